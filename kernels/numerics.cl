// Floating-point error bounds and robust ray spawning (pbrt-v4, "Floating-Point Arithmetic").
// requires: types.cl

// gamma(n) = n*eps / (1 - n*eps) with eps = 2^-24 bounds the relative error of n roundings.
#define MACHINE_EPS (FLT_EPSILON * 0.5f)
inline float gamma_n(int n) { return (n * MACHINE_EPS) / (1.0f - n * MACHINE_EPS); }

// nextafter(v, +-INFINITY) on the bits (pbrt's NextFloatUp/Down; the builtin is a call on PoCL).
inline float next_float_up(float v) {
    if (v == INFINITY || v != v) return v;
    uint bits = as_uint(v == 0.0f ? 0.0f : v);  // -0 steps up like +0
    return as_float(v >= 0.0f ? bits + 1u : bits - 1u);
}
inline float next_float_down(float v) {
    if (v == -INFINITY || v != v) return v;
    uint bits = as_uint(v == 0.0f ? -0.0f : v);
    return as_float(v > 0.0f ? bits - 1u : bits + 1u);
}

// Move p off the surface along the geometric normal, on the side of direction w, by the
// projection of its error box onto the normal, then one more ulp away: the new origin is
// provably on the right side of the surface and no t-epsilon is needed.
float3 offset_ray_origin(float3 p, float3 perr, float3 ng, float3 w) {
    float dist = dot(fabs(ng), perr);
    float3 offset = dist * ng;
    if (dot(w, ng) < 0.0f) offset = -offset;
    float3 po = p + offset;
    po.x = offset.x > 0.0f ? next_float_up(po.x) : (offset.x < 0.0f ? next_float_down(po.x) : po.x);
    po.y = offset.y > 0.0f ? next_float_up(po.y) : (offset.y < 0.0f ? next_float_down(po.y) : po.y);
    po.z = offset.z > 0.0f ? next_float_up(po.z) : (offset.z < 0.0f ? next_float_down(po.z) : po.z);
    return po;
}

// Ray leaving a surface hit in direction w (any length).
Ray spawn_ray(const SurfaceHit* sh, float3 w) {
    Ray r;
    r.o = offset_ray_origin(sh->p, sh->perr, sh->ng, w);
    r.d = w;
    r.tmax = INFINITY;
    r.time = sh->time;
    return r;
}

// Segment from a surface hit towards a point (a light). Its tmax stops just short of the
// target so the target's own surface (for area lights) is not counted as an occluder.
Ray spawn_ray_to(const SurfaceHit* sh, float3 target) {
    Ray r;
    r.o = offset_ray_origin(sh->p, sh->perr, sh->ng, target - sh->p);
    r.d = target - r.o;
    r.tmax = 1.0f - 1e-4f;  // ShadowEpsilon, a fraction of the segment, scale-free
    r.time = sh->time;
    return r;
}

// Replace non-finite radiance by zero (and count it) and clamp negative values to zero, so no NaN
// or Inf reaches the image.
inline float3 guard_radiance(float3 c, int* bad) {
    if (!(isfinite(c.x) && isfinite(c.y) && isfinite(c.z))) {
        *bad += 1;
        return (float3)(0.0f);
    }
    return fmax(c, (float3)(0.0f));
}
