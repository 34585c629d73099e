// Inline forms of the OpenCL builtins the hot loops use most. PoCL links its builtin library
// after optimisation, so every dot(), fabs(), fmax(), normalize() ... is an out-of-line call
// there (a profile of the path tracer spent a quarter of its time in such calls and their
// call overhead). Each function here computes what the OpenCL specification defines for the
// builtin of the same name, NaN rules included, and the macros below route our code's calls
// to them; clr_lib_* still reach the library, as the inline length and normalize do for the
// rare operands (subnormal or overflowing lengths) where the library rescales. On GPU
// compilers the builtins compile to these same operations anyway, so the forms are used on CPU
// devices only (INLINE_BUILTINS), where they matter, and GPU compilers never see the clang
// extensions they rely on (overloadable functions, __builtin_sqrtf).
// Included first by types.cl, so every kernel file sees the same definitions.

#pragma OPENCL FP_CONTRACT OFF  // as in types.cl: dot and cross round as written

#ifdef INLINE_BUILTINS  // set by clrender/program.py for CPU devices
#define CLR_OVL inline __attribute__((overloadable, always_inline))

// The library builtins, reachable after the macros below take their names (PoCL itself
// defines some of those names as macros, so `(name)(x)` is no way back): the rescaling
// fallbacks here and the tests that compare both forms call them.
#define CLR_DEF_LIB1(F, T) CLR_OVL T clr_lib_##F(T x) { return F(x); }
#define CLR_DEF_LIB2(F, T) CLR_OVL T clr_lib_##F(T x, T y) { return F(x, y); }
CLR_DEF_LIB2(fmax, float)
CLR_DEF_LIB2(fmin, float)
CLR_DEF_LIB1(fabs, float)
CLR_DEF_LIB1(sqrt, float)
CLR_DEF_LIB1(sqrt, float8)  // kernels/lanes.cl: the library's vector form
CLR_OVL int clr_lib_isfinite(float x) { return isfinite(x); }
CLR_DEF_LIB2(cross, float3)
CLR_OVL float clr_lib_dot(float3 a, float3 b) { return dot(a, b); }
#define CLR_DEF_LIB_LENGTH(T)                                               \
    CLR_OVL float clr_lib_length(T v) { return length(v); }                 \
    CLR_OVL T clr_lib_normalize(T v) { return normalize(v); }
CLR_DEF_LIB_LENGTH(float2)
CLR_DEF_LIB_LENGTH(float3)
CLR_DEF_LIB_LENGTH(float4)

// One definition per float width the shading code uses: (v, v) and, for vectors, (v, scalar).
#define CLR_FOR_FLOAT_WIDTHS(M) M(float) M(float2) M(float3) M(float4)
#define CLR_FOR_VECTOR_WIDTHS(M) M(float2, float) M(float3, float) M(float4, float)

// fmax/fmin: the non-NaN operand when one is NaN.
#define CLR_DEF_FMINMAX(T)                                                          \
    CLR_OVL T clr_fmax(T a, T b) { return ((a > b) | (b != b)) ? a : b; }           \
    CLR_OVL T clr_fmin(T a, T b) { return ((a < b) | (b != b)) ? a : b; }
CLR_FOR_FLOAT_WIDTHS(CLR_DEF_FMINMAX)
#define CLR_DEF_FMINMAX_S(T, S)                                                     \
    CLR_OVL T clr_fmax(T a, S b) { return clr_fmax(a, (T)(b)); }                   \
    CLR_OVL T clr_fmin(T a, S b) { return clr_fmin(a, (T)(b)); }
CLR_FOR_VECTOR_WIDTHS(CLR_DEF_FMINMAX_S)

// fabs clears the sign bit (so fabs(-0) = +0 and NaN stays NaN).
CLR_OVL float clr_fabs(float x) { return as_float(as_uint(x) & 0x7fffffffu); }
CLR_OVL float2 clr_fabs(float2 x) { return as_float2(as_uint2(x) & 0x7fffffffu); }
CLR_OVL float3 clr_fabs(float3 x) { return as_float3(as_uint3(x) & 0x7fffffffu); }
CLR_OVL float4 clr_fabs(float4 x) { return as_float4(as_uint4(x) & 0x7fffffffu); }
CLR_OVL double clr_fabs(double x) { return as_double(as_ulong(x) & 0x7fffffffffffffffUL); }

