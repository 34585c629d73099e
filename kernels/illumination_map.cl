// The illumination-map method (slide 29): the photon pass's records binned into texels
// (illum_accumulate), and the camera pass that reads them (render_illum). The texel of a hit
// (illum_texel) is photon_trace.cl's, which the photon pass keys its records with.
// requires: photon_estimate.cl

#ifdef ILLUM_MAP
// texel_flux[key] += the flux of the records of that texel (keys sorted; the first record of each
// run of equal keys sums the run, so every texel is written by one work-item, in record order).
__kernel void illum_accumulate(__global const uint* keys, __global const uint* vals, uint n, __global const half* flux,
                               __global float4* texel_flux) {
    uint i = get_global_id(0);
    if (i >= n || (i > 0 && keys[i - 1] == keys[i])) return;
    uint key = keys[i];
    float3 sum = (float3)(0.0f);
    for (uint j = i; j < n && keys[j] == key; ++j) sum += vload_half4(vals[j], flux).xyz;
    texel_flux[key] += (float4)(sum, 0.0f);
}
#endif

#ifdef ILLUM_MAP
// The illumination-map method's camera pass (slide 29, step 2): Whitted's structure, shadow rays
// for direct light and specular (delta) bounces, with the indirect light of the first
// non-specular surface read from its texel of the illumination map (irradiance texel_E, applied
// to the diffuse lobe).
__kernel void render_illum(SCENE_PARAMS, FILM_PARAMS ILLUM_PARAMS, __global const float4* texel_E) {
    FILM_PIXEL(pixel);
    SCENE_INIT(s);
    ILLUM_INIT(layout);
    Camera cam = *camera;
    int rays = 0, bad = 0;
    FOR_EACH_SAMPLE(index) {
        Ray ray = film_camera_ray(&cam, pixel, width, index, seed, sampler, spp_total);
        CameraPath cp = camera_path_start(ray, pixel, index, seed);
        Hit h;
        SurfaceHit sh;
        while (camera_path_hit(&s, &cp, world[0].xyz, &rays, &h, &sh)) {
            __global const Material* m = &s.materials[sh.material];
            if (has_nondelta_lobe(m, &sh)) {
                float3 ul = (float3)(camera_path_rand(&cp, 0), camera_path_rand(&cp, 1), camera_path_rand(&cp, 2));
                float3 e = direct_shadow_ray(&s, m, &sh, cp.wo, ul, &rays);
                uint texel = illum_texel(&s, &layout, &h, &sh);
                if (texel != ILLUM_NONE) e += photon_bsdf_prepare(m, &sh).f * texel_E[texel].xyz;
                cp.L += cp.beta * e;
            }
            if (!camera_path_delta(&s, &cp, &sh)) break;
        }
        FILM_ADD(pixel, index, cp.L, &bad);
    }
    report_counters(counters, rays, bad, 0);
}
#endif
