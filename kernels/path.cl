// Monte Carlo path tracing (slides 25-26): an iterative bounce loop with next-event estimation
// and BSDF sampling combined by multiple importance sampling (power heuristic) and Russian
// roulette. Semantics follow Mitsuba 3's `path` integrator so both converge to the same image:
// MAX_DEPTH counts path segments including the camera ray (1 = emitters seen directly,
// 2 = direct light), roulette starts once RR_DEPTH segments were traced, with survival
// probability min(max(throughput) * eta^2, 0.95).
//
// Written once over a lane width (kernels/lanes.cl): a work-item runs LANES paths, one per lane,
// lane j on pixel LANES * id + j; every lane walks its pixel's samples in index order, and when
// a lane's path ends it adds the sample to the film and starts the next one, so the lanes stay
// busy until the last samples. LANES = 1 on GPUs (one path per work-item); 8 on AVX2 CPUs and
// 16 on AVX-512 ones (clrender/methods/path.py), where the rays of all lanes go through one
// packet traversal (kernels/packet.cl) and the vector units do the work. The shading between
// two traversals is path_vertex, lane by lane: every material, shape, light, texture and
// camera of the scalar code, and the same operations in the same order at every width, so
// every width renders the same image (tests compare them). Lanes that hit a Lambertian
// triangle (LANE_LAMBERT) shade together in vector form instead (lambert_vertices, the same
// operations lane-wise), rough mirrors and plastics with them (LANE_GLOSSY, glossy_eval_l),
// and sample point, directional and triangle lights and a lat-long environment in vector form
// too (LANE_LIGHTS, lambert_next_event); smooth dielectrics and mirrors have their own vector
// vertex (LANE_SPECULAR, specular_vertices).
// requires: types.cl sampling.cl camera.cl scene.cl bvh.cl optics.cl lights.cl bsdf.cl film.cl lanes.cl packet.cl

#ifndef MAX_DEPTH
#define MAX_DEPTH 8
#endif
#ifndef RR_DEPTH
#define RR_DEPTH 5
#endif

// The lights next-event estimation picks from, uniformly: the scene's, and a lat-long
// environment map (HAS_ENV_SAMPLING: kernels/lights.cl sample_environment), as Mitsuba's path
// integrator picks among its emitters.
#ifdef HAS_ENV_SAMPLING
#define NEE_LIGHTS(s) ((s)->num_lights + 1)
#else
#define NEE_LIGHTS(s) ((s)->num_lights)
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
    return area_light_pdf(s, &l, from, sh->p, sh->ng, sh->time) / (float)NEE_LIGHTS(s);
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


// A path between two vertices: the ray to trace next and what the path carries.
typedef struct {
    Ray ray;
    float3 L, beta;
    float eta2;       // product of squared relative indices crossed (for roulette)
    float prev_pdf;   // solid-angle density of the last BSDF sample
    int prev_delta;   // camera rays and delta bounces see emitters without MIS
    float3 prev_p;
    int depth;        // segments traced before this ray
    int skip;         // hide_emitters: emitters the camera ray passed through
} PathState;

// With a sampled environment, next_event and path_vertex take the environment's light sample
// drawn beforehand (null: draw it there); other scenes compile them without the parameter
// (with it, unused, cornell_caustic took 1.09x the time: the calls changed).
#ifdef HAS_ENV_SAMPLING
#define ENV_SAMPLE_PARAM , const LightSample* env
#define ENV_SAMPLE_PASS(x) , (x)
#else
#define ENV_SAMPLE_PARAM
#define ENV_SAMPLE_PASS(x)
#endif

// A light sample waiting for its shadow ray: the contribution it adds if the segment is clear.
typedef struct {
    Ray ray;
    float3 contribution;
    int pending;
} ShadowTest;

// Next-event estimation at vertex sh of a path carrying beta: one light, chosen uniformly, and
// sampled; *shadow gets the segment to test and what it adds to L when clear (pending).
// `env`, when not null, is what sample_environment draws here for the light sample's random
// numbers, drawn beforehand (the lanes' sample_environment_l); its point is found here.
void next_event(const Scene* s, __global const Material* m, const SurfaceHit* sh, float3 wo, float3 beta, uint pixel,
                uint index, uint seed, int depth, PathSampler ps ENV_SAMPLE_PARAM, ShadowTest* shadow) {
    float pick = path_rand(pixel, index, seed, depth, 0);
    int n = NEE_LIGHTS(s);
    int i = min((int)(pick * n), n - 1);
#ifdef HAS_ENV_SAMPLING
    LightSample ls;
    if (i == s->num_lights && env) {
        ls = *env;
        ls.point = sh->p + ls.wi;
    } else {
        float2 ul = path_rand2(pixel, index, seed, depth, 1, ps);
        ls = i == s->num_lights ? sample_environment(s, sh->p, ul) : sample_one_light(s, i, sh->p, ul, sh->time);
    }
#else
    float2 ul = path_rand2(pixel, index, seed, depth, 1, ps);
    LightSample ls = sample_one_light(s, i, sh->p, ul, sh->time);
#endif
    if (!(ls.pdf > 0.0f && max3(ls.li) > 0.0f)) return;
    float pdf_b;
    float3 f = bsdf_eval(m, sh, wo, ls.wi, &pdf_b);
    float cos_i = fabs(dot(sh->ns, ls.wi));
    if (!(max3(f) > 0.0f)) return;
    // Every surface blocks a path tracer's shadow ray: light through glass arrives by BSDF
    // sampling (refraction), and Whitted's kt-tinted shadows would count it twice.
    float pdf_l = ls.pdf / (float)n;
    float w = ls.delta ? 1.0f : power_heuristic(pdf_l, pdf_b);
    shadow->ray = shadow_ray(sh, &ls);
    shadow->contribution = beta * f * ls.li * (cos_i * w / pdf_l);
    shadow->pending = 1;
}

// One vertex of the path: the closest-hit query of st->ray found h (found) or nothing. Adds
// what the vertex emits (MIS-weighted), prepares next-event estimation (*shadow; env: as for
// next_event) and samples the BSDF for the next ray. Returns false when the path ends (escaped, absorbed, depth limit,
// roulette). The operations and random dimensions are those of the one-loop scalar tracer.
bool path_vertex(const Scene* s, PathState* st, const Hit* h, bool found, float3 background, uint pixel, uint index,
                 uint seed, PathSampler ps ENV_SAMPLE_PARAM, ShadowTest* shadow) {
    shadow->pending = 0;
    int depth = st->depth;
#ifdef HIDE_EMITTERS
    // Mitsuba's hide_emitters: camera rays pass through area emitters and do not see the
    // background; light still arrives from both by every later bounce.
    if (depth == 0 && found && st->skip < 16 && hit_is_emitter(s, h)) {
        SurfaceHit through = surface_at(s, &st->ray, h);
        st->ray = spawn_ray(&through, st->ray.d);
        st->skip += 1;
        return true;
    }
    if (!found && depth == 0) return false;
#endif
    if (!found) {
#ifdef HAS_ENV_SAMPLING  // MIS-weighted against sampling the environment
        float pdf_env;
        float3 le = environment_arrival(s, st->ray.d, &pdf_env);
        float w = st->prev_delta ? 1.0f : power_heuristic(st->prev_pdf, pdf_env / (float)NEE_LIGHTS(s));
        st->L += st->beta * w * le;
#else
        st->L += st->beta * scene_background(s, st->ray.d, background);
#endif
        return false;
    }
    SurfaceHit sh = surface_at(s, &st->ray, h);
    __global const Material* m = &s->materials[sh.material];
    float3 le = emitted(s, &sh);
    if (max3(le) > 0.0f) {
        float w = 1.0f;
#ifdef HAS_AREA_LIGHTS
        if (!st->prev_delta) w = power_heuristic(st->prev_pdf, hit_light_pdf(s, h, &sh, st->prev_p));
#endif
        st->L += st->beta * w * le;
    }
    if (depth + 1 >= MAX_DEPTH) return false;  // another segment would exceed the depth limit
    float3 wo = -normalize(st->ray.d);

    // Next-event estimation: one light, chosen uniformly.
    if (NEE_LIGHTS(s) > 0 && !bsdf_is_delta(m, &sh))
        next_event(s, m, &sh, wo, st->beta, pixel, index, seed, depth, ps ENV_SAMPLE_PASS(env), shadow);

    // Continue the path by sampling the BSDF.
    float3 u = (float3)(path_rand(pixel, index, seed, depth, 3), path_rand2(pixel, index, seed, depth, 4, ps));
    BsdfSample bs = bsdf_sample(m, &sh, wo, u);
    if (!(max3(bs.weight) > 0.0f)) return false;
    st->beta *= bs.weight;
    st->eta2 *= bs.eta2;
    st->prev_pdf = bs.pdf;
    st->prev_delta = bs.delta;
    st->prev_p = sh.p;
    st->ray = spawn_ray(&sh, bs.wi);
    st->depth = depth + 1;

    if (depth + 1 >= RR_DEPTH) {
        float q = fmin(max3(st->beta) * st->eta2, 0.95f);
        if (path_rand(pixel, index, seed, depth, 6) >= q) return false;
        st->beta /= q;
    }
    return true;
}

// The shadow segments of the lanes, and what each adds to L when clear.
typedef struct {
    v3 o, d, contribution;
    floatL tmax;
    intL pending;
} ShadowLanes;

#if defined(LANE_LAMBERT) && defined(HAS_ENV_SAMPLING)
// The environment's light samples of the lanes that pick it for next-event estimation, drawn
// together in vector form (sample_environment_l) for next_event.
typedef struct {
    v3 wi, li;
    floatL pdf;
    intL lanes;  // the lanes that pick the environment
} EnvSamples;

// Lane j's sample, if it picked the environment, in *ls: its address, else null.
inline const LightSample* env_lane_sample(const EnvSamples* e, int j, LightSample* ls) {
    if (!e || !lane_i(e->lanes, j)) return 0;
    ls->wi = v3_lane(e->wi, j);
    ls->li = v3_lane(e->li, j);
    ls->pdf = lane_f(e->pdf, j);
    ls->delta = false;
    ls->infinite = true;
    return ls;
}
#define ENV_SAMPLES_ARG , const EnvSamples* env
#define ENV_ARG(e) , (e)
#define ENV_LANE_DECL(ls) LightSample ls;
#define ENV_LANE(env, j, ls) env_lane_sample(env, j, &ls)
#else
#define ENV_SAMPLES_ARG
#define ENV_ARG(e)
#define ENV_LANE_DECL(ls)
#define ENV_LANE(env, j, ls) 0
#endif

#ifdef LANE_LAMBERT
// The paths of a work-item's lanes as vectors, one lane per path: the vector vertex
// (lambert_vertices) works on them in place, path_vertex on a lane's copy.
typedef struct {
    v3 o, d, L, beta, prev_p;
    floatL time, eta2, prev_pdf;
    intL depth, prev_delta, skip;
    uintL index;  // the sample each lane is on
} PathLanes;

inline uint lane_sample(const PathLanes* P, int j) { return (uint)lane_i(as_intL(P->index), j); }
inline v3 lanes_radiance(const PathLanes* P) { return P->L; }
inline uintL lanes_index(const PathLanes* P) { return P->index; }

inline void lanes_rays(const PathLanes* P, v3* o, v3* d, floatL* time) {
    *o = P->o;
    *d = P->d;
    *time = P->time;
}

inline void add_light(PathLanes* P, intL seen, const ShadowLanes* sl) {
    P->L = v3_select(seen, v3_add(P->L, sl->contribution), P->L);
}

