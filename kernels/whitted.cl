// Whitted recursive ray tracing (1979/80) without recursion: every sample owns a fixed-size
// stack of pending (ray, weight, depth) entries. Each hit adds its local term and pushes the
// reflected and transmitted rays, weighted by the enhanced illumination equation
//     I = (1 - kr)(1 - kt) I_local + kr I_reflected + kt I_transmitted.
// With DISTRIBUTED defined this is Cook's distributed ray tracing (slides 22-25) on the same
// structure: each sample jitters its shadow rays over area lights (soft shadows) and its
// reflected and refracted rays about GGX microfacet normals of the material's roughness (glossy
// reflection, blurred refraction); the camera adds lens (depth of field) and time (motion blur).
// Each entry also carries the media its ray is in (kernels/media.cl), so absolute iors refract by
// the ratio of the two sides' indices.
// requires: types.cl sampling.cl camera.cl scene.cl bvh.cl optics.cl lights.cl film.cl media.cl lanes.cl packet.cl

#ifndef MAX_DEPTH
#define MAX_DEPTH 8
#endif
#ifndef WHITTED_STACK
#define WHITTED_STACK 16
#endif

typedef struct {
    Ray ray;
    float3 weight;
    int depth;
    Media media;  // what the ray travels through
} PendingRay;

inline void set_pending(PendingRay* e, Ray ray, float3 weight, int depth, const Media* media) {
    e->ray = ray;
    e->weight = weight;
    e->depth = depth;
    e->media = *media;
}

// Pushes an entry; on a full stack the entry of lowest weight (the new one included) is dropped,
// ties going to the newest, so overflow is deterministic. Returns 1 when something was dropped.
int push_ray(PendingRay* stack, int* top, Ray ray, float3 weight, int depth, const Media* media) {
    if (*top < WHITTED_STACK) {
        set_pending(&stack[*top], ray, weight, depth, media);
        *top += 1;
        return 0;
    }
    int lowest = -1;
    float lowest_w = max3(weight);
    for (int i = 0; i < WHITTED_STACK; ++i) {
        float w = max3(stack[i].weight);
        if (w < lowest_w) {
            lowest_w = w;
            lowest = i;
        }
    }
    if (lowest >= 0) set_pending(&stack[lowest], ray, weight, depth, media);
    return 1;
}

// Normal to mirror or refract about: the shading normal, or in distributed mode a GGX microfacet
// normal drawn around it for rough materials.
inline float3 scatter_normal(const SurfaceHit* sh, __global const Material* m, float3 d, float2 u) {
#ifdef DISTRIBUTED
    float alpha = material_roughness(m);
    if (alpha > 0.0f) {
        float pdf;
        float3 h = sample_ggx_normal(u, sh->ns, alpha, &pdf);
        if (dot(h, d) < 0.0f) return h;  // a facet the ray can see
    }
#endif
    return sh->ns;
}

// Random dimensions of distributed ray tracing: each hit ("event") of a sample draws 6 numbers.
#define DIM_FIRST_EVENT 8
#define DIMS_PER_EVENT 6

inline float2 event_rand2(uint pixel, uint index, uint seed, int event, int k) {
    uint dim = (uint)(DIM_FIRST_EVENT + event * DIMS_PER_EVENT + k);
    return (float2)(rand_unit(pixel, index, dim, seed), rand_unit(pixel, index, dim + 1, seed));
}

