// Ray-primitive intersection: spheres (cancellation-free), watertight triangles, planes, boxes.
// requires: types.cl numerics.cl

// Both roots of |o + t d - c|^2 = r^2, t0 <= t1. The discriminant comes from the squared
// distance of the centre to the ray line (Ray Tracing Gems ch. 7), not from b^2 - 4ac, and the
// roots from q = b + sign(b) sqrt(.), so neither cancels. That alone does not make float roots
// exact: f = o - c rounds by eps |f|, and the discriminant inherits that error amplified by the
// conditioning (for a radius-1e5 wall seen from 50 units inside it, t was off by thousands of
// ulps and a re-spawned ray could miss the wall or hit it at ~0). Where the device has doubles
// the whole evaluation is therefore done in double on the exact float inputs and rounded once,
// so the roots are correct to one float rounding (what surface_at's error bound assumes) and
// |f|^2 - r^2 always has the right sign for an origin that offset_ray_origin moved off the
// surface.
bool sphere_roots(float3 o, float3 d, float3 c, float radius, float* t0, float* t1) {
#ifdef cl_khr_fp64
    double3 f = convert_double3(o) - convert_double3(c);
    double3 dd = convert_double3(d);
    double r = (double)radius;
    double a = dot(dd, dd);
    double b = -dot(f, dd);
    double3 perp = f + (b / a) * dd;
    double disc = r * r - dot(perp, perp);
    if (!(disc >= 0.0)) return false;
    double q = b + copysign(sqrt(a * disc), b);
    double cc = dot(f, f) - r * r;
    double ta = (q != 0.0) ? cc / q : 0.0;
    double tb = q / a;
    *t0 = (float)fmin(ta, tb);
    *t1 = (float)fmax(ta, tb);
#else
    float3 f = o - c;
    float a = dot(d, d);
    float b = -dot(f, d);
    float3 perp = f + (b / a) * d;
    float disc = radius * radius - dot(perp, perp);
    if (!(disc >= 0.0f)) return false;
    float q = b + copysign(sqrt(a * disc), b);
    float cc = dot(f, f) - radius * radius;
    float ta = (q != 0.0f) ? cc / q : 0.0f;
    float tb = q / a;
    *t0 = fmin(ta, tb);
    *t1 = fmax(ta, tb);
#endif
    return true;
}

#ifdef cl_khr_fp64
inline float sphere_root_floor(float3 o, float3 d, float3 c, float radius, float t) { return 0.0f; }
#else
// Without doubles |f|^2 - r^2 cancels: a root closer than its own error bound is the surface
// the ray left, not a hit.
inline float sphere_root_floor(float3 o, float3 d, float3 c, float radius, float t) {
    float3 f = o - c;
    float q = fabs(dot(f, d)) + sqrt(dot(d, d)) * radius;
    return gamma_n(7) * (dot(f, f) + radius * radius) / fmax(q, FLT_MIN) + gamma_n(3) * fabs(t);
}
#endif

// Nearest root in (0, tmax].
bool intersect_sphere(float3 o, float3 d, float tmax, float4 sphere, float* t_hit) {
    float t0, t1;
    if (!sphere_roots(o, d, sphere.xyz, sphere.w, &t0, &t1)) return false;
    if (t0 > tmax || t1 <= 0.0f) return false;
    float t = t0;
    if (t <= sphere_root_floor(o, d, sphere.xyz, sphere.w, t0)) {
        t = t1;
        if (t > tmax || t <= sphere_root_floor(o, d, sphere.xyz, sphere.w, t1)) return false;
    }
    *t_hit = t;
    return true;
}

// Per-ray constants of the watertight test (Woop, Benthin, Wald, JCGT 2013): the axis where
// the direction is largest becomes z, and the shear maps the direction to (0, 0, 1).
typedef struct {
    uint4 perm;  // (kx, ky, kz, 3): one shuffle permutes a vertex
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
    s.perm = (uint4)(s.kx, s.ky, s.kz, 3);
    return s;
}

inline float3 permute3(float3 v, const RayShear* s) { return shuffle((float4)(v, 0.0f), s->perm).xyz; }

// Zero-area corners (repeated or collinear) give an exactly zero cross product of the edges
// when the edges are exact: in double they are (float differences fit in 53 bits), and equal
// products then round equally. Without doubles this catches corners whose float differences
// are exact, as pbrt-v4's check does.
inline bool triangle_degenerate(float3 p0, float3 p1, float3 p2) {
#ifdef cl_khr_fp64
    double3 e1 = convert_double3(p1) - convert_double3(p0);
    double3 e2 = convert_double3(p2) - convert_double3(p0);
    double nx = e1.y * e2.z - e1.z * e2.y;
    double ny = e1.z * e2.x - e1.x * e2.z;
    double nz = e1.x * e2.y - e1.y * e2.x;
#else
    float3 e1 = p1 - p0, e2 = p2 - p0;
    float nx = e1.y * e2.z - e1.z * e2.y;
    float ny = e1.z * e2.x - e1.x * e2.z;
    float nz = e1.x * e2.y - e1.y * e2.x;
#endif
    return nx == 0 && ny == 0 && nz == 0;
}

