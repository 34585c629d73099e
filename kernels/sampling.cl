// Random numbers: a counter-based hash of (pixel, sample, dimension, seed), so any sample can
// be regenerated without state and every device gives the same stream. Below them: warps of
// [0,1)^2 to directions and points with their densities, and stratified / Sobol generators.
// requires: types.cl

// A 32-bit integer finaliser (lowbias32, Chris Wellons) with good avalanche; one source for
// uint and kernels/lanes.cl's uint8.
#define DEFINE_HASH_U32(NAME, U) \
    inline U NAME(U x) {         \
        x ^= x >> 16;            \
        x *= 0x7feb352dU;        \
        x ^= x >> 15;            \
        x *= 0x846ca68bU;        \
        x ^= x >> 16;            \
        return x;                \
    }
DEFINE_HASH_U32(hash_u32, uint)

inline uint hash4(uint a, uint b, uint c, uint d) {
    return hash_u32(a ^ hash_u32(b ^ hash_u32(c ^ hash_u32(d))));
}

// Uniform float in [0, 1): the top 24 bits, so 1.0 is never returned.
inline float u32_to_unit(uint x) { return (float)(x >> 8) * (1.0f / 16777216.0f); }

inline float rand_unit(uint pixel, uint sample, uint dim, uint seed) {
    return u32_to_unit(hash4(pixel, sample, dim, seed));
}

// ---------------------------------------------------------------------------------------------
// Warping [0,1)^2 to directions, points and pdfs. Conventions shared by every caller:
//  * u is clamped into [0, 1) first, so u = 1 (or NaN) from a careless caller still gives a
//    finite sample;
//  * directions are unit length, in world space, built in the frame of make_frame(n);
//  * pdfs are w.r.t. solid angle unless stated otherwise; a pdf of 0 marks a sample of zero
//    density (the horizon, a degenerate input) and the caller should discard it rather than
//    divide by it.

#ifndef M_PI_F
#define M_PI_F 3.14159265358979323846f
#endif
#define SAMPLING_INV_PI 0.318309886183790671538f
#define SAMPLING_INV_2PI 0.159154943091895335769f
#define SAMPLING_INV_4PI 0.0795774715459476678844f
#define SAMPLING_2PI 6.28318530717958647693f
#define SAMPLING_ONE_MINUS_EPS 0x1.fffffep-1f

// Roughness is clamped so alpha^4 (D's denominator at the peak) stays a normal float; a lobe
// narrower than 1e-7 rad is beyond what float32 directions resolve anyway (DEFINE_GGX).
#define GGX_ALPHA_MIN 1e-7f
#define GGX_ALPHA_MAX 1e7f
// Exponents beyond this overflow (n + 1) / (2 pi); such a lobe is a delta for float32 directions.
#define PHONG_EXPONENT_MAX 1e30f

// fmax/fmin return the non-NaN operand, so NaN maps to 0 as well.
inline float2 clamp_unit2(float2 u) {
    return fmin(fmax(u, (float2)(0.0f)), (float2)(SAMPLING_ONE_MINUS_EPS));
}

// Orthonormal t, b with t x b = n for unit n (Duff et al. 2017, "Building an Orthonormal Basis,
// Revisited"): branchless, and copysign keeps 1 + |n.z| away from zero, so n = (0, 0, -1) (and
// -0.0 in n.z) is as accurate as any other normal.
void make_frame(float3 n, float3* t, float3* b) {
    float sign = copysign(1.0f, n.z);
    float a = -1.0f / (sign + n.z);
    float c = n.x * n.y * a;
    *t = (float3)(1.0f + sign * n.x * n.x * a, sign * c, -sign * n.x);
    *b = (float3)(c, sign + n.y * n.y * a, -n.y);
}

// v given in the frame of n (z along n) to world space.
inline float3 frame_to_world(float3 n, float3 v) {
    float3 t, b;
    make_frame(n, &t, &b);
    return v.x * t + v.y * b + v.z * n;
}

inline float3 spherical_direction(float sin_t, float cos_t, float phi) {
    float cos_phi, sin_phi = sin_cos_small(phi, &cos_phi);
    return (float3)(sin_t * cos_phi, sin_t * sin_phi, cos_t);
}

// Unit vector along v, or `fallback` when v has no usable direction (zero, overflowed, NaN).
inline float3 normalize_or(float3 v, float3 fallback) {
    float len = length(v);
    return (len > 0.0f && isfinite(len)) ? v / len : fallback;
}

