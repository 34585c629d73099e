// Shared device types. Every other file requires this one.
// Layouts of the __global structs are mirrored in clrender/device_scene.py.
// requires: builtins.cl

// No fused multiply-add contraction: the error bounds and the watertight edge functions rely on
// a*b - c*d being rounded exactly as written (an fma makes the two triangles sharing an edge
// disagree about which side a ray passes on).
#pragma OPENCL FP_CONTRACT OFF

#ifdef cl_khr_fp64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#endif

#ifndef INFINITY
#define INFINITY (1.0f / 0.0f)
#endif

typedef struct {
    float3 o;    // origin
    float3 d;    // direction (not necessarily unit length)
    float tmax;  // the segment is (0, tmax]
    float time;  // in the shutter interval [0, 1): where moving shapes are
} Ray;

// Primitive references stored in BVH leaves: ref >= 0 is a triangle, ref < 0 the sphere ~ref.
// Planes are unbounded and live outside the BVH; PRIM_PLANE tags them in hits.
#define PRIM_NONE 0
#define PRIM_TRIANGLE 1
#define PRIM_SPHERE 2
#define PRIM_PLANE 3

typedef struct {
    float t;
    float b1, b2;  // triangle barycentrics of vertices 1 and 2
    int kind;      // PRIM_*
    int index;     // index within its kind's buffers
} Hit;

// What shading needs to know about a hit point.
typedef struct {
    float3 p;      // point computed from the surface parameterisation
    float3 perr;   // conservative absolute error bound of p, per axis
    float3 ng;     // unit geometric normal, facing the side the ray came from
    float3 ns;     // unit shading normal, same side as ng
    float2 uv;
    bool front;    // the ray hit the side the surface's normal points to (entering)
    int material;
    float time;    // of the ray that found it: rays spawned here share it
#ifdef HAS_TEXTURES
    float3 kd, ks, kr, emission;  // the material's coefficients here, textures applied (texture.cl)
#endif
#ifdef HAS_ANISOTROPIC
    float3 dpdu;   // the surface's tangent along u (Mitsuba's dp_du), for anisotropic microfacets
#endif
} SurfaceHit;

// One material: Whitted's coefficients plus what the Monte Carlo methods need
// (see clrender/scene.py Material for the meaning of each field).
#define MAT_FRESNEL 1    // kr / kt split by the dielectric Fresnel term
#define MAT_TWO_SIDED 2  // the back side scatters and emits like the front
#define MAT_RELATIVE_IOR 4  // ior is int_ior / ext_ior of the interface (Mitsuba's dielectric)
#define MAT_PLASTIC 8  // Mitsuba's smooth plastic (kernels/bsdf.cl): ior the coat's int/ext ratio, kr
                       // the coat's reflectance at normal incidence (what the non-Monte-Carlo methods use)
#define MAT_NONLINEAR 16  // plastic: Mitsuba's `nonlinear` (internal scattering shifts colours)
#define MAT_CONDUCTOR 32  // the mirror lobe (kr) is scaled by the conductor Fresnel term of eta + i k
#define MAT_BECKMANN 64   // rough lobes use Beckmann's microfacet distribution instead of GGX
#define MAT_THIN 128      // a thin dielectric sheet: kr reflects, kt passes straight through (fresnel_thin)
#define MAT_MASK 256      // params.w is the opacity: the rest of the light passes through untouched
#define MAT_BLEND 512     // (1 - w) this material's BSDF + w another's (Mitsuba's blendbsdf): w in
                          // eta.w, the other's offset from this record in k.w (int bits)
#define MAT_LAMBERT 1024  // the BSDF is kd / pi alone, kd constant or textured, emission untextured
                          // (the path tracer's vector vertex, kernels/path.cl lambert_vertices)
#define MAT_SPECULAR 2048  // delta lobes only (a smooth dielectric, a thin sheet, or a mirror of kr alone,
                           // with a conductor's Fresnel term or none), untextured, not emitting
                           // (kernels/path.cl specular_vertices)
#define MAT_GLOSSY 4096  // untextured, not emitting: a rough mirror of kr alone (one isotropic GGX or
                         // Beckmann lobe, a conductor's Fresnel term or none) or a plastic, smooth
                         // or rough (kernels/path.cl glossy_eval_l)

