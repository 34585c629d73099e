// Stochastic progressive photon mapping (Hachisuka & Jensen 2009, pbrt-v4's SppmIntegrator),
// consistent: each iteration
//   1. sppm_camera: one camera path per pixel follows delta lobes to a non-specular event, adds
//      emission on the way and direct light there (shadow ray), and leaves a visible point
//      (position, normals, wo, material, throughput beta);
//   2. a photon pass (photon_trace.cl) whose photons after the first bounce go into a photon map;
//   3. sppm_update: every pixel gathers the photons within its radius R (M of them, Phi = sum
//      of f * flux) and updates (facts.md)
//          N' = N + alpha M,  R' = R sqrt((N + alpha M) / (N + M)),  tau' = (tau + beta Phi) R'^2 / R^2.
// The image is Ld / camera samples + tau / (pi R^2 N_emitted) (clrender/methods/sppm.py reads it
// back). An iteration may take several camera samples per pixel (sample_count): all of them add
// to Ld (emission and direct light: antialiasing and soft shadows converge faster), the first
// one leaves the visible point.
// At a material with both delta and non-delta lobes the path records its visible point with the
// probability p of the non-delta lobes (beta / p) and otherwise follows a delta lobe, so one
// visible point per pixel and iteration suffices.
// The camera path (delta bounces to the visible point) is photon_camera.cl's, as for the photon method.
// requires: photon_estimate.cl lanes.cl packet.cl

#define SPPM_VP_PARAMS                                                                                 \
    __global float4 *vp_p, __global float4 *vp_ns, __global float4 *vp_ng, __global float4 *vp_wo, \
        __global float4 *vp_beta, __global int *vp_mat, __global float4 *vp_tex
#define SPPM_VP_ARGS vp_p, vp_ns, vp_ng, vp_wo, vp_beta, vp_mat, vp_tex

// One camera sample of `pixel` (ray, and its first hit where found another way): its emission
// and direct light, returned; where `record` (the iteration's first sample) its visible point,
// *recorded set when it left one.
float3 sppm_camera_sample(const Scene* s, Ray ray, const Hit* first, float3 background, int pixel, uint index,
                          uint seed, bool record, bool* recorded, SPPM_VP_PARAMS, int* rays) {
    CameraPath cp = camera_path_start(ray, pixel, index, seed);
    Hit h;
    SurfaceHit sh;
    while (camera_path_hit_from(s, &cp, background, rays, &h, &sh, first)) {
        __global const Material* m = &s->materials[sh.material];
        float p_nd = has_nondelta_lobe(m, &sh) ? bsdf_nondelta_probability(m, &sh, cp.wo) : 0.0f;
        if (camera_path_rand(&cp, CAMERA_DIM_PICK) < p_nd) {  // the pick of camera_path_delta
            float3 b = cp.beta / p_nd;
            float3 ul = (float3)(camera_path_rand(&cp, 0), camera_path_rand(&cp, 1), camera_path_rand(&cp, 2));
            cp.L += b * direct_shadow_ray(s, m, &sh, cp.wo, ul, rays);
            if (!record) break;
            vp_p[pixel] = (float4)(sh.p, 0.0f);
            vp_ns[pixel] = (float4)(sh.ns, sh.front ? 1.0f : 0.0f);
            vp_ng[pixel] = (float4)(sh.ng, 0.0f);
            vp_wo[pixel] = (float4)(cp.wo, 0.0f);
            vp_beta[pixel] = (float4)(b, 1.0f);
            vp_mat[pixel] = sh.material;
#ifdef HAS_TEXTURES
            vp_tex[3 * pixel] = (float4)(sh.kd, 0.0f);  // the textured coefficients bsdf_eval reads
            vp_tex[3 * pixel + 1] = (float4)(sh.ks, 0.0f);
            vp_tex[3 * pixel + 2] = (float4)(sh.kr, 0.0f);
#endif
            *recorded = true;
            break;
        }
        if (!camera_path_delta(s, &cp, &sh)) break;  // it picks a delta lobe here (pick >= p_nd)
    }
    return cp.L;
}

