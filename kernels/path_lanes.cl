// The path tracer of kernels/path.cl with eight paths per work-item, one per float8 lane, for
// CPU devices (PoCL runs path.cl's loop as scalar code; here the vector units do the work).
// Each work-item owns eight consecutive pixels, lane j pixel 8 * id + j, and every lane walks
// its pixel's samples in index order: when a lane's path ends it adds the sample to the film
// and starts its next one, so the lanes stay busy until the last samples. Rays go through the
// packet traversal (kernels/packet.cl, -DRAY_PACKET=8).
//
// It covers the scenes whose every material is a one- or two-sided Lambertian (kd only, with
// any emission), with triangles only, triangle area lights, no motion, textures, vertex normals
// or environment map (clrender/methods/path.py lanes_supported decides). For those, each lane
// performs path_radiance's operations in its order (the same random dimensions, MIS weights,
// roulette and rounding), so the image equals path.cl's up to which of two triangles at the
// same distance a packet reports; tests compare both.
// requires: path.cl packet.cl lanes.cl

#ifdef PATH_LANES
#if RAY_PACKET != 8
#error "PATH_LANES needs -DRAY_PACKET=8"
#endif

// path_rand for eight lanes at their own depths.
inline float8 path_rand_x8(uint8 pixel, uint8 index, uint seed, int8 depth, int k) {
    return rand_unit_x8(pixel, index, as_uint8(DIM_FIRST_BOUNCE + depth * DIMS_PER_BOUNCE + k), seed);
}

// sampling.cl's sample_2d in lanes (each lane at its own dimension): the independent and Sobol
// samplers as vectors, the stratified one lane by lane.
inline void sample_2d_x8(uint8 pixel, uint8 index, uint8 dim, uint seed, PathSampler ps, float8* x, float8* y) {
    if (ps.sampler == SAMPLER_INDEPENDENT) {
        *x = rand_unit_x8(pixel, index, dim, seed);
        *y = rand_unit_x8(pixel, index, dim + 1u, seed);
        return;
    }
    if (ps.sampler == SAMPLER_SOBOL) {
        sobol_2d_x8(pixel, index, dim, seed, x, y);
        return;
    }
    for (int j = 0; j < 8; ++j) {
        float2 u = sample_2d(((uint*)&pixel)[j], ((uint*)&index)[j], ((uint*)&dim)[j], seed, ps.sampler, ps.spp_total);
        set_lane_f(x, j, u.x);
        set_lane_f(y, j, u.y);
    }
}

// path_rand2 for eight lanes at their own depths.
inline void path_rand2_x8(uint8 pixel, uint8 index, uint seed, int8 depth, int k, PathSampler ps, float8* x,
                          float8* y) {
    sample_2d_x8(pixel, index, as_uint8(DIM_FIRST_BOUNCE + depth * DIMS_PER_BOUNCE + k), seed, ps, x, y);
}

// film_camera_ray for a pinhole that does not move (PINHOLE_CAMERA, STATIC_CAMERA: the camera
// ray is the pixel sample's direction), in lanes: camera_ray's operations in its order.
inline void pinhole_rays_x8(const Camera* cam, int8 pixel, int width, uint8 index, uint seed, int sampler,
                            uint spp_total, v3* o, v3* d) {
    float8 jx = (float8)(0.5f), jy = (float8)(0.5f);
    PathSampler ps = {sampler, spp_total};
    if (sampler >= 0) sample_2d_x8(as_uint8(pixel), index, (uint8)(DIM_PIXEL), seed, ps, &jx, &jy);
    float8 px = TO_FLOAT8(pixel % width) + jx, py = TO_FLOAT8(pixel / width) + jy;
    v3 du = v3_splat(cam->du.xyz), dv = v3_splat(cam->dv.xyz);
    v3 dir = v3_add(v3_add(v3_splat(cam->corner.xyz), v3_scale(du, px)), v3_scale(dv, py));
    *o = v3_splat(cam->eye.xyz);
    *d = v3_normalize(dir);
}

inline float8 power_heuristic_x8(float8 a, float8 b) {
    float8 a2 = a * a;
    return a2 > 0.0f ? a2 / (a2 + b * b) : (float8)(0.0f);
}

