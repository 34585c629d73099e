// Monte Carlo path tracing (slides 25-26): an iterative bounce loop with next-event estimation
// and BSDF sampling combined by multiple importance sampling (power heuristic) and Russian
// roulette. Semantics follow Mitsuba 3's `path` integrator so both converge to the same image:
// MAX_DEPTH counts path segments including the camera ray (1 = emitters seen directly,
// 2 = direct light), roulette starts once RR_DEPTH segments were traced, with survival
// probability min(max(throughput) * eta^2, 0.95).
// requires: types.cl sampling.cl camera.cl scene.cl bvh.cl optics.cl lights.cl bsdf.cl film.cl

#ifndef MAX_DEPTH
#define MAX_DEPTH 8
#endif
#ifndef RR_DEPTH
#define RR_DEPTH 5
#endif

inline float power_heuristic(float a, float b) {
    float a2 = a * a;
    return a2 > 0.0f ? a2 / (a2 + b * b) : 0.0f;
}

// Random dimensions of one bounce: light pick, light uv, lobe, direction uv, roulette.
#define DIMS_PER_BOUNCE 8
#define DIM_FIRST_BOUNCE 8  // after film.cl's pixel, lens and time dimensions

inline float path_rand(uint pixel, uint index, uint seed, int depth, int k) {
    return rand_unit(pixel, index, (uint)(DIM_FIRST_BOUNCE + depth * DIMS_PER_BOUNCE + k), seed);
}

// The 2-D dimensions (light uv at k = 1, direction uv at k = 4) come from the film's sampler:
// stratified or Sobol points there stratify soft shadows and the first bounces, where most of
// the variance is. With independent samples these are the path_rand values of k and k + 1.
typedef struct {
    int sampler;
    uint spp_total;
} PathSampler;

inline float2 path_rand2(uint pixel, uint index, uint seed, int depth, int k, PathSampler ps) {
    return sample_2d(pixel, index, (uint)(DIM_FIRST_BOUNCE + depth * DIMS_PER_BOUNCE + k), seed, ps.sampler,
                     ps.spp_total);
}

// Emitted radiance of a hit towards the viewer, zero on the back of one-sided emitters.
inline float3 emitted(const Scene* s, const SurfaceHit* sh) {
    __global const Material* m = &s->materials[sh->material];
    return material_active_side(m, sh->front) ? material_emission(m, sh) : (float3)(0.0f);
}

#ifdef HAS_AREA_LIGHTS
// Light-sampling density (with the pick probability) of the emitter point a BSDF ray just hit.
float hit_light_pdf(const Scene* s, const Hit* h, const SurfaceHit* sh, float3 from) {
    int light = -1;
#ifdef HAS_TRIANGLES
    if (h->kind == PRIM_TRIANGLE) light = s->tri_light[h->index];
#endif
#ifdef HAS_SPHERES
    if (h->kind == PRIM_SPHERE) light = s->sphere_light[h->index];
#endif
    if (light < 0) return 0.0f;
    Light l = s->lights[light];
    return area_light_pdf(s, &l, from, sh->p, sh->ng, sh->time) / (float)s->num_lights;
}
#endif

#ifdef HIDE_EMITTERS
// Whether the hit shape emits (on either side), as Mitsuba asks of a shape with an emitter.
inline bool hit_is_emitter(const Scene* s, const Hit* h) {
    int m = -1;
#ifdef HAS_TRIANGLES
    if (h->kind == PRIM_TRIANGLE) m = s->tri_mat[h->index];
#endif
#ifdef HAS_SPHERES
    if (h->kind == PRIM_SPHERE) m = s->sphere_mat[h->index];
#endif
#ifdef HAS_PLANES
    if (h->kind == PRIM_PLANE) m = s->plane_mat[h->index];
#endif
    return m >= 0 && max3(s->materials[m].emission.xyz) > 0.0f;
}
#endif

