// Ray-primitive intersection: spheres (cancellation-free), watertight triangles, planes, boxes.
// requires: types.cl numerics.cl

// Per-ray constants of the watertight test (Woop, Benthin, Wald, JCGT 2013): the axis where
// the direction is largest becomes z, and the shear maps the direction to (0, 0, 1).
typedef struct {
    int kx, ky, kz;
    float sx, sy, sz;
} RayShear;

RayShear ray_shear(float3 d) {
    float3 ad = fabs(d);
    RayShear s;
    s.kz = (ad.x > ad.y) ? ((ad.x > ad.z) ? 0 : 2) : ((ad.y > ad.z) ? 1 : 2);
    s.kx = (s.kz + 1) % 3;
    s.ky = (s.kx + 1) % 3;
    if (comp3(d, s.kz) < 0.0f) {  // keep the winding, so the sign test below is consistent
        int tmp = s.kx;
        s.kx = s.ky;
        s.ky = tmp;
    }
    float dz = comp3(d, s.kz);
    s.sx = comp3(d, s.kx) / dz;
    s.sy = comp3(d, s.ky) / dz;
    s.sz = 1.0f / dz;
    return s;
}

inline float3 permute3(float3 v, const RayShear* s) { return (float3)(comp3(v, s->kx), comp3(v, s->ky), comp3(v, s->kz)); }

// The watertight test below is written once and instantiated for several widths W of float
// vectors: W empty (scalar: one ray, one triangle), 4 (one ray against the four triangles of a
// leaf) and 8 or 16 (a packet of rays against one triangle, kernels/packet.cl). Each lane is an
// independent (ray, triangle) pair and computes exactly what the scalar test computes, with
// the same operations in the same order, so all widths agree bit for bit. Vector ops stay
// operators: PoCL compiles builtins (fmin, fabs, select, any, convert_*) to calls.
// Lane masks are what comparisons return: 1/0 for scalars, -1/0 for vectors; & | and !
// combine both kinds alike, and cond ? a : b selects per lane. Vector code never uses && or
// ||: PoCL's LLVM turns each into a vector of bools and back (pack, and, widen, two shifts),
// and the eight-lane path tracer ran 1.2x faster with & and | (BENCHMARKS.md).
#define ANY_(m) (m)
#define ANY_4(m) ((m).x | (m).y | (m).z | (m).w)
// The bits of an eight-lane mask (bit j = lane j; lanes must be -1 or 0): on x86 with AVX one
// vmovmskps of the sign bits, elsewhere a tree of ORs.
#if defined(__AVX__) && defined(__x86_64__)
#define MASK_BITS_8(m) __builtin_ia32_movmskps256(as_float8(m))
#else
#define MASK_BITS_8(m) ANY_4(((m).lo & (int4)(1, 2, 4, 8)) | ((m).hi & (int4)(16, 32, 64, 128)))
#endif
#define MASK_BITS_16(m) (MASK_BITS_8((m).lo) | (MASK_BITS_8((m).hi) << 8))
#define ANY_8(m) (MASK_BITS_8(m) != 0)
#define ANY_16(m) (MASK_BITS_16(m) != 0)
// float -> double and back without the convert_* calls where the compiler allows it.
#if defined(__has_builtin)
#if __has_builtin(__builtin_convertvector)
#define TO_DOUBLE4(x) __builtin_convertvector((x), double4)
#define TO_DOUBLE8(x) __builtin_convertvector((x), double8)
#define TO_DOUBLE16(x) __builtin_convertvector((x), double16)
#define TO_FLOAT4(x) __builtin_convertvector((x), float4)
#define TO_FLOAT8(x) __builtin_convertvector((x), float8)
#define TO_FLOAT16(x) __builtin_convertvector((x), float16)
#define TO_INT4(x) __builtin_convertvector((x), int4)
#define TO_INT8(x) __builtin_convertvector((x), int8)
#define TO_INT16(x) __builtin_convertvector((x), int16)
#endif
#endif
#ifndef TO_DOUBLE4
#define TO_DOUBLE4(x) convert_double4(x)
#define TO_DOUBLE8(x) convert_double8(x)
#define TO_DOUBLE16(x) convert_double16(x)
#define TO_FLOAT4(x) convert_float4(x)
#define TO_FLOAT8(x) convert_float8(x)
#define TO_FLOAT16(x) convert_float16(x)
#define TO_INT4(x) convert_int4(x)
#define TO_INT8(x) convert_int8(x)
#define TO_INT16(x) convert_int16(x)
#endif
#define TO_INT(x) (x)
#define TO_DOUBLE(x) ((double)(x))
#define TO_FLOAT(x) ((float)(x))