// Shirley & Chiu's concentric map in pbrt's form: squares map to circles, so the strata of a
// stratified u stay compact on the disk (a thin lens keeps its low-discrepancy samples).
float2 sample_concentric_disk(float2 u) {
    u = clamp_unit2(u);
    float2 o = 2.0f * u - 1.0f;
    if (o.x == 0.0f && o.y == 0.0f) return (float2)(0.0f);
    float r, theta;
    if (fabs(o.x) > fabs(o.y)) {
        r = o.x;
        theta = (M_PI_F * 0.25f) * (o.y / o.x);
    } else {
        r = o.y;
        theta = M_PI_F * 0.5f - (M_PI_F * 0.25f) * (o.x / o.y);
    }
    float cos_t, sin_t = sin_cos_small(theta, &cos_t);
    return r * (float2)(cos_t, sin_t);
}

inline float pdf_cosine_hemisphere(float3 n, float3 w) { return fmax(dot(n, w), 0.0f) * SAMPLING_INV_PI; }

// Malley's method: a uniform disk point lifted onto the hemisphere has density cos / pi.
float3 sample_cosine_hemisphere(float2 u, float3 n, float* pdf) {
    float2 d = sample_concentric_disk(u);
    float z = sqrt(fmax(0.0f, 1.0f - dot(d, d)));
    *pdf = z * SAMPLING_INV_PI;
    return frame_to_world(n, (float3)(d, z));
}

inline float pdf_uniform_sphere(void) { return SAMPLING_INV_4PI; }

// sin is computed as 2 sqrt(u (1 - u)) = sqrt(1 - z^2) without the cancellation near the poles.
float3 sample_uniform_sphere(float2 u) {
    u = clamp_unit2(u);
    float z = 1.0f - 2.0f * u.x;
    float r = 2.0f * sqrt(u.x * (1.0f - u.x));
    return spherical_direction(r, z, SAMPLING_2PI * u.y);
}

inline float pdf_uniform_hemisphere(float3 n, float3 w) { return dot(n, w) >= 0.0f ? SAMPLING_INV_2PI : 0.0f; }

// z = 1 - u.x lies in (0, 1], so no sample falls on the horizon; sin^2 = u.x (2 - u.x) exactly.
float3 sample_uniform_hemisphere(float2 u, float3 n) {
    u = clamp_unit2(u);
    float z = 1.0f - u.x;
    float r = sqrt(u.x * (2.0f - u.x));
    return frame_to_world(n, spherical_direction(r, z, SAMPLING_2PI * u.y));
}

inline float phong_exponent(float exponent) { return fmin(fmax(exponent, 0.0f), PHONG_EXPONENT_MAX); }

// The lobe lives on the hemisphere around the axis (cos^n is undefined below it for fractional n).
float pdf_phong_lobe(float3 axis, float exponent, float3 w) {
    float e = phong_exponent(exponent);
    float c = fmin(dot(axis, w), 1.0f);
    if (!(c >= 0.0f)) return 0.0f;
    return (e + 1.0f) * SAMPLING_INV_2PI * unit_pow(c, e);
}

// Inverting the cdf gives cos = u^(1/(n+1)). For large n cos is within an ulp of 1, so sin comes
// from log(cos) via expm1 and cos^n from u directly; both keep full precision.
float3 sample_phong_lobe(float2 u, float3 axis, float exponent, float* pdf) {
    u = clamp_unit2(u);
    float e = phong_exponent(exponent);
    float log_cos = log(u.x) / (e + 1.0f);
    float cos_t = exp(log_cos);
    float sin_t = sqrt(fmax(0.0f, -expm1(2.0f * log_cos)));
    *pdf = (e + 1.0f) * SAMPLING_INV_2PI * unit_pow(u.x, e / (e + 1.0f));
    return frame_to_world(axis, spherical_direction(sin_t, cos_t, SAMPLING_2PI * u.y));
}