float3 path_radiance(const Scene* s, Ray ray, float3 background, uint pixel, uint index, uint seed, PathSampler ps,
                     int* rays) {
    float3 L = (float3)(0.0f), beta = (float3)(1.0f);
    float eta2 = 1.0f;         // product of squared relative indices crossed (for roulette)
    float prev_pdf = 1.0f;     // solid-angle density of the last BSDF sample
    bool prev_delta = true;    // camera rays and delta bounces see emitters without MIS
    float3 prev_p = ray.o;
    for (int depth = 0; depth < MAX_DEPTH; ++depth) {
        Hit h;
        *rays += 1;
        bool found = intersect_scene(s, &ray, &h);
#ifdef HIDE_EMITTERS
        // Mitsuba's hide_emitters: camera rays pass through area emitters and do not see the
        // background; light still arrives from both by every later bounce.
        for (int skip = 0; depth == 0 && found && skip < 16 && hit_is_emitter(s, &h); ++skip) {
            SurfaceHit through = surface_at(s, &ray, &h);
            ray = spawn_ray(&through, ray.d);
            *rays += 1;
            found = intersect_scene(s, &ray, &h);
        }
        if (!found && depth == 0) break;
#endif
        if (!found) {
            L += beta * scene_background(s, ray.d, background);
            break;
        }
        SurfaceHit sh = surface_at(s, &ray, &h);
        __global const Material* m = &s->materials[sh.material];
        float3 le = emitted(s, &sh);
        if (max3(le) > 0.0f) {
            float w = 1.0f;
#ifdef HAS_AREA_LIGHTS
            if (!prev_delta) w = power_heuristic(prev_pdf, hit_light_pdf(s, &h, &sh, prev_p));
#endif
            L += beta * w * le;
        }
        if (depth + 1 >= MAX_DEPTH) break;  // another segment would exceed the depth limit
        float3 wo = -normalize(ray.d);

        // Next-event estimation: one light, chosen uniformly.
        if (s->num_lights > 0 && !bsdf_is_delta(m, &sh)) {
            float pick = path_rand(pixel, index, seed, depth, 0);
            int i = min((int)(pick * s->num_lights), s->num_lights - 1);
            float2 ul = path_rand2(pixel, index, seed, depth, 1, ps);
            LightSample ls = sample_one_light(s, i, sh.p, ul, sh.time);
            if (ls.pdf > 0.0f && max3(ls.li) > 0.0f) {
                float pdf_b;
                float3 f = bsdf_eval(m, &sh, wo, ls.wi, &pdf_b);
                float cos_i = fabs(dot(sh.ns, ls.wi));
                if (max3(f) > 0.0f) {
                    *rays += 1;
                    // Every surface blocks a path tracer's shadow ray: light through glass arrives
                    // by BSDF sampling (refraction), and Whitted's kt-tinted shadows would count it twice.
                    if (unoccluded(s, shadow_ray(&sh, &ls))) {
                        float pdf_l = ls.pdf / (float)s->num_lights;
                        float w = ls.delta ? 1.0f : power_heuristic(pdf_l, pdf_b);
                        L += beta * f * ls.li * (cos_i * w / pdf_l);
                    }
                }
            }
        }

        // Continue the path by sampling the BSDF.
        float3 u = (float3)(path_rand(pixel, index, seed, depth, 3), path_rand2(pixel, index, seed, depth, 4, ps));
        BsdfSample bs = bsdf_sample(m, &sh, wo, u);
        if (!(max3(bs.weight) > 0.0f)) break;
        beta *= bs.weight;
        eta2 *= bs.eta2;
        prev_pdf = bs.pdf;
        prev_delta = bs.delta;
        prev_p = sh.p;
        ray = spawn_ray(&sh, bs.wi);

        if (depth + 1 >= RR_DEPTH) {
            float q = fmin(max3(beta) * eta2, 0.95f);
            if (path_rand(pixel, index, seed, depth, 6) >= q) break;
            beta /= q;
        }
    }
    return L;
}

__kernel void render_path(SCENE_PARAMS, FILM_PARAMS) {
    FILM_PIXEL(pixel);
    SCENE_INIT(s);
    Camera cam = *camera;
    int rays = 0, bad = 0;
    PathSampler ps = {max(sampler, 0), spp_total};
    FOR_EACH_SAMPLE(index) {
        Ray r = film_camera_ray(&cam, pixel, width, index, seed, sampler, spp_total);
        float3 L = path_radiance(&s, r, world[0].xyz, (uint)pixel, index, seed, ps, &rays);
        FILM_ADD(pixel, index, L, &bad);
    }
    report_counters(counters, rays, bad, 0);
}