// lights.cl's cdf_search in every lane, each in its light's cdf cdf[first .. first + count).
inline int8 cdf_search_x8(__global const float* cdf, int8 first, int8 count, float8 u) {
    int8 lo = (int8)(0), hi = count - 1;
    for (int8 open = lo < hi; ANY_8(open); open = lo < hi) {
        int8 mid = (lo + hi) >> 1;
        int8 below = gather_f(cdf, first + mid) < u;
        lo = (open & below) ? mid + 1 : lo;
        hi = (open & !below) ? mid : hi;
    }
    return lo;
}

// Per-lane gathers from the scene (lanes of dead paths read triangle 0).
typedef struct {
    v3 p0, p1, p2;
} Corners8;

inline Corners8 gather_corners(const Scene* s, int8 tri) {
    Corners8 c = {gather_v3(s->tri_pos, 3 * tri), gather_v3(s->tri_pos + 1, 3 * tri), gather_v3(s->tri_pos + 2, 3 * tri)};
    return c;
}

// What the lanes need of a Lambertian material: kd, emission, and whether it is two-sided.
typedef struct {
    v3 kd, emission;
    int8 two_sided;
} Lambert8;

#define MATERIAL_ROWS 8  // float4 rows of a Material (kernels/types.cl)
#define LIGHT_ROWS 3     // float4 rows of a Light

inline int8 two_sided_x8(const Scene* s, int8 mat) {
    // params.y (row 5, lane 1) holds the MAT_* flags as int bits.
    int8 flags = gather_i((__global const int*)s->materials, 4 * MATERIAL_ROWS * mat + 4 * 5 + 1);
    return (flags & MAT_TWO_SIDED) != 0;
}

inline Lambert8 gather_materials(const Scene* s, int8 mat) {
    __global const float4* rows = (__global const float4*)s->materials;
    Lambert8 m = {gather_v3(rows + 0, MATERIAL_ROWS * mat), gather_v3(rows + 4, MATERIAL_ROWS * mat),
                  two_sided_x8(s, mat)};
    return m;
}

// surface_point + orient_normals for triangle hits: point, error bound, normal facing the ray.
inline void lanes_surface(Corners8 c, float8 b1, float8 b2, v3 d, v3* p, v3* perr, v3* ng, int8* front) {
    float8 b0 = 1.0f - b1 - b2;
    v3 w0 = v3_scale(c.p0, b0), w1 = v3_scale(c.p1, b1), w2 = v3_scale(c.p2, b2);
    *p = v3_add(v3_add(w0, w1), w2);
    v3 a = v3_make(abs8(w0.x) + abs8(w1.x) + abs8(w2.x), abs8(w0.y) + abs8(w1.y) + abs8(w2.y),
                   abs8(w0.z) + abs8(w1.z) + abs8(w2.z));
    float8 e = gamma_n(7) * max3_8(a);
    *perr = v3_make(e, e, e);
    *ng = v3_normalize(v3_cross(v3_sub(c.p1, c.p0), v3_sub(c.p2, c.p0)));
    *front = v3_dot(d, *ng) < 0.0f;
    *ng = v3_select(*front, *ng, v3_neg(*ng));
}

// area_light_pdf for triangle lights of total area `area`.
inline float8 area_light_pdf_x8(v3 p, v3 x, v3 nl, float8 area) {
    v3 to = v3_sub(x, p);
    float8 d2 = v3_dot(to, to);
    float8 cos_l = abs8(v3_dot(nl, to)) / sqrt8(d2);
    return cos_l > 0.0f ? d2 / (cos_l * area) : (float8)(0.0f);
}

// The Lambertian bsdf_eval: f = kd / pi on the front of the shading point, density cos / pi.
inline v3 lambert_eval_x8(Lambert8 m, int8 active, v3 n, v3 wo, v3 wi, float8* pdf) {
    float8 co = v3_dot(n, wo), ci = v3_dot(n, wi);
    int8 on = active & (co > 0.0f) & (max3_8(m.kd) > 0.0f) & (ci > 0.0f);
    // ng == ns for flat triangles, so bsdf_eval's dot(ng, wi) > 0 is ci > 0.
    *pdf = on ? fmax8(ci, (float8)(0.0f)) * SAMPLING_INV_PI : (float8)(0.0f);
    v3 f = v3_scale(m.kd, (float8)(1.0f / M_PI_F));
    return v3_select(on, f, v3_splat((float3)(0.0f)));
}