inline PathState lane_state(const PathLanes* P, int j) {
    PathState st;
    st.ray.o = v3_lane(P->o, j);
    st.ray.d = v3_lane(P->d, j);
    st.ray.tmax = INFINITY;
    st.ray.time = lane_f(P->time, j);
    st.L = v3_lane(P->L, j);
    st.beta = v3_lane(P->beta, j);
    st.eta2 = lane_f(P->eta2, j);
    st.prev_pdf = lane_f(P->prev_pdf, j);
    st.prev_delta = lane_i(P->prev_delta, j);
    st.prev_p = v3_lane(P->prev_p, j);
    st.depth = lane_i(P->depth, j);
    st.skip = lane_i(P->skip, j);
    return st;
}

inline void set_lane_state(PathLanes* P, int j, const PathState* st) {
    v3_set_lane(&P->o, j, st->ray.o);
    v3_set_lane(&P->d, j, st->ray.d);
    set_lane_f(&P->time, j, st->ray.time);
    v3_set_lane(&P->L, j, st->L);
    v3_set_lane(&P->beta, j, st->beta);
    set_lane_f(&P->eta2, j, st->eta2);
    set_lane_f(&P->prev_pdf, j, st->prev_pdf);
    ((int*)&P->prev_delta)[j] = st->prev_delta ? -1 : 0;
    v3_set_lane(&P->prev_p, j, st->prev_p);
    ((int*)&P->depth)[j] = st->depth;
    ((int*)&P->skip)[j] = st->skip;
}
#else
// The paths of a work-item's lanes, one PathState per lane, which path_vertex reads and writes in
// place (measured on materials.xml: 1.2x over vector fields read and written lane by lane).
typedef struct {
    PathState st[LANES];
    uint index[LANES];  // the sample each lane is on
} PathLanes;

inline uint lane_sample(const PathLanes* P, int j) { return P->index[j]; }
inline v3 lanes_radiance(const PathLanes* P) {
    v3 L = v3_splat((float3)(0.0f));
    for (int j = 0; j < LANES; ++j) v3_set_lane(&L, j, P->st[j].L);
    return L;
}
inline uintL lanes_index(const PathLanes* P) {
    uintL index;
    for (int j = 0; j < LANES; ++j) ((uint*)&index)[j] = P->index[j];
    return index;
}

// The rays the lanes trace next.
inline void lanes_rays(const PathLanes* P, v3* o, v3* d, floatL* time) {
    for (int j = 0; j < LANES; ++j) {
        v3_set_lane(o, j, P->st[j].ray.o);
        v3_set_lane(d, j, P->st[j].ray.d);
        set_lane_f(time, j, P->st[j].ray.time);
    }
}

// Lane j starts sample `index` with the camera ray r.
inline void start_lane(PathLanes* P, int j, uint index, Ray r) {
    PathState* st = &P->st[j];
    P->index[j] = index;
    st->ray = r;
    st->L = (float3)(0.0f);
    st->beta = (float3)(1.0f);
    st->eta2 = 1.0f;
    st->prev_pdf = 1.0f;
    st->prev_delta = 1;
    st->prev_p = r.o;
    st->depth = 0;
    st->skip = 0;
}

// Clear shadow segments add their contributions.
inline void add_light(PathLanes* P, intL seen, const ShadowLanes* sl) {
    FOR_EACH_LANE(j, seen)
        P->st[j].L += v3_lane(sl->contribution, j);
}
#endif

// Lane j's shadow segment is st's (pending).
inline void set_shadow_lane(ShadowLanes* sl, int j, const ShadowTest* st) {
    v3_set_lane(&sl->o, j, st->ray.o);
    v3_set_lane(&sl->d, j, st->ray.d);
    set_lane_f(&sl->tmax, j, st->ray.tmax);
    v3_set_lane(&sl->contribution, j, st->contribution);
    ((int*)&sl->pending)[j] = -1;
}

// path_vertex for every lane of `lanes`, one after the other; returns those whose path ended.
// Their shadow segments go to sl (pending), other lanes' entries are left as they are.
inline intL general_vertices(const Scene* s, PathLanes* P, ShadowLanes* sl, intL lanes, floatL t, floatL b1,
                             floatL b2, intL kind, intL index, float3 background, intL pixel, uint seed,
                             PathSampler ps ENV_SAMPLES_ARG) {
    intL ending = (intL)(0);
    FOR_EACH_LANE(j, lanes) {
        Hit h = {lane_f(t, j), lane_f(b1, j), lane_f(b2, j), lane_i(kind, j), lane_i(index, j)};
        ShadowTest sh;
        ENV_LANE_DECL(env_j)
#ifdef LANE_LAMBERT
        PathState st = lane_state(P, j);
        PathState* state = &st;
#else
        PathState* state = &P->st[j];
#endif
        bool goes_on = path_vertex(s, state, &h, h.kind != PRIM_NONE, background, (uint)lane_i(pixel, j),
                                   lane_sample(P, j), seed, ps ENV_SAMPLE_PASS(ENV_LANE(env, j, env_j)), &sh);
#ifdef LANE_LAMBERT
        set_lane_state(P, j, &st);
#endif
        if (!goes_on) ((int*)&ending)[j] = -1;
        if (sh.pending) set_shadow_lane(sl, j, &sh);
    }
    return ending;
}

// path_rand for every lane, each at its own depth.
inline floatL path_rand_l(uintL pixel, uintL index, uint seed, intL depth, int k) {
    return rand_unit_l(pixel, index, as_uintL(DIM_FIRST_BOUNCE + depth * DIMS_PER_BOUNCE + k), seed);
}

// sampling.cl's sample_2d in lanes (each lane at its own dimension): the independent and Sobol
// samplers as vectors, the stratified one lane by lane.
inline void sample_2d_l(uintL pixel, uintL index, uintL dim, uint seed, PathSampler ps, floatL* x, floatL* y) {
    if (ps.sampler == SAMPLER_INDEPENDENT) {
        *x = rand_unit_l(pixel, index, dim, seed);
        *y = rand_unit_l(pixel, index, dim + 1u, seed);
        return;
    }
    if (ps.sampler == SAMPLER_SOBOL) {
        sobol_2d_l(pixel, index, dim, seed, x, y);
        return;
    }
    for (int j = 0; j < LANES; ++j) {
        float2 u = sample_2d(((uint*)&pixel)[j], ((uint*)&index)[j], ((uint*)&dim)[j], seed, ps.sampler, ps.spp_total);
        set_lane_f(x, j, u.x);
        set_lane_f(y, j, u.y);
    }
}

// path_rand2 for every lane, each at its own depth.
inline void path_rand2_l(uintL pixel, uintL index, uint seed, intL depth, int k, PathSampler ps, floatL* x,
                          floatL* y) {
    sample_2d_l(pixel, index, as_uintL(DIM_FIRST_BOUNCE + depth * DIMS_PER_BOUNCE + k), seed, ps, x, y);
}

// film_camera_ray for a perspective pinhole that does not move (PINHOLE_CAMERA, STATIC_CAMERA,
// no ORTHOGRAPHIC_CAMERA: the camera ray is the pixel sample's direction), in lanes:
// camera_ray's operations in its order.
inline void pinhole_rays_l(const Camera* cam, intL pixel, int width, uintL index, uint seed, int sampler,
                            uint spp_total, v3* o, v3* d) {
    floatL jx = (floatL)(0.5f), jy = (floatL)(0.5f);
    PathSampler ps = {sampler, spp_total};
    if (sampler >= 0) sample_2d_l(as_uintL(pixel), index, (uintL)(DIM_PIXEL), seed, ps, &jx, &jy);
    floatL px = TO_FLOATL(pixel % width) + jx, py = TO_FLOATL(pixel / width) + jy;
    v3 du = v3_splat(cam->du.xyz), dv = v3_splat(cam->dv.xyz);
    v3 dir = v3_add(v3_add(v3_splat(cam->corner.xyz), v3_scale(du, px)), v3_scale(dv, py));
    *o = v3_splat(cam->eye.xyz);
    *d = v3_normalize(dir);
}


#ifdef LANE_LAMBERT
inline floatL power_heuristic_l(floatL a, floatL b) {
    floatL a2 = a * a;
    return a2 > 0.0f ? a2 / (a2 + b * b) : (floatL)(0.0f);
}

// lights.cl's cdf_search_between in every lane: the first entry >= u of cdf[first + lo ..
// first + hi], each lane in its own range.
inline intL cdf_search_between_l(__global const float* cdf, intL first, intL lo, intL hi, floatL u) {
    for (intL open = lo < hi; ANY_L(open); open = lo < hi) {
        intL mid = (lo + hi) >> 1;
        intL below = gather_f(cdf, first + mid) < u;
        lo = (open & below) ? mid + 1 : lo;
        hi = (open & !below) ? mid : hi;
    }
    return lo;
}

// lights.cl's cdf_search in every lane, each in its light's cdf cdf[first .. first + count).
inline intL cdf_search_l(__global const float* cdf, intL first, intL count, floatL u) {
    return cdf_search_between_l(cdf, first, (intL)(0), count - 1, u);
}

// builtins.cl's int min(a, b), and clamp(k, 0, hi) (max, then min), per lane.
inline intL min_i_l(intL a, int b) { return b < a ? (intL)(b) : a; }
inline intL clamp_i_l(intL k, int hi) { return min_i_l(k < 0 ? (intL)(0) : k, hi); }

// builtins.cl's clamp(x, 0, 0x1.fffffep-1f) (max, then min), per lane.
inline floatL clamp_below_one_l(floatL x) {
    x = x < 0.0f ? (floatL)(0.0f) : x;
    return 0x1.fffffep-1f < x ? (floatL)(0x1.fffffep-1f) : x;
}

// next_event's light pick, min((int)(pick * n), n - 1) of the NEE_LIGHTS(s) lights, per lane.
inline intL nee_light_l(const Scene* s, floatL pick) {
    int n = NEE_LIGHTS(s);
    return min_i_l(TO_INTL(pick * (float)n), n - 1);
}

#ifdef HAS_ENV_SAMPLING
// The lat-long environment in lanes: lights.cl's environment_arrival and sample_environment,
// each lane performing their operations in their order (envmap.cl's environment_frame,
// latlong_st and latlong_radiance with texture.cl's image_nearest or image_bilinear,
// repeating; lights.cl's latlong_pdf, cdf_search_guided, latlong_direction and
// latlong_cell_pdf), so every lane gives the scalar functions' bits. Their gathers issue every
// lane's texel and table reads together, where lane after lane the cache misses came one after
// another.
inline v3 texels_l(__global const float4* texels, int4 img, intL c, intL r) {
    return gather_v3(texels, img.y + r * img.z + c);
}
inline intL wrap_repeat_near_l(intL i, int n) {  // texture.cl's wrap_index_near, WRAP_REPEAT
    return clamp_i_l(i < 0 ? i + n : (i >= n ? i - n : i), n - 1);
}

// latlong_radiance at (st_x, st_y).
inline v3 latlong_radiance_l(const Scene* s, floatL st_x, floatL st_y) {
    __global const Environment* env = s->maps.env;
    int4 img = env->face[0];
    if (env->info.z) st_y = (st_y * ((float)img.w - 1.0f) + 0.5f) / (float)img.w;
    v3 c;
    if (env->info.y == FILTER_NEAREST) {
        floatL u = st_x - floor(st_x), v = st_y - floor(st_y);
        c = texels_l(s->maps.texels, img, min_i_l(TO_INTL(u * (float)img.z), img.z - 1),
                     min_i_l(TO_INTL(v * (float)img.w), img.w - 1));
    } else {
        floatL x = (st_x - floor(st_x)) * (float)img.z - 0.5f;
        floatL y = (st_y - floor(st_y)) * (float)img.w - 0.5f;
        floatL x0 = floor(x), y0 = floor(y);
        floatL fx = x - x0, fy = y - y0;
        intL c0 = TO_INTL(x0), r0 = TO_INTL(y0);
        intL ca = wrap_repeat_near_l(c0, img.z), cb = wrap_repeat_near_l(c0 + 1, img.z);
        intL ra = wrap_repeat_near_l(r0, img.w), rb = wrap_repeat_near_l(r0 + 1, img.w);
        __global const float4* tex = s->maps.texels;
        v3 bottom = v3_add(v3_scale(texels_l(tex, img, ca, ra), 1.0f - fx), v3_scale(texels_l(tex, img, cb, ra), fx));
        v3 top = v3_add(v3_scale(texels_l(tex, img, ca, rb), 1.0f - fx), v3_scale(texels_l(tex, img, cb, rb), fx));
        c = v3_add(v3_scale(bottom, 1.0f - fy), v3_scale(top, fy));
    }
    return v3_mul(c, v3_splat(env->scale.xyz));
}