// `first`, when not null, is the primary ray's hit found another way (the hybrid method's
// rasterised G-buffer, kernels/hybrid.cl); PRIM_NONE there means the ray left the scene.
// `eye` holds the media around the camera (whitted_eye_media). *overflow counts rays dropped on a
// full stack, *media_overflow media a ray could not record (MEDIA_DEPTH).
float3 whitted_radiance_from(const Scene* s, Ray primary, const Hit* first, const Media* eye, float3 background,
                             float3 ambient, uint pixel, uint index, uint seed, int* rays, int* overflow,
                             int* media_overflow) {
    int event = 0;
    PendingRay stack[WHITTED_STACK];
    int top = 0;
    push_ray(stack, &top, primary, (float3)(1.0f), 0, eye);
    float3 L = (float3)(0.0f);
    while (top > 0) {
        PendingRay e = stack[--top];
        Hit h;
        bool found;
        if (first != 0 && e.depth == 0) {
            h = *first;
            found = h.kind != PRIM_NONE;
        } else {
            *rays += 1;
            found = intersect_scene(s, &e.ray, &h);
        }
        if (!found) {
            L += e.weight * scene_background(s, e.ray.d, background);
            continue;
        }
        SurfaceHit sh = surface_at(s, &e.ray, &h);
        __global const Material* m = &s->materials[sh.material];
        if (!material_active_side(m, sh.front)) continue;  // back of a one-sided surface: black
        float3 d = normalize(e.ray.d);
        float cos_o = -dot(d, sh.ns);
        float3 kr = material_mirror(m, &sh, cos_o), kt = m->kt.xyz;  // conductors: kr times Fresnel
        Media beyond = e.media;  // the media past the surface, for a refracted ray
        int dropped = 0;
        float2 n12 = (float2)(1.0f);  // indices on the near and far side, where they matter
        bool thin = (material_flags(m) & MAT_THIN) != 0;  // a sheet: no medium inside, no bending
        if (!thin && (max3(kt) > 0.0f || (material_flags(m) & MAT_FRESNEL)))
            n12 = interface_iors(s, &sh, &beyond, &dropped);
        if (material_flags(m) & MAT_FRESNEL) {  // a dielectric: the Fresnel term splits kr and kt
            float fr = fresnel_dielectric(cos_o, n12.y / n12.x);
            kr *= fr;
            kt *= 1.0f - fr;
        }
        if (thin) {
            float fr = fresnel_thin(cos_o, m->ks_ior.w);
            kr *= fr;
            kt *= 1.0f - fr;
        }
        // A mask's clear part (1 - opacity) passes the ray on unchanged; the rest is the surface's.
        float opacity = (material_flags(m) & MAT_MASK) ? m->params.w : 1.0f;
        if (opacity < 1.0f && e.depth < MAX_DEPTH)
            *overflow += push_ray(stack, &top, spawn_ray(&sh, d), e.weight * (1.0f - opacity), e.depth + 1, &e.media);
        e.weight *= opacity;
#ifdef DISTRIBUTED
        float2 u_light = event_rand2(pixel, index, seed, event, 0);
        float2 u_reflect = event_rand2(pixel, index, seed, event, 2);
        float2 u_refract = event_rand2(pixel, index, seed, event, 4);
        ++event;
#else
        float2 u_light = (float2)(0.5f), u_reflect = (float2)(0.5f), u_refract = (float2)(0.5f);
#endif
        float3 i_local = material_emission(m, &sh) + ambient * material_kd(m, &sh) + direct_light(s, &sh, -d, true, u_light, rays);
        L += e.weight * (1.0f - kr) * (1.0f - kt) * i_local;
        if (e.depth >= MAX_DEPTH) continue;
#ifdef HAS_REFLECTION
        if (max3(kr) > 0.0f) {
            float3 wr = reflect_dir(d, scatter_normal(&sh, m, d, u_reflect));
            if (dot(wr, sh.ng) <= 0.0f) wr = reflect_dir(d, sh.ng);  // normal too tilted for this ray
            *overflow += push_ray(stack, &top, spawn_ray(&sh, wr), e.weight * kr, e.depth + 1, &e.media);
        }
#endif
#ifdef HAS_REFRACTION
        if (max3(kt) > 0.0f) {
            float3 n = scatter_normal(&sh, m, d, u_refract);
            float3 wt;
            bool through = refract_dir(d, n, n12.x / n12.y, &wt);
            if (!through) wt = reflect_dir(d, n);  // total internal reflection: stays in its medium
            if (thin) wt = d;
            *media_overflow += through ? dropped : 0;
            const Media* media = through ? &beyond : &e.media;
            *overflow += push_ray(stack, &top, spawn_ray(&sh, wt), e.weight * kt, e.depth + 1, media);
        }
#endif
    }
    return L;
}