typedef struct {
    float4 kd_exponent;  // diffuse reflectance rgb, Phong exponent
    float4 ks_ior;       // specular (Phong) reflectance rgb, index of refraction (relative with
                         // MAT_RELATIVE_IOR, else absolute; the path tracer takes it as relative)
    float4 kr;           // mirror reflection coefficient rgb; w: anisotropic microfacets: alpha
                         // along dp/dv (x then along dp/du), 0 when isotropic
    float4 kt;           // transmission colour rgb, w: absolute index inside (kernels/media.cl)
    float4 emission;     // emitted radiance rgb
    float4 params;       // x: roughness (microfacet alpha, 0 = smooth), y: MAT_* flags as int bits,
                         // z: rough plastic: offset (int bits) from this material to its
                         //    transmittance table, two rows after the materials (kernels/bsdf.cl)
                         // w: rough plastic: the coat's internal diffuse reflectance; mask: opacity
    float4 eta;          // conductor: real part of the relative index, rgb; w: blend weight
    float4 k;            // conductor: imaginary part (extinction), rgb; w: blend partner offset
} Material;

inline int material_flags(__global const Material* m) { return as_int(m->params.y); }
inline float material_roughness(__global const Material* m) { return m->params.x; }

// One-sided materials (Mitsuba's diffuse, conductors, area emitters) neither scatter nor emit
// on their back side.
inline bool material_active_side(__global const Material* m, bool front) {
    return front || (material_flags(m) & MAT_TWO_SIDED);
}

// A material's coefficients at a surface point: with textures (kernels/texture.cl) the values
// surface_at stored in the hit, else the material's constants. Shading reads them only so.
#ifdef HAS_TEXTURES
inline float3 material_kd(__global const Material* m, const SurfaceHit* sh) { return sh->kd; }
inline float3 material_ks(__global const Material* m, const SurfaceHit* sh) { return sh->ks; }
inline float3 material_kr(__global const Material* m, const SurfaceHit* sh) { return sh->kr; }
inline float3 material_emission(__global const Material* m, const SurfaceHit* sh) { return sh->emission; }
#else
inline float3 material_kd(__global const Material* m, const SurfaceHit* sh) { return m->kd_exponent.xyz; }
inline float3 material_ks(__global const Material* m, const SurfaceHit* sh) { return m->ks_ior.xyz; }
inline float3 material_kr(__global const Material* m, const SurfaceHit* sh) { return m->kr.xyz; }
inline float3 material_emission(__global const Material* m, const SurfaceHit* sh) { return m->emission.xyz; }
#endif

// Point light: position and intensity (W/sr). Directional light: direction the light
// travels and irradiance (W/m^2) on a surface facing it. Area lights are emissive shapes:
// a triangle set (light_tris[first .. first + count), sampled by area through light_cdf)
// or one sphere; their radiance is the shape's material emission.
#define LIGHT_POINT 0
#define LIGHT_DIRECTIONAL 1
#define LIGHT_AREA_TRIANGLES 2
#define LIGHT_AREA_SPHERE 3

typedef struct {
    float4 pos_type;  // xyz position or direction, w = LIGHT_* as float
    float4 power;     // rgb intensity or irradiance (area lights: unused)
    float4 shape;     // area lights: x first (int bits), y count (int bits), z total area, w material (int bits)
} Light;

inline float comp3(float3 v, int i) { return i == 0 ? v.x : (i == 1 ? v.y : v.z); }
inline float max3(float3 v) { return fmax(v.x, fmax(v.y, v.z)); }

// x^y for x in [0, 1] and y >= 0, as the Phong lobes raise cosines (optics.cl, sampling.cl,
// bsdf.cl): exp2(y log2 x), in double where the device has it (then within an ulp of the
// exact power), else in float (about |y log2 x| ulps: tests/test_kernel_numerics.py). PoCL's
// pow takes the extended-precision route of the general case: 19 % of textured_box.toml's
// path-tracing time.
inline float unit_pow(float x, float y) {
    if (y == 0.0f) return 1.0f;  // pow(x, 0) is 1 for every x
#ifdef cl_khr_fp64
    return (float)exp2((double)y * log2((double)x));
#else
    return exp2(y * log2(x));
#endif
}