// latlong_cell_pdf.
inline floatL latlong_cell_pdf_l(floatL p_cell, int rows, int cols, floatL sin_theta) {
    return sin_theta > 0.0f ? p_cell * (float)(rows * cols) / (2.0f * M_PI_F * M_PI_F * sin_theta) : (floatL)(0.0f);
}

// environment_arrival for the lanes of `lanes` (the others measure +z): the radiance arriving
// along -d and (*pdf) the density with which sample_environment draws d.
inline v3 environment_arrival_l(const Scene* s, v3 d, intL lanes, floatL* pdf) {
    __global const Environment* env = s->maps.env;
    d = v3_select(lanes, d, v3_make((floatL)(0.0f), (floatL)(0.0f), (floatL)(1.0f)));
    v3 m = v3_normalize(v3_make(v3_dot(v3_splat(env->rot[0].xyz), d), v3_dot(v3_splat(env->rot[1].xyz), d),
                                v3_dot(v3_splat(env->rot[2].xyz), d)));
    // latlong_st
    floatL cy = m.y < -1.0f ? (floatL)(-1.0f) : m.y;
    cy = 1.0f < cy ? (floatL)(1.0f) : cy;
    floatL st_x = 0.5f - 0.5f * atan2pi_poly_l(m.x, m.z), st_y = 1.0f - acospi_poly_l(cy);
    // latlong_pdf
    __global const float* cdf = s->maps.env_cdf;
    int rows = as_int(cdf[0]), cols = as_int(cdf[1]);
    intL i = TO_INTL(st_x * (float)cols), k = TO_INTL(st_y * (float)rows);
    i = clamp_i_l(i, cols - 1);
    k = clamp_i_l(k, rows - 1);
    intL first = 2 + rows + k * cols;
    floatL p_row = gather_f(cdf, 2 + k) - (k > 0 ? gather_f(cdf, 1 + k) : (floatL)(0.0f));
    floatL p_col = gather_f(cdf, first + i) - (i > 0 ? gather_f(cdf, first + i - 1) : (floatL)(0.0f));
    *pdf = latlong_cell_pdf_l(p_row * p_col, rows, cols, sqrt_l(m.x * m.x + m.z * m.z));
    return latlong_radiance_l(s, st_x, st_y);
}

// cdf_search_guided in every lane: count entries from cdf[first], the guide from `guide`.
inline intL cdf_search_guided_l(__global const float* cdf, intL first, int count, __global const int* guide,
                                intL guide_first, floatL u) {
    intL k = guide_first + min_i_l(TO_INTL(u * (float)count), count - 1);
    return cdf_search_between_l(cdf, first, gather_i(guide, k), gather_i(guide, k + 1), u);
}

// sample_environment at (ux, uy) for the lanes of `lanes` (without the point, which needs the
// vertex: next_event adds it).
inline EnvSamples sample_environment_l(const Scene* s, floatL ux, floatL uy, intL lanes) {
    EnvSamples e;
    e.lanes = lanes;
    __global const float* cdf = s->maps.env_cdf;
    int rows = as_int(cdf[0]), cols = as_int(cdf[1]);
    __global const int* guides = (__global const int*)(cdf + 2 + rows + rows * cols);
    intL j = cdf_search_guided_l(cdf, (intL)(2), rows, guides, (intL)(0), ux);
    floatL r0 = j > 0 ? gather_f(cdf, 1 + j) : (floatL)(0.0f), r1 = gather_f(cdf, 2 + j);
    floatL fy = clamp_below_one_l((ux - r0) / fmax_l(r1 - r0, (floatL)(FLT_MIN)));
    intL first = 2 + rows + j * cols;
    intL i = cdf_search_guided_l(cdf, first, cols, guides, (rows + 1) + j * (cols + 1), uy);
    floatL c0 = i > 0 ? gather_f(cdf, first + i - 1) : (floatL)(0.0f), c1 = gather_f(cdf, first + i);
    floatL fx = clamp_below_one_l((uy - c0) / fmax_l(c1 - c0, (floatL)(FLT_MIN)));
    floatL st_x = (TO_FLOATL(i) + fx) / (float)cols, st_y = (TO_FLOATL(j) + fy) / (float)rows;
    // latlong_direction
    floatL cos_theta, cos_phi;
    floatL sin_theta = sin_cos_small_l(M_PI_F * (1.0f - st_y), &cos_theta);
    floatL sin_phi = sin_cos_small_l(M_PI_F * (1.0f - 2.0f * st_x), &cos_phi);
    v3 m = v3_make(sin_theta * sin_phi, cos_theta, sin_theta * cos_phi);
    __global const Environment* env = s->maps.env;  // back to the world: rot is a rotation
    e.wi = v3_normalize(v3_add(v3_add(v3_scale(v3_splat(env->rot[0].xyz), m.x), v3_scale(v3_splat(env->rot[1].xyz), m.y)),
                               v3_scale(v3_splat(env->rot[2].xyz), m.z)));
    e.li = latlong_radiance_l(s, st_x, st_y);
    e.pdf = latlong_cell_pdf_l((r1 - r0) * (c1 - c0), rows, cols, sin_theta);
    return e;
}

// next_event's light pick for the lanes of `lanes` and, for those that pick the environment,
// its sample at the light sample's random numbers.
inline EnvSamples env_samples_l(const Scene* s, intL lanes, uintL upix, uintL sample, uint seed, intL depth,
                                PathSampler ps) {
    intL env = lanes & (nee_light_l(s, path_rand_l(upix, sample, seed, depth, 0)) == s->num_lights);
    if (!ANY_L(env)) {
        EnvSamples none;
        none.lanes = env;
        return none;
    }
    floatL ux, uy;
    path_rand2_l(upix, sample, seed, depth, 1, ps, &ux, &uy);
    return sample_environment_l(s, ux, uy, env);
}
#endif

// Per-lane gathers from the scene (lanes of dead paths read triangle 0).
typedef struct {
    v3 p0, p1, p2;
} Corners;

#ifdef HAS_TRIANGLES
inline Corners gather_corners(const Scene* s, intL tri) {
    Corners c = {gather_v3(s->tri_pos, 3 * tri), gather_v3(s->tri_pos + 1, 3 * tri), gather_v3(s->tri_pos + 2, 3 * tri)};
    return c;
}
#endif

#if defined(LANE_GLOSSY) && defined(HAS_PLASTIC)
DEFINE_FRESNEL_DIFFUSE_REFLECTANCE(fresnel_diffuse_reflectance_l, floatL)  // (bsdf.cl's, lane-wide)
#endif

// What the lanes need of a Lambertian material: kd, emission, and whether it is two-sided;
// with LANE_GLOSSY, of a rough mirror or a plastic (MAT_GLOSSY) too: which lanes have one, which
// of them are plastics, rough (alpha > 0), use Beckmann's distribution or a conductor's Fresnel
// term (eta + i k), the roughness, kr, and a plastic's index, `nonlinear`, internal reflectance
// and (rough) transmittance table; and, once the vertex knows wo, a plastic's coat towards it
// (plastic_coat_l: the light and BSDF samples share it).
typedef struct {
    v3 kd, emission;
    intL two_sided;
#ifdef LANE_GLOSSY
    intL glossy, plastic, rough, beckmann, conductor, nonlinear, table;
    floatL alpha, ior, fdr;
    v3 kr, eta, k;
    v3 coat_tint, coat_diffuse;  // plastic_at's tint and diffuse factor
    floatL coat_t_o, coat_ps;    // T(cos_o), and the coat lobe's selection probability
#endif
} LambertLanes;

#define MATERIAL_ROWS 8  // float4 rows of a Material (kernels/types.cl)
#define LIGHT_ROWS 3     // float4 rows of a Light

// The MAT_* flags of each lane's material: params.y (row 5, lane 1), int bits.
inline intL material_flags_l(const Scene* s, intL mat) {
    return gather_i((__global const int*)s->materials, 4 * MATERIAL_ROWS * mat + 4 * 5 + 1);
}

inline intL two_sided_l(const Scene* s, intL mat) { return (material_flags_l(s, mat) & MAT_TWO_SIDED) != 0; }

inline LambertLanes gather_materials(const Scene* s, intL mat) {
    __global const float4* rows = (__global const float4*)s->materials;
    intL flags = material_flags_l(s, mat);
    LambertLanes m = {gather_v3(rows + 0, MATERIAL_ROWS * mat), gather_v3(rows + 4, MATERIAL_ROWS * mat),
                      (flags & MAT_TWO_SIDED) != 0};
#ifdef HAS_TEXTURES
    // texture_surface's bounds on an untextured material's kd and emission.
    floatL zero = (floatL)(0.0f);
    m.kd = v3_clamp_unit(m.kd);
    m.emission = v3_make(fmax_l(m.emission.x, zero), fmax_l(m.emission.y, zero), fmax_l(m.emission.z, zero));
#endif
#ifdef LANE_GLOSSY
    m.glossy = (flags & MAT_GLOSSY) != 0;
    m.plastic = m.rough = m.beckmann = m.conductor = m.nonlinear = m.table = (intL)(0);
    m.alpha = m.ior = m.fdr = (floatL)(0.0f);
    m.kr = m.eta = m.k = m.coat_tint = m.coat_diffuse = v3_splat((float3)(0.0f));
    m.coat_t_o = m.coat_ps = (floatL)(0.0f);
    if (ANY_L(m.glossy)) {
        intL row = MATERIAL_ROWS * mat;
        __global const float* f = (__global const float*)s->materials;
        m.alpha = gather_f(f, 4 * row + 4 * 5);  // params.x (row 5)
        m.rough = m.glossy & (m.alpha > 0.0f);
        m.kr = gather_v3(rows + 2, row);
#ifdef HAS_TEXTURES
        m.kr = v3_clamp_unit(m.kr);  // texture_surface's bounds on an untextured kr
#endif
#ifdef HAS_BECKMANN
        m.beckmann = m.glossy & ((flags & MAT_BECKMANN) != 0);
#endif
#ifdef HAS_PLASTIC
        m.plastic = m.glossy & ((flags & MAT_PLASTIC) != 0);
        if (ANY_L(m.plastic)) {
            m.nonlinear = (flags & MAT_NONLINEAR) != 0;
            m.ior = gather_f(f, 4 * row + 4 + 3);  // ks_ior.w (row 1)
            // plastic_at's Fdr: params.w for a rough coat, the closed form for a smooth one.
            m.fdr = m.rough ? gather_f(f, 4 * row + 4 * 5 + 3) : fresnel_diffuse_reflectance_l(1.0f / m.ior);
            // params.z: the table's offset in materials from this one (int bits), as a float index.
            intL offset = gather_i((__global const int*)s->materials, 4 * row + 4 * 5 + 2);
            m.table = (m.plastic & m.rough) ? 4 * MATERIAL_ROWS * (mat + offset) : (intL)(0);
        }
#endif
#ifdef HAS_CONDUCTORS
        m.conductor = m.glossy & ((flags & MAT_CONDUCTOR) != 0);
        if (ANY_L(m.conductor)) {
            m.eta = gather_v3(rows + 6, row);
            m.k = gather_v3(rows + 7, row);
        }
#endif
    }
#endif
    return m;
}