float3 whitted_radiance(const Scene* s, Ray primary, const Media* eye, float3 background, float3 ambient, uint pixel,
                        uint index, uint seed, int* rays, int* overflow, int* media_overflow) {
    return whitted_radiance_from(s, primary, 0, eye, background, ambient, pixel, index, seed, rays, overflow,
                                 media_overflow);
}

#ifdef HAS_REFRACTION
// The media around the camera, found once per render (clrender/render.py) rather than per pixel:
// written into world[WORLD_EYE_MEDIA] as material indices (int bits). The eye at shutter open;
// a thin lens is taken to lie in one medium. Without transmitting materials there are none.
__kernel void whitted_eye_media(SCENE_PARAMS, __global const Camera* camera, __global float4* world) {
    if (get_global_id(0) != 0) return;
    SCENE_INIT(s);
    int rays = 0;
    Media md = media_around(&s, camera->eye.xyz, 0.0f, &rays);
    world[WORLD_EYE_MEDIA] = as_float4(media_record(&md));
}
#endif

#if LANES > 1
// On the lane core (kernels/lanes.cl, packet.cl; -DLANES=8|16 on CPUs): a work-item renders
// a tile of LANES pixels (lane_tile_pixels), sample by sample. Each sample's camera rays of all lanes are traced
// as one packet (lanes_closest gives every lane the hit intersect_scene would), then each lane
// follows its ray tree from that hit alone (whitted_radiance_from, as the hybrid method does from
// its rasterised hit): the image of one pixel per work-item, bit for bit.
__kernel void render_whitted(SCENE_PARAMS, FILM_PARAMS) {
    LANE_PIXELS(pixel, alive);
    SCENE_INIT(s);
    Camera cam = *camera;
    Media eye = media_from_record(as_int4(world[WORLD_EYE_MEDIA]));
    int rays = 0, bad = 0, overflow = 0, media_overflow = 0;
    FilmLanes film = film_lanes_load(accum, accum_comp, pixel, alive, width * height);
    FOR_EACH_SAMPLE(index) {
        Ray primary[LANES];
        Hit first[LANES];
        lanes_camera_hits(&s, &cam, pixel, alive, width, index, seed, sampler, spp_total, primary, first);
        rays += lane_count(alive);
        v3 L = v3_splat((float3)(0.0f));
        FOR_EACH_LANE(j, alive) {
            v3_set_lane(&L, j, whitted_radiance_from(&s, primary[j], &first[j], &eye, world[0].xyz, world[1].xyz,
                                                     (uint)lane_i(pixel, j), index, seed, &rays, &overflow,
                                                     &media_overflow));
        }
        film_lanes_add(&film, alive, (uintL)(index), guard_radiance_l(L, alive, &bad));
    }
    film_lanes_store(accum, accum_comp, &film, pixel, alive, width * height);
    report_counters(counters, rays, bad, overflow);
    report_medium_overflows(counters, media_overflow);
}
#else
__kernel void render_whitted(SCENE_PARAMS, FILM_PARAMS) {
    FILM_PIXEL(pixel);
    SCENE_INIT(s);
    Camera cam = *camera;
    Media eye = media_from_record(as_int4(world[WORLD_EYE_MEDIA]));
    int rays = 0, bad = 0, overflow = 0, media_overflow = 0;
    FOR_EACH_SAMPLE(index) {
        Ray r = film_camera_ray(&cam, pixel, width, index, seed, sampler, spp_total);
        float3 L = whitted_radiance(&s, r, &eye, world[0].xyz, world[1].xyz, (uint)pixel, index, seed, &rays, &overflow,
                                    &media_overflow);
        FILM_ADD(pixel, index, L, &bad);
    }
    report_counters(counters, rays, bad, overflow);
    report_medium_overflows(counters, media_overflow);
}
#endif