// GGX's arithmetic, written once: the scalar functions below and kernels/lanes.cl's lane-wide
// ones (S the name suffix, F the float type, MAX MIN ABS SQRT its fmax fmin fabs sqrt). The
// callers form the dot products: D takes c = n.h and xx = |n x h|^2, G1 vn = v.n, vh = v.h and
// xx = |n x v|^2, the sampler a clamped u.x. Branches are selects of finite operands.
//  * alpha2: roughness is clamped so alpha^4 (D's denominator at the peak) stays a normal float.
//  * D = alpha^2 / (pi (alpha^2 cos^2 + sin^2)^2), sin^2 from the cross product: for a smooth
//    surface h is within 1e-4 rad of n and 1 - cos^2 would be all rounding error.
//  * Smith masking 2 / (1 + sqrt(1 + alpha^2 tan^2)), written as 2 cos / (cos + sqrt(cos^2 +
//    alpha^2 sin^2)) so grazing v needs no division by cos. v may be below the surface
//    (transmission): the chi+ factor only asks that v lies on the same side of the microfacet
//    as of the macro-surface.
//  * Sampling (Walter et al. 2007, eq. 35-36): tan^2 = alpha^2 u / (1 - u). With q = (1 - u) +
//    alpha^2 u (both terms positive, no cancellation) cos^2 = (1 - u) / q, sin^2 = alpha^2 u / q
//    and the density D cos simplifies to q^2 cos / (pi alpha^2), finite for every u < 1.
#define DEFINE_GGX(S, F, MAX, MIN, ABS, SQRT)                                                      \
    inline F ggx_alpha2##S(F alpha) {                                                              \
        F a = MIN(MAX(alpha, (F)(GGX_ALPHA_MIN)), (F)(GGX_ALPHA_MAX));                             \
        return a * a;                                                                              \
    }                                                                                              \
    inline F ggx_D_of##S(F c, F xx, F alpha) {                                                     \
        F a2 = ggx_alpha2##S(alpha);                                                               \
        F d = a2 * c * c + xx;                                                                     \
        return c > 0.0f ? a2 / (M_PI_F * d * d) : (F)(0.0f);                                       \
    }                                                                                              \
    inline F ggx_G1_of##S(F vn, F vh, F xx, F alpha) {                                             \
        F c = ABS(vn);                                                                             \
        F g = 2.0f * c / (c + SQRT(c * c + ggx_alpha2##S(alpha) * xx));                            \
        return (((vn > 0.0f) & (vh > 0.0f)) | ((vn < 0.0f) & (vh < 0.0f))) ? g : (F)(0.0f);        \
    }                                                                                              \
    inline void ggx_sample_of##S(F ux, F alpha, F* cos_t, F* sin_t, F* pdf) {                      \
        F a2 = ggx_alpha2##S(alpha);                                                               \
        F one_minus = 1.0f - ux;                                                                   \
        F q = one_minus + a2 * ux;                                                                 \
        *cos_t = SQRT(one_minus / q);                                                              \
        *sin_t = SQRT(a2 * ux / q);                                                                \
        *pdf = q * q * *cos_t / (M_PI_F * a2);                                                     \
    }
DEFINE_GGX(, float, fmax, fmin, fabs, sqrt)

float ggx_D(float3 n, float3 h, float alpha) {
    float3 x = cross(n, h);
    return ggx_D_of(dot(n, h), dot(x, x), alpha);
}

float ggx_G1(float3 n, float3 v, float3 h, float alpha) {
    float3 x = cross(n, v);
    return ggx_G1_of(dot(v, n), dot(v, h), dot(x, x), alpha);
}

inline float pdf_ggx_normal(float3 n, float3 h, float alpha) { return ggx_D(n, h, alpha) * fmax(dot(n, h), 0.0f); }

float3 sample_ggx_normal(float2 u, float3 n, float alpha, float* pdf) {
    u = clamp_unit2(u);
    float cos_t, sin_t;
    ggx_sample_of(u.x, alpha, &cos_t, &sin_t, pdf);
    return frame_to_world(n, spherical_direction(sin_t, cos_t, SAMPLING_2PI * u.y));
}

// Beckmann (Gaussian slopes), the default of Mitsuba's rough plugins, written once as DEFINE_GGX
// is (EXP and LOG1P the exp and log1p, the library's in both forms: kernels/lanes.cl calls them
// lane by lane):
//  * D = exp(-tan^2 / alpha^2) / (pi alpha^2 cos^4), tan^2 = |n x h|^2 / cos^2 as for GGX's D.
//  * Smith masking by Walter et al. 2007's rational fit in a = 1 / (alpha tan), exactly 1 from
//    a = 1.6 on (the form Mitsuba evaluates); a alpha sin = |cos|. Sides as for GGX's G1.
//  * Sampling by inverting the cdf of D cos: tan^2 = -alpha^2 log(1 - u); the density is
//    (1 - u) / (pi alpha^2 cos^3). log1p keeps small u (h near n) exact (builtins.cl's
//    log1p_poly: the lanes' form gives its bits).
#define DEFINE_BECKMANN(S, F, MAX, MIN, ABS, SQRT, EXP, LOG1P)                                     \
    inline F beckmann_D_of##S(F c, F xx, F alpha) {                                                \
        F a2 = ggx_alpha2##S(alpha), c2 = c * c;                                                   \
        F d = EXP(-xx / (c2 * a2)) / (M_PI_F * a2 * c2 * c2);                                      \
        return c > 0.0f ? d : (F)(0.0f);                                                           \
    }                                                                                              \
    inline F beckmann_G1_of##S(F vn, F vh, F xx, F alpha) {                                        \
        F s = SQRT(xx);                                                                            \
        F a_alpha = ABS(vn);                                                                       \
        F alpha_s = SQRT(ggx_alpha2##S(alpha)) * s;                                                \
        F a = a_alpha / alpha_s;                                                                   \
        F g = (3.535f * a + 2.181f * a * a) / (1.0f + 2.276f * a + 2.577f * a * a);                \
        g = a_alpha >= 1.6f * alpha_s ? (F)(1.0f) : g;                                             \
        return (((vn > 0.0f) & (vh > 0.0f)) | ((vn < 0.0f) & (vh < 0.0f))) ? g : (F)(0.0f);        \
    }                                                                                              \
    inline void beckmann_sample_of##S(F ux, F alpha, F* cos_t, F* sin_t, F* pdf) {                 \
        F a2 = ggx_alpha2##S(alpha);                                                               \
        F tan2 = -a2 * LOG1P(-ux);                                                                 \
        F cos2 = 1.0f / (1.0f + tan2);                                                             \
        *cos_t = SQRT(cos2);                                                                       \
        *sin_t = SQRT(tan2 * cos2);                                                                \
        *pdf = (1.0f - ux) / (M_PI_F * a2 * cos2 * *cos_t);                                        \
    }
