// Lane-wide forms of the shading functions, for the path tracer's lanes (kernels/path.cl): one
// work-item runs LANES paths, one per lane of floatL vectors (LANES = 1, 8 or 16; -DLANES).
// PoCL runs a kernel with loops one work-item at a time as scalar code; written over floatL the
// same arithmetic fills the vector units (8 lanes on AVX2, 16 on AVX-512), and at LANES = 1 the
// same source is plain scalar code. Each function performs the operations of its scalar
// namesake in the same order (FP_CONTRACT is off), so every lane gives the scalar function's
// bits; tests check it at every width. Branches become per-lane selects, so both sides are
// computed: only cheap, finite-safe ones. Masks are what comparisons give (-1/0 per lane for
// vectors, 1/0 for scalars): they are combined with & | ! and selected with ?:, never counted.
// requires: types.cl numerics.cl sampling.cl intersect.cl optics.cl

#ifndef LANES
#define LANES 1
#endif
#define LCAT_(a, b) a##b
#define LCAT(a, b) LCAT_(a, b)
#if LANES == 1
#define floatL float
#define intL int
#define uintL uint
#define ANY_L(m) ((m) != 0)
#define MASK_BITS_L(m) ((m) != 0)
#define TO_FLOATL(x) ((float)(x))
#define TO_INTL(x) ((int)(x))
#define as_intL as_int
#define as_uintL as_uint
#define as_floatL as_float
#define LANE_INDICES 0
typedef vec3x v3;
#elif LANES == 8 || LANES == 16
#define floatL LCAT(float, LANES)
#define intL LCAT(int, LANES)
#define uintL LCAT(uint, LANES)
#define ANY_L LCAT(ANY_, LANES)
#define MASK_BITS_L LCAT(MASK_BITS_, LANES)
#define TO_FLOATL LCAT(TO_FLOAT, LANES)
#define TO_INTL LCAT(TO_INT, LANES)
#define as_intL LCAT(as_int, LANES)
#define as_uintL LCAT(as_uint, LANES)
#define as_floatL LCAT(as_float, LANES)
#if LANES == 16
#define LANE_INDICES (int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15)
#else
#define LANE_INDICES (intL)(0, 1, 2, 3, 4, 5, 6, 7)
#endif
typedef LCAT(vec3x, LANES) v3;
#else
#error "LANES must be 1, 8 or 16"
#endif

// `FOR_EACH_LANE(j, m) body`: the body for each lane j set in mask m, lowest first; the mask is
// read once, at the start. (A scan of all LANES lanes, testing each, ran its compare and branch
// sixteen times per bounce for the few lanes a mask holds.)
#define FOR_EACH_LANE(j, m) \
    for (int lanes_left_ = MASK_BITS_L(m), j = 0; lanes_left_ != 0 && ((j = 31 - clz(lanes_left_ & -lanes_left_)), 1); \
         lanes_left_ &= lanes_left_ - 1)

// The pixels of work-item `item` on a width x height film: a tile of LANE_TILE_W x LANE_TILE_H
// pixels (4 x 4 at 16 lanes, 4 x 2 at 8), tiles in rows (clrender/render.py sizes the launch
// to match); lanes past the film's edge get pixel width * height. Camera rays of a tile stay
// closer together than those of a row of LANES pixels, so their packet visits fewer nodes.
// Random numbers follow the pixel, so any layout gives one pixel per work-item's image.
#if LANES == 16
#define LANE_TILE_W 4
#define LANE_TILE_H 4
#elif LANES == 8
#define LANE_TILE_W 4
#define LANE_TILE_H 2
#else
#define LANE_TILE_W 1
#define LANE_TILE_H 1
#endif
inline intL lane_tile_pixels(int item, int width, int height) {
    int tiles_x = (width + LANE_TILE_W - 1) / LANE_TILE_W;
    intL x = (item % tiles_x) * LANE_TILE_W + LANE_INDICES % LANE_TILE_W;
    intL y = (item / tiles_x) * LANE_TILE_H + LANE_INDICES / LANE_TILE_W;
    return ((x < width) & (y < height)) ? y * width + x : (intL)(width * height);
}
// The lane kernels' counterpart of film.cl's FILM_PIXEL: the work-item's tile of pixels and the
// lanes whose pixel is on the film (a kernel of FILM_PARAMS); work-items past the film return.
#define LANE_PIXELS(pixel, on_film)                                        \
    intL pixel = lane_tile_pixels(film_order((int)get_global_id(0), 16), width, height); \
    intL on_film = pixel < width * height;                                \
    if (!ANY_L(on_film)) return

