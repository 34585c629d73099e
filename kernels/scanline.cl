// Scanline rendering (slides 36-42): primary visibility comes from the rasteriser's G-buffer
// (kernels/raster.cl); each pixel is shaded with the same surface, material, texture and light
// code as the ray tracers (surface_at, direct_light). Without rays, shadows come from shadow
// maps (kernels/shadowmap.cl) and reflections and refractions from the environment map used as
// a reflection / refraction map (slide 37): the enhanced illumination equation with the map
// standing in for the traced rays,
//     I = (1 - kr)(1 - kt) I_local + kr env(reflected) + kt env(refracted).
// requires: types.cl sampling.cl camera.cl scene.cl bvh.cl optics.cl lights.cl film.cl raster.cl

#ifdef HAS_SHADOW_MAPS
#define SHADOW_MAP_PARAMS , __global const ShadowMap* shadow_maps, __global const float* shadow_depth, __global const int* light_shadow
#define SHADOW_MAP_INIT(s) (s).maps.shadow_maps = shadow_maps; (s).maps.shadow_depth = shadow_depth; (s).maps.light_shadow = light_shadow;
#define SCANLINE_SHADOWS true
#else
#define SHADOW_MAP_PARAMS
#define SHADOW_MAP_INIT(s)
#define SCANLINE_SHADOWS false
#endif

float3 scanline_radiance(const Scene* s, __global const View* view, const Ray* ray, int4 g, float v, float3 background,
                         float3 ambient, int* rays) {
    if (g.x == PRIM_NONE) return scene_background(s, ray->d, background);
    Hit h = gbuffer_hit(view, g, v, ray, false);
    SurfaceHit sh = surface_at(s, ray, &h);
    __global const Material* m = &s->materials[sh.material];
    if (!material_active_side(m, sh.front)) return (float3)(0.0f);  // back of a one-sided surface
    float3 d = ray->d;
    float3 kr = material_kr(m, &sh), kt = m->kt.xyz;
    if (material_flags(m) & MAT_FRESNEL) {
        float fr = fresnel_dielectric(-dot(d, sh.ns), sh.front ? m->ks_ior.w : 1.0f / m->ks_ior.w);
        kr *= fr;
        kt *= 1.0f - fr;
    }
    float3 i_local = material_emission(m, &sh) + ambient * material_kd(m, &sh) +
                     direct_light(s, &sh, -d, SCANLINE_SHADOWS, (float2)(0.5f), rays);
    float3 L = (1.0f - kr) * (1.0f - kt) * i_local;
#ifdef HAS_REFLECTION
    if (max3(kr) > 0.0f) L += kr * scene_background(s, reflect_dir(d, sh.ns), background);  // reflection map
#endif
#ifdef HAS_REFRACTION
    if (max3(kt) > 0.0f) {  // refraction map: the refracted direction looked up in the environment
        float ior = m->ks_ior.w;
        float3 wt;
        if (!refract_dir(d, sh.ns, sh.front ? 1.0f / ior : ior, &wt)) wt = reflect_dir(d, sh.ns);
        L += kt * scene_background(s, wt, background);
    }
#endif
    return L;
}

// One sample per pixel from the G-buffer the rasteriser wrote for sample index sample_start
// (the host rasterises once per sample index, then launches this with sample_count = 1).
__kernel void render_scanline(SCENE_PARAMS, FILM_PARAMS, __global const View* view, __global const int4* gbuf,
                              __global const float* gdepth SHADOW_MAP_PARAMS) {
    FILM_PIXEL(pixel);
    SCENE_INIT(s);
    SHADOW_MAP_INIT(s);
    Camera cam = *camera;
    cam.eye.w = 0.0f;  // a pinhole: the rasteriser projects through the eye point
    int rays = 0, bad = 0;
    FOR_EACH_SAMPLE(index) {
        float2 j = pixel_sample(pixel, index, seed, sampler, spp_total);
        Ray r = camera_ray(&cam, (pixel % width) + j.x, (pixel / width) + j.y, (float2)(0.5f), 0.0f);
        float3 L = scanline_radiance(&s, view, &r, gbuf[pixel], gdepth[pixel], world[0].xyz, world[1].xyz, &rays);
        FILM_ADD(pixel, index, L, &bad);
    }
    report_counters(counters, rays, bad, 0);
}
