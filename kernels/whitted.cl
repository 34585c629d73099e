// Whitted recursive ray tracing (1979/80) without recursion: every sample owns a fixed-size
// stack of pending (ray, weight, depth) entries. Each hit adds its local term and pushes the
// reflected and transmitted rays, weighted by the enhanced illumination equation
//     I = (1 - kr)(1 - kt) I_local + kr I_reflected + kt I_transmitted.
// requires: types.cl sampling.cl camera.cl scene.cl bvh.cl materials.cl lights.cl film.cl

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
} PendingRay;

// Pushes an entry; on a full stack the entry of lowest weight (the new one included) is dropped,
// ties going to the newest, so overflow is deterministic. Returns 1 when something was dropped.
int push_ray(PendingRay* stack, int* top, Ray ray, float3 weight, int depth) {
    if (*top < WHITTED_STACK) {
        stack[*top].ray = ray;
        stack[*top].weight = weight;
        stack[*top].depth = depth;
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
    if (lowest >= 0) {
        stack[lowest].ray = ray;
        stack[lowest].weight = weight;
        stack[lowest].depth = depth;
    }
    return 1;
}

float3 whitted_radiance(const Scene* s, Ray primary, float3 background, float3 ambient, int* rays,
                        int* overflow) {
    PendingRay stack[WHITTED_STACK];
    int top = 0;
    push_ray(stack, &top, primary, (float3)(1.0f), 0);
    float3 L = (float3)(0.0f);
    while (top > 0) {
        PendingRay e = stack[--top];
        Hit h;
        *rays += 1;
        if (!intersect_scene(s, &e.ray, &h)) {
            L += e.weight * background;
            continue;
        }
        SurfaceHit sh = surface_at(s, &e.ray, &h);
        __global const Material* m = &s->materials[sh.material];
        if (!material_active_side(m, sh.front)) continue;  // back of a one-sided surface: black
        float3 d = normalize(e.ray.d);
        float3 kr = m->kr.xyz, kt = m->kt.xyz;
        if (material_flags(m) & MAT_FRESNEL) {  // a dielectric: the Fresnel term splits kr and kt
            float fr = fresnel_dielectric(-dot(d, sh.ns), sh.front ? m->ks_ior.w : 1.0f / m->ks_ior.w);
            kr *= fr;
            kt *= 1.0f - fr;
        }
        float3 i_local = m->emission.xyz + ambient * m->kd_exponent.xyz + direct_light(s, &sh, -d, true, rays);
        L += e.weight * (1.0f - kr) * (1.0f - kt) * i_local;
        if (e.depth >= MAX_DEPTH) continue;
#ifdef HAS_REFLECTION
        if (max3(kr) > 0.0f) {
            float3 wr = reflect_dir(d, sh.ns);
            if (dot(wr, sh.ng) <= 0.0f) wr = reflect_dir(d, sh.ng);  // shading normal too tilted
            *overflow += push_ray(stack, &top, spawn_ray(&sh, wr), e.weight * kr, e.depth + 1);
        }
#endif
#ifdef HAS_REFRACTION
        if (max3(kt) > 0.0f) {
            // Entering when the ray hit the front side: eta = n_outside / n_inside.
            float ior = m->ks_ior.w;
            float eta = sh.front ? 1.0f / ior : ior;
            float3 wt;
            if (!refract_dir(d, sh.ns, eta, &wt)) wt = reflect_dir(d, sh.ns);  // total internal reflection
            *overflow += push_ray(stack, &top, spawn_ray(&sh, wt), e.weight * kt, e.depth + 1);
        }
#endif
    }
    return L;
}

__kernel void render_whitted(SCENE_PARAMS, FILM_PARAMS) {
    int pixel = get_global_id(0);
    if (pixel >= width * height) return;
    SCENE_INIT(s);
    Camera cam = *camera;
    int rays = 0, bad = 0, overflow = 0;
    for (uint k = 0; k < sample_count; ++k) {
        uint index = sample_start + k;
        float2 j = pixel_sample(pixel, index, seed, jitter);
        Ray r = camera_ray(&cam, (pixel % width) + j.x, (pixel / width) + j.y);
        float3 L = whitted_radiance(&s, r, world[0].xyz, world[1].xyz, &rays, &overflow);
        film_add(accum, accum_comp, pixel, width * height, index, guard_radiance(L, &bad));
    }
    report_counters(counters, rays, bad, overflow);
}