// surface_point + orient_normals for triangle hits: point, error bound, normal facing the ray.
inline void lanes_surface(Corners c, floatL b1, floatL b2, v3 d, v3* p, v3* perr, v3* ng, intL* front) {
    floatL b0 = 1.0f - b1 - b2;
    v3 w0 = v3_scale(c.p0, b0), w1 = v3_scale(c.p1, b1), w2 = v3_scale(c.p2, b2);
    *p = v3_add(v3_add(w0, w1), w2);
    v3 a = v3_make(abs_l(w0.x) + abs_l(w1.x) + abs_l(w2.x), abs_l(w0.y) + abs_l(w1.y) + abs_l(w2.y),
                   abs_l(w0.z) + abs_l(w1.z) + abs_l(w2.z));
    floatL e = gamma_n(7) * max3_l(a);
    *perr = v3_make(e, e, e);
    *ng = v3_normalize(v3_cross(v3_sub(c.p1, c.p0), v3_sub(c.p2, c.p0)));
    *front = v3_dot(d, *ng) < 0.0f;
    *ng = v3_select(*front, *ng, v3_neg(*ng));
}

#ifdef HAS_VERTEX_NORMALS
// surface_at's interpolated shading normal (normalised, on the wound side of the triangle;
// the geometric normal where it vanishes), then orient_normals' turn towards the ray: ng is
// the normal lanes_surface turned, front its side.
inline v3 lanes_shading_normal(const Scene* s, intL tri, floatL b1, floatL b2, v3 ng, intL front) {
    // Triangles without normals (a mesh that has none beside one that has) take the geometric
    // normal: their flag first, and the corners only where some lane has them (Mitsuba's
    // shapes.xml, whose disk has none and its cylinder radial ones: 1.05x the time without).
    __global const float* rows = (__global const float*)s->tri_nrm;
    intL k = 12 * tri;
    intL has = gather_f(rows, k + 3) != 0.0f;
    if (!ANY_L(has)) return ng;
    floatL b0 = 1.0f - b1 - b2;
    v3 n0 = v3_make(gather_f(rows, k), gather_f(rows, k + 1), gather_f(rows, k + 2));
    v3 n1 = v3_make(gather_f(rows, k + 4), gather_f(rows, k + 5), gather_f(rows, k + 6));
    v3 n2 = v3_make(gather_f(rows, k + 8), gather_f(rows, k + 9), gather_f(rows, k + 10));
    v3 n = v3_add(v3_add(v3_scale(n0, b0), v3_scale(n1, b1)), v3_scale(n2, b2));
    // Those lanes, and normals that cancel, have length 0, so the geometric normal: measured
    // with ng in their place, so that v3_length keeps its vector path (a zero vector takes its
    // lane-by-lane one: 8 % of shapes.xml's time).
    intL none = !has | ((n.x == 0.0f) & (n.y == 0.0f) & (n.z == 0.0f));
    floatL len = v3_length(v3_select(none, ng, n));
    len = none ? (floatL)(0.0f) : len;
    v3 wound = v3_select(front, ng, v3_neg(ng));
    n = v3_make(n.x / len, n.y / len, n.z / len);
    n = v3_select(v3_dot(n, wound) < 0.0f, v3_neg(n), n);
    v3 ns = v3_select(len > 0.0f, n, wound);
    ns = v3_select(front, ns, v3_neg(ns));
    return v3_select(v3_dot(ns, ng) < 0.0f, ng, ns);  // an interpolated normal facing away
}
#endif

// surface_at for the lanes of `on`, each hit a triangle or a sphere (kind, index; distance t
// along o + t d, barycentrics b1, b2): point, error bound, geometric normal ng and shading
// normal n facing the ray (a sphere's shading normal is its geometric one), the side `front`
// and, where mat is not 0, the material.
#ifdef HAS_TRIANGLES
// Triangle lanes (other lanes read triangle 0).
inline __attribute__((always_inline)) void lanes_triangle_surface(const Scene* s, intL tri, floatL b1, floatL b2,
                                                                 v3 d, v3* p, v3* perr, v3* ng, v3* n, intL* front) {
    lanes_surface(gather_corners(s, tri), b1, b2, d, p, perr, ng, front);
#ifdef HAS_VERTEX_NORMALS
    *n = lanes_shading_normal(s, tri, b1, b2, *ng, *front);
#else
    *n = *ng;  // flat triangles: the shading normal is the geometric one
#endif
}
#endif

#ifdef HAS_PLANES
// surface_point + orient_normals for the lanes' plane hits (plane `plane` at distance t along
// o + t d): the point projected onto the plane, its error bound and the plane's normal facing
// the ray, on the side `front`.
inline void lanes_plane_surface(const Scene* s, intL plane, v3 o, v3 d, floatL t, v3* p, v3* perr, v3* ng,
                                intL* front) {
    v3 pn = gather_v3(s->planes, 2 * plane);
    floatL w = gather_f((__global const float*)s->planes, 8 * plane + 3);
    v3 x = v3_add(o, v3_scale(d, t));
    *p = v3_sub(x, v3_scale(pn, v3_dot(pn, x) - w));
    floatL e = (floatL)(gamma_n(6)) * (max3_l(v3_make(abs_l(p->x), abs_l(p->y), abs_l(p->z))) + abs_l(w));
    *perr = v3_make(e, e, e);  // isotropic: surface_point's
    *front = v3_dot(d, pn) < 0.0f;
    *ng = v3_select(*front, pn, v3_neg(pn));
}
#endif

// The kinds of primitive a vector vertex is compiled for beside triangles: PRIMS_SPHERES,
// PRIMS_PLANES (bits of lanes_surface_at's `prims`).
#define PRIMS_SPHERES 1
#define PRIMS_PLANES 2
#ifdef HAS_SPHERES
#define SCENE_SPHERES PRIMS_SPHERES
#else
#define SCENE_SPHERES 0
#endif
#if defined(LANE_LAMBERT_SPHERES) && defined(LANE_LAMBERT_PLANES)
#define LAMBERT_PRIMS (PRIMS_SPHERES | PRIMS_PLANES)
#elif defined(LANE_LAMBERT_SPHERES)
#define LAMBERT_PRIMS PRIMS_SPHERES
#elif defined(LANE_LAMBERT_PLANES)
#define LAMBERT_PRIMS PRIMS_PLANES
#else
#define LAMBERT_PRIMS 0
#endif
// The lanes of `on` take one kind's surface (point, error bound, normals, side) and, where mat
// is not 0, their primitive's (`prim`) material from that kind's `materials`.
inline __attribute__((always_inline)) void take_surface(intL on, v3 sp, v3 se, v3 sg, v3 sn, intL sf,
                                                       __global const int* materials, intL prim, v3* p,
                                                       v3* perr, v3* ng, v3* n, intL* front, intL* mat) {
    *p = v3_select(on, sp, *p);
    *perr = v3_select(on, se, *perr);
    *ng = v3_select(on, sg, *ng);
    *n = v3_select(on, sn, *n);
    *front = on ? sf : *front;
    if (mat) *mat = on ? gather_i(materials, prim) : *mat;
}

// Without `prims` every hit is a triangle's. (Always inlined: its results through memory,
// the Cornell box took 1.05x the time.)
inline __attribute__((always_inline)) void lanes_surface_at(const Scene* s, intL on, intL kind, intL index, v3 o,
                                                           v3 d, floatL t, floatL b1, floatL b2, v3* p, v3* perr,
                                                           v3* ng, v3* n, intL* front, intL* mat, const int prims) {
#ifdef HAS_TRIANGLES
    if (!prims) {  // no selects (they cost the Cornell box 1.05x its time)
        intL tri = on ? index : (intL)(0);
        lanes_triangle_surface(s, tri, b1, b2, d, p, perr, ng, n, front);
        if (mat) *mat = gather_i(s->tri_mat, tri);
        return;
    }
#endif
    *p = *perr = *ng = *n = v3_splat((float3)(0.0f));
    *front = (intL)(0);
    if (mat) *mat = (intL)(0);
#ifdef HAS_TRIANGLES
    intL on_tri = on & (kind == PRIM_TRIANGLE);
    if (ANY_L(on_tri)) {
        intL tri = on_tri ? index : (intL)(0);
        v3 tp, te, tn, ts;
        intL tf;
        lanes_triangle_surface(s, tri, b1, b2, d, &tp, &te, &tn, &ts, &tf);
        take_surface(on_tri, tp, te, tn, ts, tf, s->tri_mat, tri, p, perr, ng, n, front, mat);
    }
#endif
#ifdef HAS_SPHERES
    intL on_sphere = on & (kind == PRIM_SPHERE);
    if ((prims & PRIMS_SPHERES) && ANY_L(on_sphere)) {
        intL sphere = on_sphere ? index : (intL)(0);
        v3 sp, se, sn;
        intL sf;
        lanes_sphere_surface(s, on_sphere, sphere, o, d, t, &sp, &se, &sn, &sf);
        take_surface(on_sphere, sp, se, sn, sn, sf, s->sphere_mat, sphere, p, perr, ng, n, front, mat);
    }
#endif
#ifdef HAS_PLANES
    intL on_plane = on & (kind == PRIM_PLANE);
    if ((prims & PRIMS_PLANES) && ANY_L(on_plane)) {
        intL plane = on_plane ? index : (intL)(0);
        v3 pp, pe, pn;
        intL pf;
        lanes_plane_surface(s, plane, o, d, t, &pp, &pe, &pn, &pf);
        take_surface(on_plane, pp, pe, pn, pn, pf, s->plane_mat, plane, p, perr, ng, n, front, mat);
    }
#endif
}

// The lanes of `busy` whose hit lambert_vertices shades, a primitive whose material is
// MAT_LAMBERT: a triangle; with LANE_LAMBERT_SPHERES (clrender/methods/path.py lambert_spheres)
// a sphere that is no area light (an emitting sphere is always a light, device_scene.py
// _lights: its hits are path_vertex's); with LANE_LAMBERT_PLANES (lambert_planes) a plane.
inline intL lambert_hits(const Scene* s, intL busy, intL kind, intL index) {
    intL on = (intL)(0), mat = (intL)(0);
#ifdef HAS_TRIANGLES
    intL on_tri = busy & (kind == PRIM_TRIANGLE);
    on = on_tri;
    mat = gather_i(s->tri_mat, on_tri ? index : (intL)(0));
#endif
#ifdef LANE_LAMBERT_SPHERES
    intL on_sphere = busy & (kind == PRIM_SPHERE);
    if (ANY_L(on_sphere)) {  // (most iterations of a scene of triangles and spheres hit none)
        intL sphere = on_sphere ? index : (intL)(0);
#ifdef HAS_AREA_LIGHTS
        on_sphere = on_sphere & (gather_i(s->sphere_light, sphere) < 0);
#endif
        on = on | on_sphere;
        mat = on_sphere ? gather_i(s->sphere_mat, sphere) : mat;
    }
#endif
#ifdef LANE_LAMBERT_PLANES
    intL on_plane = busy & (kind == PRIM_PLANE);
    if (ANY_L(on_plane)) {
        on = on | on_plane;
        mat = on_plane ? gather_i(s->plane_mat, on_plane ? index : (intL)(0)) : mat;
    }
#endif
#ifdef LANE_GLOSSY
    return on & ((material_flags_l(s, mat) & (MAT_LAMBERT | MAT_GLOSSY)) != 0);
#else
    return on & ((material_flags_l(s, mat) & MAT_LAMBERT) != 0);
#endif
}

