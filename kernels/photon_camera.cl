// The camera paths of the photon-mapping methods (photon, photon + final gathering, illumination
// map, SPPM), written once so that all of them follow the same path with the same random numbers:
// a camera ray followed through specular (delta) bounces, with its throughput beta, adding
// emission and background on the way, to the surfaces where each method estimates light (those
// with a non-delta lobe). A method's loop:
//
//     CameraPath cp = camera_path_start(ray, pixel, index, seed);
//     Hit h;
//     SurfaceHit sh;
//     while (camera_path_hit(s, &cp, background, &rays, &h, &sh)) {
//         ... light estimates at sh (if has_nondelta_lobe), weighted by cp.beta ...
//         if (!camera_path_delta(s, &cp, &sh)) break;
//     }
//     ... cp.L ...
//
// Random dimensions of the vertex at depth d start at PHOTON_DIM_FIRST + d * PHOTON_DIMS_PER_BOUNCE:
// 0-2 the method's own (the shadow ray's light pick and point), 3 the lobe pick, 4-5 the delta
// lobe's direction, 6 Russian roulette.
// requires: types.cl sampling.cl scene.cl bvh.cl optics.cl bsdf.cl photon_trace.cl

#ifndef MAX_DEPTH
#define MAX_DEPTH 8
#endif
#ifndef RR_DEPTH
#define RR_DEPTH 5
#endif
#define PHOTON_DIMS_PER_BOUNCE 8
#define PHOTON_DIM_FIRST 8  // after film.cl's pixel, lens and time dimensions
#define CAMERA_DIM_PICK 3   // the lobe pick: below nondelta_probability picks a non-delta lobe

inline float pgather_rand(uint pixel, uint index, uint seed, uint dim) { return rand_unit(pixel, index, dim, seed); }

// Emitted radiance of a hit towards the viewer, zero on the back of one-sided emitters.
inline float3 surface_emission(const Scene* s, const SurfaceHit* sh) {
    __global const Material* m = &s->materials[sh->material];
    return material_active_side(m, sh->front) ? material_emission(m, sh) : (float3)(0.0f);
}

// One camera sample's path: its next segment, what it has gathered, and its random stream.
typedef struct {
    Ray ray;                  // the next segment to trace
    float3 L;                 // emission and background gathered so far (times beta)
    float3 beta;              // throughput of the next segment
    float3 wo;                // towards the viewer at the last surface hit
    int depth;                // segments traced before the next one
    uint pixel, index, seed;  // random stream (pgather_rand)
} CameraPath;

inline CameraPath camera_path_start(Ray ray, uint pixel, uint index, uint seed) {
    CameraPath cp;
    cp.ray = ray;
    cp.L = (float3)(0.0f);
    cp.beta = (float3)(1.0f);
    cp.wo = -ray.d;
    cp.depth = 0;
    cp.pixel = pixel;
    cp.index = index;
    cp.seed = seed;
    return cp;
}

// Random number k (0-7) of the path's current vertex, in the layout above.
inline float camera_path_rand(const CameraPath* cp, uint k) {
    return pgather_rand(cp->pixel, cp->index, cp->seed,
                        PHOTON_DIM_FIRST + (uint)cp->depth * PHOTON_DIMS_PER_BOUNCE + k);
}

// Traces the next segment (at most MAX_DEPTH in all): adds the background on a miss, else the
// emission of the surface hit (h, sh) and sets cp->wo. True when there is a surface to shade: a
// hit on the active side of its material (the back of a one-sided surface ends the path).
// `first`, when not null, is the first segment's hit found another way (a packet of camera rays:
// kernels/packet.cl lanes_camera_hits); PRIM_NONE there means the ray left the scene.
bool camera_path_hit_from(const Scene* s, CameraPath* cp, float3 background, int* rays, Hit* h, SurfaceHit* sh,
                          const Hit* first) {
    if (cp->depth >= MAX_DEPTH) return false;
    *rays += 1;
    bool found;
    if (first != 0 && cp->depth == 0) {
        *h = *first;
        found = h->kind != PRIM_NONE;
    } else {
        found = intersect_scene(s, &cp->ray, h);
    }
    if (!found) {
        cp->L += cp->beta * scene_background(s, cp->ray.d, background);
        return false;
    }
    *sh = surface_at(s, &cp->ray, h);
    cp->L += cp->beta * surface_emission(s, sh);
    cp->wo = -normalize(cp->ray.d);
    return material_active_side(&s->materials[sh->material], sh->front);
}

inline bool camera_path_hit(const Scene* s, CameraPath* cp, float3 background, int* rays, Hit* h, SurfaceHit* sh) {
    return camera_path_hit_from(s, cp, background, rays, h, sh, 0);
}

// Continues the path from sh along a delta lobe (mirror, glass), Russian roulette from RR_DEPTH
// segments on. The lobe pick (dimension CAMERA_DIM_PICK) picks a non-delta lobe with probability
// nondelta_probability: there the path ends, the caller having estimated those lobes' light at sh
// with the full beta (or, SPPM, having kept sh as its visible point). False when the path ends.
bool camera_path_delta(const Scene* s, CameraPath* cp, const SurfaceHit* sh) {
    __global const Material* m = &s->materials[sh->material];
    if (bsdf_nondelta_probability(m, sh, cp->wo) >= 1.0f) return false;  // no delta lobe: skip the sampling
    float3 u = (float3)(camera_path_rand(cp, CAMERA_DIM_PICK), camera_path_rand(cp, 4), camera_path_rand(cp, 5));
    BsdfSample bs = bsdf_sample(m, sh, cp->wo, u);
    if (!bs.delta || !(max3(bs.weight) > 0.0f)) return false;
    cp->beta *= bs.weight;
    cp->ray = spawn_ray(sh, bs.wi);
    if (cp->depth + 1 >= RR_DEPTH) {
        float q = fmin(max3(cp->beta), 0.95f);
        if (camera_path_rand(cp, 6) >= q) return false;
        cp->beta /= q;
    }
    cp->depth += 1;
    return true;
}