// How many lanes of a mask are set.
inline int lane_count(intL m) { return popcount(MASK_BITS_L(m)); }

inline v3 v3_make(floatL x, floatL y, floatL z) {
    v3 r = {x, y, z};
    return r;
}
inline v3 v3_splat(float3 a) { return v3_make((floatL)(a.x), (floatL)(a.y), (floatL)(a.z)); }
inline v3 v3_add(v3 a, v3 b) { return v3_make(a.x + b.x, a.y + b.y, a.z + b.z); }
inline v3 v3_sub(v3 a, v3 b) { return v3_make(a.x - b.x, a.y - b.y, a.z - b.z); }
inline v3 v3_mul(v3 a, v3 b) { return v3_make(a.x * b.x, a.y * b.y, a.z * b.z); }
inline v3 v3_scale(v3 a, floatL s) { return v3_make(a.x * s, a.y * s, a.z * s); }
inline v3 v3_neg(v3 a) { return v3_make(-a.x, -a.y, -a.z); }
inline floatL v3_dot(v3 a, v3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline v3 v3_cross(v3 a, v3 b) {
    return v3_make(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
inline v3 v3_select(intL m, v3 yes, v3 no) {
    return v3_make(m ? yes.x : no.x, m ? yes.y : no.y, m ? yes.z : no.z);
}
inline floatL abs_l(floatL x) { return as_floatL(as_intL(x) & 0x7fffffff); }
// fmax / fmin with the specification's NaN rule, as builtins.cl's inline forms.
inline floatL fmax_l(floatL a, floatL b) { return ((a > b) | (b != b)) ? a : b; }
inline floatL fmin_l(floatL a, floatL b) { return ((a < b) | (b != b)) ? a : b; }
inline floatL max3_l(v3 v) { return fmax_l(v.x, fmax_l(v.y, v.z)); }
inline floatL sqrt_l(floatL x) { return sqrt(x); }

// Lane j of a vector, and the vector with lane j replaced (through memory: j is a run-time index).
inline float lane_f(floatL v, int j) { return ((float*)&v)[j]; }
inline int lane_i(intL v, int j) { return ((int*)&v)[j]; }
inline float3 v3_lane(v3 v, int j) { return (float3)(lane_f(v.x, j), lane_f(v.y, j), lane_f(v.z, j)); }
inline void set_lane_f(floatL* v, int j, float x) { ((float*)v)[j] = x; }
inline void v3_set_lane(v3* v, int j, float3 a) {
    set_lane_f(&v->x, j, a.x);
    set_lane_f(&v->y, j, a.y);
    set_lane_f(&v->z, j, a.z);
}

// Gathers: lane j reads element i[j]. The vectors are built from the loaded values (the
// compiler emits inserts and shuffles) rather than written lane by lane in memory, which keeps
// the live vectors in registers (measured: the same speed either way on PoCL). Sixteen lanes
// are two gathers of eight.
#if LANES == 1
inline float gather_f(__global const float* a, int i) { return a[i]; }
inline int gather_i(__global const int* a, int i) { return a[i]; }
inline v3 gather_v3(__global const float4* a, int i) {
    float4 v = a[i];
    return v3_make(v.x, v.y, v.z);
}
#else
inline float8 gather_f8(__global const float* a, int8 i) {
    return (float8)(a[i.s0], a[i.s1], a[i.s2], a[i.s3], a[i.s4], a[i.s5], a[i.s6], a[i.s7]);
}
inline int8 gather_i8(__global const int* a, int8 i) {
    return (int8)(a[i.s0], a[i.s1], a[i.s2], a[i.s3], a[i.s4], a[i.s5], a[i.s6], a[i.s7]);
}
// xyz of the float4 a[idx[j]] in lane j.
inline vec3x8 gather_v3_8(__global const float4* a, int8 i) {
    float4 a0 = a[i.s0], a1 = a[i.s1], a2 = a[i.s2], a3 = a[i.s3];
    float4 a4 = a[i.s4], a5 = a[i.s5], a6 = a[i.s6], a7 = a[i.s7];
    vec3x8 r = {(float8)(a0.x, a1.x, a2.x, a3.x, a4.x, a5.x, a6.x, a7.x),
                (float8)(a0.y, a1.y, a2.y, a3.y, a4.y, a5.y, a6.y, a7.y),
                (float8)(a0.z, a1.z, a2.z, a3.z, a4.z, a5.z, a6.z, a7.z)};
    return r;
}
#if LANES == 8
inline float8 gather_f(__global const float* a, int8 i) { return gather_f8(a, i); }
inline int8 gather_i(__global const int* a, int8 i) { return gather_i8(a, i); }
inline v3 gather_v3(__global const float4* a, int8 i) { return gather_v3_8(a, i); }
#else
inline float16 gather_f(__global const float* a, int16 i) { return (float16)(gather_f8(a, i.lo), gather_f8(a, i.hi)); }
inline int16 gather_i(__global const int* a, int16 i) { return (int16)(gather_i8(a, i.lo), gather_i8(a, i.hi)); }
inline v3 gather_v3(__global const float4* a, int16 i) {
    vec3x8 lo = gather_v3_8(a, i.lo), hi = gather_v3_8(a, i.hi);
    return v3_make((float16)(lo.x, hi.x), (float16)(lo.y, hi.y), (float16)(lo.z, hi.z));
}
#endif
#endif

// normalize as builtins.cl: direct for a normal squared length; lanes outside that range (zero,
// tiny or huge vectors) take the library's rescaling form one by one.
inline v3 v3_normalize(v3 v) {
    floatL l2 = v3_dot(v, v);
    floatL len = sqrt_l(l2);
    v3 r = v3_make(v.x / len, v.y / len, v.z / len);
    intL odd = !((l2 >= FLT_MIN) & (l2 <= FLT_MAX));
    if (ANY_L(odd))
        FOR_EACH_LANE(j, odd)
            v3_set_lane(&r, j, normalize(v3_lane(v, j)));
    return r;
}

// length as builtins.cl: direct for a normal squared length, else the library's, lane by lane.
inline floatL v3_length(v3 v) {
    floatL l2 = v3_dot(v, v);
    floatL len = sqrt_l(l2);
    intL odd = !((l2 >= FLT_MIN) & (l2 <= FLT_MAX));
    if (ANY_L(odd))
        FOR_EACH_LANE(j, odd)
            set_lane_f(&len, j, length(v3_lane(v, j)));
    return len;
}

// builtins.cl's clamp(x, 0, 1) (min(max(x, 0), 1) as it orders them) per coordinate.
inline v3 v3_clamp_unit(v3 v) {
    floatL zero = (floatL)(0.0f), one = (floatL)(1.0f);
    v3 m = v3_make(v.x < zero ? zero : v.x, v.y < zero ? zero : v.y, v.z < zero ? zero : v.z);
    return v3_make(one < m.x ? one : m.x, one < m.y ? one : m.y, one < m.z ? one : m.z);
}

// sampling.cl's rand_unit per lane (pixel, sample index, dimension).
DEFINE_HASH_U32(hash_u32_l, uintL)
inline floatL u32_to_unit_l(uintL x) { return TO_FLOATL(as_intL(x >> 8)) * (1.0f / 16777216.0f); }
inline floatL rand_unit_l(uintL pixel, uintL sample, uintL dim, uint seed) {
    uintL h = hash_u32_l(dim ^ (uintL)(hash_u32(seed)));
    return u32_to_unit_l(hash_u32_l(pixel ^ hash_u32_l(sample ^ h)));
}

// sampling.cl's sobol_2d per lane (pixel, index, dimension).
DEFINE_BIT_REVERSE(bit_reverse32_l, uintL)
DEFINE_LK_PERMUTE(lk_permute_l, uintL)
DEFINE_SOBOL_DIM1_REVERSED(sobol_dim1_reversed_l, uintL)
inline uintL owen_scramble_l(uintL x, uintL seed) { return bit_reverse32_l(lk_permute_l(bit_reverse32_l(x), seed)); }
inline void sobol_2d_l(uintL pixel, uintL index, uintL dim, uint seed, floatL* u, floatL* v) {
    uint inner = hash_u32(seed ^ hash_u32(SALT_SOBOL_2D));  // hash4's lane-independent part
    uintL key = hash_u32_l(pixel ^ hash_u32_l(dim ^ (uintL)(inner)));
    uintL i = owen_scramble_l(index, hash_u32_l(key ^ 0x1u));
    uintL x = bit_reverse32_l(lk_permute_l(i, hash_u32_l(key ^ 0x2u)));
    // owen_scramble(sobol_dim1(i)): the bit reversals between them cancel.
    uintL y = bit_reverse32_l(lk_permute_l(sobol_dim1_reversed_l(i), hash_u32_l(key ^ 0x3u)));
    *u = u32_to_unit_l(x);
    *v = u32_to_unit_l(y);
}

// clamp_unit2 per coordinate.
inline floatL clamp_unit_l(floatL u) { return fmin_l(fmax_l(u, (floatL)(0.0f)), (floatL)(SAMPLING_ONE_MINUS_EPS)); }

// builtins.cl's sin_cos_small.
DEFINE_SIN_COS_SMALL(sin_cos_small_l, floatL, intL, TO_INTL, TO_FLOATL)
// builtins.cl's atan2pi_poly and acospi_poly.
DEFINE_ATAN2PI(atan2pi_poly_l, acospi_poly_l, floatL, intL, abs_l, sqrt_l)

// sampling.cl's sample_concentric_disk (the lanes' unused branch divides by zero harmlessly).
inline void sample_concentric_disk_l(floatL ux, floatL uy, floatL* dx, floatL* dy) {
    floatL ox = 2.0f * clamp_unit_l(ux) - 1.0f, oy = 2.0f * clamp_unit_l(uy) - 1.0f;
    intL wide = abs_l(ox) > abs_l(oy);
    floatL r = wide ? ox : oy;
    floatL theta = wide ? (M_PI_F * 0.25f) * (oy / ox) : M_PI_F * 0.5f - (M_PI_F * 0.25f) * (ox / oy);
    floatL cos_t, sin_t = sin_cos_small_l(theta, &cos_t);
    intL centre = (ox == 0.0f) & (oy == 0.0f);
    *dx = centre ? (floatL)(0.0f) : r * cos_t;
    *dy = centre ? (floatL)(0.0f) : r * sin_t;
}

// sampling.cl's frame_to_world (make_frame's basis, copysign on the bits).
inline v3 frame_to_world_l(v3 n, v3 v) {
    floatL sign = as_floatL((as_intL(n.z) & (int)0x80000000) | as_intL((floatL)(1.0f)));
    floatL a = -1.0f / (sign + n.z);
    floatL c = n.x * n.y * a;
    v3 t = v3_make(1.0f + sign * n.x * n.x * a, sign * c, -sign * n.x);
    v3 b = v3_make(c, sign + n.y * n.y * a, -n.y);
    return v3_make(v.x * t.x + v.y * b.x + v.z * n.x, v.x * t.y + v.y * b.y + v.z * n.y,
                   v.x * t.z + v.y * b.z + v.z * n.z);
}

// sampling.cl's sample_cosine_hemisphere.
inline v3 sample_cosine_hemisphere_l(floatL ux, floatL uy, v3 n, floatL* pdf) {
    floatL dx, dy;
    sample_concentric_disk_l(ux, uy, &dx, &dy);
    floatL z = sqrt_l(fmax_l((floatL)(0.0f), 1.0f - (dx * dx + dy * dy)));
    *pdf = z * SAMPLING_INV_PI;
    return frame_to_world_l(n, v3_make(dx, dy, z));
}

// sampling.cl's sample_triangle (barycentrics only: the caller forms the point).
inline void sample_triangle_bary_l(floatL ux, floatL uy, floatL* b0, floatL* b1, floatL* b2) {
    ux = clamp_unit_l(ux);
    uy = clamp_unit_l(uy);
    intL lower = ux < uy;
    floatL h1 = 0.5f * ux, h2 = 0.5f * uy;
    *b1 = lower ? h1 : ux - h2;
    *b2 = lower ? uy - h1 : h2;
    *b0 = fmax_l((floatL)(0.0f), 1.0f - *b1 - *b2);
}

// optics.cl's reflect_dir, refract_dir (*ok: no total internal reflection) and
// fresnel_dielectric in lanes.
inline v3 reflect_dir_l(v3 d, v3 n) {
    floatL k = 2.0f * v3_dot(d, n);
    return v3_make(d.x - k * n.x, d.y - k * n.y, d.z - k * n.z);
}

inline v3 refract_dir_l(v3 d, v3 n, floatL eta, intL* ok) {
    floatL cos_i = -v3_dot(d, n);
    floatL sin2_t = eta * eta * fmax_l((floatL)(0.0f), 1.0f - cos_i * cos_i);
    *ok = !(sin2_t >= 1.0f);
    floatL cos_t = sqrt_l(1.0f - sin2_t);  // NaN where *ok is not set: unused there
    floatL k = eta * cos_i - cos_t;
    return v3_make(eta * d.x + k * n.x, eta * d.y + k * n.y, eta * d.z + k * n.z);
}

inline floatL fresnel_dielectric_l(floatL cos_i, floatL eta) {
    cos_i = cos_i < 0.0f ? (floatL)(0.0f) : cos_i;  // clamp as builtins.cl
    cos_i = 1.0f < cos_i ? (floatL)(1.0f) : cos_i;
    floatL sin2_t = (1.0f - cos_i * cos_i) / (eta * eta);
    floatL cos_t = sqrt_l(1.0f - sin2_t);
    floatL r_par = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    floatL r_perp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    floatL f = 0.5f * (r_par * r_par + r_perp * r_perp);
    return sin2_t >= 1.0f ? (floatL)(1.0f) : f;
}

// optics.cl's fresnel_thin.
DEFINE_FRESNEL_THIN(fresnel_thin_l, floatL, fresnel_dielectric_l)

// optics.cl's clamp01 (clamp as builtins.cl) and fresnel_conductor, channel by channel.
inline floatL clamp01_l(floatL x) {
    x = x < 0.0f ? (floatL)(0.0f) : x;
    return 1.0f < x ? (floatL)(1.0f) : x;
}
DEFINE_FRESNEL_CONDUCTOR(fresnel_conductor_l, floatL, floatL, clamp01_l, fmax_l, sqrt_l)

// sampling.cl's GGX arithmetic (ggx_alpha2_l, ggx_D_of_l, ggx_G1_of_l, ggx_sample_of_l).
DEFINE_GGX(_l, floatL, fmax_l, fmin_l, abs_l, sqrt_l)

// The library's exp lane by lane (its vector form need not give the scalar bits), builtins.cl's
// log1p_poly, and sampling.cl's Beckmann arithmetic with them.
inline floatL exp_lanes(floatL x) {
    floatL r = x;
    for (int j = 0; j < LANES; ++j) set_lane_f(&r, j, exp(lane_f(x, j)));
    return r;
}
DEFINE_LOG1P(log1p_poly_l, floatL, intL, as_intL, as_floatL, TO_FLOATL)
DEFINE_BECKMANN(_l, floatL, fmax_l, fmin_l, abs_l, sqrt_l, exp_lanes, log1p_poly_l)

// numerics.cl's next_float_up / next_float_down and offset_ray_origin.
inline floatL next_float_up_l(floatL v) {
    uintL bits = as_uintL(v == 0.0f ? (floatL)(0.0f) : v);
    floatL r = as_floatL(v >= 0.0f ? bits + 1u : bits - 1u);
    return ((v == INFINITY) | (v != v)) ? v : r;
}
inline floatL next_float_down_l(floatL v) {
    uintL bits = as_uintL(v == 0.0f ? (floatL)(-0.0f) : v);
    floatL r = as_floatL(v > 0.0f ? bits - 1u : bits + 1u);
    return ((v == -INFINITY) | (v != v)) ? v : r;
}
inline floatL nudge_l(floatL po, floatL offset) {
    return offset > 0.0f ? next_float_up_l(po) : (offset < 0.0f ? next_float_down_l(po) : po);
}
inline v3 offset_ray_origin_l(v3 p, v3 perr, v3 ng, v3 w) {
    floatL dist = abs_l(ng.x) * perr.x + abs_l(ng.y) * perr.y + abs_l(ng.z) * perr.z;
    v3 offset = v3_scale(ng, dist);
    offset = v3_select(v3_dot(w, ng) < 0.0f, v3_neg(offset), offset);
    v3 po = v3_add(p, offset);
    return v3_make(nudge_l(po.x, offset.x), nudge_l(po.y, offset.y), nudge_l(po.z, offset.z));
}

// numerics.cl's guard_radiance in every lane of `lanes`: non-finite radiance counts in *bad
// and becomes black, the rest is clamped at zero (the builtins' fmax, lane-wise).
inline intL isfinite_l(floatL x) { return (as_intL(x) & 0x7f800000) != 0x7f800000; }  // builtins.cl's
inline v3 guard_radiance_l(v3 c, intL lanes, int* bad) {
    intL finite = isfinite_l(c.x) & isfinite_l(c.y) & isfinite_l(c.z);
    *bad += lane_count(lanes & !finite);
    floatL zero = (floatL)(0.0f);
    return v3_select(finite, v3_make(fmax_l(c.x, zero), fmax_l(c.y, zero), fmax_l(c.z, zero)), v3_splat((float3)(0.0f)));
}

// film.cl's two Kahan sums per pixel (even and odd sample indices) for the pixels of a
// work-item's lanes, held in registers for the whole launch and written back once: each pixel
// belongs to one lane of one work-item, and film_lanes_add performs film_add's operations in
// its order, so the film gets film_add's bits (adding into memory sample by sample, lane by
// lane, was 8 % of materials.xml's profile: every lane's radiance went through the stack).
typedef struct {
    v3 sum[2], comp[2];
} FilmLanes;

inline FilmLanes film_lanes_load(__global const float4* sum, __global const float4* comp, intL pixel, intL on_film,
                                 int n_pixels) {
    intL at = on_film ? pixel : (intL)(0);
    FilmLanes f = {{gather_v3(sum, at), gather_v3(sum, at + n_pixels)},
                   {gather_v3(comp, at), gather_v3(comp, at + n_pixels)}};
    return f;
}

// film_add of `value` into the lanes of `lanes`, each at its sample index.
inline void film_lanes_add(FilmLanes* f, intL lanes, uintL index, v3 value) {
    intL odd = as_intL(index & 1u) != 0;
    for (int h = 0; h < 2; ++h) {
        intL m = lanes & (h ? odd : !odd);
        v3 y = v3_sub(value, f->comp[h]);
        v3 t = v3_add(f->sum[h], y);
        f->comp[h] = v3_select(m, v3_sub(v3_sub(t, f->sum[h]), y), f->comp[h]);
        f->sum[h] = v3_select(m, t, f->sum[h]);
    }
}

// Lane j's sums back into the film at `pixel` (the w lanes as they were: film_add keeps them 0).
inline void film_lane_store(__global float4* sum, __global float4* comp, const FilmLanes* f, int j, int pixel,
                            int n_pixels) {
    for (int h = 0; h < 2; ++h) {
        int slot = pixel + h * n_pixels;
        sum[slot] = (float4)(v3_lane(f->sum[h], j), sum[slot].w);
        comp[slot] = (float4)(v3_lane(f->comp[h], j), comp[slot].w);
    }
}

// The lanes' sums back into the film.
inline void film_lanes_store(__global float4* sum, __global float4* comp, const FilmLanes* f, intL pixel, intL on_film,
                             int n_pixels) {
    FOR_EACH_LANE(j, on_film) film_lane_store(sum, comp, f, j, lane_i(pixel, j), n_pixels);
}

// A pixel queue (PIXEL_QUEUE): a work-item of `tiles` tiles in a row (a kernel argument:
// clrender/methods/path.py film_queue_tiles, fewer where a small film would leave cores idle) starts
// its lanes on the first tile's pixels, and a lane whose pixel has all its samples takes the
// next pixel of the others, in lane order, its sums handed back to the film and the new pixel's
// read. Lanes would otherwise wait for the slowest pixel of their tile: 64 spp of Mitsuba's
// Cornell box kept 0.84 of the lanes busy (materials.xml 0.90, mesh_glass 0.82). Each pixel's
// samples still run in index order on one lane, so the film gets the same bits at every width
// and queue length.
typedef struct {
    int first_tile, next, slots;  // the work-item's first tile; its next slot (tile s / LANES after it, lane s % LANES); tiles x LANES
} PixelQueue;

inline PixelQueue pixel_queue(int item, int tiles) {
    PixelQueue q = {item * tiles, LANES, tiles * LANES};
    return q;
}

// film_order's runs stay 16 tiles long (16 / tiles work-items), whatever the queue's length.
inline int pixel_run(int tiles) { return tiles < 16 ? 16 / tiles : 1; }

// The pixel of slot s of the queue (lane_tile_pixels' layout), width * height past the film.
inline int slot_pixel(const PixelQueue* q, int s, int width, int height) {
    int tile = q->first_tile + s / LANES, lane = s % LANES, tiles_x = (width + LANE_TILE_W - 1) / LANE_TILE_W;
    int x = (tile % tiles_x) * LANE_TILE_W + lane % LANE_TILE_W, y = (tile / tiles_x) * LANE_TILE_H + lane / LANE_TILE_W;
    return (x < width && y < height) ? y * width + x : width * height;
}

// The lanes of `finished` (their pixels done) move to the queue's next pixels, lowest lane
// first, while it has any; a lane whose slot lies past the film's edge stays finished (its
// done at sample_count) and takes another slot next time. Lane by lane, with selects: one or
// two lanes finish at a time, and in vector form (gathers, a division per lane) the queue took
// more than it gave on matpreview.
inline void next_pixels(PixelQueue* q, intL finished, intL* pixel, intL* done, FilmLanes* f, __global float4* sum,
                        __global float4* comp, int width, int height) {
    int n_pixels = width * height;
    FOR_EACH_LANE(j, finished) {
        if (q->next == q->slots) break;
        int at = lane_i(*pixel, j), moved = slot_pixel(q, q->next++, width, height);
        intL lane = LANE_INDICES == j;
        if (at < n_pixels) film_lane_store(sum, comp, f, j, at, n_pixels);
        if (moved < n_pixels) {  // the new pixel's sums from the film, its samples from the start
            for (int h = 0; h < 2; ++h) {
                f->sum[h] = v3_select(lane, v3_splat(sum[moved + h * n_pixels].xyz), f->sum[h]);
                f->comp[h] = v3_select(lane, v3_splat(comp[moved + h * n_pixels].xyz), f->comp[h]);
            }
            *done = lane ? (intL)(0) : *done;
        }
        *pixel = lane ? (intL)(moved) : *pixel;
    }
}
