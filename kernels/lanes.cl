// Eight-lane forms of the shading functions, for kernels that run eight paths per work-item in
// float8 lanes on CPU devices (kernels/path_lanes.cl). PoCL runs a kernel with loops one
// work-item at a time as scalar code; written over float8, the same arithmetic fills the
// vector units. Each function here performs the operations of its scalar namesake in the same
// order (FP_CONTRACT is off), so every lane gives the scalar function's bits; tests check it.
// Branches become per-lane selects, so both sides are computed: only cheap, finite-safe ones.
// requires: types.cl numerics.cl sampling.cl intersect.cl

typedef vec3x8 v3;

inline v3 v3_make(float8 x, float8 y, float8 z) {
    v3 r = {x, y, z};
    return r;
}
inline v3 v3_splat(float3 a) { return v3_make((float8)(a.x), (float8)(a.y), (float8)(a.z)); }
inline v3 v3_add(v3 a, v3 b) { return v3_make(a.x + b.x, a.y + b.y, a.z + b.z); }
inline v3 v3_sub(v3 a, v3 b) { return v3_make(a.x - b.x, a.y - b.y, a.z - b.z); }
inline v3 v3_mul(v3 a, v3 b) { return v3_make(a.x * b.x, a.y * b.y, a.z * b.z); }
inline v3 v3_scale(v3 a, float8 s) { return v3_make(a.x * s, a.y * s, a.z * s); }
inline v3 v3_neg(v3 a) { return v3_make(-a.x, -a.y, -a.z); }
inline float8 v3_dot(v3 a, v3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline v3 v3_cross(v3 a, v3 b) {
    return v3_make(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
inline v3 v3_select(int8 m, v3 yes, v3 no) {
    return v3_make(m ? yes.x : no.x, m ? yes.y : no.y, m ? yes.z : no.z);
}
inline float8 abs8(float8 x) { return as_float8(as_int8(x) & 0x7fffffff); }
// fmax / fmin with the specification's NaN rule, as builtins.cl's inline forms.
inline float8 fmax8(float8 a, float8 b) { return ((a > b) | (b != b)) ? a : b; }
inline float8 fmin8(float8 a, float8 b) { return ((a < b) | (b != b)) ? a : b; }
inline float8 max3_8(v3 v) { return fmax8(v.x, fmax8(v.y, v.z)); }
inline float8 sqrt8(float8 x) { return sqrt(x); }

// Lane j of a vector, and the vector with lane j replaced (through memory: j is a run-time index).
inline float lane_f(float8 v, int j) { return ((float*)&v)[j]; }
inline int lane_i(int8 v, int j) { return ((int*)&v)[j]; }
inline float3 v3_lane(v3 v, int j) { return (float3)(lane_f(v.x, j), lane_f(v.y, j), lane_f(v.z, j)); }
inline void set_lane_f(float8* v, int j, float x) { ((float*)v)[j] = x; }
inline void v3_set_lane(v3* v, int j, float3 a) {
    set_lane_f(&v->x, j, a.x);
    set_lane_f(&v->y, j, a.y);
    set_lane_f(&v->z, j, a.z);
}

// Gathers: lane j reads element i[j]. The vectors are built from the loaded values (the
// compiler emits inserts and shuffles) rather than written lane by lane in memory, which keeps
// the live vectors in registers (measured: the same speed either way on PoCL).
inline float8 gather_f(__global const float* a, int8 i) {
    return (float8)(a[i.s0], a[i.s1], a[i.s2], a[i.s3], a[i.s4], a[i.s5], a[i.s6], a[i.s7]);
}
inline int8 gather_i(__global const int* a, int8 i) {
    return (int8)(a[i.s0], a[i.s1], a[i.s2], a[i.s3], a[i.s4], a[i.s5], a[i.s6], a[i.s7]);
}
// xyz of the float4 a[idx[j]] in lane j.
inline v3 gather_v3(__global const float4* a, int8 i) {
    float4 a0 = a[i.s0], a1 = a[i.s1], a2 = a[i.s2], a3 = a[i.s3];
    float4 a4 = a[i.s4], a5 = a[i.s5], a6 = a[i.s6], a7 = a[i.s7];
    return v3_make((float8)(a0.x, a1.x, a2.x, a3.x, a4.x, a5.x, a6.x, a7.x),
                   (float8)(a0.y, a1.y, a2.y, a3.y, a4.y, a5.y, a6.y, a7.y),
                   (float8)(a0.z, a1.z, a2.z, a3.z, a4.z, a5.z, a6.z, a7.z));
}

// normalize as builtins.cl: direct for a normal squared length; lanes outside that range (zero,
// tiny or huge vectors) take the library's rescaling form one by one.
inline v3 v3_normalize(v3 v) {
    float8 l2 = v3_dot(v, v);
    float8 len = sqrt8(l2);
    v3 r = v3_make(v.x / len, v.y / len, v.z / len);
    int8 odd = !((l2 >= FLT_MIN) & (l2 <= FLT_MAX));
    if (ANY_8(odd))
        for (int j = 0; j < 8; ++j)
            if (lane_i(odd, j)) v3_set_lane(&r, j, normalize(v3_lane(v, j)));
    return r;
}

// sampling.cl's rand_unit for eight sample indices (and dimensions) of one pixel.
DEFINE_HASH_U32(hash_u32_x8, uint8)
inline float8 u32_to_unit_x8(uint8 x) { return TO_FLOAT8(as_int8(x >> 8)) * (1.0f / 16777216.0f); }
inline float8 rand_unit_x8(uint8 pixel, uint8 sample, uint8 dim, uint seed) {
    uint8 h = hash_u32_x8(dim ^ (uint8)(hash_u32(seed)));
    return u32_to_unit_x8(hash_u32_x8(pixel ^ hash_u32_x8(sample ^ h)));
}

// sampling.cl's sobol_2d for eight (pixel, index, dimension) triples.
DEFINE_BIT_REVERSE(bit_reverse32_x8, uint8)
DEFINE_LK_PERMUTE(lk_permute_x8, uint8)
DEFINE_SOBOL_DIM1_REVERSED(sobol_dim1_reversed_x8, uint8)
inline uint8 owen_scramble_x8(uint8 x, uint8 seed) { return bit_reverse32_x8(lk_permute_x8(bit_reverse32_x8(x), seed)); }
inline void sobol_2d_x8(uint8 pixel, uint8 index, uint8 dim, uint seed, float8* u, float8* v) {
    uint inner = hash_u32(seed ^ hash_u32(SALT_SOBOL_2D));  // hash4's lane-independent part
    uint8 key = hash_u32_x8(pixel ^ hash_u32_x8(dim ^ (uint8)(inner)));
    uint8 i = owen_scramble_x8(index, hash_u32_x8(key ^ 0x1u));
    uint8 x = bit_reverse32_x8(lk_permute_x8(i, hash_u32_x8(key ^ 0x2u)));
    // owen_scramble(sobol_dim1(i)): the bit reversals between them cancel.
    uint8 y = bit_reverse32_x8(lk_permute_x8(sobol_dim1_reversed_x8(i), hash_u32_x8(key ^ 0x3u)));
    *u = u32_to_unit_x8(x);
    *v = u32_to_unit_x8(y);
}

// clamp_unit2 per coordinate.
inline float8 clamp_unit_x8(float8 u) { return fmin8(fmax8(u, (float8)(0.0f)), (float8)(SAMPLING_ONE_MINUS_EPS)); }

// builtins.cl's sin_cos_small.
DEFINE_SIN_COS_SMALL(sin_cos_small_x8, float8, int8, TO_INT8, TO_FLOAT8)

// sampling.cl's sample_concentric_disk (the lanes' unused branch divides by zero harmlessly).
inline void sample_concentric_disk_x8(float8 ux, float8 uy, float8* dx, float8* dy) {
    float8 ox = 2.0f * clamp_unit_x8(ux) - 1.0f, oy = 2.0f * clamp_unit_x8(uy) - 1.0f;
    int8 wide = abs8(ox) > abs8(oy);
    float8 r = wide ? ox : oy;
    float8 theta = wide ? (M_PI_F * 0.25f) * (oy / ox) : M_PI_F * 0.5f - (M_PI_F * 0.25f) * (ox / oy);
    float8 cos_t, sin_t = sin_cos_small_x8(theta, &cos_t);
    int8 centre = (ox == 0.0f) & (oy == 0.0f);
    *dx = centre ? (float8)(0.0f) : r * cos_t;
    *dy = centre ? (float8)(0.0f) : r * sin_t;
}

// sampling.cl's frame_to_world (make_frame's basis, copysign on the bits).
inline v3 frame_to_world_x8(v3 n, v3 v) {
    float8 sign = as_float8((as_int8(n.z) & (int)0x80000000) | as_int8((float8)(1.0f)));
    float8 a = -1.0f / (sign + n.z);
    float8 c = n.x * n.y * a;
    v3 t = v3_make(1.0f + sign * n.x * n.x * a, sign * c, -sign * n.x);
    v3 b = v3_make(c, sign + n.y * n.y * a, -n.y);
    return v3_make(v.x * t.x + v.y * b.x + v.z * n.x, v.x * t.y + v.y * b.y + v.z * n.y,
                   v.x * t.z + v.y * b.z + v.z * n.z);
}

// sampling.cl's sample_cosine_hemisphere.
inline v3 sample_cosine_hemisphere_x8(float8 ux, float8 uy, v3 n, float8* pdf) {
    float8 dx, dy;
    sample_concentric_disk_x8(ux, uy, &dx, &dy);
    float8 z = sqrt8(fmax8((float8)(0.0f), 1.0f - (dx * dx + dy * dy)));
    *pdf = z * SAMPLING_INV_PI;
    return frame_to_world_x8(n, v3_make(dx, dy, z));
}

// sampling.cl's sample_triangle (barycentrics only: the caller forms the point).
inline void sample_triangle_bary_x8(float8 ux, float8 uy, float8* b0, float8* b1, float8* b2) {
    ux = clamp_unit_x8(ux);
    uy = clamp_unit_x8(uy);
    int8 lower = ux < uy;
    float8 h1 = 0.5f * ux, h2 = 0.5f * uy;
    *b1 = lower ? h1 : ux - h2;
    *b2 = lower ? uy - h1 : h2;
    *b0 = fmax8((float8)(0.0f), 1.0f - *b1 - *b2);
}

// numerics.cl's next_float_up / next_float_down and offset_ray_origin.
inline float8 next_float_up_x8(float8 v) {
    uint8 bits = as_uint8(v == 0.0f ? (float8)(0.0f) : v);
    float8 r = as_float8(v >= 0.0f ? bits + 1u : bits - 1u);
    return ((v == INFINITY) | (v != v)) ? v : r;
}
inline float8 next_float_down_x8(float8 v) {
    uint8 bits = as_uint8(v == 0.0f ? (float8)(-0.0f) : v);
    float8 r = as_float8(v > 0.0f ? bits - 1u : bits + 1u);
    return ((v == -INFINITY) | (v != v)) ? v : r;
}
inline float8 nudge_x8(float8 po, float8 offset) {
    return offset > 0.0f ? next_float_up_x8(po) : (offset < 0.0f ? next_float_down_x8(po) : po);
}
inline v3 offset_ray_origin_x8(v3 p, v3 perr, v3 ng, v3 w) {
    float8 dist = abs8(ng.x) * perr.x + abs8(ng.y) * perr.y + abs8(ng.z) * perr.z;
    v3 offset = v3_scale(ng, dist);
    offset = v3_select(v3_dot(w, ng) < 0.0f, v3_neg(offset), offset);
    v3 po = v3_add(p, offset);
    return v3_make(nudge_x8(po.x, offset.x), nudge_x8(po.y, offset.y), nudge_x8(po.z, offset.z));
}
