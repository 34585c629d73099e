// The scene's maps on the device: textures with their uvs and uv mappings (kernels/texture.cl),
// the environment map (kernels/envmap.cl) and, in the scanline method, shadow maps
// (kernels/shadowmap.cl). kernels/scene.cl appends MAPS_PARAMS to SCENE_PARAMS and keeps a
// SceneMaps in its Scene; clrender/device_scene.py passes the buffers in this order. They exist
// only in scenes that have them, so the kernels of other scenes do not change.
// requires: types.cl texture.cl envmap.cl shadowmap.cl

#if defined(HAS_TEXTURES) || defined(HAS_ENVMAP) || defined(HAS_SHADOW_MAPS)
#define HAS_MAPS
#endif

#define MAT_TEX_KD 0
#define MAT_TEX_KS 1
#define MAT_TEX_KR 2
#define MAT_TEX_EMISSION 3

#if defined(HAS_TEXTURES) || defined(HAS_ENVMAP)
#define TEXELS_PARAMS , __global const float4* texels
#define TEXELS_INIT(s) (s).maps.texels = texels;
#else
#define TEXELS_PARAMS
#define TEXELS_INIT(s)
#endif
#ifdef HAS_TEXTURES
#define TEX_PARAMS , __global const Texture* textures, __global const int4* mat_tex
#define TEX_INIT(s) (s).maps.textures = textures; (s).maps.mat_tex = mat_tex;
#else
#define TEX_PARAMS
#define TEX_INIT(s)
#endif
#if defined(HAS_TEXTURES) && defined(HAS_UVS)
#define UVS_PARAMS , __global const float2* tri_uv
#define UVS_INIT(s) (s).maps.tri_uv = tri_uv;
#else
#define UVS_PARAMS
#define UVS_INIT(s)
#endif
#if defined(HAS_TEXTURES) && defined(HAS_UV_MAPPINGS)
#define UVMAP_PARAMS , __global const UvMap* uv_maps, __global const int* prim_uvmap
#define UVMAP_INIT(s) (s).maps.uv_maps = uv_maps; (s).maps.prim_uvmap = prim_uvmap;
#else
#define UVMAP_PARAMS
#define UVMAP_INIT(s)
#endif
#ifdef HAS_ENV_SAMPLING  // a lat-long map, with the path tracer's sampling tables (textures.py)
#define ENV_PARAMS , __global const Environment* environment, __global const float* env_cdf
#define ENV_INIT(s) (s).maps.env = environment; (s).maps.env_cdf = env_cdf;
#elif defined(HAS_ENVMAP)
#define ENV_PARAMS , __global const Environment* environment
#define ENV_INIT(s) (s).maps.env = environment;
#else
#define ENV_PARAMS
#define ENV_INIT(s)
#endif

#define MAPS_PARAMS TEXELS_PARAMS TEX_PARAMS UVS_PARAMS UVMAP_PARAMS ENV_PARAMS
#define MAPS_INIT(s) TEXELS_INIT(s) TEX_INIT(s) UVS_INIT(s) UVMAP_INIT(s) ENV_INIT(s)

typedef struct {
#if defined(HAS_TEXTURES) || defined(HAS_ENVMAP)
    __global const float4* texels;  // every bitmap, bottom row first (kernels/texture.cl)
#endif
#ifdef HAS_TEXTURES
    __global const Texture* textures;
    __global const int4* mat_tex;   // per material: texture of kd, ks, kr, emission (MAT_TEX_*), -1 none
#ifdef HAS_UVS
    __global const float2* tri_uv;  // (s, t) of each triangle corner
#endif
#ifdef HAS_UV_MAPPINGS
    __global const UvMap* uv_maps;   // record 0: the shapes' own (s, t)
    __global const int* prim_uvmap;  // per triangle, then sphere, then plane: its UvMap
#endif
#endif
#ifdef HAS_ENVMAP
    __global const Environment* env;
#endif
#ifdef HAS_ENV_SAMPLING
    __global const float* env_cdf;  // [rows, columns], the rows' cdf, each row's cdf (lights.cl)
#endif
#ifdef HAS_SHADOW_MAPS
    // Not scene buffers: the scanline kernels take these as their own parameters.
    __global const ShadowMap* shadow_maps;
    __global const float* shadow_depth;
    __global const int* light_shadow;  // per light: first shadow map (-1: none), maps per light in .w
#endif
} SceneMaps;

#ifdef HAS_TEXTURES
inline float3 textured_or(const SceneMaps* ms, int slot, float2 uv, float3 fallback) {
    return slot < 0 ? fallback : texture_value(ms->textures, ms->texels, slot, uv);
}

// Fills sh->uv (the shape's own (s, t) or its projection) and the material's coefficients at
// this point. Called with the outward normal, before normals are turned towards the viewer.
void texture_surface(const SceneMaps* ms, __global const Material* m, const Hit* h, SurfaceHit* sh) {
    if (h->kind == PRIM_TRIANGLE) {
#ifdef HAS_UVS
        __global const float2* uv = ms->tri_uv + 3 * h->index;
        sh->uv = (1.0f - h->b1 - h->b2) * uv[0] + h->b1 * uv[1] + h->b2 * uv[2];
#else
        sh->uv = (float2)(h->b1, h->b2);
#endif
    } else if (h->kind == PRIM_SPHERE) {
        sh->uv = sphere_uv(sh->ng);
    } else {
        sh->uv = plane_uv(sh->p, sh->ng);
    }
#ifdef HAS_UV_MAPPINGS
    int4 bases = ms->uv_maps[0].info;
    int base = h->kind == PRIM_TRIANGLE ? 0 : (h->kind == PRIM_SPHERE ? bases.y : bases.z);
    int map = ms->prim_uvmap[base + h->index];
    if (map > 0) sh->uv = uv_project(&ms->uv_maps[map], sh->p, sh->ng, sh->uv);
#endif
    int4 slots = ms->mat_tex[sh->material];
    // Reflectances stay in [0, 1] whatever an image holds; emission only non-negative.
    sh->kd = clamp(textured_or(ms, slots.x, sh->uv, m->kd_exponent.xyz), 0.0f, 1.0f);
    sh->ks = clamp(textured_or(ms, slots.y, sh->uv, m->ks_ior.xyz), 0.0f, 1.0f);
    sh->kr = clamp(textured_or(ms, slots.z, sh->uv, m->kr.xyz), 0.0f, 1.0f);
    sh->emission = fmax(textured_or(ms, slots.w, sh->uv, m->emission.xyz), 0.0f);
}
#endif

// Radiance of a ray of scene s that leaves the scene along d: the environment map if there is
// one, else the constant background. (Macros: the Scene is defined after this file.)
#ifdef HAS_ENVMAP
#define scene_background(s, d, background) environment_lookup((s)->maps.env, (s)->maps.texels, (d))
#else
#define scene_background(s, d, background) (background)
#endif

// Shadow-map visibility of light i from hit sh towards light point lpos (1 without shadow maps).
#ifdef HAS_SHADOW_MAPS
#define scene_shadow_visibility(s, i, sh, wi, lpos) \
    shadow_visibility_maps((s)->maps.shadow_maps, (s)->maps.shadow_depth, (s)->maps.light_shadow, (i), (sh)->p, (sh)->ng, (wi), (lpos))
#else
#define scene_shadow_visibility(s, i, sh, wi, lpos) 1.0f
#endif