// Three coordinates, each a W-wide vector (structure of arrays).
#define DEFINE_VEC3(W) \
    typedef struct {   \
        float##W x, y, z; \
    } vec3x##W;
DEFINE_VEC3()
DEFINE_VEC3(4)
DEFINE_VEC3(8)
DEFINE_VEC3(16)

// Both roots of |o + t d - c|^2 = r^2, t0 <= t1, one (ray, sphere) pair per lane of W-wide
// vectors (W empty: one ray; 8 or 16: a packet of rays against one sphere, kernels/packet.cl),
// every width the same operations in the same order, so all agree bit for bit. Returns the
// lanes whose line meets the sphere. The discriminant comes from the squared distance of the
// centre to the ray line (Ray Tracing Gems ch. 7), not from b^2 - 4ac, and the roots from
// q = b + sign(b) sqrt(.), so neither cancels. That alone does not make float roots exact:
// f = o - c rounds by eps |f|, and the discriminant inherits that error amplified by the
// conditioning (for a radius-1e5 wall seen from 50 units inside it, t was off by thousands of
// ulps and a re-spawned ray could miss the wall or hit it at ~0). Where the device has doubles
// the whole evaluation is therefore done in double on the exact float inputs and rounded once,
// so the roots are correct to one float rounding (what surface_at's error bound assumes) and
// |f|^2 - r^2 always has the right sign for an origin that offset_ray_origin moved off the
// surface. Sums are written out and signs taken from the sign bit: PoCL compiles dot and
// copysign on vectors to calls.
#ifdef cl_khr_fp64
#define SPHERE_REAL(W) double##W
#define SPHERE_UP(W, x) TO_DOUBLE##W(x)
#define SPHERE_DOWN(W, x) TO_FLOAT##W(x)
#define SPHERE_MASK(W, m) TO_INT##W(m)  // double comparisons give long lanes
#define SPHERE_SIGNED(W, x) (as_long##W(x) < 0)
#else
#define SPHERE_REAL(W) float##W
#define SPHERE_UP(W, x) (x)
#define SPHERE_DOWN(W, x) (x)
#define SPHERE_MASK(W, m) (m)
#define SPHERE_SIGNED(W, x) (as_int##W(x) < 0)
#endif
#define DEFINE_SPHERE_ROOTS(W)                                                                     \
    inline int##W sphere_roots_x##W(vec3x##W o, vec3x##W d, vec3x##W c, float##W radius, float##W* t0, \
                                    float##W* t1) {                                                \
        SPHERE_REAL(W) fx = SPHERE_UP(W, o.x) - SPHERE_UP(W, c.x);                                \
        SPHERE_REAL(W) fy = SPHERE_UP(W, o.y) - SPHERE_UP(W, c.y);                                \
        SPHERE_REAL(W) fz = SPHERE_UP(W, o.z) - SPHERE_UP(W, c.z);                                \
        SPHERE_REAL(W) dx = SPHERE_UP(W, d.x), dy = SPHERE_UP(W, d.y), dz = SPHERE_UP(W, d.z);    \
        SPHERE_REAL(W) r = SPHERE_UP(W, radius);                                                   \
        SPHERE_REAL(W) a = dx * dx + dy * dy + dz * dz;                                            \
        SPHERE_REAL(W) b = -(fx * dx + fy * dy + fz * dz);                                         \
        SPHERE_REAL(W) k = b / a;                                                                  \
        SPHERE_REAL(W) px = fx + k * dx, py = fy + k * dy, pz = fz + k * dz;                       \
        SPHERE_REAL(W) disc = r * r - (px * px + py * py + pz * pz);                               \
        int##W meets = SPHERE_MASK(W, disc >= 0.0f); /* false for NaN too */                      \
        SPHERE_REAL(W) root = sqrt(a * disc); /* NaN in lanes that miss, unused */               \
        SPHERE_REAL(W) q = b + (SPHERE_SIGNED(W, b) ? -root : root);                              \
        SPHERE_REAL(W) cc = (fx * fx + fy * fy + fz * fz) - r * r;                                 \
        SPHERE_REAL(W) ta = q != 0.0f ? cc / q : (SPHERE_REAL(W))(0.0f);                           \
        SPHERE_REAL(W) tb = q / a;                                                                 \
        *t0 = SPHERE_DOWN(W, ta < tb ? ta : tb);                                                   \
        *t1 = SPHERE_DOWN(W, ta < tb ? tb : ta);                                                   \
        return meets;                                                                              \
    }