DEFINE_BECKMANN(, float, fmax, fmin, fabs, sqrt, exp, log1p_poly)

float beckmann_D(float3 n, float3 h, float alpha) {
    float3 x = cross(n, h);
    return beckmann_D_of(dot(n, h), dot(x, x), alpha);
}

float beckmann_G1(float3 n, float3 v, float3 h, float alpha) {
    float3 x = cross(n, v);
    return beckmann_G1_of(dot(v, n), dot(v, h), dot(x, x), alpha);
}

inline float pdf_beckmann_normal(float3 n, float3 h, float alpha) {
    return beckmann_D(n, h, alpha) * fmax(dot(n, h), 0.0f);
}

float3 sample_beckmann_normal(float2 u, float3 n, float alpha, float* pdf) {
    u = clamp_unit2(u);
    float cos_t, sin_t;
    beckmann_sample_of(u.x, alpha, &cos_t, &sin_t, pdf);
    return frame_to_world(n, spherical_direction(sin_t, cos_t, SAMPLING_2PI * u.y));
}

// Anisotropic microfacets (Mitsuba's alpha_u / alpha_v), in the local frame of the surface: x
// along dp/du, y along dp/dv, z the normal; alpha ax along x and ay along y.
float ggx_D_aniso(float3 h, float ax, float ay) {
    if (!(h.z > 0.0f)) return 0.0f;
    float x = h.x / ax, y = h.y / ay;
    float d = x * x + y * y + h.z * h.z;
    return 1.0f / (M_PI_F * ax * ay * d * d);
}

float beckmann_D_aniso(float3 h, float ax, float ay) {
    if (!(h.z > 0.0f)) return 0.0f;
    float x = h.x / ax, y = h.y / ay, z2 = h.z * h.z;
    return exp(-(x * x + y * y) / z2) / (M_PI_F * ax * ay * z2 * z2);
}

// Smith masking with the roughness projected on v's azimuth: alpha^2 tan^2 = (ax^2 vx^2 + ay^2 vy^2)
// / vz^2, then GGX's closed form or Beckmann's rational fit (as ggx_G1, beckmann_G1).
float microfacet_G1_aniso(float3 v, float3 h, float ax, float ay, bool beckmann) {
    float vh = dot(v, h);
    if (!((v.z > 0.0f && vh > 0.0f) || (v.z < 0.0f && vh < 0.0f))) return 0.0f;
    float xy = ax * ax * v.x * v.x + ay * ay * v.y * v.y;
    if (!(xy > 0.0f)) return 1.0f;
    float c = fabs(v.z);
    if (beckmann) {
        float a = c / sqrt(xy);
        if (a >= 1.6f) return 1.0f;
        return (3.535f * a + 2.181f * a * a) / (1.0f + 2.276f * a + 2.577f * a * a);
    }
    return 2.0f * c / (c + sqrt(c * c + xy));
}

// A normal with density D cos: the azimuth from tan(phi) = (ay / ax) tan(2 pi u.y), written as the
// direction of (ax cos, ay sin) so it has its quadrant and no infinity; then the elevation of the
// isotropic distribution whose alpha is the one of that azimuth.
float3 sample_microfacet_aniso(float2 u, float ax, float ay, bool beckmann) {
    u = clamp_unit2(u);
    float2 dir = (float2)(ax * cos(SAMPLING_2PI * u.y), ay * sin(SAMPLING_2PI * u.y));
    dir *= rsqrt(dot(dir, dir));
    float a2 = 1.0f / ((dir.x / ax) * (dir.x / ax) + (dir.y / ay) * (dir.y / ay));
    float cos2, sin2;
    if (beckmann) {
        float tan2 = -a2 * log1p(-u.x);
        cos2 = 1.0f / (1.0f + tan2);
        sin2 = tan2 * cos2;
    } else {
        float q = (1.0f - u.x) + a2 * u.x;
        cos2 = (1.0f - u.x) / q;
        sin2 = a2 * u.x / q;
    }
    float sin_t = sqrt(sin2);
    return (float3)(sin_t * dir.x, sin_t * dir.y, sqrt(cos2));
}