// sqrt: the compiler's builtin is the IEEE (correctly rounded) square root instruction.
CLR_OVL float clr_sqrt(float x) { return __builtin_sqrtf(x); }
CLR_OVL double clr_sqrt(double x) { return __builtin_sqrt(x); }
CLR_OVL float2 clr_sqrt(float2 x) { return (float2)(__builtin_sqrtf(x.x), __builtin_sqrtf(x.y)); }
CLR_OVL float3 clr_sqrt(float3 x) { return (float3)(__builtin_sqrtf(x.x), __builtin_sqrtf(x.y), __builtin_sqrtf(x.z)); }
CLR_OVL float4 clr_sqrt(float4 x) { return (float4)(clr_sqrt(x.xy), clr_sqrt(x.zw)); }
#if defined(__AVX__) && defined(__x86_64__)
CLR_OVL float8 clr_sqrt(float8 x) { return __builtin_ia32_sqrtps256(x); }  // vsqrtps, as IEEE as sqrtss
#else
CLR_OVL float8 clr_sqrt(float8 x) { return clr_lib_sqrt(x); }
#endif
// Two halves (no AVX-512 builtin here: this source is compiled unchanged on either ISA).
CLR_OVL float16 clr_sqrt(float16 x) { return (float16)(clr_sqrt(x.lo), clr_sqrt(x.hi)); }
#ifdef cl_khr_fp64  // the packets' sphere roots (kernels/intersect.cl)
#if defined(__AVX__) && defined(__x86_64__)
CLR_OVL double4 clr_sqrt(double4 x) { return __builtin_ia32_sqrtpd256(x); }  // vsqrtpd
#else
CLR_DEF_LIB1(sqrt, double4)
CLR_OVL double4 clr_sqrt(double4 x) { return clr_lib_sqrt(x); }
#endif
CLR_OVL double8 clr_sqrt(double8 x) { return (double8)(clr_sqrt(x.lo), clr_sqrt(x.hi)); }
CLR_OVL double16 clr_sqrt(double16 x) { return (double16)(clr_sqrt(x.lo), clr_sqrt(x.hi)); }
#endif

// isfinite: the exponent is not all ones (the library's is a call).
CLR_OVL int clr_isfinite(float x) { return (as_uint(x) & 0x7f800000u) != 0x7f800000u; }