// Without doubles |f|^2 - r^2 cancels: a root closer than its own error bound is the surface
// the ray left, not a hit. With doubles the roots are exact enough that 0 is the floor.
#ifdef cl_khr_fp64
#define SPHERE_ROOT_FLOOR(W, o, d, c, radius, t) ((float##W)(0.0f))
#else
#define SPHERE_ROOT_FLOOR(W, o, d, c, radius, t) sphere_root_floor_x##W(o, d, c, radius, t)
#endif
#define DEFINE_SPHERE_ROOT_FLOOR(W)                                                                \
    inline float##W sphere_root_floor_x##W(vec3x##W o, vec3x##W d, vec3x##W c, float##W radius, float##W t) { \
        float##W fx = o.x - c.x, fy = o.y - c.y, fz = o.z - c.z;                                   \
        float##W q = ABS_F(W, fx * d.x + fy * d.y + fz * d.z) + sqrt(d.x * d.x + d.y * d.y + d.z * d.z) * radius; \
        q = q > FLT_MIN ? q : (float##W)(FLT_MIN);                                                 \
        return gamma_n(7) * ((fx * fx + fy * fy + fz * fz) + radius * radius) / q + gamma_n(3) * ABS_F(W, t); \
    }

// Nearest root in (0, tmax] for the lanes of `active`: returns the lanes hit, *t_hit set there.
#define DEFINE_SPHERE_TEST(W)                                                                      \
    DEFINE_SPHERE_ROOTS(W)                                                                         \
    DEFINE_SPHERE_ROOT_FLOOR(W)                                                                    \
    inline __attribute__((always_inline)) int##W intersect_sphere_x##W(vec3x##W o, vec3x##W d, float##W tmax, \
                                                                       vec3x##W c, float##W radius, int##W active, \
                                                                       float##W* t_hit) {          \
        float##W t0, t1;                                                                           \
        int##W ok = active & sphere_roots_x##W(o, d, c, radius, &t0, &t1);                         \
        ok = ok & !((t0 > tmax) | (t1 <= 0.0f));                                                   \
        int##W far = t0 <= SPHERE_ROOT_FLOOR(W, o, d, c, radius, t0);                              \
        ok = ok & !(far & ((t1 > tmax) | (t1 <= SPHERE_ROOT_FLOOR(W, o, d, c, radius, t1))));      \
        *t_hit = far ? t1 : t0;                                                                    \
        return ok;                                                                                 \
    }

// Zero-area corners (repeated or collinear) give an exactly zero cross product of the edges
// when the edges are exact: in double they are (float differences fit in 53 bits), and equal
// products then round equally. Without doubles this catches corners whose float differences
// are exact, as pbrt-v4's check does. Permuting the axes only permutes (and maybe negates) the
// cross product, so the corners may come permuted.
#ifdef cl_khr_fp64
#define DEGENERATE_MASK(W, m) TO_INT##W(m)  // double comparisons give long lanes
#define DEGENERATE_BODY(W)                                                                         \
    double##W e1x = TO_DOUBLE##W(q1.x) - TO_DOUBLE##W(q0.x), e1y = TO_DOUBLE##W(q1.y) - TO_DOUBLE##W(q0.y); \
    double##W e1z = TO_DOUBLE##W(q1.z) - TO_DOUBLE##W(q0.z), e2x = TO_DOUBLE##W(q2.x) - TO_DOUBLE##W(q0.x); \
    double##W e2y = TO_DOUBLE##W(q2.y) - TO_DOUBLE##W(q0.y), e2z = TO_DOUBLE##W(q2.z) - TO_DOUBLE##W(q0.z);
#else
#define DEGENERATE_MASK(W, m) (m)
#define DEGENERATE_BODY(W)                                          \
    float##W e1x = q1.x - q0.x, e1y = q1.y - q0.y, e1z = q1.z - q0.z; \
    float##W e2x = q2.x - q0.x, e2y = q2.y - q0.y, e2z = q2.z - q0.z;
