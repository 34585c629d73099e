// Film: where each sample lands in its pixel, and compensated accumulation of samples, so a
// pixel summed over millions of samples does not drift (Kahan summation in float32).
// requires: types.cl sampling.cl camera.cl

#define COUNTER_RAYS 0
#define COUNTER_NONFINITE 1
#define COUNTER_STACK_OVERFLOW 2
#define COUNTER_MEDIUM_OVERFLOW 3  // whitted: media a ray could not record (kernels/media.cl)

// Rows of the `world` buffer: background, ambient, and the media around the camera (material
// indices as int bits, -1 unused; written by whitted_eye_media, clrender/render.py film_buffers).
#define WORLD_EYE_MEDIA 2

// Random dimensions every camera sample uses first: pixel position, lens, time.
#define DIM_PIXEL 0
#define DIM_LENS 2
#define DIM_TIME 4

// Sub-pixel position of sample `index`: the pixel centre for sampler -1 (one sample per pixel),
// else a SAMPLER_* point in the pixel (box filter; stratified and Sobol spread spp_total samples).
inline float2 pixel_sample(int pixel, uint index, uint seed, int sampler, uint spp_total) {
    if (sampler < 0) return (float2)(0.5f, 0.5f);
    return sample_2d((uint)pixel, index, DIM_PIXEL, seed, sampler, spp_total);
}

// The camera ray of one sample: pixel position, lens position and time all drawn for it.
// PINHOLE_CAMERA and STATIC_CAMERA (clrender/camera.py camera_defines) skip the draws nothing
// reads: a pinhole ignores the lens sample, and without camera or object motion the time only
// blends a pose with itself. Each dimension is its own counter, so the others keep their values.
inline Ray film_camera_ray(const Camera* cam, int pixel, int width, uint index, uint seed, int sampler, uint spp_total) {
    float2 j = pixel_sample(pixel, index, seed, sampler, spp_total);
    int smp = max(sampler, 0);
#ifdef PINHOLE_CAMERA
    float2 lens = (float2)(0.5f);
#else
    float2 lens = sample_2d((uint)pixel, index, DIM_LENS, seed, smp, spp_total);
#endif
#if defined(STATIC_CAMERA) && !defined(HAS_MOTION)
    float t = 0.0f;
#else
    float t = sample_1d((uint)pixel, index, DIM_TIME, seed, smp, spp_total);
#endif
    return camera_ray(cam, (pixel % width) + j.x, (pixel / width) + j.y, lens, t);
}

// Two half-buffers: samples with even and odd index accumulate apart, so their difference
// estimates the noise; the image is their sum. Each is a Kahan sum (comp carries the low-order
// bits lost by each addition) and sees its samples in index order whatever the pass sizes, so
// an interrupted and resumed render is bit-identical to an uninterrupted one.
inline void film_add(__global float4* sum, __global float4* comp, int pixel, int n_pixels, uint index, float3 value) {
    int slot = pixel + (int)(index & 1u) * n_pixels;
    float4 s = sum[slot];
    float4 y = (float4)(value, 0.0f) - comp[slot];
    float4 t = s + y;
    comp[slot] = (t - s) - y;
    sum[slot] = t;
}

// Where in the film's order work-item `item` of a launch works. PoCL's CPU device deals its
// threads work-groups in contiguous runs that shrink as the launch drains (the first a thread's
// share of all groups), so with the film in order one thread could take the costly rows and the
// other wait: a 120x120 Whitted render kept 1.41 of 2 cores busy. With FILM_STRIPES (CPU
// devices, clrender/device.py) the launch's items go to the film in runs of `run` consecutive
// items (a divisor of the launch's size), dealt in turn to FILM_STRIPES stripes of the film
// (run k to stripe k % FILM_STRIPES): every group then holds a sample of the whole image. A
// pixel's samples depend on the pixel alone, so images do not change. GPUs schedule groups
// themselves and keep the film's order (a warp's items stay neighbours).
#ifdef FILM_STRIPES
inline int film_order(int item, int run) {
    int runs = (int)get_global_size(0) / run, r = item / run;
    if (r >= runs) return item;
    int per_stripe = runs / FILM_STRIPES, longer = runs % FILM_STRIPES, stripe = r % FILM_STRIPES;
    return (stripe * per_stripe + min(stripe, longer) + r / FILM_STRIPES) * run + item % run;
}
#else
inline int film_order(int item, int run) { return item; }
#endif

// The per-pixel sample loop every image kernel shares: the work-item's pixel (work-items past the
// film return), its samples sample_start .. sample_start + sample_count - 1 in index order, and
// each sample's radiance into the film (non-finite values counted in `bad` and dropped).
#define FILM_PIXEL(pixel)                             \
    int pixel = film_order((int)get_global_id(0), 64); \
    if (pixel >= width * height) return
#define FOR_EACH_SAMPLE(index) for (uint index = sample_start; index - sample_start < sample_count; ++index)
#define FILM_ADD(pixel, index, L, bad) \
    film_add(accum, accum_comp, pixel, width * height, index, guard_radiance(L, bad))

inline void report_counters(__global int* counters, int rays, int nonfinite, int overflow) {
    atomic_add(&counters[COUNTER_RAYS], rays);
    if (nonfinite) atomic_add(&counters[COUNTER_NONFINITE], nonfinite);
    if (overflow) atomic_add(&counters[COUNTER_STACK_OVERFLOW], overflow);
}

inline void report_medium_overflows(__global int* counters, int dropped) {
    if (dropped) atomic_add(&counters[COUNTER_MEDIUM_OVERFLOW], dropped);
}

// Kernel parameters every image method shares after the scene's.
#define FILM_PARAMS                                                                         \
    __global const Camera* camera, __global const float4* world, int width, int height,   \
    uint sample_start, uint sample_count, uint seed, int sampler, uint spp_total,        \
    __global float4* accum, __global float4* accum_comp, __global int* counters