// area_light_pdf for triangle lights of total area `area`.
inline floatL area_light_pdf_l(v3 p, v3 x, v3 nl, floatL area) {
    v3 to = v3_sub(x, p);
    floatL d2 = v3_dot(to, to);
    floatL cos_l = abs_l(v3_dot(nl, to)) / sqrt_l(d2);
    return cos_l > 0.0f ? d2 / (cos_l * area) : (floatL)(0.0f);
}

// The Lambertian bsdf_eval: f = kd / pi above both the shading normal n and the geometric one
// ng, on an active side, density cos / pi (surface_eval's diffuse lobe, chosen with probability 1).
inline v3 lambert_eval_l(LambertLanes m, intL active, v3 n, v3 ng, v3 wo, v3 wi, floatL* pdf) {
    floatL co = v3_dot(n, wo), ci = v3_dot(n, wi);
    intL on = active & (co > 0.0f) & (max3_l(m.kd) > 0.0f) & (ci > 0.0f) & (v3_dot(ng, wi) > 0.0f);
    *pdf = on ? fmax_l(ci, (floatL)(0.0f)) * SAMPLING_INV_PI : (floatL)(0.0f);
    v3 f = v3_scale(m.kd, (floatL)(1.0f / M_PI_F));
    return v3_select(on, f, v3_splat((float3)(0.0f)));
}

#ifdef LANE_GLOSSY
// mf_D and mf_G1 (of wo and of wi) for each lane's distribution, GGX or Beckmann, at normal n and
// microfacet normal h; each distribution only where some lane of `on` has it.
inline void microfacet_terms_l(const LambertLanes* m, intL on, v3 n, v3 h, v3 wo, v3 wi, floatL* d, floatL* g_o,
                               floatL* g_i) {
    v3 xh = v3_cross(n, h), xo = v3_cross(n, wo), xi = v3_cross(n, wi);
    floatL nh = v3_dot(n, h), hh = v3_dot(xh, xh), on_ = v3_dot(wo, n), oh = v3_dot(wo, h);
    floatL oo = v3_dot(xo, xo), in_ = v3_dot(wi, n), ih = v3_dot(wi, h), ii = v3_dot(xi, xi);
    *d = *g_o = *g_i = (floatL)(0.0f);
    if (ANY_L(on & !m->beckmann)) {
        *d = ggx_D_of_l(nh, hh, m->alpha);
        *g_o = ggx_G1_of_l(on_, oh, oo, m->alpha);
        *g_i = ggx_G1_of_l(in_, ih, ii, m->alpha);
    }
#ifdef HAS_BECKMANN
    if (ANY_L(on & m->beckmann)) {
        *d = m->beckmann ? beckmann_D_of_l(nh, hh, m->alpha) : *d;
        *g_o = m->beckmann ? beckmann_G1_of_l(on_, oh, oo, m->alpha) : *g_o;
        *g_i = m->beckmann ? beckmann_G1_of_l(in_, ih, ii, m->alpha) : *g_i;
    }
#endif
}

#ifdef HAS_PLASTIC
// bsdf.cl's plastic_transmittance at cosine c: 1 - F(c) through a smooth coat, the table of a
// rough one, linearly interpolated (each where a lane of `on` has it).
inline floatL plastic_transmittance_l(const Scene* s, const LambertLanes* m, intL on, floatL c) {
    floatL smooth = (floatL)(0.0f), rough = smooth;
    if (ANY_L(on & !m->rough)) smooth = 1.0f - fresnel_dielectric_l(c, m->ior);
    if (ANY_L(on & m->rough)) {
        __global const float* f = (__global const float*)s->materials;
        floatL x = clamp01_l(c) * (float)(PLASTIC_TABLE_SIZE - 1);
        intL i = min_i_l(TO_INTL(x), PLASTIC_TABLE_SIZE - 2);
        floatL t = x - TO_FLOATL(i);
        rough = (1.0f - t) * gather_f(f, m->table + i) + t * gather_f(f, m->table + i + 1);
    }
    return m->rough ? rough : smooth;
}

// The coat of the plastics of `lanes` at cosine co towards the viewer: plastic_at's tint,
// diffuse factor and specular weight w, T(co), and plastic_specular_probability there.
inline void plastic_coat_l(const Scene* s, LambertLanes* m, intL lanes, floatL co) {
    if (!ANY_L(lanes)) return;
    floatL eta = m->ior;
    floatL r = (eta - 1.0f) / (eta + 1.0f);
    v3 tint = v3_make(m->kr.x / (r * r), m->kr.y / (r * r), m->kr.z / (r * r));
    v3 kd = m->kd;
    floatL one_minus = 1.0f - m->fdr;
    v3 inner = v3_make(m->nonlinear ? 1.0f - kd.x * m->fdr : one_minus, m->nonlinear ? 1.0f - kd.y * m->fdr : one_minus,
                       m->nonlinear ? 1.0f - kd.z * m->fdr : one_minus);
    floatL c = 1.0f / (M_PI_F * eta * eta);
    m->coat_diffuse = v3_make(kd.x / inner.x * c, kd.y / inner.y * c, kd.z / inner.z * c);
    floatL s_mean = (tint.x + tint.y + tint.z) / 3.0f, d_mean = (kd.x + kd.y + kd.z) / 3.0f;
    floatL w = s_mean + d_mean > 0.0f ? s_mean / (s_mean + d_mean) : (floatL)(0.0f);
    floatL t_o = plastic_transmittance_l(s, m, lanes, co);
    floatL ps = (1.0f - t_o) * w, pd = t_o * (1.0f - w);
    m->coat_tint = tint;
    m->coat_t_o = t_o;
    m->coat_ps = ps + pd > 0.0f ? ps / (ps + pd) : (floatL)(0.0f);
}
#endif

// surface_eval for the lanes of `on`, each a MAT_GLOSSY material (untextured), its operations in
// their order, above both normals. A rough mirror (one isotropic microfacet lobe, GGX or
// Beckmann): f = kr F(wo.h) D G1(wo) G1(wi) / (4 cos_o cos_i) (F the conductor's Fresnel term,
// else 1), density D(h) (n.h) / (4 |wo.h|), h the half vector. A plastic (plastic_eval): the
// base through the coat, diffuse T(cos_o) T(cos_i), density (1 - ps) cos / pi, and for a rough
// coat its lobe of tint F_dielectric(wo.h) too, density ps D (n.h) / (4 |wo.h|).
inline v3 glossy_eval_l(const Scene* s, const LambertLanes* m, intL on, v3 n, v3 ng, v3 wo, v3 wi, floatL* pdf) {
    floatL co = v3_dot(n, wo), ci = v3_dot(n, wi);
    on = on & (co > 0.0f) & (ci > 0.0f) & (v3_dot(ng, wi) > 0.0f);
    // (Other lanes normalise n: wo + wi may vanish there, and v3_normalize would go lane by lane.)
    v3 h = v3_normalize(v3_select(on, v3_add(wo, wi), n));
    floatL oh = v3_dot(wo, h), nh = v3_dot(n, h);
    floatL d, g_o, g_i;
    microfacet_terms_l(m, on, n, h, wo, wi, &d, &g_o, &g_i);
    floatL r = d * g_o * g_i / (4.0f * co * ci);   // mf_reflect_f
    floatL mf_pdf = d * fmax_l(nh, (floatL)(0.0f)); // mf_pdf
    v3 tint = m->kr;
#ifdef HAS_CONDUCTORS
    if (ANY_L(on & m->conductor)) {
        v3 fr = v3_make(fresnel_conductor_l(oh, m->eta.x, m->k.x), fresnel_conductor_l(oh, m->eta.y, m->k.y),
                        fresnel_conductor_l(oh, m->eta.z, m->k.z));
        tint = v3_select(m->conductor, v3_mul(tint, fr), tint);
    }
#endif
    v3 f = v3_scale(tint, r);
    floatL p = mf_pdf / (4.0f * abs_l(oh));  // mf_reflect_pdf, the lobe chosen with probability 1
#ifdef HAS_PLASTIC
    intL plastic = on & m->plastic;
    if (ANY_L(plastic)) {
        v3 tint_p = m->coat_tint, diffuse = m->coat_diffuse;  // (plastic_coat_l at this cos_o)
        floatL ps = m->coat_ps;
        floatL t2 = m->coat_t_o * plastic_transmittance_l(s, m, plastic, ci);
        // The base, then (rough coats) the coat's lobe; a smooth coat's is a delta.
        v3 fp = v3_make(diffuse.x * t2, diffuse.y * t2, diffuse.z * t2);
        floatL pp = (1.0f - ps) * (fmax_l(ci, (floatL)(0.0f)) * SAMPLING_INV_PI);
        floatL fr = fresnel_dielectric_l(oh, m->ior) * r;
        fp = v3_select(m->rough, v3_make(fp.x + tint_p.x * fr, fp.y + tint_p.y * fr, fp.z + tint_p.z * fr), fp);
        pp = m->rough ? pp + ps * mf_pdf / (4.0f * abs_l(oh)) : pp;
        f = v3_select(plastic, fp, f);
        p = plastic ? pp : p;
    }
#endif
    *pdf = on ? p : (floatL)(0.0f);
    return v3_select(on, f, v3_splat((float3)(0.0f)));
}
#endif

// bsdf_eval of the vector vertex's lanes: lambert_eval_l, and glossy_eval_l where m has MAT_GLOSSY ones.
inline v3 vertex_eval_l(const Scene* s, const LambertLanes* m, intL active, v3 n, v3 ng, v3 wo, v3 wi,
                        floatL* pdf) {
    v3 f = lambert_eval_l(*m, active, n, ng, wo, wi, pdf);
#ifdef LANE_GLOSSY
    if (ANY_L(m->glossy)) {
        floatL pdf_g;
        v3 fg = glossy_eval_l(s, m, active & m->glossy, n, ng, wo, wi, &pdf_g);
        f = v3_select(m->glossy, fg, f);
        *pdf = m->glossy ? pdf_g : *pdf;
    }
#endif
    return f;
}

#ifndef LANE_LIGHTS
// The SurfaceHit surface_at builds for lane j of a Lambertian hit (for next_event).
inline SurfaceHit lane_surface_hit(const Scene* s, int j, v3 p, v3 perr, v3 ng, v3 ns, intL front, LambertLanes m,
                                   int material, int kind, int index, float b1, float b2) {
    SurfaceHit sh;
    sh.p = v3_lane(p, j);
    sh.perr = v3_lane(perr, j);
    sh.ng = v3_lane(ng, j);
    sh.ns = v3_lane(ns, j);
    // (The Lambertian BSDF reads kd alone, m's, textured or not: a sphere's uv is not needed.)
    sh.uv = kind == PRIM_TRIANGLE ? (float2)(b1, b2) : (float2)(0.0f);
    sh.front = lane_i(front, j) != 0;
    sh.material = material;
#ifdef HAS_TEXTURES
    __global const Material* mat = &s->materials[sh.material];
    sh.kd = v3_lane(m.kd, j);
    sh.ks = clamp(mat->ks_ior.xyz, 0.0f, 1.0f);
    sh.kr = clamp(mat->kr.xyz, 0.0f, 1.0f);
    sh.emission = v3_lane(m.emission, j);
#endif
#ifdef HAS_ANISOTROPIC
    float3 out = sh.front ? sh.ng : -sh.ng;  // surface_at's tangent comes before orient_normals
    sh.dpdu = kind == PRIM_TRIANGLE ? s->tri_tangent[index].xyz : (float3)(-out.y, out.x, 0.0f);
#endif
    return sh;
}
#endif