#endif
#define DEFINE_DEGENERATE(W)                                                                   \
    inline int##W triangle_degenerate_x##W(vec3x##W q0, vec3x##W q1, vec3x##W q2) {            \
        DEGENERATE_BODY(W)                                                                     \
        return DEGENERATE_MASK(W, (e1y * e2z - e1z * e2y == 0) & (e1z * e2x - e1x * e2z == 0) &        \
                                      (e1x * e2y - e1y * e2x == 0));                               \
    }
DEFINE_DEGENERATE()
DEFINE_DEGENERATE(4)
// The packet widths only where packets are compiled: 16-wide vector arguments without
// AVX-512 make PoCL print ABI warnings at every first launch.
#if defined(RAY_PACKET) && RAY_PACKET == 8
DEFINE_DEGENERATE(8)
#elif defined(RAY_PACKET) && RAY_PACKET == 16
DEFINE_DEGENERATE(16)
#endif

inline bool triangle_degenerate(float3 p0, float3 p1, float3 p2) {
    vec3x q0 = {p0.x, p0.y, p0.z}, q1 = {p1.x, p1.y, p1.z}, q2 = {p2.x, p2.y, p2.z};
    return triangle_degenerate_x(q0, q1, q2);
}

// An edge function that rounds to exactly zero is re-evaluated in double, so a ray through an
// edge is decided consistently by both triangles sharing it (lanes with a zero edge only).
#ifdef cl_khr_fp64
#define EDGE_REEVALUATE(W)                                                                         \
    int##W zero = (e0 == 0.0f) | (e1 == 0.0f) | (e2 == 0.0f);                                      \
    if (ANY_##W(zero & active)) {                                                                  \
        double##W dax = TO_DOUBLE##W(ax), day = TO_DOUBLE##W(ay), dbx = TO_DOUBLE##W(bx);          \
        double##W dby = TO_DOUBLE##W(by), dcx = TO_DOUBLE##W(cx), dcy = TO_DOUBLE##W(cy);          \
        e0 = zero ? TO_FLOAT##W(dbx * dcy - dby * dcx) : e0;                                       \
        e1 = zero ? TO_FLOAT##W(dcx * day - dcy * dax) : e1;                                       \
        e2 = zero ? TO_FLOAT##W(dax * dby - day * dbx) : e2;                                       \
    }
#else
#define EDGE_REEVALUATE(W)
#endif