// Uniform by area (pdf 1/area is the caller's). Heitz 2019's low-distortion square-to-triangle
// map: area-preserving and piecewise linear, so stratified u stay stratified on the triangle.
// *bary = (b1, b2), the weights of p1 and p2 as in Hit; the point is b0 p0 + b1 p1 + b2 p2.
float3 sample_triangle(float2 u, float3 p0, float3 p1, float3 p2, float2* bary) {
    u = clamp_unit2(u);
    float b1, b2;
    if (u.x < u.y) {
        b1 = 0.5f * u.x;
        b2 = u.y - b1;
    } else {
        b2 = 0.5f * u.y;
        b1 = u.x - b2;
    }
    float b0 = fmax(0.0f, 1.0f - b1 - b2);
    *bary = (float2)(b1, b2);
    return b0 * p0 + b1 * p1 + b2 * p2;
}

// Uniform by area (pdf 1 / (4 pi radius^2) is the caller's).
inline float3 sample_sphere_area(float2 u, float3 centre, float radius) {
    return centre + radius * sample_uniform_sphere(u);
}

// 1 - cos(theta_max) of the cone of directions from distance dc > radius: as sin^2 / (1 + cos) it
// keeps full precision for a far sphere (1 - sqrt(1 - 1e-6) in float32 is 10% off). Clamped so a
// sphere too far to resolve still has a finite density.
inline float sphere_cone_one_minus_cos(float dc, float radius) {
    float sin_max = radius / dc;
    float s2 = sin_max * sin_max;
    return fmax(s2 / (1.0f + sqrt(fmax(0.0f, 1.0f - s2))), FLT_MIN);
}

inline bool sphere_is_valid(float radius) { return radius > 0.0f && isfinite(radius); }

// p at distance dc from the centre sees the sphere from outside. A shading point on the sphere
// itself (an emitter lit by its own far side) lands a rounding error inside or outside; counting
// points within ~8 ulps of the coordinates as "on" sends them all to the area sampling, which
// reaches the far side, instead of a cone whose near side is p itself.
inline bool sphere_seen_from_outside(float dc, float3 centre, float radius) {
    float tol = 8.0f * FLT_EPSILON * (radius + fmax(fabs(centre.x), fmax(fabs(centre.y), fabs(centre.z))));
    return dc > radius + tol;
}

// Solid-angle density of the direction-independent cone sampling of a sphere seen from outside.
// Inside or on the sphere the density depends on the direction and this returns 0: callers whose
// p may be there (an emitter's own surface) need pdf_sphere_solid_angle_dir.
float pdf_sphere_solid_angle(float3 p, float3 centre, float radius) {
    float dc = length(centre - p);
    if (!sphere_is_valid(radius) || !sphere_seen_from_outside(dc, centre, radius) || !isfinite(dc)) return 0.0f;
    return SAMPLING_INV_2PI / sphere_cone_one_minus_cos(dc, radius);
}

// Density of direction w (unit) from p under sample_sphere_solid_angle, 0 where w misses the sphere.
float pdf_sphere_solid_angle_dir(float3 p, float3 centre, float radius, float3 w) {
    if (!sphere_is_valid(radius)) return 0.0f;
    float3 f = p - centre;
    float dc = length(f);
    if (!isfinite(dc)) return 0.0f;
    if (sphere_seen_from_outside(dc, centre, radius)) {
        // Inside the cone iff sin(w, axis) <= sin theta_max. The slack (relative, plus a few ulps
        // of a unit vector, which is all a far sphere's cone is wide) keeps directions sampled on
        // the rim from being rejected for their rounding.
        float3 x = cross(w, f);
        float sin2 = dot(x, x) / (dc * dc);
        float sin_max = radius / dc * (1.0f + 1e-5f) + 4e-7f;
        if (!(dot(w, f) < 0.0f) || sin2 > sin_max * sin_max) return 0.0f;
        return SAMPLING_INV_2PI / sphere_cone_one_minus_cos(dc, radius);
    }
    // Inside: exactly one exit point q = p + t w; area density 1/(4 pi r^2) in solid angle is
    // t^2 / (4 pi r^2 cos_q), with cos_q = dot(q - c, w) / r = (b + t) / r.
    float b = dot(f, w);
    float3 perp = f - b * w;
    float h = sqrt(fmax(0.0f, radius * radius - dot(perp, perp)));
    // The far root, without cancelling -b against h when b > 0.
    float t = b > 0.0f ? (radius - dc) * (radius + dc) / (b + h) : h - b;
    float bt = b + t;
    if (!(t > 0.0f) || !(bt > 0.0f)) return 0.0f;  // from the surface, w leaves the sphere
    return t * t / (4.0f * M_PI_F * radius * bt);
}

