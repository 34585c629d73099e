// Auxiliary outputs (AOVs) of the camera rays' first hits, for denoisers and compositing:
// albedo (the surface's reflectance as the path tracer mixes it: diffuse and Phong scaled by
// (1 - kr)(1 - kt), plus mirror kr and transmission (1 - kr) kt; the background where the ray
// escapes), shading normal (world space, facing the camera) and depth (distance along the ray;
// 0 where it escapes, so no Inf reaches the image). Each is the mean over the pixel's samples,
// drawn at the same sub-pixel positions as the image's (kernels/film.cl).
// requires: types.cl sampling.cl camera.cl scene.cl bvh.cl optics.cl film.cl

inline float3 aov_albedo(__global const Material* m, const SurfaceHit* sh) {
    float3 kr = material_kr(m, sh), kt = m->kt.xyz;
    float3 rough = (material_kd(m, sh) + material_ks(m, sh)) * (1.0f - kr) * (1.0f - kt);
    float3 a = rough + kr + (1.0f - kr) * kt + material_emission(m, sh);
    return clamp(a, 0.0f, 1.0f);
}

__kernel void render_aov(SCENE_PARAMS, __global const Camera* camera, __global const float4* world, int width,
                         int height, uint sample_count, uint seed, int sampler, uint spp_total,
                         __global float4* albedo_out, __global float4* normal_out, __global float* depth_out) {
    int pixel = get_global_id(0);
    if (pixel >= width * height) return;
    SCENE_INIT(s);
    Camera cam = *camera;
    float3 albedo = (float3)(0.0f), normal = (float3)(0.0f);
    float depth = 0.0f;
    for (uint index = 0; index < sample_count; ++index) {
        Ray r = film_camera_ray(&cam, pixel, width, index, seed, sampler, spp_total);
        Hit h;
        if (!intersect_scene(&s, &r, &h)) {
            albedo += clamp(scene_background(&s, r.d, world[0].xyz), 0.0f, 1.0f);
            continue;
        }
        SurfaceHit sh = surface_at(&s, &r, &h);
        __global const Material* m = &s.materials[sh.material];
        albedo += material_active_side(m, sh.front) ? aov_albedo(m, &sh) : (float3)(0.0f);
        normal += sh.ns;
        depth += h.t * length(r.d);
    }
    float inv = 1.0f / (float)max(sample_count, 1u);
    albedo_out[pixel] = (float4)(albedo * inv, 0.0f);
    normal_out[pixel] = (float4)(normal * inv, 0.0f);
    depth_out[pixel] = depth * inv;
}
