// Ray casting (Appel 1968): one primary ray per sample, closest hit, local shading with every
// light assumed visible (no shadow rays).
// requires: types.cl sampling.cl camera.cl scene.cl bvh.cl optics.cl lights.cl film.cl

float3 raycast_radiance(const Scene* s, Ray ray, float3 background, float3 ambient, int* rays) {
    Hit h;
    *rays += 1;
    if (!intersect_scene(s, &ray, &h)) return scene_background(s, ray.d, background);
    SurfaceHit sh = surface_at(s, &ray, &h);
    __global const Material* m = &s->materials[sh.material];
    if (!material_active_side(m, sh.front)) return (float3)(0.0f);
    float3 wv = -normalize(ray.d);
    return material_emission(m, &sh) + ambient * material_kd(m, &sh) + direct_light(s, &sh, wv, false, (float2)(0.5f), rays);
}

__kernel void render_raycast(SCENE_PARAMS, FILM_PARAMS) {
    FILM_PIXEL(pixel);
    SCENE_INIT(s);
    Camera cam = *camera;
    int rays = 0, bad = 0;
    FOR_EACH_SAMPLE(index) {
        Ray r = film_camera_ray(&cam, pixel, width, index, seed, sampler, spp_total);
        float3 L = raycast_radiance(&s, r, world[0].xyz, world[1].xyz, &rays);
        FILM_ADD(pixel, index, L, &bad);
    }
    report_counters(counters, rays, bad, 0);
}