// From inside or on the sphere every direction sees one surface point, so sample the area
// uniformly and convert: pdf = dist^2 / (4 pi r^2 cos), cos measured at the sampled point.
float3 sample_sphere_from_inside(float2 u, float3 p, float3 centre, float radius, float* pdf) {
    float3 s = sample_uniform_sphere(u);
    float3 d = (centre + radius * s) - p;
    float d2 = dot(d, d);
    float dist = sqrt(d2);
    if (!(dist > 0.0f) || !isfinite(d2)) {  // sampled p itself (p on the sphere)
        *pdf = 0.0f;
        return -s;
    }
    float3 w = d / dist;
    float cos_q = dot(s, w);
    *pdf = cos_q > 0.0f ? d2 * SAMPLING_INV_4PI / (radius * radius * cos_q) : 0.0f;
    return w;
}

// Uniform over the cone from p subtending the sphere (pbrt's method): cos theta uniform in
// [cos theta_max, 1], with 1 - cos and sin^2 = (1 - cos)(1 + cos) formed without cancellation.
float3 sample_sphere_solid_angle(float2 u, float3 p, float3 centre, float radius, float* pdf) {
    u = clamp_unit2(u);
    float3 to_c = centre - p;
    float dc = length(to_c);
    if (!sphere_is_valid(radius) || !isfinite(dc)) {
        *pdf = 0.0f;
        return normalize_or(to_c, (float3)(0.0f, 0.0f, 1.0f));
    }
    if (!sphere_seen_from_outside(dc, centre, radius)) return sample_sphere_from_inside(u, p, centre, radius, pdf);
    float omc_max = sphere_cone_one_minus_cos(dc, radius);
    float omc = u.x * omc_max;
    float sin_t = sqrt(fmax(0.0f, omc * (2.0f - omc)));
    *pdf = SAMPLING_INV_2PI / omc_max;
    return frame_to_world(to_c / dc, spherical_direction(sin_t, 1.0f - omc, SAMPLING_2PI * u.y));
}

// ---------------------------------------------------------------------------------------------
// Sample generators for the pixel, lens, light, ... dimensions. sample_1d and sample_2d map
// (pixel, sample index, dimension, seed) to [0,1) with integer arithmetic only, so every device
// produces the same bits. `dim` counts 1-D dimensions: sample_1d uses dim, sample_2d uses dim and
// dim + 1 (the independent sampler reads rand_unit at both), so advance dim by 1 or 2.

#define SAMPLER_INDEPENDENT 0
#define SAMPLER_STRATIFIED 1
#define SAMPLER_SOBOL 2

// Distinct salts keep the hash streams of the samplers apart from each other and from rand_unit.
#define SALT_STRATA 0x5ca1ab1eu
#define SALT_JITTER 0x0ddba11u
#define SALT_SOBOL_2D 0x50b01u
#define SALT_SOBOL_1D 0x50b02u

// The bit operations below are written once for uint and for kernels/lanes.cl's uint8.
#define DEFINE_BIT_REVERSE(NAME, U)                                     \
    inline U NAME(U x) {                                                \
        x = (x << 16) | (x >> 16);                                      \
        x = ((x & 0x00ff00ffu) << 8) | ((x >> 8) & 0x00ff00ffu);        \
        x = ((x & 0x0f0f0f0fu) << 4) | ((x >> 4) & 0x0f0f0f0fu);        \
        x = ((x & 0x33333333u) << 2) | ((x >> 2) & 0x33333333u);        \
        x = ((x & 0x55555555u) << 1) | ((x >> 1) & 0x55555555u);        \
        return x;                                                       \
    }
DEFINE_BIT_REVERSE(bit_reverse32_shifts, uint)

#ifdef NO_BITREVERSE_INTRINSIC
// Oclgrind's interpreter lacks llvm.bitreverse.i32, into which its optimiser also turns the
// shifts above: reverse the four bytes through a table instead (the same bits).
#define R2(n) n, n + 2 * 64, n + 1 * 64, n + 3 * 64
#define R4(n) R2(n), R2(n + 2 * 16), R2(n + 1 * 16), R2(n + 3 * 16)
#define R6(n) R4(n), R4(n + 2 * 4), R4(n + 1 * 4), R4(n + 3 * 4)
__constant uchar BYTE_REVERSED[256] = {R6(0), R6(2), R6(1), R6(3)};
#undef R2
#undef R4
#undef R6
#endif