__kernel void render_path_lanes(SCENE_PARAMS, FILM_PARAMS) {
    const int n_pixels = width * height;
    const int8 lane_ids = (int8)(0, 1, 2, 3, 4, 5, 6, 7);
    int8 pixel = 8 * (int)get_global_id(0) + lane_ids;
    SCENE_INIT(s);
    Camera cam = *camera;
    PathSampler ps = {max(sampler, 0), spp_total};
    float3 background = world[0].xyz;
    int rays = 0, bad = 0;

    // Per lane: samples done, and the path in flight.
    int8 done = pixel < n_pixels ? (int8)(0) : (int8)(sample_count);
    int8 busy = (int8)(0);
    int8 depth = (int8)(0), prev_delta = (int8)(0);
    uint8 index = (uint8)(0);
    v3 o, d, L, beta, prev_p;
    float8 prev_pdf = (float8)(1.0f);
    o = d = L = beta = prev_p = v3_splat((float3)(0.0f));
    for (;;) {
        int8 start = !busy & (done < (int)sample_count);
        if (ANY_8(start)) {
            // Camera rays lane by lane into arrays, loaded as vectors once (the live vectors
            // are never addressed lane by lane).
            index = start ? as_uint8(done) + sample_start : index;
#if defined(PINHOLE_CAMERA) && defined(STATIC_CAMERA)
            v3 co, cd;
            pinhole_rays_x8(&cam, pixel, width, index, seed, sampler, spp_total, &co, &cd);
            o = v3_select(start, co, o);
            d = v3_select(start, cd, d);
#else
            float ray[6][8] = {{0.0f}};
            for (int j = 0; j < 8; ++j) {
                if (!lane_i(start, j)) continue;
                uint idx = (uint)lane_i(as_int8(index), j);
                Ray r = film_camera_ray(&cam, lane_i(pixel, j), width, idx, seed, sampler, spp_total);
                ray[0][j] = r.o.x;
                ray[1][j] = r.o.y;
                ray[2][j] = r.o.z;
                ray[3][j] = r.d.x;
                ray[4][j] = r.d.y;
                ray[5][j] = r.d.z;
            }
            o = v3_select(start, v3_make(vload8(0, ray[0]), vload8(0, ray[1]), vload8(0, ray[2])), o);
            d = v3_select(start, v3_make(vload8(0, ray[3]), vload8(0, ray[4]), vload8(0, ray[5])), d);
#endif
            L = v3_select(start, v3_splat((float3)(0.0f)), L);
            beta = v3_select(start, v3_splat((float3)(1.0f)), beta);
            prev_pdf = start ? (float8)(1.0f) : prev_pdf;
            prev_delta = start ? (int8)(-1) : prev_delta;
            prev_p = v3_select(start, o, prev_p);
            depth = start ? (int8)(0) : depth;
            busy = busy | start;
        }
        if (!ANY_8(busy)) break;
        uint8 upix = as_uint8(pixel);

        // Closest hit of every path in flight.
        RayPacket r = {o, d, (float8)(INFINITY)};
        float8 b1 = (float8)(0.0f), b2 = (float8)(0.0f);
        int8 prim = (int8)(-1);
        vec3x8 unused;
        trace_packet_body(&s, &r, busy, TRACE_CLOSEST, &b1, &b2, &prim, &unused);
        rays += -(busy.s0 + busy.s1 + busy.s2 + busy.s3 + busy.s4 + busy.s5 + busy.s6 + busy.s7);
        int8 hit = busy & (prim >= 0);
        int8 ending = busy & !hit;  // escaped: background, then the sample is complete
        L = v3_select(ending, v3_add(L, v3_mul(beta, v3_splat(background))), L);

        int8 tri = hit ? prim : (int8)(0);
        Corners8 c = gather_corners(&s, tri);
        Lambert8 m = gather_materials(&s, gather_i(s.tri_mat, tri));
        v3 p, perr, ng;
        int8 front;
        lanes_surface(c, b1, b2, d, &p, &perr, &ng, &front);
        int8 active = front | m.two_sided;

        // Emission, MIS-weighted against light sampling for BSDF-sampled hits.
        v3 le = v3_select(active, m.emission, v3_splat((float3)(0.0f)));
        int8 emits = hit & (max3_8(le) > 0.0f);
        if (ANY_8(emits)) {
            float8 w = (float8)(1.0f);
            int8 mis = emits & !prev_delta;
#ifdef HAS_AREA_LIGHTS  // (without area lights nothing emits: the scene has only the background)
            if (ANY_8(mis)) {
                int8 light = gather_i(s.tri_light, tri);
                __global const float* light_f = (__global const float*)s.lights;
                // shape.z (row 2, lane 2): the light's total area.
                int8 row = 4 * LIGHT_ROWS * (light > 0 ? light : (int8)(0)) + 10;
                float8 area = light >= 0 ? gather_f(light_f, row) : (float8)(1.0f);
                float8 pdf_l = area_light_pdf_x8(prev_p, p, ng, area) / (float)s.num_lights;
                pdf_l = light >= 0 ? pdf_l : (float8)(0.0f);
                w = mis ? power_heuristic_x8(prev_pdf, pdf_l) : w;
            }
#endif
            L = v3_select(emits, v3_add(L, v3_mul(v3_scale(beta, w), le)), L);
        }
        // Another segment would exceed the depth limit.
        ending = ending | (hit & (depth + 1 >= MAX_DEPTH));
        int8 go = hit & !ending;
        v3 wo = v3_neg(v3_normalize(d));
        v3 n = ng;  // flat triangles: the shading normal is the geometric one

        // Next-event estimation: one light, chosen uniformly, sampled on one of its triangles.
        int8 nee = go & (max3_8(m.kd) > 0.0f);  // a black Lambertian is a delta BSDF to path.cl
#ifdef HAS_AREA_LIGHTS  // lanes_supported admits area lights only
        if (s.num_lights > 0 && ANY_8(nee)) {
            float8 pick = path_rand_x8(upix, index, seed, depth, 0);
            float8 ux, uy;
            path_rand2_x8(upix, index, seed, depth, 1, ps, &ux, &uy);
            // The light of each lane, and its shape record: first, count (int bits), area, material.
            int8 light = TO_INT8(pick * (float)s.num_lights);
            light = light < s.num_lights - 1 ? light : (int8)(s.num_lights - 1);  // min as builtins.cl
            int8 shape = 4 * LIGHT_ROWS * light + 8;
            __global const int* light_i = (__global const int*)s.lights;
            int8 first = gather_i(light_i, shape), count = gather_i(light_i, shape + 1);
            float8 area = gather_f((__global const float*)s.lights, shape + 2);
            int8 lmat = gather_i(light_i, shape + 3);
            int8 k = cdf_search_x8(s.light_cdf, first, count, ux);
            float8 c0 = k > 0 ? gather_f(s.light_cdf, first + (k > 0 ? k - 1 : (int8)(0))) : (float8)(0.0f);
            float8 c1 = gather_f(s.light_cdf, first + k);
            float8 t = (ux - c0) / fmax8(c1 - c0, (float8)(FLT_MIN));
            t = t < 0.0f ? (float8)(0.0f) : t;  // clamp as builtins.cl: min(max(t, 0), hi)
            ux = 0x1.fffffep-1f < t ? (float8)(0x1.fffffep-1f) : t;
            int8 ltri = gather_i(s.light_tris, first + k);
            Lambert8 lm = {v3_splat((float3)(0.0f)), gather_v3((__global const float4*)s.materials + 4, MATERIAL_ROWS * lmat),
                           two_sided_x8(&s, lmat)};
            Corners8 lc = gather_corners(&s, ltri);
            float8 lb0, lb1, lb2;
            sample_triangle_bary_x8(ux, uy, &lb0, &lb1, &lb2);
            v3 x = v3_add(v3_add(v3_scale(lc.p0, lb0), v3_scale(lc.p1, lb1)), v3_scale(lc.p2, lb2));
            v3 nl = v3_normalize(v3_cross(v3_sub(lc.p1, lc.p0), v3_sub(lc.p2, lc.p0)));
            v3 to = v3_sub(x, p);
            float8 d2 = v3_dot(to, to);
            float8 dist = sqrt8(d2);
            v3 wi = v3_make(to.x / dist, to.y / dist, to.z / dist);
            int8 lit = nee & (d2 > 0.0f) & ((v3_dot(nl, wi) < 0.0f) | lm.two_sided);
            float8 pdf = area_light_pdf_x8(p, x, nl, area);
            lit = lit & (pdf > 0.0f) & (max3_8(lm.emission) > 0.0f);
            float8 pdf_b;
            v3 f = lambert_eval_x8(m, active, n, wo, wi, &pdf_b);
            float8 cos_i = abs8(v3_dot(n, wi));
            lit = lit & (max3_8(f) > 0.0f);
            if (ANY_8(lit)) {
                // spawn_ray_to: every surface blocks a path tracer's shadow ray.
                v3 so = offset_ray_origin_x8(p, perr, ng, v3_sub(x, p));
                RayPacket sr = {so, v3_sub(x, so), (float8)(1.0f - 1e-4f)};
                int8 blocker = (int8)(-1);
                trace_packet_body(&s, &sr, lit, TRACE_VISIBLE, &b1, &b2, &blocker, &unused);
                rays += -(lit.s0 + lit.s1 + lit.s2 + lit.s3 + lit.s4 + lit.s5 + lit.s6 + lit.s7);
                int8 seen = lit & (blocker < 0);
                float8 pdf_l = pdf / (float)s.num_lights;
                float8 w = power_heuristic_x8(pdf_l, pdf_b);
                v3 add = v3_scale(v3_mul(v3_mul(beta, f), lm.emission), cos_i * w / pdf_l);
                L = v3_select(seen, v3_add(L, add), L);
            }
        }

#endif

        // Continue by sampling the Lambertian lobe (u.x would pick the lobe: there is one).
        float8 ux, uy;
        path_rand2_x8(upix, index, seed, depth, 4, ps, &ux, &uy);
        float8 spdf;
        v3 wi = sample_cosine_hemisphere_x8(ux, uy, n, &spdf);
        float8 pdf_b;
        v3 f = lambert_eval_x8(m, active, n, wo, wi, &pdf_b);
        float8 ci = abs8(v3_dot(n, wi));
        v3 weight = v3_make(f.x * ci / pdf_b, f.y * ci / pdf_b, f.z * ci / pdf_b);
        int8 scattered = go & (pdf_b > 0.0f) & (max3_8(weight) > 0.0f);
        ending = ending | (go & !scattered);
        beta = v3_select(scattered, v3_mul(beta, weight), beta);
        prev_pdf = scattered ? pdf_b : prev_pdf;
        prev_delta = scattered ? (int8)(0) : prev_delta;
        prev_p = v3_select(scattered, p, prev_p);
        o = v3_select(scattered, offset_ray_origin_x8(p, perr, ng, wi), o);
        d = v3_select(scattered, wi, d);

        // Russian roulette once RR_DEPTH segments were traced.
        int8 rr = scattered & (depth + 1 >= RR_DEPTH);
        if (ANY_8(rr)) {
            float8 q = fmin8(max3_8(beta), (float8)(0.95f));
            int8 killed = rr & (path_rand_x8(upix, index, seed, depth, 6) >= q);
            ending = ending | killed;
            int8 survived = rr & !killed;
            beta = v3_select(survived, v3_make(beta.x / q, beta.y / q, beta.z / q), beta);
        }
        depth += 1;

        // Completed samples go to the film in each pixel's index order.
        if (ANY_8(ending)) {
            for (int j = 0; j < 8; ++j)
                if (lane_i(ending, j))
                    film_add(accum, accum_comp, lane_i(pixel, j), n_pixels, lane_i(as_int8(index), j),
                             guard_radiance(v3_lane(L, j), &bad));
            done -= ending;  // masks are -1
            busy = busy & !ending;
        }
    }
    report_counters(counters, rays, bad, 0);
}
#endif  // PATH_LANES
