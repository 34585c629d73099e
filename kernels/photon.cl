// The `photon` method's camera pass (slides 30-36): camera rays follow specular (delta) bounces
// to the first surface with a non-specular lobe; there direct light comes from shadow rays,
// caustics from the caustic map and the rest of the indirect light from the global map read
// directly, or (final gathering) from FG rays (photon_estimate.cl), optionally through the FG map.
// requires: photon_estimate.cl

// The camera path of the photon method: delta bounces until a surface with a non-specular lobe,
// where direct + caustic + indirect are estimated (and the path goes on only along delta lobes).
float3 photon_radiance(const Scene* s, Ray ray, float3 background, const PhotonMap* gmap, const PhotonMap* cmap,
                       const PhotonMap* fmap, float gr, float cr, float fr, int fg_rays, uint pixel, uint index,
                       uint seed, int* rays) {
    CameraPath cp = camera_path_start(ray, pixel, index, seed);
    Hit h;
    SurfaceHit sh;
    while (camera_path_hit(s, &cp, background, rays, &h, &sh)) {
        __global const Material* m = &s->materials[sh.material];
        if (has_nondelta_lobe(m, &sh)) {
            float3 ul = (float3)(camera_path_rand(&cp, 0), camera_path_rand(&cp, 1), camera_path_rand(&cp, 2));
            float3 e = direct_shadow_ray(s, m, &sh, cp.wo, ul, rays);
            e += photon_estimate(cmap, m, &sh, cp.wo, cr, 1 << PHOTON_CAUSTIC);
            if (fg_rays > 0) {
                float3 E;
                PhotonBsdf pb = photon_bsdf_prepare(m, &sh);
                if (fmap->count > 0 && pb.lambert && fg_map_lookup(fmap, sh.p, sh.ns, fr, &E))
                    e += pb.f * E;
                else
                    e += final_gather(s, gmap, gr, m, &sh, cp.wo, fg_rays, pixel, index, seed, rays);
            } else {
                e += photon_estimate(gmap, m, &sh, cp.wo, gr, 1 << PHOTON_INDIRECT);
            }
            cp.L += cp.beta * e;
        }
        if (!camera_path_delta(s, &cp, &sh)) break;  // non-delta lobes were estimated above
    }
    return cp.L;
}

__kernel void render_photon(SCENE_PARAMS, FILM_PARAMS, PHOTON_MAP_PARAMS(gmap), PHOTON_MAP_PARAMS(cmap),
                            PHOTON_MAP_PARAMS(fmap), float gr, float cr, float fr, int fg_rays) {
    FILM_PIXEL(pixel);
    SCENE_INIT(s);
    PHOTON_MAP_INIT(g, gmap);
    PHOTON_MAP_INIT(c, cmap);
    PHOTON_MAP_INIT(f, fmap);
    Camera cam = *camera;
    int rays = 0, bad = 0;
    FOR_EACH_SAMPLE(index) {
        Ray r = film_camera_ray(&cam, pixel, width, index, seed, sampler, spp_total);
        float3 L = photon_radiance(&s, r, world[0].xyz, &g, &c, &f, gr, cr, fr, fg_rays, (uint)pixel, index, seed, &rays);
        FILM_ADD(pixel, index, L, &bad);
    }
    report_counters(counters, rays, bad, 0);
}