inline uint bit_reverse32(uint x) {
#ifdef NO_BITREVERSE_INTRINSIC
    return ((uint)BYTE_REVERSED[x & 0xffu] << 24) | ((uint)BYTE_REVERSED[(x >> 8) & 0xffu] << 16) |
           ((uint)BYTE_REVERSED[(x >> 16) & 0xffu] << 8) | (uint)BYTE_REVERSED[x >> 24];
#else
#if defined(__has_builtin)
#if __has_builtin(__builtin_bitreverse32)
    return __builtin_bitreverse32(x);  // one instruction sequence the backend picks
#endif
#endif
    return bit_reverse32_shifts(x);
#endif
}

// Laine-Karras style permutation (constants from N. Vegdahl 2021): each operation changes a bit
// only as a function of the bits below it (plus the seed).
#define DEFINE_LK_PERMUTE(NAME, U)     \
    inline U NAME(U x, U seed) {       \
        x ^= x * 0x3d20adeau;          \
        x += seed;                     \
        x *= (seed >> 16) | 1u;        \
        x ^= x * 0x05526c56u;          \
        x ^= x * 0x53a22864u;          \
        return x;                      \
    }
DEFINE_LK_PERMUTE(lk_permute, uint)

// Nested uniform (Owen) scramble of a 32-bit binary fraction: on the reversed bits, lk_permute
// flips each digit by a hash of the more significant digits. Applied to a sample index it maps
// every aligned block of 2^k indices onto an aligned block of 2^k, which keeps Sobol's nets.
inline uint owen_scramble(uint x, uint seed) { return bit_reverse32(lk_permute(bit_reverse32(x), seed)); }

// Second Sobol dimension: the generator matrix is Pascal's triangle mod 2, whose columns follow
// v <- v ^ (v >> 1). (The first dimension is the van der Corput sequence, bit_reverse32.) By
// Lucas' theorem C(k, j) is odd iff j's bits are a subset of k's, so output digit j is the XOR
// of the index bits k that contain j: a superset sum, five butterfly steps instead of a loop
// over the 32 bits of a scrambled index (returned before the final bit reversal).
#define DEFINE_SOBOL_DIM1_REVERSED(NAME, U) \
    inline U NAME(U y) {                    \
        y ^= (y >> 1) & 0x55555555u;        \
        y ^= (y >> 2) & 0x33333333u;        \
        y ^= (y >> 4) & 0x0f0f0f0fu;        \
        y ^= (y >> 8) & 0x00ff00ffu;        \
        y ^= (y >> 16) & 0x0000ffffu;       \
        return y;                           \
    }
DEFINE_SOBOL_DIM1_REVERSED(sobol_dim1_reversed, uint)
inline uint sobol_dim1(uint index) { return bit_reverse32(sobol_dim1_reversed(index)); }

// Owen-scrambled Sobol (Burley 2020): the index is shuffled per pixel and dimension, so padding
// dimensions with independent scrambles does not correlate them, and each coordinate gets its own
// scramble. owen_scramble(bit_reverse32(i)) is bit_reverse32(lk_permute(i)).
inline float2 sobol_2d(uint pixel, uint index, uint dim, uint seed) {
    uint key = hash4(pixel, dim, seed, SALT_SOBOL_2D);
    uint i = owen_scramble(index, hash_u32(key ^ 0x1u));
    uint x = bit_reverse32(lk_permute(i, hash_u32(key ^ 0x2u)));
    uint y = owen_scramble(sobol_dim1(i), hash_u32(key ^ 0x3u));
    return (float2)(u32_to_unit(x), u32_to_unit(y));
}

inline float sobol_1d(uint pixel, uint index, uint dim, uint seed) {
    uint key = hash4(pixel, dim, seed, SALT_SOBOL_1D);
    uint i = owen_scramble(index, hash_u32(key ^ 0x1u));
    return u32_to_unit(bit_reverse32(lk_permute(i, hash_u32(key ^ 0x2u))));
}

