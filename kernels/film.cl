// Film: where each sample lands in its pixel, and compensated accumulation of samples, so a
// pixel summed over millions of samples does not drift (Kahan summation in float32).
// requires: types.cl sampling.cl

#define COUNTER_RAYS 0
#define COUNTER_NONFINITE 1
#define COUNTER_STACK_OVERFLOW 2

// Sub-pixel position of sample `index`: the pixel centre when jitter is off (one sample per
// pixel), else uniform in the pixel (box filter).
inline float2 pixel_sample(int pixel, uint index, uint seed, int jitter) {
    if (!jitter) return (float2)(0.5f, 0.5f);
    return (float2)(rand_unit(pixel, index, 0u, seed), rand_unit(pixel, index, 1u, seed));
}

// sum += value, with comp carrying the low-order bits lost by each addition.
inline void film_add(__global float4* sum, __global float4* comp, int pixel, float3 value) {
    float4 s = sum[pixel];
    float4 y = (float4)(value, 0.0f) - comp[pixel];
    float4 t = s + y;
    comp[pixel] = (t - s) - y;
    sum[pixel] = t;
}

inline void report_counters(__global int* counters, int rays, int nonfinite, int overflow) {
    atomic_add(&counters[COUNTER_RAYS], rays);
    if (nonfinite) atomic_add(&counters[COUNTER_NONFINITE], nonfinite);
    if (overflow) atomic_add(&counters[COUNTER_STACK_OVERFLOW], overflow);
}

// Kernel parameters every image method shares after the scene's.
#define FILM_PARAMS                                                                         \
    __global const Camera* camera, __global const float4* world, int width, int height,   \
    uint sample_start, uint sample_count, uint seed, int jitter,                         \
    __global float4* accum, __global float4* accum_comp, __global int* counters