// Watertight ray-triangle test (Woop, Benthin, Wald, JCGT 2013) on vertices whose coordinates
// are already permuted by the ray's shear (kx, ky, kz), as is the origin o (permuting commutes
// with translating). sx, sy, sz: the shear (RayShear). Lanes outside `active` are ignored.
// Returns the lanes hit, with t, b1, b2 set there (p = (1 - b1 - b2) p0 + b1 p1 + b2 p2).
// A ray through a shared edge or vertex hits at least one of the triangles sharing it;
// degenerate triangles never hit.
// Packets (8 and 16 lanes) skip the degeneracy test: they trace only BVHs, which hold no
// static degenerate triangle (clrender/device_scene.py flatten leaves them out, deciding with
// the same float64 products), and never moving ones (packets trace static scenes only).
#define CHECK_DEGENERATE_ 1
#define CHECK_DEGENERATE_4 1
#define CHECK_DEGENERATE_8 0
#define CHECK_DEGENERATE_16 0
// Always inlined: as a call, its vec3 arguments travel through memory (PoCL, 10 % of the
// eight-lane path tracer's time).
// Early exits once every lane has missed: for one ray or one ray against four triangles they
// pay; in packets of 8 or 16 rays some lane rarely misses, and the unpredictable exit branch
// cost more than finishing the test (eight-lane path tracer: 1.05-1.2x without them).
#define EARLY_EXIT_ 1
#define EARLY_EXIT_4 1
#define EARLY_EXIT_8 0
#define EARLY_EXIT_16 0
#define DEFINE_TRIANGLE_TEST(W)                                                                    \
    inline __attribute__((always_inline)) int##W intersect_triangle_x##W(vec3x##W o, vec3x##W shear, float##W tmax, vec3x##W q0,  \
                                          vec3x##W q1, vec3x##W q2, int##W active, float##W* t,    \
                                          float##W* b1, float##W* b2) {                            \
        float##W a_z = q0.z - o.z, b_z = q1.z - o.z, c_z = q2.z - o.z;                             \
        float##W ax = (q0.x - o.x) - shear.x * a_z, ay = (q0.y - o.y) - shear.y * a_z;             \
        float##W bx = (q1.x - o.x) - shear.x * b_z, by = (q1.y - o.y) - shear.y * b_z;             \
        float##W cx = (q2.x - o.x) - shear.x * c_z, cy = (q2.y - o.y) - shear.y * c_z;             \
        float##W e0 = bx * cy - by * cx;                                                           \
        float##W e1 = cx * ay - cy * ax;                                                           \
        float##W e2 = ax * by - ay * bx;                                                           \
        EDGE_REEVALUATE(W)                                                                         \
        int##W ok = active & !(((e0 < 0.0f) | (e1 < 0.0f) | (e2 < 0.0f)) & ((e0 > 0.0f) | (e1 > 0.0f) | (e2 > 0.0f))); \
        float##W det = e0 + e1 + e2;                                                               \
        ok = ok & (det != 0.0f);                                                                   \
        if (EARLY_EXIT_##W && !ANY_##W(ok)) return ok;                                             \
        float##W az = shear.z * a_z, bz = shear.z * b_z, cz = shear.z * c_z;                       \
        float##W tscaled = e0 * az + e1 * bz + e2 * cz;                                            \
        /* Compare t against (0, tmax] scaled by det, without dividing. */                         \
        float##W tdet = tmax * det;                                                                \
        ok = ok & (det < 0.0f ? !((tscaled >= 0.0f) | (tscaled < tdet)) : !((tscaled <= 0.0f) | (tscaled > tdet))); \
        if (EARLY_EXIT_##W && !ANY_##W(ok)) return ok;                                             \
        /* A degenerate triangle has det == 0 only in exact arithmetic: translating and shearing  \
           round collinear corners apart, so a ray aimed at the segment could pass the tests      \
           above with det as rounding noise. Rays that got this far check the corners. */        \
        if (CHECK_DEGENERATE_##W) ok = ok & !triangle_degenerate_x##W(q0, q1, q2);                 \
        float##W inv = 1.0f / det;                                                                 \
        *t = tscaled * inv;                                                                        \
        *b1 = e1 * inv;                                                                            \
        *b2 = e2 * inv;                                                                            \
        /* No t-epsilon: surface_at's error bound is isotropic (the sheared coordinates here mix  \
           every axis), so offset_ray_origin moves a spawned origin off the plane by more than    \
           this test's rounding, even for points exactly on an axis-aligned plane. (pbrt-v4's     \
           delta_t bound grows like 1/det and dropped grazing hits on sliver triangles.) */       \
        return ok;                                                                                 \
    }
#define ABS_F(W, x) as_float##W(as_int##W(x) & 0x7fffffff)
#define MAX_F(W, a, b) ((((a) > (b)) | ((b) != (b))) ? (a) : (b))
DEFINE_TRIANGLE_TEST()
DEFINE_TRIANGLE_TEST(4)
DEFINE_SPHERE_TEST()
// Packet widths only with packets (see DEFINE_DEGENERATE's instances).
#if defined(RAY_PACKET) && RAY_PACKET == 8
DEFINE_SPHERE_TEST(8)
#elif defined(RAY_PACKET) && RAY_PACKET == 16
DEFINE_SPHERE_TEST(16)
#endif

// Scalar forms (one ray, one sphere), used by traversal, lights and rasterisation.
inline bool sphere_roots(float3 o, float3 d, float3 c, float radius, float* t0, float* t1) {
    vec3x vo = {o.x, o.y, o.z}, vd = {d.x, d.y, d.z}, vc = {c.x, c.y, c.z};
    return sphere_roots_x(vo, vd, vc, radius, t0, t1);
}

inline float sphere_root_floor(float3 o, float3 d, float3 c, float radius, float t) {
    vec3x vo = {o.x, o.y, o.z}, vd = {d.x, d.y, d.z}, vc = {c.x, c.y, c.z};
    return SPHERE_ROOT_FLOOR(, vo, vd, vc, radius, t);
}

bool intersect_sphere(float3 o, float3 d, float tmax, float4 sphere, float* t_hit) {
    vec3x vo = {o.x, o.y, o.z}, vd = {d.x, d.y, d.z}, vc = {sphere.x, sphere.y, sphere.z};
    return intersect_sphere_x(vo, vd, tmax, vc, sphere.w, 1, t_hit);
}

// Packet widths only with packets (see DEFINE_DEGENERATE's instances).
#if defined(RAY_PACKET) && RAY_PACKET == 8
DEFINE_TRIANGLE_TEST(8)
#elif defined(RAY_PACKET) && RAY_PACKET == 16
DEFINE_TRIANGLE_TEST(16)
#endif

// Scalar forms: the origin and corners permuted by s (intersect_triangle_permuted, used by
// traversal, which loads permuted coordinates straight from memory) or not.
// (Always inlined: the single-ray walks' small leaves called it out of line, 5 % of a
// 100k-triangle mesh's profile; inlined, that path tracer took 0.94 of the time.)
inline __attribute__((always_inline)) bool intersect_triangle_permuted(float3 op, float tmax, const RayShear* s,
                                                                       float3 q0, float3 q1, float3 q2, float* t,
                                                                       float* b1, float* b2) {
    vec3x o = {op.x, op.y, op.z}, sh = {s->sx, s->sy, s->sz};
    vec3x v0 = {q0.x, q0.y, q0.z}, v1 = {q1.x, q1.y, q1.z}, v2 = {q2.x, q2.y, q2.z};
    return intersect_triangle_x(o, sh, tmax, v0, v1, v2, 1, t, b1, b2);
}

bool intersect_triangle(float3 o, float tmax, const RayShear* s, float3 p0, float3 p1, float3 p2,
                        float* t, float* b1, float* b2) {
    return intersect_triangle_permuted(permute3(o, s), tmax, s, permute3(p0, s), permute3(p1, s), permute3(p2, s),
                                       t, b1, b2);
}

// A plane dot(n, x) = w (n unit length) within its bound (centre, radius^2: a disk; radius^2 =
// +inf: none), one ray per lane of W-wide vectors (W empty: one ray; 8 or 16: the lane kernels'
// rays against one plane, kernels/packet.cl), the same operations at every width: the lanes whose ray
// meets it in (0, tmax] within the bound, at *t_hit (written in every lane).
#define DEFINE_BOUNDED_PLANE(W)                                                                    \
    inline int##W intersect_bounded_plane_x##W(vec3x##W o, vec3x##W d, float##W tmax, float4 plane, float4 bound, \
                                               float##W* t_hit) {                                  \
        float##W denom = plane.x * d.x + plane.y * d.y + plane.z * d.z;                            \
        float##W t = (plane.w - (plane.x * o.x + plane.y * o.y + plane.z * o.z)) / denom;          \
        int##W ok = (denom != 0.0f) & (t > 0.0f) & (t <= tmax); /* false for NaN too */           \
        if (bound.w != INFINITY) {                                                                 \
            float##W qx = o.x + t * d.x - bound.x, qy = o.y + t * d.y - bound.y, qz = o.z + t * d.z - bound.z; \
            ok = ok & (qx * qx + qy * qy + qz * qz <= bound.w);                                    \
        }                                                                                          \
        *t_hit = t;                                                                                \
        return ok;                                                                                 \
    }
DEFINE_BOUNDED_PLANE()
// The lane kernels' width (kernels/packet.cl's lanes_nearest_planes, lanes_visible).
#if defined(LANES) && LANES == 8
DEFINE_BOUNDED_PLANE(8)
#elif defined(LANES) && LANES == 16
DEFINE_BOUNDED_PLANE(16)
#endif

// Scalar forms: *t_hit written only on a hit.
bool intersect_bounded_plane(float3 o, float3 d, float tmax, float4 plane, float4 bound, float* t_hit) {
    vec3x vo = {o.x, o.y, o.z}, vd = {d.x, d.y, d.z};
    float t;
    if (!intersect_bounded_plane_x(vo, vd, tmax, plane, bound, &t)) return false;
    *t_hit = t;
    return true;
}
bool intersect_plane(float3 o, float3 d, float tmax, float4 plane, float* t_hit) {
    return intersect_bounded_plane(o, d, tmax, plane, (float4)(0.0f, 0.0f, 0.0f, INFINITY), t_hit);
}

// Slab test, one (ray, box) pair per lane of W-wide vectors: one ray against the children of a
// 4- or 8-wide BVH node (W = 4, 8, kernels/bvh.cl) or a packet of rays against one box (W = 8,
// 16, kernels/packet.cl). The caller picks each axis's near and far planes by the sign of the
// direction (near = lo where inv_d >= 0), which orders the two slab distances without
// min/max: lo - o <= hi - o survives rounding, and so does the product with inv_d. inv_d may
// hold infinities (no fast-math: they are exact here). Boxes with lo = +inf, hi = -inf (empty
// slots) are never entered. Returns the lanes hit, with their entry distances in *t_enter.
#define DEFINE_SLAB_TEST(W)                                                                        \
    inline int##W slab_test_x##W(vec3x##W near, vec3x##W far, vec3x##W o, vec3x##W inv_d, float##W tmax, \
                                 bool parallel, float##W* t_enter) {                               \
        float##W tnx = (near.x - o.x) * inv_d.x, tfx = (far.x - o.x) * inv_d.x;                    \
        float##W tny = (near.y - o.y) * inv_d.y, tfy = (far.y - o.y) * inv_d.y;                    \
        float##W tnz = (near.z - o.z) * inv_d.z, tfz = (far.z - o.z) * inv_d.z;                    \
        if (parallel) {                                                                            \
            /* A ray parallel to an axis (inv_d infinite) whose origin lies on one of that axis's \
               two planes gets 0 * inf = NaN there. The origin is inside the closed slab, so that \
               axis does not constrain the ray. Only rays with an infinite inv_d make NaNs. */    \
            int##W nan_x = (tnx != tnx) | (tfx != tfx);                                            \
            int##W nan_y = (tny != tny) | (tfy != tfy);                                            \
            int##W nan_z = (tnz != tnz) | (tfz != tfz);                                            \
            tnx = nan_x ? (float##W)(-INFINITY) : tnx;                                             \
            tfx = nan_x ? (float##W)(INFINITY) : tfx;                                              \
            tny = nan_y ? (float##W)(-INFINITY) : tny;                                             \
            tfy = nan_y ? (float##W)(INFINITY) : tfy;                                              \
            tnz = nan_z ? (float##W)(-INFINITY) : tnz;                                             \
            tfz = nan_z ? (float##W)(INFINITY) : tfz;                                              \
        }                                                                                          \
        /* Max and min as comparisons (fmin/fmax are calls on PoCL; no NaN is left here). */      \
        float##W tnear = tnx > tny ? tnx : tny;                                                    \
        float##W tnz0 = tnz > 0.0f ? tnz : (float##W)(0.0f);                                       \
        tnear = tnear > tnz0 ? tnear : tnz0;                                                       \
        float##W tfar = tfx < tfy ? tfx : tfy;                                                     \
        float##W tfzm = tfz < tmax ? tfz : tmax;                                                   \
        tfar = tfar < tfzm ? tfar : tfzm;                                                          \
        /* 1 + 2 gamma(3) keeps the test conservative against rounding in the slab distances. */ \
        tfar *= 1.0f + 2.0f * gamma_n(3);                                                          \
        *t_enter = tnear;                                                                          \
        return tnear <= tfar;                                                                      \
    }
DEFINE_SLAB_TEST(4)
// Packet widths only with packets (see DEFINE_DEGENERATE's instances); 8 also for a BVH of
// 8-wide nodes (kernels/bvh.cl, BVH_WIDTH).
#if (defined(RAY_PACKET) && RAY_PACKET == 8) || (defined(BVH_WIDTH) && BVH_WIDTH == 8)
DEFINE_SLAB_TEST(8)
#endif
#if defined(RAY_PACKET) && RAY_PACKET == 16
DEFINE_SLAB_TEST(16)
#endif

// True when some component of inv_d is infinite (the slab test's `parallel`).
inline bool any_parallel(float3 inv_d) {
    float3 a = fabs(inv_d);
    return a.x == INFINITY || a.y == INFINITY || a.z == INFINITY;
}

// x, y, z broadcast to every lane.
inline vec3x4 splat3x4(float3 v) {
    vec3x4 r = {(float4)(v.x), (float4)(v.y), (float4)(v.z)};
    return r;
}

// Slab test against [lo, hi].
inline bool intersect_box(float3 o, float3 inv_d, float tmax, float3 lo, float3 hi, float* t_enter) {
    float3 n = select(lo, hi, inv_d < 0.0f), f = select(hi, lo, inv_d < 0.0f);
    float4 te;
    int4 hit = slab_test_x4(splat3x4(n), splat3x4(f), splat3x4(o), splat3x4(inv_d), (float4)(tmax),
                            any_parallel(inv_d), &te);
    *t_enter = te.x;
    return hit.x != 0;
}