#ifdef LANE_LIGHTS
// next_event, in vector form, for the lanes of `nee`: Lambertian vertices at p (error bound
// perr, geometric normal ng and shading normal n facing the ray) of paths carrying beta. Every
// light is a point light without a cone, a directional light, a triangle area light of
// untextured emission or the sampled lat-long environment (sample_environment_l; LANE_LIGHTS:
// clrender/methods/path.py vector_lights), each lane
// performing sample_one_light's and next_event's operations in their order. Writes sl for
// every lane, pending for the lanes whose sample adds light when its segment is clear.
// (Inlined: as a call, with its vectors passed through memory, the Cornell box ran 1.05x slower.)
inline __attribute__((always_inline)) void lambert_next_event(const Scene* s, v3 p, v3 perr, v3 ng, v3 n, v3 wo,
                                                              v3 beta, LambertLanes m, intL active, intL nee,
                                                              uintL upix, uintL sample, uint seed, intL depth,
                                                              PathSampler ps, ShadowLanes* sl) {
    floatL pick = path_rand_l(upix, sample, seed, depth, 0);
    floatL ux, uy;
    path_rand2_l(upix, sample, seed, depth, 1, ps, &ux, &uy);
    intL light = nee_light_l(s, pick);
#ifdef HAS_ENV_SAMPLING
    intL env = nee & (light == s->num_lights);  // the environment, after the scene's lights
    light = env ? (intL)(0) : light;  // (their rows read light 0's, unused)
#else
    intL env = (intL)(0);
#endif
    __global const float4* rows = (__global const float4*)s->lights;
#ifdef LANE_DELTA_LIGHTS
    // pos_type (row 0): position or direction, and the kind; power (row 1).
    floatL kind = gather_f((__global const float*)s->lights, 4 * LIGHT_ROWS * light + 3);
    intL directional = !env & (kind == (float)LIGHT_DIRECTIONAL), point = !env & (kind == (float)LIGHT_POINT);
#else
    intL directional = (intL)(0), point = (intL)(0);  // triangle area lights only
#endif

    // Point lights: towards the position, intensity / d^2 (pdf 1); directional lights: against
    // their direction, their irradiance, along wi without end. (Each only where a lane has one:
    // other lanes would take v3_normalize's slow path on an area light's zero row.)
    v3 wi = v3_splat((float3)(0.0f)), li = wi, target = wi;
    if (ANY_L(nee & (point | directional))) {
        v3 at = gather_v3(rows, LIGHT_ROWS * light), power = gather_v3(rows + 1, LIGHT_ROWS * light);
        target = at;
        if (ANY_L(nee & point)) {
            v3 to = v3_sub(at, p);
            floatL d2 = v3_dot(to, to);
            floatL dist = sqrt_l(d2);
            wi = v3_select(point, v3_make(to.x / dist, to.y / dist, to.z / dist), wi);
            li = v3_select(point, v3_make(power.x / d2, power.y / d2, power.z / d2), li);
        }
        if (ANY_L(nee & directional)) {
            wi = v3_select(directional, v3_neg(v3_normalize(v3_select(directional, at, v3_splat((float3)(1.0f))))), wi);
            li = v3_select(directional, power, li);
        }
    }
    floatL pdf = (floatL)(1.0f);
    intL lit = nee;
#ifdef HAS_ENV_SAMPLING
    if (ANY_L(env)) {  // sample_environment_l: along wi without end
        EnvSamples e = sample_environment_l(s, ux, uy, env);
        wi = v3_select(env, e.wi, wi);
        li = v3_select(env, e.li, li);
        pdf = env ? e.pdf : pdf;
    }
#endif
#ifdef HAS_AREA_LIGHTS
    // Triangle area lights: one of the light's triangles by area (the cdf), a point on it.
    intL area = nee & !directional & !point & !env;
    if (ANY_L(area)) {
        // The shape record (row 2): first, count (int bits), area, material; other lanes read
        // light 0's cdf entry and material 0, unused.
        intL shape = 4 * LIGHT_ROWS * light + 8;
        __global const int* light_i = (__global const int*)s->lights;
        intL first = area ? gather_i(light_i, shape) : (intL)(0), count = area ? gather_i(light_i, shape + 1) : (intL)(1);
        floatL total = gather_f((__global const float*)s->lights, shape + 2);
        intL lmat = area ? gather_i(light_i, shape + 3) : (intL)(0);
        __global const float4* rows_m = (__global const float4*)s->materials;
        intL k = cdf_search_l(s->light_cdf, first, count, ux);
        floatL c0 = k > 0 ? gather_f(s->light_cdf, first + (k > 0 ? k - 1 : (intL)(0))) : (floatL)(0.0f);
        floatL c1 = gather_f(s->light_cdf, first + k);
        floatL t = (ux - c0) / fmax_l(c1 - c0, (floatL)(FLT_MIN));
        floatL uxt = clamp_below_one_l(t);
        LambertLanes lm = {v3_splat((float3)(0.0f)), gather_v3(rows_m + 4, MATERIAL_ROWS * lmat), two_sided_l(s, lmat)};
#ifdef HAS_TEXTURES
        floatL zero = (floatL)(0.0f);  // texture_surface's bound on an untextured emission
        lm.emission = v3_make(fmax_l(lm.emission.x, zero), fmax_l(lm.emission.y, zero), fmax_l(lm.emission.z, zero));
#endif
        Corners lc = gather_corners(s, gather_i(s->light_tris, first + k));
        floatL lb0, lb1, lb2;
        sample_triangle_bary_l(uxt, uy, &lb0, &lb1, &lb2);
        v3 x = v3_add(v3_add(v3_scale(lc.p0, lb0), v3_scale(lc.p1, lb1)), v3_scale(lc.p2, lb2));
        v3 nl = v3_normalize(v3_cross(v3_sub(lc.p1, lc.p0), v3_sub(lc.p2, lc.p0)));
        v3 tx = v3_sub(x, p);
        floatL dx2 = v3_dot(tx, tx);
        floatL dx = sqrt_l(dx2);
        v3 wx = v3_make(tx.x / dx, tx.y / dx, tx.z / dx);
        intL faces = (dx2 > 0.0f) & ((v3_dot(nl, wx) < 0.0f) | lm.two_sided);
        floatL pdf_x = area_light_pdf_l(p, x, nl, total);
        wi = v3_select(area, wx, wi);
        li = v3_select(area, lm.emission, li);
        target = v3_select(area, x, target);
        pdf = area ? pdf_x : pdf;
        lit = lit & (!area | faces);
    }
#endif
    // next_event: a sample that carries light, where the BSDF is not zero, MIS-weighted
    // against BSDF sampling unless the light is a delta one.
    lit = lit & (pdf > 0.0f) & (max3_l(li) > 0.0f);
    floatL pdf_b;
    v3 f = vertex_eval_l(s, &m, active, n, ng, wo, wi, &pdf_b);
    floatL cos_i = abs_l(v3_dot(n, wi));
    lit = lit & (max3_l(f) > 0.0f);
    floatL pdf_l = pdf / (float)NEE_LIGHTS(s);
    floatL w = (directional | point) ? (floatL)(1.0f) : power_heuristic_l(pdf_l, pdf_b);
    // shadow_ray: spawn_ray along wi for directional lights and the environment, spawn_ray_to
    // the sample otherwise (every surface blocks a path tracer's shadow ray).
    intL infinite = directional | env;
    v3 so = offset_ray_origin_l(p, perr, ng, v3_select(infinite, wi, v3_sub(target, p)));
    sl->o = so;
    sl->d = v3_select(infinite, wi, v3_sub(target, so));
    sl->tmax = infinite ? (floatL)(INFINITY) : (floatL)(1.0f - 1e-4f);
    sl->contribution = v3_scale(v3_mul(v3_mul(beta, f), li), cos_i * w / pdf_l);
    sl->pending = lit;
}
#endif

// path_vertex's last steps for the lanes of `scattered`, whose BSDF sample (direction wi,
// weight, pdf, delta or not, factor of eta^2) continues the path from p (error bound perr,
// geometric normal ng facing the ray): the path takes it, then Russian roulette once RR_DEPTH
// segments were traced. Returns the lanes roulette ended; the caller counts the segment.
// (Inlined: as a call, the Cornell box ran 1.09x slower.)
inline __attribute__((always_inline)) intL continue_paths(PathLanes* P, intL scattered, v3 p, v3 perr, v3 ng, v3 wi,
                                                          v3 weight, floatL pdf, intL delta, floatL eta2_factor,
                                                          uintL upix, uint seed) {
    v3 beta = v3_select(scattered, v3_mul(P->beta, weight), P->beta);
    floatL eta2 = scattered ? P->eta2 * eta2_factor : P->eta2;
    P->prev_pdf = scattered ? pdf : P->prev_pdf;
    P->prev_delta = scattered ? delta : P->prev_delta;
    P->prev_p = v3_select(scattered, p, P->prev_p);
    P->o = v3_select(scattered, offset_ray_origin_l(p, perr, ng, wi), P->o);
    P->d = v3_select(scattered, wi, P->d);
    intL killed = (intL)(0);
    intL rr = scattered & (P->depth + 1 >= RR_DEPTH);
    if (ANY_L(rr)) {
        floatL q = fmin_l(max3_l(beta) * eta2, (floatL)(0.95f));
        killed = rr & (path_rand_l(upix, P->index, seed, P->depth, 6) >= q);
        intL survived = rr & !killed;
        beta = v3_select(survived, v3_make(beta.x / q, beta.y / q, beta.z / q), beta);
    }
    P->beta = beta;
    P->eta2 = eta2;
    return killed;
}

