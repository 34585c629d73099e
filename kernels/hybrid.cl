// Hybrid rendering: primary visibility is rasterised into a G-buffer (kernels/raster.cl; spheres
// and planes resolved exactly per pixel), then Whitted's shadow, reflection and refraction rays
// are traced from those hits by the Whitted code itself (whitted_radiance_from), so the image is
// Whitted's up to the float rounding of the rasterised barycentrics.
// requires: types.cl sampling.cl camera.cl scene.cl bvh.cl optics.cl lights.cl film.cl whitted.cl raster.cl

__kernel void render_hybrid(SCENE_PARAMS, FILM_PARAMS, __global const View* view, __global const int4* gbuf,
                            __global const float* gdepth) {
    FILM_PIXEL(pixel);
    SCENE_INIT(s);
    Camera cam = *camera;
    cam.eye.w = 0.0f;  // a pinhole: the rasteriser projects through the eye point
    Media eye = media_from_record(as_int4(world[WORLD_EYE_MEDIA]));
    int rays = 0, bad = 0, overflow = 0, media_overflow = 0;
    FOR_EACH_SAMPLE(index) {
        float2 j = pixel_sample(pixel, index, seed, sampler, spp_total);
        Ray r = camera_ray(&cam, (pixel % width) + j.x, (pixel / width) + j.y, (float2)(0.5f), 0.0f);
        Hit h = gbuffer_hit(view, gbuf[pixel], gdepth[pixel], &r, true);
        float3 L = whitted_radiance_from(&s, r, &h, &eye, world[0].xyz, world[1].xyz, (uint)pixel, index, seed, &rays,
                                         &overflow, &media_overflow);
        FILM_ADD(pixel, index, L, &bad);
    }
    report_counters(counters, rays, bad, overflow);
    report_medium_overflows(counters, media_overflow);
}