// dot and cross, summed left to right as written (FP_CONTRACT is off in types.cl).
CLR_OVL float clr_dot(float a, float b) { return a * b; }
CLR_OVL float clr_dot(float2 a, float2 b) { return a.x * b.x + a.y * b.y; }
CLR_OVL float clr_dot(float3 a, float3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
CLR_OVL float clr_dot(float4 a, float4 b) { return a.x * b.x + a.y * b.y + a.z * b.z + a.w * b.w; }
CLR_OVL double clr_dot(double3 a, double3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
CLR_OVL float3 clr_cross(float3 a, float3 b) {
    return (float3)(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
CLR_OVL double3 clr_cross(double3 a, double3 b) {
    return (double3)(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}

// A squared length the direct formulas can use: normal (neither subnormal, zero, nor infinite).
CLR_OVL bool clr_normal_square(float l2) { return l2 >= FLT_MIN && l2 <= FLT_MAX; }

// length and normalize: direct when the squared length is a normal float, else the library's
// rescaling versions (zero vectors, tiny or huge components).
#define CLR_DEF_LENGTH(T)                                                           \
    CLR_OVL float clr_length(T v) {                                                 \
        float l2 = clr_dot(v, v);                                                   \
        return clr_normal_square(l2) ? __builtin_sqrtf(l2) : clr_lib_length(v);           \
    }                                                                               \
    CLR_OVL T clr_normalize(T v) {                                                  \
        float l2 = clr_dot(v, v);                                                   \
        return clr_normal_square(l2) ? v / __builtin_sqrtf(l2) : clr_lib_normalize(v);    \
    }
CLR_DEF_LENGTH(float2)
CLR_DEF_LENGTH(float3)
CLR_DEF_LENGTH(float4)
CLR_OVL float clr_length(float v) { return clr_fabs(v); }

// Integer and float min / max / clamp (OpenCL leaves NaN operands undefined for these).
#define CLR_DEF_MINMAX(T)                                                           \
    CLR_OVL T clr_min(T a, T b) { return b < a ? b : a; }                           \
    CLR_OVL T clr_max(T a, T b) { return a < b ? b : a; }                           \
    CLR_OVL T clr_clamp(T x, T lo, T hi) { return clr_min(clr_max(x, lo), hi); }
CLR_DEF_MINMAX(int)
CLR_DEF_MINMAX(uint)
CLR_DEF_MINMAX(long)
CLR_DEF_MINMAX(ulong)
CLR_DEF_MINMAX(float)
CLR_DEF_MINMAX(float2)
CLR_DEF_MINMAX(float3)
CLR_DEF_MINMAX(float4)
CLR_DEF_MINMAX(int2)
CLR_DEF_MINMAX(int3)
CLR_DEF_MINMAX(int4)
#define CLR_DEF_MINMAX_S(T, S)                                                      \
    CLR_OVL T clr_min(T a, S b) { return clr_min(a, (T)(b)); }                      \
    CLR_OVL T clr_max(T a, S b) { return clr_max(a, (T)(b)); }                      \
    CLR_OVL T clr_clamp(T x, S lo, S hi) { return clr_clamp(x, (T)(lo), (T)(hi)); }
CLR_DEF_MINMAX_S(float2, float)
CLR_DEF_MINMAX_S(float3, float)
CLR_DEF_MINMAX_S(float4, float)

// mix(a, b, t) = a + (b - a) * t, the specification's formula.
#define CLR_DEF_MIX(T)                                                              \
    CLR_OVL T clr_mix(T a, T b, T t) { return a + (b - a) * t; }
CLR_FOR_FLOAT_WIDTHS(CLR_DEF_MIX)
#define CLR_DEF_MIX_S(T, S)                                                         \
    CLR_OVL T clr_mix(T a, T b, S t) { return a + (b - a) * t; }
CLR_FOR_VECTOR_WIDTHS(CLR_DEF_MIX_S)

#undef fmax
#define fmax(a, b) clr_fmax(a, b)
#undef fmin
#define fmin(a, b) clr_fmin(a, b)
#undef fabs
#define fabs(x) clr_fabs(x)
#undef sqrt
#define sqrt(x) clr_sqrt(x)
#undef isfinite
#define isfinite(x) clr_isfinite(x)
#undef dot
#define dot(a, b) clr_dot(a, b)
#undef cross
#define cross(a, b) clr_cross(a, b)
#undef length
#define length(v) clr_length(v)
#undef normalize
#define normalize(v) clr_normalize(v)
#undef min
#define min(a, b) clr_min(a, b)
#undef max
#define max(a, b) clr_max(a, b)
#undef clamp
#define clamp(x, lo, hi) clr_clamp(x, lo, hi)
#undef mix
#define mix(a, b, t) clr_mix(a, b, t)
#endif  // INLINE_BUILTINS

// sin and cos of an angle in [-4 pi, 4 pi] (the samplers' angles: 2 pi u, disk and cone
// angles): a Cody-Waite reduction by pi/2 in three parts, then minimax polynomials on
// [-pi/4, pi/4] (Cephes' sinf/cosf coefficients), within 2 ulp of the true values there and
// the same bits on every device. PoCL's sin/cos spend most of their time in a general
// argument reduction these angles never need.
// One source for the scalar form and kernels/lanes.cl's lane-wide one: F/I the float and int
// types, TO_I/TO_F their conversions (truncating, as a C cast).
#define DEFINE_SIN_COS_SMALL(NAME, F, I, TO_I, TO_F)                                              \
    inline F NAME(F x, F* cos_out) {                                                               \
        F q = x * 0x1.45f306p-1f; /* x * 2/pi */                                                   \
        I k = TO_I(q + (q >= 0.0f ? (F)(0.5f) : (F)(-0.5f)));                                      \
        F kf = TO_F(k);                                                                            \
        F r = ((x - kf * 1.5703125f) - kf * 4.837512969970703125e-4f) - kf * 7.549789948768648e-8f; \
        F r2 = r * r;                                                                              \
        F s = r + r * r2 * (-1.6666654611e-1f + r2 * (8.3321608736e-3f + r2 * -1.9515295891e-4f));  \
        F c = 1.0f - 0.5f * r2 +                                                                   \
              r2 * r2 * (4.166664568298827e-2f + r2 * (-1.388731625493765e-3f + r2 * 2.443315711809948e-5f)); \
        I quadrant = k & 3;                                                                        \
        F sin_x = quadrant == 0 ? s : (quadrant == 1 ? c : (quadrant == 2 ? -s : -c));             \
        *cos_out = quadrant == 0 ? c : (quadrant == 1 ? -s : (quadrant == 2 ? -c : s));            \
        return sin_x;                                                                              \
    }
#define CLR_CAST_INT(x) ((int)(x))
#define CLR_CAST_FLOAT(x) ((float)(x))
DEFINE_SIN_COS_SMALL(sin_cos_small, float, int, CLR_CAST_INT, CLR_CAST_FLOAT)

// atan2(y, x) / pi and acos(c) / pi, the lat-long maps' angles (kernels/envmap.cl latlong_st):
// t, the smaller of |y| and |x| over the larger, is reduced to |z| <= tan(pi/8) (above it
// atan t = pi/4 + atan((t - 1) / (t + 1))), atan z = z + z^3 P(z^2) with P a degree-4 fit made
// for this (weighted least squares on Chebyshev nodes, within 0.61 ulp of float64's atan there
// in float32), then the octant restored (within 2.5 ulp of float64's atan2 / pi, measured in
// tests/test_kernel_builtins.py); acos c = atan2(sqrt((1 - c)(1 + c)), c). The library's
// atan2pi and acospi have no vector form that promises their scalar bits, so lanes called them
// one by one (the environment then cost about 10 % of matpreview's time); this one source gives
// the scalar and the lane-wide forms the same bits. F/I the float and mask types, ABS and SQRT
// their fabs and sqrt. The sign of a zero is not read: (-0, x < 0) gives 1 (the seam's other
// side), (+-0, -0) gives 0.
#define DEFINE_ATAN2PI(NAME, ACOS_NAME, F, I, ABS, SQRT)                                            \
    inline F NAME(F y, F x) {                                                                      \
        F ax = ABS(x), ay = ABS(y);                                                                \
        I swap = ay > ax;                                                                          \
        F lo = swap ? ax : ay, hi = swap ? ay : ax;                                                \
        F t = hi > 0.0f ? lo / hi : (F)(0.0f);                                                     \
        I big = t > 0.414213568f;                                                                  \
        F z = big ? (t - 1.0f) / (t + 1.0f) : t;                                                   \
        F w = z * z;                                                                               \
        F p = -0.333333194f + w * (0.199986979f + w * (-0.142475829f + w * (0.106226929f + w * -0.0614968389f))); \
        F a = z + z * w * p;                                                                       \
        a = big ? a + 0.785398185f : a;                                                            \
        a = swap ? 1.57079637f - a : a;                                                            \
        a = x < 0.0f ? 3.14159274f - a : a;                                                        \
        a = y < 0.0f ? -a : a;                                                                     \
        return a * 0.318309873f;                                                                   \
    }                                                                                              \
    inline F ACOS_NAME(F c) { return NAME(SQRT((1.0f - c) * (1.0f + c)), c); }
DEFINE_ATAN2PI(atan2pi_poly, acospi_poly, float, int, fabs, sqrt)

// log(1 + x), for Beckmann's sampler (kernels/sampling.cl DEFINE_BECKMANN: log1p(-u), u in
// [0, 1)): y = 1 + x = 2^k m with m in [sqrt(1/2), sqrt(2)), log m = 2 atanh(s) with
// s = (m - 1) / (m + 1) (|s| <= 0.1716) by 2 s + s^3 P(s^2), P a degree-2 fit made for this as
// atan2pi_poly's, plus y's rounding error (x - (y - 1)) / y and k ln 2 in two parts (k ln2_hi
// exact). Within 2.5 ulp of float64's log1p on (-1, 1] (2.24 seen: tests/test_kernel_builtins.py);
// -inf at -1, NaN below or at NaN, +inf at +inf. The library's log1p is an out-of-line call that
// lanes made one by one (Sleef_log1pf_u10, 2 % of matpreview's profile); this one source gives the
// scalar and lane-wide forms the same bits. F/I the float and int types, AS_I/AS_F their
// reinterpretations, TO_F the int-to-float conversion.
#define DEFINE_LOG1P(NAME, F, I, AS_I, AS_F, TO_F)                                                \
    inline F NAME(F x) {                                                                           \
        F y = 1.0f + x;                                                                            \
        I iy = AS_I(y);                                                                            \
        I k = (iy - 0x3f3504f3) >> 23; /* 0x3f3504f3: sqrt(1/2) */                                  \
        F m = AS_F(iy - (k << 23));                                                                \
        F f = m - 1.0f;                                                                            \
        F c = (x - (y - 1.0f)) / y;                                                                \
        F s = f / (2.0f + f), z = s * s;                                                           \
        F r = 2.0f * s + s * z * (0.666667581f + z * (0.399798304f + z * 0.298104793f));           \
        F kf = TO_F(k);                                                                            \
        F out = kf * 0.693145752f + (r + (c + kf * 1.42860677e-06f));                              \
        out = y == 0.0f ? (F)(-INFINITY) : out;                                                    \
        out = y < 0.0f ? (F)(NAN) : out;                                                           \
        return x == INFINITY ? x : out;                                                            \
    }
DEFINE_LOG1P(log1p_poly, float, int, as_int, as_float, CLR_CAST_FLOAT)