// path_vertex, in vector form, for the lanes of `vec`: each hit a primitive whose material is
// MAT_LAMBERT (kd / pi, kd constant or textured) or, with LANE_GLOSSY, MAT_GLOSSY (vertex_eval_l
// and the microfacet sample below), in a LANE_LAMBERT scene
// (clrender/methods/path.py lambert_lanes: nothing moves). Light sampling is vector code where every light is a point, directional or triangle
// area light (LANE_LIGHTS: lambert_next_event), else next_event lane by lane. Each lane performs
// path_vertex's operations in its order, so the image is the one path_vertex renders; tests
// compare them. Runs before general_vertices: writes sl for every lane, pending for its own.
// Returns the lanes of vec whose path ended.
inline intL lambert_vertices(const Scene* s, PathLanes* P, ShadowLanes* sl, intL vec, floatL t, floatL b1,
                             floatL b2, intL kind, intL index, intL pixel, uint seed, PathSampler ps) {
    v3 d = P->d, L = P->L, beta = P->beta, prev_p = P->prev_p;
    floatL prev_pdf = P->prev_pdf;
    intL depth = P->depth, prev_delta = P->prev_delta;
    uintL sample = P->index, upix = as_uintL(pixel);
    intL hit = vec, ending = (intL)(0);
    intL on_tri = hit & (kind == PRIM_TRIANGLE);
    intL tri = on_tri ? index : (intL)(0);
    v3 p, perr, ng, n;
    intL front, mat;
    lanes_surface_at(s, hit, kind, index, P->o, d, t, b1, b2, &p, &perr, &ng, &n, &front, &mat, LAMBERT_PRIMS);
    LambertLanes m = gather_materials(s, mat);
    intL active = front | m.two_sided;
#ifdef HAS_TEXTURES
    // A textured kd (MAT_LAMBERT allows one): surface_at's texture_surface lane by lane, at the
    // point and the outward normal surface_point gave, for the lanes whose kd has a texture.
    intL textured = hit & (gather_i((__global const int*)s->maps.mat_tex, 4 * mat) >= 0);
    FOR_EACH_LANE(j, textured) {
        Hit hj = {lane_f(t, j), lane_f(b1, j), lane_f(b2, j), lane_i(kind, j), lane_i(index, j)};
        SurfaceHit sh;
        sh.p = v3_lane(p, j);
        float3 ngj = v3_lane(ng, j);
        sh.ng = lane_i(front, j) ? ngj : -ngj;
        sh.material = lane_i(mat, j);
        texture_surface(&s->maps, &s->materials[sh.material], &hj, &sh);
        v3_set_lane(&m.kd, j, sh.kd);
    }
#endif

    // Emission, MIS-weighted against light sampling for BSDF-sampled hits.
    v3 le = v3_select(active, m.emission, v3_splat((float3)(0.0f)));
    intL emits = hit & (max3_l(le) > 0.0f);
    if (ANY_L(emits)) {
        floatL w = (floatL)(1.0f);
        intL mis = emits & !prev_delta;
#ifdef HAS_AREA_LIGHTS  // (without area lights nothing emits: the scene has only the background)
        if (ANY_L(mis)) {
            // Only triangles among these are lights (an emitting plane is none: weight 1; an
            // emitting sphere is a light and not here).
            intL light = on_tri ? gather_i(s->tri_light, tri) : (intL)(-1);
            __global const float* light_f = (__global const float*)s->lights;
            // shape.z (row 2, lane 2): the light's total area.
            intL row = 4 * LIGHT_ROWS * (light > 0 ? light : (intL)(0)) + 10;
            floatL area = light >= 0 ? gather_f(light_f, row) : (floatL)(1.0f);
            floatL pdf_l = area_light_pdf_l(prev_p, p, ng, area) / (float)NEE_LIGHTS(s);
            pdf_l = light >= 0 ? pdf_l : (floatL)(0.0f);
            w = mis ? power_heuristic_l(prev_pdf, pdf_l) : w;
        }
#endif
        L = v3_select(emits, v3_add(L, v3_mul(v3_scale(beta, w), le)), L);
    }
    // Another segment would exceed the depth limit.
    ending = ending | (hit & (depth + 1 >= MAX_DEPTH));
    intL go = hit & !ending;
    v3 wo = v3_neg(v3_normalize(d));
#if defined(LANE_GLOSSY) && defined(HAS_PLASTIC)
    plastic_coat_l(s, &m, go & m.plastic, v3_dot(n, wo));  // for the light sample and the BSDF's
#endif

    // Next-event estimation: one light, chosen uniformly.
    intL nee = go & (max3_l(m.kd) > 0.0f);  // a black Lambertian is a delta BSDF to path_vertex
#ifdef LANE_GLOSSY
    nee = nee | (go & m.glossy);  // (kr > 0: a glossy lobe)
#endif
#ifdef LANE_LIGHTS
    if (NEE_LIGHTS(s) > 0 && ANY_L(nee))
        lambert_next_event(s, p, perr, ng, n, wo, beta, m, active, nee, upix, sample, seed, depth, ps, sl);
#else
    // Some light is another kind (a spot, a sphere, textured emission): next_event lane by lane
    // on the lane's SurfaceHit.
    if (NEE_LIGHTS(s) > 0 && ANY_L(nee)) {
        ShadowLanes shadows = *sl;  // addressed by lane: a copy, so the caller's stays in registers
#ifdef HAS_ENV_SAMPLING
        EnvSamples env_nee = env_samples_l(s, nee, upix, sample, seed, depth, ps);
        const EnvSamples* env = &env_nee;
#endif
        FOR_EACH_LANE(j, nee) {
            ENV_LANE_DECL(env_j)
            SurfaceHit sh = lane_surface_hit(s, j, p, perr, ng, n, front, m, lane_i(mat, j), lane_i(kind, j),
                                             lane_i(index, j), lane_f(b1, j), lane_f(b2, j));
            sh.time = lane_f(P->time, j);
            ShadowTest st;
            st.pending = 0;
            next_event(s, &s->materials[sh.material], &sh, v3_lane(wo, j), v3_lane(beta, j), (uint)lane_i(pixel, j),
                       (uint)lane_i(as_intL(sample), j), seed, lane_i(depth, j), ps ENV_SAMPLE_PASS(ENV_LANE(env, j, env_j)),
                       &st);
            if (st.pending) set_shadow_lane(&shadows, j, &st);
        }
        *sl = shadows;
    }
#endif

    // Continue by sampling the Lambertian lobe (u.x would pick the lobe: there is one).
    floatL ux, uy;
    path_rand2_l(upix, sample, seed, depth, 4, ps, &ux, &uy);
    floatL spdf;
    v3 wi = sample_cosine_hemisphere_l(ux, uy, n, &spdf);
    intL sampled = go;
    intL delta = (intL)(0);  // lanes whose sample took a delta lobe (a smooth plastic's coat)
#ifdef LANE_GLOSSY
    // A microfacet lobe (surface_sample's, and plastic_sample's above u.x = 1 - ps): the normal h
    // from mf_sample (GGX or Beckmann, each only where a lane has it), wi reflected about it,
    // kept where wo is above h (below n, wi gets no density from glossy_eval_l, which ends the
    // path as the samplers do). A rough mirror always takes it (u.x < 1). Above 1 - ps a smooth
    // plastic's coat reflects as a mirror instead: weight tint F(cos_o) / ps, density ps, a delta.
    intL glossy = go & m.glossy;
    v3 delta_weight = v3_splat((float3)(0.0f));
    floatL delta_pdf = (floatL)(0.0f);
    if (ANY_L(glossy)) {
        intL lobe = glossy;
#ifdef HAS_PLASTIC
        intL plastic = glossy & m.plastic;
        if (ANY_L(plastic)) {
            floatL co = v3_dot(n, wo), ps = m.coat_ps;
            floatL pick = path_rand_l(upix, sample, seed, depth, 3);
            lobe = lobe & !(plastic & (pick < 1.0f - ps));  // the base's cosine-weighted wi, as sampled
            delta = lobe & plastic & !m.rough;
            if (ANY_L(delta)) {
                floatL fr = fresnel_dielectric_l(co, m.ior) / ps;
                // (surface_sample draws nothing on an inactive side or from below the normal.)
                delta_weight = v3_select(active & (co > 0.0f),
                                         v3_make(m.coat_tint.x * fr, m.coat_tint.y * fr, m.coat_tint.z * fr), delta_weight);
                delta_pdf = ps;
                wi = v3_select(delta, reflect_dir_l(v3_neg(wo), n), wi);
                lobe = lobe & !delta;
            }
        }
#endif
        if (ANY_L(lobe)) {
            floatL gx = clamp_unit_l(ux), gy = clamp_unit_l(uy);
            floatL cos_t = (floatL)(1.0f), sin_t = (floatL)(0.0f), pdf_h;
            if (ANY_L(lobe & !m.beckmann)) ggx_sample_of_l(gx, m.alpha, &cos_t, &sin_t, &pdf_h);
#ifdef HAS_BECKMANN
            if (ANY_L(lobe & m.beckmann)) {
                floatL bc, bs, bp;
                beckmann_sample_of_l(gx, m.alpha, &bc, &bs, &bp);
                cos_t = m.beckmann ? bc : cos_t;
                sin_t = m.beckmann ? bs : sin_t;
            }
#endif
            floatL cos_phi, sin_phi = sin_cos_small_l(SAMPLING_2PI * gy, &cos_phi);
            v3 h = frame_to_world_l(n, v3_make(sin_t * cos_phi, sin_t * sin_phi, cos_t));
            v3 wg = reflect_dir_l(v3_neg(wo), h);
            sampled = sampled & (!lobe | (v3_dot(h, wo) > 0.0f));
            wi = v3_select(lobe, wg, wi);
        }
    }
#endif
    floatL pdf_b;
    v3 f = vertex_eval_l(s, &m, active, n, ng, wo, wi, &pdf_b);
    floatL ci = abs_l(v3_dot(n, wi));
    v3 weight = v3_make(f.x * ci / pdf_b, f.y * ci / pdf_b, f.z * ci / pdf_b);
#ifdef LANE_GLOSSY
    weight = v3_select(delta, delta_weight, weight);
    pdf_b = delta ? delta_pdf : pdf_b;
#endif
    intL scattered = sampled & (pdf_b > 0.0f) & (max3_l(weight) > 0.0f);
    ending = ending | (go & !scattered);
    P->L = L;
    ending = ending | continue_paths(P, scattered, p, perr, ng, wi, weight, pdf_b, delta, (floatL)(1.0f), upix, seed);
    P->depth = vec ? depth + 1 : depth;
    return ending;
}
#ifdef LANE_SPECULAR
// path_vertex, in vector form, for the lanes of `spec`: each hit a triangle or a sphere whose
// material (mat) is MAT_SPECULAR (clrender/device_scene.py is_specular: a smooth dielectric, a
// thin sheet, or a mirror of kr alone, with a conductor's Fresnel term or none; untextured, not
// emitting), in a LANE_LAMBERT scene. A delta BSDF takes no light sample: the vertex samples the
// BSDF (surface_sample's thin sheet, smooth dielectric and mirror cases, as bsdf_sample reaches
// them) and plays Russian roulette, each lane performing path_vertex's operations in its order.
// Returns the lanes of spec whose path ended.
inline intL specular_vertices(const Scene* s, PathLanes* P, intL spec, intL mat, floatL t, floatL b1, floatL b2,
                              intL kind, intL index, intL pixel, uint seed) {
    v3 o = P->o, d = P->d;
    intL depth = P->depth;
    uintL sample = P->index, upix = as_uintL(pixel);

    // surface_at: point, error bound, normals facing the ray (shading = geometric on spheres).
    v3 p, perr, ng, n;
    intL front;
    lanes_surface_at(s, spec, kind, index, o, d, t, b1, b2, &p, &perr, &ng, &n, &front, 0, SCENE_SPHERES);
    __global const float4* rows = (__global const float4*)s->materials;
    intL row = MATERIAL_ROWS * mat;
    // ks_ior.w (row 1, lane 3): the relative index.
    intL flags = material_flags_l(s, mat);
    floatL ior = gather_f((__global const float*)s->materials, 4 * row + 4 + 3);
    v3 kr = gather_v3(rows + 2, row), kt = gather_v3(rows + 3, row);
#ifdef HAS_TEXTURES
    kr = v3_clamp_unit(kr);  // texture_surface's bounds on an untextured kr
#endif
    intL active = front | ((flags & MAT_TWO_SIDED) != 0);
    intL fresnel = (flags & MAT_FRESNEL) != 0;

    // Nothing is emitted; another segment would exceed the depth limit; no light sample.
    intL ending = spec & (depth + 1 >= MAX_DEPTH);
    intL go = spec & !ending;
    v3 wo = v3_neg(v3_normalize(d));
    floatL co = v3_dot(n, wo);
    // A smooth dielectric reflects with probability F, else refracts (with fr < 1 refract_dir
    // cannot fail; where rounding says otherwise wi stays no_sample's n). A mirror reflects.
    floatL ux = path_rand_l(upix, sample, seed, depth, 3);
    floatL eta = front ? ior : 1.0f / ior;
    floatL fr = fresnel_dielectric_l(co, eta);
    intL reflects = !fresnel | (ux < fr);
    intL refracted;
    v3 wt = refract_dir_l(v3_neg(wo), n, 1.0f / eta, &refracted);
    v3 wi = v3_select(reflects, reflect_dir_l(v3_neg(wo), n), v3_select(refracted, wt, n));
    floatL e2 = eta * eta;
#ifdef HAS_CONDUCTORS
    // A conductor's mirror: kr times its Fresnel term at co (material_mirror), channel by channel.
    intL conductor = !fresnel & ((flags & MAT_CONDUCTOR) != 0);
    if (ANY_L(spec & conductor)) {
        v3 eta_c = gather_v3(rows + 6, row), k_c = gather_v3(rows + 7, row);
        v3 f = v3_make(fresnel_conductor_l(co, eta_c.x, k_c.x), fresnel_conductor_l(co, eta_c.y, k_c.y),
                       fresnel_conductor_l(co, eta_c.z, k_c.z));
        kr = v3_select(conductor, v3_mul(kr, f), kr);
    }
#endif
    v3 weight = v3_select(reflects, kr, v3_make(kt.x / e2, kt.y / e2, kt.z / e2));
    floatL pdf = reflects ? (fresnel ? fr : (floatL)(1.0f)) : 1.0f - fr;
    intL facing = co > 0.0f;
    floatL eta2_factor = reflects ? (floatL)(1.0f) : e2;
#ifdef HAS_THIN
    // A thin sheet reflects with probability R = fresnel_thin(|co|, ior), else passes straight
    // through, on either side of its shading normal.
    intL thin = (flags & MAT_THIN) != 0;
    if (ANY_L(spec & thin)) {
        floatL r = fresnel_thin_l(abs_l(co), ior);
        intL thin_reflects = ux < r;
        wi = v3_select(thin, v3_select(thin_reflects, reflect_dir_l(v3_neg(wo), n), v3_neg(wo)), wi);
        weight = v3_select(thin, v3_select(thin_reflects, kr, kt), weight);
        pdf = thin ? (thin_reflects ? r : 1.0f - r) : pdf;
        facing = facing | thin;
        eta2_factor = thin ? (floatL)(1.0f) : eta2_factor;
    }
#endif
    intL scattered = go & active & facing & (max3_l(weight) > 0.0f);
    ending = ending | (go & !scattered);
    ending = ending | continue_paths(P, scattered, p, perr, ng, wi, weight, pdf, (intL)(-1), eta2_factor, upix, seed);
    P->depth = spec ? depth + 1 : depth;
    return ending;
}
#endif  // LANE_SPECULAR
#endif  // LANE_LAMBERT