// Pseudo-random permutation of [0, l) keyed by p (Kensler 2013, "Correlated Multi-Jittered
// Sampling"): a hash that is a bijection on the next power of two, cycle-walked into [0, l). The walk
// ends after about two steps; the cap only guards against a hang.
inline uint kensler_permute(uint i, uint l, uint p) {
    uint w = l - 1u;
    w |= w >> 1;
    w |= w >> 2;
    w |= w >> 4;
    w |= w >> 8;
    w |= w >> 16;
    for (int walk = 0; walk < 1024; ++walk) {
        i ^= p;
        i *= 0xe170893du;
        i ^= p >> 16;
        i ^= (i & w) >> 4;
        i ^= p >> 8;
        i *= 0x0929eb3fu;
        i ^= p >> 23;
        i ^= (i & w) >> 1;
        i *= 1u | p >> 27;
        i *= 0x6935fa69u;
        i ^= (i & w) >> 11;
        i *= 0x74dcb303u;
        i ^= (i & w) >> 2;
        i *= 0x9e501cc3u;
        i ^= (i & w) >> 2;
        i *= 0xc860a3dfu;
        i &= w;
        i ^= i >> 5;
        if (i < l) break;
    }
    return (i + p) % l;
}

// floor(sqrt(v)); the float estimate is off by at most one for 32-bit v.
inline uint isqrt_u32(uint v) {
    uint r = (uint)sqrt((float)v);
    for (int k = 0; k < 4 && (ulong)r * r > v; ++k) --r;
    for (int k = 0; k < 4 && (ulong)(r + 1u) * (r + 1u) <= v; ++k) ++r;
    return r;
}

// Point of stratum c of n (n <= 2^24) on the 2^-24 grid, placed by 24-bit jitter j. The grid points
// of [c/n, (c+1)/n) are ceil(c 2^24 / n) ... ceil((c+1) 2^24 / n) - 1; integer arithmetic keeps the
// point inside its stratum, where the float (c + j) / n can round into the next one.
inline float stratum_point(uint c, uint n, uint j) {
    ulong lo = (((ulong)c << 24) + n - 1u) / n;
    ulong hi = (((ulong)(c + 1u) << 24) + n - 1u) / n;
    ulong x = lo + (((hi - lo) * (ulong)j) >> 24);
    return (float)(uint)x * (1.0f / 16777216.0f);
}

inline uint jitter24(uint pixel, uint index, uint dim, uint seed, uint axis) {
    return hash4(pixel ^ SALT_JITTER, index, dim, hash_u32(seed ^ axis)) >> 8;
}

inline float2 independent_2d(uint pixel, uint index, uint dim, uint seed) {
    return (float2)(rand_unit(pixel, index, dim, seed), rand_unit(pixel, index, dim + 1u, seed));
}

// Jittered n x n grid, n = floor(sqrt(spp_total)); sample index k takes stratum perm(k), the
// permutation keyed by pixel and dimension so that dimensions pair their strata independently.
inline float2 stratified_2d(uint pixel, uint index, uint dim, uint seed, uint spp_total) {
    uint n = isqrt_u32(spp_total);
    uint cells = n * n;  // n <= 65535, no overflow
    if (index >= cells) return independent_2d(pixel, index, dim, seed);
    uint cell = kensler_permute(index, cells, hash4(pixel, dim, seed, SALT_STRATA));
    return (float2)(stratum_point(cell % n, n, jitter24(pixel, index, dim, seed, 0u)),
                    stratum_point(cell / n, n, jitter24(pixel, index, dim, seed, 1u)));
}

// spp_total strata in 1-D; finer strata than the 2^-24 output grid cannot be told apart.
inline float stratified_1d(uint pixel, uint index, uint dim, uint seed, uint spp_total) {
    if (index >= spp_total || spp_total > (1u << 24)) return rand_unit(pixel, index, dim, seed);
    uint cell = kensler_permute(index, spp_total, hash4(pixel, dim, seed, SALT_STRATA ^ 1u));
    return stratum_point(cell, spp_total, jitter24(pixel, index, dim, seed, 2u));
}

// sampler: SAMPLER_INDEPENDENT (rand_unit), SAMPLER_STRATIFIED (indices >= floor(sqrt(spp))^2 fall
// back to independent) or SAMPLER_SOBOL (progressive; spp_total unused). Unknown values act as
// independent.
float2 sample_2d(uint pixel, uint index, uint dim, uint seed, int sampler, uint spp_total) {
    if (sampler == SAMPLER_STRATIFIED) return stratified_2d(pixel, index, dim, seed, spp_total);
    if (sampler == SAMPLER_SOBOL) return sobol_2d(pixel, index, dim, seed);
    return independent_2d(pixel, index, dim, seed);
}

float sample_1d(uint pixel, uint index, uint dim, uint seed, int sampler, uint spp_total) {
    if (sampler == SAMPLER_STRATIFIED) return stratified_1d(pixel, index, dim, seed, spp_total);
    if (sampler == SAMPLER_SOBOL) return sobol_1d(pixel, index, dim, seed);
    return rand_unit(pixel, index, dim, seed);
}