#if LANES > 1
// On the lane core (as kernels/whitted.cl's): a lane tile's camera rays of each sample traced as
// one packet, then each pixel's path alone from its hit; the image of one pixel per work-item.
__kernel void sppm_camera(SCENE_PARAMS, FILM_PARAMS, SPPM_VP_PARAMS) {
    LANE_PIXELS(pixel, alive);
    SCENE_INIT(s);
    Camera cam = *camera;
    int rays = 0, bad = 0;
    bool recorded[LANES];
    FOR_EACH_LANE(j, alive) recorded[j] = false;
    FilmLanes film = film_lanes_load(accum, accum_comp, pixel, alive, width * height);
    FOR_EACH_SAMPLE(index) {
        Ray primary[LANES];
        Hit first[LANES];
        lanes_camera_hits(&s, &cam, pixel, alive, width, index, seed, sampler, spp_total, primary, first);
        v3 L = v3_splat((float3)(0.0f));
        FOR_EACH_LANE(j, alive) {
            v3_set_lane(&L, j, sppm_camera_sample(&s, primary[j], &first[j], world[0].xyz, lane_i(pixel, j), index,
                                                  seed, index == sample_start, &recorded[j], SPPM_VP_ARGS, &rays));
        }
        film_lanes_add(&film, alive, (uintL)(index), guard_radiance_l(L, alive, &bad));
    }
    film_lanes_store(accum, accum_comp, &film, pixel, alive, width * height);
    FOR_EACH_LANE(j, alive) if (!recorded[j]) vp_beta[lane_i(pixel, j)] = (float4)(0.0f);
    report_counters(counters, rays, bad, 0);
}
#else
__kernel void sppm_camera(SCENE_PARAMS, FILM_PARAMS, SPPM_VP_PARAMS) {
    FILM_PIXEL(pixel);
    SCENE_INIT(s);
    Camera cam = *camera;
    int rays = 0, bad = 0;
    bool recorded = false;
    FOR_EACH_SAMPLE(index) {  // the first sample leaves the visible point
        Ray ray = film_camera_ray(&cam, pixel, width, index, seed, sampler, spp_total);
        float3 L = sppm_camera_sample(&s, ray, 0, world[0].xyz, pixel, index, seed, index == sample_start, &recorded,
                                      SPPM_VP_ARGS, &rays);
        FILM_ADD(pixel, index, L, &bad);
    }
    if (!recorded) vp_beta[pixel] = (float4)(0.0f);
    report_counters(counters, rays, bad, 0);
}
#endif

// state_tau: (tau rgb in W of path flux, N); state_r: R. Pixels without a visible point keep theirs.
__kernel void sppm_update(__global const Material* materials, PHOTON_MAP_PARAMS(pm), int n_pixels, float alpha,
                          __global const float4* vp_p, __global const float4* vp_ns, __global const float4* vp_ng,
                          __global const float4* vp_wo, __global const float4* vp_beta, __global const int* vp_mat,
                          __global const float4* vp_tex, __global float4* state_tau, __global float* state_r, __global int* found) {
    int pixel = get_global_id(0);
    if (pixel >= n_pixels) return;
    float4 b = vp_beta[pixel];
    if (!(b.w > 0.0f)) return;
    PHOTON_MAP_INIT(map, pm);
    SurfaceHit sh;
    sh.p = vp_p[pixel].xyz;
    float4 ns = vp_ns[pixel];
    sh.ns = ns.xyz;
    sh.front = ns.w > 0.5f;
    sh.ng = vp_ng[pixel].xyz;
    sh.material = vp_mat[pixel];
    sh.perr = (float3)(0.0f);
    sh.uv = (float2)(0.0f);
    sh.time = 0.0f;
#ifdef HAS_TEXTURES
    sh.kd = vp_tex[3 * pixel].xyz;
    sh.ks = vp_tex[3 * pixel + 1].xyz;
    sh.kr = vp_tex[3 * pixel + 2].xyz;
    sh.emission = (float3)(0.0f);
#endif
    __global const Material* m = &materials[sh.material];
    float3 wo = vp_wo[pixel].xyz;
    float r = state_r[pixel];
    float r2 = r * r;
    PhotonBsdf pb = photon_bsdf_prepare(m, &sh);
    GridIter it;
    grid_begin(&map, sh.p, r, &it);
    uint i;
    int M = 0;
    float3 phi = (float3)(0.0f);
    while (grid_next(&map, &it, &i)) {
        float3 q = photon_position(&map, i);
        if (photon_dist2(q, sh.p) > r2 || !photon_on_surface(&map, i, q, &sh, r)) continue;
        float4 fl = vload_half4(i, map.flux);
        ++M;
        phi += photon_bsdf(&pb, m, &sh, wo, oct_decode(map.dir[i])) * fl.xyz;
    }
    if (M == 0) return;
    atomic_add(found, M);
    float4 st = state_tau[pixel];
    float n_new = st.w + alpha * (float)M;
    float r_new = r * sqrt(n_new / (st.w + (float)M));
    float shrink = (r_new * r_new) / r2;
    float3 tau = (st.xyz + b.xyz * phi * map.scale) * shrink;
    state_tau[pixel] = (float4)(tau, n_new);
    state_r[pixel] = r_new;
}