// The lanes of `start` begin their next samples (index done + sample_start) with camera rays.
inline void start_lanes(PathLanes* P, intL start, intL done, const Camera* cam, intL pixel, int width, uint seed,
                        int sampler, uint spp_total, uint sample_start) {
#ifdef LANE_LAMBERT
    P->index = start ? as_uintL(done) + sample_start : P->index;
#if defined(PINHOLE_CAMERA) && defined(STATIC_CAMERA) && !defined(ORTHOGRAPHIC_CAMERA)
    v3 co, cd;
    pinhole_rays_l(cam, pixel, width, P->index, seed, sampler, spp_total, &co, &cd);
    P->o = v3_select(start, co, P->o);
    P->d = v3_select(start, cd, P->d);
    P->time = start ? (floatL)(0.0f) : P->time;
#else
    // Lane by lane into local vectors, so that P is never addressed by lane (see the kernel).
    v3 co = P->o, cd = P->d;
    floatL ct = P->time;
    FOR_EACH_LANE(j, start) {
        Ray r = film_camera_ray(cam, lane_i(pixel, j), width, lane_sample(P, j), seed, sampler, spp_total);
        v3_set_lane(&co, j, r.o);
        v3_set_lane(&cd, j, r.d);
        set_lane_f(&ct, j, r.time);
    }
    P->o = co;
    P->d = cd;
    P->time = ct;
#endif
    P->L = v3_select(start, v3_splat((float3)(0.0f)), P->L);
    P->beta = v3_select(start, v3_splat((float3)(1.0f)), P->beta);
    P->prev_p = v3_select(start, P->o, P->prev_p);
    P->prev_pdf = start ? (floatL)(1.0f) : P->prev_pdf;
    P->eta2 = start ? (floatL)(1.0f) : P->eta2;
    P->prev_delta = start ? (intL)(-1) : P->prev_delta;
    P->depth = start ? (intL)(0) : P->depth;
    P->skip = start ? (intL)(0) : P->skip;
#else
    FOR_EACH_LANE(j, start) {
        uint index = (uint)lane_i(done, j) + sample_start;
        start_lane(P, j, index, film_camera_ray(cam, lane_i(pixel, j), width, index, seed, sampler, spp_total));
    }
#endif
}

__kernel void render_path(SCENE_PARAMS, FILM_PARAMS, int pixel_tiles) {
    const int n_pixels = width * height;
    PixelQueue queue = pixel_queue(film_order((int)get_global_id(0), pixel_run(pixel_tiles)), pixel_tiles);
    intL pixel = lane_tile_pixels(queue.first_tile, width, height);
    intL on_film = pixel < n_pixels;
    if (!ANY_L(on_film)) return;  // (a work-item's first tile is on the film if any of its tiles is)
    SCENE_INIT(s);
    Camera cam = *camera;
    PathSampler ps = {max(sampler, 0), spp_total};
    float3 background = world[0].xyz;
    int rays = 0, bad = 0;

    // Per lane: samples done, and the path in flight.
    intL done = on_film ? (intL)(0) : (intL)(sample_count);
    intL busy = (intL)(0);
    PathLanes P;
#ifdef LANE_LAMBERT
    P.o = P.d = P.L = P.beta = P.prev_p = v3_splat((float3)(0.0f));
    P.time = P.eta2 = P.prev_pdf = (floatL)(0.0f);
    P.depth = P.prev_delta = P.skip = (intL)(0);
    P.index = (uintL)(0);
#else
    Ray none = {(float3)(0.0f), (float3)(0.0f, 0.0f, 1.0f), INFINITY, 0.0f};
    for (int j = 0; j < LANES; ++j) start_lane(&P, j, 0u, none);  // lanes that never start stay defined
#endif
    FilmLanes film = film_lanes_load(accum, accum_comp, pixel, on_film, n_pixels);
    ShadowLanes sl;
    sl.o = sl.d = sl.contribution = v3_splat((float3)(0.0f));
    sl.tmax = (floatL)(0.0f);
    sl.pending = (intL)(0);
    for (;;) {
#ifdef PIXEL_QUEUE
        intL finished = !busy & (done >= (int)sample_count);
        if (queue.next < queue.slots && ANY_L(finished))
            next_pixels(&queue, finished, &pixel, &done, &film, accum, accum_comp, width, height);
#endif
        intL start = !busy & (done < (int)sample_count);
        if (ANY_L(start)) {
            start_lanes(&P, start, done, &cam, pixel, width, seed, sampler, spp_total, sample_start);
            busy = busy | start;
        }
        if (!ANY_L(busy)) {
#ifdef PIXEL_QUEUE
            if (queue.next < queue.slots) continue;  // every lane took a slot past the film's edge
#endif
            break;
        }

        // Closest hit of every path in flight, then its vertex.
        v3 o, d;
        floatL time, t, b1, b2;
        intL kind, index;
        lanes_rays(&P, &o, &d, &time);
        lanes_closest(&s, o, d, time, busy, &t, &b1, &b2, &kind, &index);
        rays += lane_count(busy);
        sl.pending = (intL)(0);
        intL rest = busy, ending = (intL)(0);
#ifdef LANE_LAMBERT
        // Lanes on a Lambertian triangle, sphere or plane (lambert_hits) shade together in
        // vector form, the others one by one.
        intL vec = lambert_hits(&s, busy, kind, index);
#ifdef HIDE_EMITTERS
        vec = vec & (P.depth > 0);  // camera rays pass through emitters: path_vertex's business
#endif
        if (ANY_L(vec)) ending = lambert_vertices(&s, &P, &sl, vec, t, b1, b2, kind, index, pixel, seed, ps);
        rest = busy & !vec;
#ifdef LANE_SPECULAR
        // Lanes on a smooth dielectric or a mirror (triangle or sphere) too.
        intL spec = rest & (kind != PRIM_NONE);
        intL spec_mat = (intL)(0);
#ifdef HAS_TRIANGLES
        spec_mat = kind == PRIM_TRIANGLE ? gather_i(s.tri_mat, (spec & (kind == PRIM_TRIANGLE)) ? index : (intL)(0))
                                         : spec_mat;
#endif
#ifdef HAS_SPHERES
        spec_mat = kind == PRIM_SPHERE ? gather_i(s.sphere_mat, (spec & (kind == PRIM_SPHERE)) ? index : (intL)(0))
                                       : spec_mat;
#endif
        spec = spec & ((material_flags_l(&s, spec_mat) & MAT_SPECULAR) != 0);
        spec = spec & ((kind == PRIM_TRIANGLE) | (kind == PRIM_SPHERE));
        if (ANY_L(spec)) ending = ending | specular_vertices(&s, &P, spec, spec_mat, t, b1, b2, kind, index, pixel, seed);
        rest = rest & !spec;
#endif
#if !defined(HAS_ENVMAP) || defined(HAS_ENV_SAMPLING)
        // Escaped paths see the constant background or the sampled environment (path_vertex's
        // first case, in vector form).
        intL escaped = rest & (kind == PRIM_NONE);
#ifdef HIDE_EMITTERS
        intL seen = escaped & (P.depth > 0);  // camera rays do not see the background
#else
        intL seen = escaped;
#endif
#ifdef HAS_ENV_SAMPLING  // MIS-weighted against sampling the environment
        if (ANY_L(seen)) {
            floatL pdf_env;
            v3 le = environment_arrival_l(&s, P.d, seen, &pdf_env);
            floatL w = P.prev_delta ? (floatL)(1.0f) : power_heuristic_l(P.prev_pdf, pdf_env / (float)NEE_LIGHTS(&s));
            P.L = v3_select(seen, v3_add(P.L, v3_mul(v3_scale(P.beta, w), le)), P.L);
        }
#else
        P.L = v3_select(seen, v3_add(P.L, v3_mul(P.beta, v3_splat(background))), P.L);
#endif
        ending = ending | escaped;
        rest = rest & !escaped;
#endif
        if (ANY_L(rest)) {
            // Lane by lane on a copy: P itself is never addressed by lane, so its vectors stay in
            // registers (addressed by lane, all of them lived in memory: the Cornell box ran 1.12x
            // slower than with the vector vertex alone, benchmarks/ab_commits.py).
            PathLanes lanes = P;
            ShadowLanes shadows = sl;
#ifdef HAS_ENV_SAMPLING
            EnvSamples env_rest = env_samples_l(&s, rest, as_uintL(pixel), P.index, seed, P.depth, ps);
            const EnvSamples* env = &env_rest;
#endif
            ending = ending | general_vertices(&s, &lanes, &shadows, rest, t, b1, b2, kind, index, background, pixel,
                                               seed, ps ENV_ARG(env));
            P = lanes;
            sl = shadows;
        }
#else
        if (ANY_L(rest))
            ending = ending | general_vertices(&s, &P, &sl, rest, t, b1, b2, kind, index, background, pixel, seed,
                                               ps ENV_ARG(0));
#endif
        // Next-event estimation's shadow rays, all lanes at once (a shadow ray keeps its
        // vertex's time, which the next ray shares).
        if (ANY_L(sl.pending)) {
            lanes_rays(&P, &o, &d, &time);
            add_light(&P, lanes_visible(&s, sl.o, sl.d, sl.tmax, time, sl.pending), &sl);
            rays += lane_count(sl.pending);
        }

        // Completed samples go to the film in each pixel's index order.
        if (ANY_L(ending)) {
            film_lanes_add(&film, ending, lanes_index(&P), guard_radiance_l(lanes_radiance(&P), ending, &bad));
            done = ending ? done + 1 : done;
            busy = busy & !ending;
        }
    }
    film_lanes_store(accum, accum_comp, &film, pixel, pixel < n_pixels, n_pixels);
    report_counters(counters, rays, bad, 0);
}