// Watertight ray-triangle test. A ray through a shared edge or vertex hits at least one of the
// triangles sharing it; degenerate triangles never hit. On a hit, *t, *b1, *b2 are set with
// p = (1 - b1 - b2) p0 + b1 p1 + b2 p2.
bool intersect_triangle(float3 o, float tmax, const RayShear* s, float3 p0, float3 p1, float3 p2,
                        float* t, float* b1, float* b2) {
    float3 a = permute3(p0 - o, s);
    float3 b = permute3(p1 - o, s);
    float3 c = permute3(p2 - o, s);
    float ax = a.x - s->sx * a.z, ay = a.y - s->sy * a.z;
    float bx = b.x - s->sx * b.z, by = b.y - s->sy * b.z;
    float cx = c.x - s->sx * c.z, cy = c.y - s->sy * c.z;
    float e0 = bx * cy - by * cx;
    float e1 = cx * ay - cy * ax;
    float e2 = ax * by - ay * bx;
#ifdef cl_khr_fp64
    // An edge function that rounds to exactly zero is re-evaluated in double, so a ray through
    // an edge is decided consistently by both triangles sharing it.
    if (e0 == 0.0f || e1 == 0.0f || e2 == 0.0f) {
        e0 = (float)((double)bx * (double)cy - (double)by * (double)cx);
        e1 = (float)((double)cx * (double)ay - (double)cy * (double)ax);
        e2 = (float)((double)ax * (double)by - (double)ay * (double)bx);
    }
#endif
    if ((e0 < 0.0f || e1 < 0.0f || e2 < 0.0f) && (e0 > 0.0f || e1 > 0.0f || e2 > 0.0f))
        return false;
    float det = e0 + e1 + e2;
    if (det == 0.0f) return false;
    // A degenerate triangle has det == 0 only in exact arithmetic: translating and shearing
    // round collinear corners apart, so a ray aimed at the segment could pass the tests above
    // with det as rounding noise. Rays that got this far check the corners themselves.
    if (triangle_degenerate(p0, p1, p2)) return false;
    float az = s->sz * a.z, bz = s->sz * b.z, cz = s->sz * c.z;
    float tscaled = e0 * az + e1 * bz + e2 * cz;
    // Compare t against (0, tmax] scaled by det, without dividing.
    if (det < 0.0f && (tscaled >= 0.0f || tscaled < tmax * det)) return false;
    if (det > 0.0f && (tscaled <= 0.0f || tscaled > tmax * det)) return false;
    float inv = 1.0f / det;
    // t must be positive beyond its own rounding error (pbrt-v4's bound for this test): an
    // origin in the triangle's plane has t = 0 exactly, but the sheared coordinates round and
    // t comes out as noise of either sign. offset_ray_origin leaves the origin in the plane
    // where the hit point is exact (every hit on a quad at y = 0 has p.y == 0 and a zero error
    // bound along its normal), and a quarter of the rays spawned there re-hit it at t ~ 1e-8.
    float max_xt = fmax(fabs(ax), fmax(fabs(bx), fabs(cx)));
    float max_yt = fmax(fabs(ay), fmax(fabs(by), fabs(cy)));
    float max_zt = fmax(fabs(az), fmax(fabs(bz), fabs(cz)));
    float max_e = fmax(fabs(e0), fmax(fabs(e1), fabs(e2)));
    float delta_x = gamma_n(5) * (max_xt + max_zt);
    float delta_y = gamma_n(5) * (max_yt + max_zt);
    float delta_z = gamma_n(3) * max_zt;
    float delta_e = 2.0f * (gamma_n(2) * max_xt * max_yt + delta_y * max_xt + delta_x * max_yt);
    float delta_t = 3.0f * (gamma_n(3) * max_e * max_zt + delta_e * max_zt + delta_z * max_e) * fabs(inv);
    *t = tscaled * inv;
    *b1 = e1 * inv;
    *b2 = e2 * inv;
    return *t > delta_t;
}

// Infinite plane dot(n, x) = offset, n unit length.
bool intersect_plane(float3 o, float3 d, float tmax, float4 plane, float* t_hit) {
    float denom = dot(plane.xyz, d);
    if (denom == 0.0f) return false;
    float t = (plane.w - dot(plane.xyz, o)) / denom;
    if (!(t > 0.0f && t <= tmax)) return false;
    *t_hit = t;
    return true;
}

// Slab test against [lo, hi]; inv_d may hold infinities (no fast-math: they are exact here).
inline bool intersect_box(float3 o, float3 inv_d, float tmax, float3 lo, float3 hi, float* t_enter) {
    float3 t0 = (lo - o) * inv_d;
    float3 t1 = (hi - o) * inv_d;
    float3 tn = fmin(t0, t1), tf = fmax(t0, t1);
    // A ray parallel to an axis (inv_d infinite) whose origin lies on one of that axis's two
    // planes gets 0 * inf = NaN there, and fmin/fmax then return the other, infinite, bound:
    // the slab would reject a ray lying in the box's face. The origin is inside the closed
    // slab, so that axis does not constrain the ray.
    int3 on_plane = isnan(t0) | isnan(t1);
    tn = select(tn, (float3)(-INFINITY), on_plane);
    tf = select(tf, (float3)(INFINITY), on_plane);
    float tnear = fmax(fmax(tn.x, tn.y), fmax(tn.z, 0.0f));
    // 1 + 2 gamma(3) keeps the test conservative against rounding in the slab distances.
    float tfar = fmin(fmin(tf.x, tf.y), fmin(tf.z, tmax)) * (1.0f + 2.0f * gamma_n(3));
    *t_enter = tnear;
    return tnear <= tfar;
}
