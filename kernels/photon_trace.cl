// Photon emission and tracing (slides 30-32): photons leave each light in proportion to its
// power, the power shared equally among them (sample_light_emission in lights.cl); at each hit
// Russian roulette picks reflect / transmit / absorb from the surface's scattering albedo (the
// same BSDF lobes the path tracer samples, bsdf.cl) and rescales the flux so it stays unbiased.
// Photons are recorded at hits on surfaces with a non-specular lobe, typed by their history:
// PHOTON_DIRECT (first hit), PHOTON_CAUSTIC (light, specular+, here), PHOTON_INDIRECT (an earlier
// non-specular bounce). The caller's store mask picks which types are kept.
//
// One work-item traces one photon path and writes its records into its own PHOTON_MAX_DEPTH
// slots, so the order of the records (path, then bounce) does not depend on scheduling;
// photon_count and photon_compact then pack them by a prefix sum (clrender/photon_map.py).
// requires: types.cl sampling.cl scene.cl bvh.cl optics.cl lights.cl bsdf.cl photon_grid.cl

#ifndef PHOTON_MAX_DEPTH
#define PHOTON_MAX_DEPTH 8  // surface interactions a path may have (and slots it may fill)
#endif

#define PHOTON_SALT 0x9407a11u
#define PHOTON_DIMS 8  // random dimensions per bounce

#define PCOUNT_EMITTED 0
#define PCOUNT_ESCAPED 1
#define PCOUNT_ABSORBED 2
#define PCOUNT_STORED 3
#define PCOUNT_RAYS 4
#define PCOUNT_DEPTH_LIMIT 5
#define PCOUNT_NONFINITE 6
#define PCOUNT_SIZE 8

// path_info: records written (low 16 bits) and how the path ended (bits 30-31).
#define PATH_ABSORBED 0u
#define PATH_ESCAPED 1u
#define PATH_DEPTH_LIMIT 2u
#define PATH_LOST 3u  // never emitted (a light of no power) or non-finite flux

inline float photon_rand(uint path, uint bounce, uint k, uint seed) {
    return rand_unit(path, bounce, k, seed ^ PHOTON_SALT);
}

// A lobe light sampling or photon lookups can reach: anything but mirrors, glass and thin sheets.
inline bool has_nondelta_lobe(__global const Material* m, const SurfaceHit* sh) {
    return (bsdf_lobes(m, sh) & BSDF_NONDELTA) != 0;
}

// Light index by power: cdf holds the running sums of the lights' powers, normalised (last = 1).
inline int pick_light(__global const float* cdf, int n, float u, float* prob) {
    int lo = 0, hi = n - 1;
    while (lo < hi) {
        int mid = (lo + hi) >> 1;
        if (cdf[mid] <= u) lo = mid + 1;
        else hi = mid;
    }
    *prob = cdf[lo] - (lo > 0 ? cdf[lo - 1] : 0.0f);
    return lo;
}

#ifdef ILLUM_MAP
// Illumination maps (slide 29, clrender/methods/illumination_map.py): texels over each surface's
// parameterisation, twice (front and back side). Triangle i: an n x n grid over its barycentrics
// (b1, b2), n = tri_n[i]; sphere i: a (u, v) = (longitude, colatitude) grid of sph_res[i] texels.
#define ILLUM_PARAMS                                                                           \
    , __global const int *tri_tex_first, __global const int *tri_tex_n, __global const int *sph_tex_first, \
        __global const int2 *sph_tex_res
#define ILLUM_INIT(L)                                                                          \
    IllumLayout L;                                                                             \
    L.tri_first = tri_tex_first;                                                               \
    L.tri_n = tri_tex_n;                                                                       \
    L.sph_first = sph_tex_first;                                                               \
    L.sph_res = sph_tex_res;
#define ILLUM_NONE 0xffffffffu

typedef struct {
    __global const int* tri_first;
    __global const int* tri_n;
    __global const int* sph_first;
    __global const int2* sph_res;
} IllumLayout;

// The texel a hit falls in (ILLUM_NONE on planes, which have no parameterisation of finite area).
uint illum_texel(const Scene* s, const IllumLayout* L, const Hit* h, const SurfaceHit* sh) {
    uint id = ILLUM_NONE;
#ifdef HAS_TRIANGLES
    if (h->kind == PRIM_TRIANGLE) {
        int n = L->tri_n[h->index];
        int i = clamp((int)(h->b1 * n), 0, n - 1), j = clamp((int)(h->b2 * n), 0, n - 1);
        id = (uint)(L->tri_first[h->index] + i * n + j);
    }
#endif
#ifdef HAS_SPHERES
    if (h->kind == PRIM_SPHERE) {
        float4 sp = sphere_at(s, h->index, sh->time);
        float3 n = normalize(sh->p - sp.xyz);
        float u = 0.5f + atan2pi(n.z, n.x) * 0.5f, v = acospi(clamp(n.y, -1.0f, 1.0f));
        int2 r = L->sph_res[h->index];
        int iu = clamp((int)(u * r.x), 0, r.x - 1), iv = clamp((int)(v * r.y), 0, r.y - 1);
        id = (uint)(L->sph_first[h->index] + iv * r.x + iu);
    }
#endif
    return id == ILLUM_NONE ? id : 2u * id + (sh->front ? 0u : 1u);
}
#else
#define ILLUM_PARAMS
#define ILLUM_INIT(L)
#endif

// Records the photon in slot `slot` of the slot arrays.
inline void photon_write(__global float* pos, __global half* flux, __global uint* dir, __global uint* nrm, uint slot,
                         float3 p, float3 f, int type, float3 wi, float3 ng) {
    vstore3(p, slot, pos);
    vstore_half4_rte((float4)(f, (float)type), slot, flux);
    dir[slot] = oct_encode(wi);
    nrm[slot] = oct_encode(ng);
}

// The photon pass: paths first_path .. first_path + n_paths - 1. Flux is relative: the light's
// power over its pick probability times inv_scale (clrender/photon_map.py: inv_scale is one over
// the lights' total power), so a photon's flux in W is flux * scale / paths emitted.
__kernel void trace_photons(SCENE_PARAMS, __global const float* light_cdf_power, float4 bounds, float inv_scale,
                            uint first_path, uint n_paths, uint seed, int store_mask, __global float* slot_pos,
                            __global half* slot_flux, __global uint* slot_dir, __global uint* slot_nrm,
                            __global uint* path_info, __global int* counters ILLUM_PARAMS) {
    uint gid = get_global_id(0);
    if (gid >= n_paths) return;
    SCENE_INIT(s);
    ILLUM_INIT(layout);
    uint path = first_path + gid;
    uint base = gid * PHOTON_MAX_DEPTH;
    int stored = 0, rays = 0, escaped = 0, absorbed = 0, limit = 0, bad = 0;
    float prob;
    int li = pick_light(light_cdf_power, s.num_lights, photon_rand(path, 0, 0, seed), &prob);
    float4 u = (float4)(photon_rand(path, 0, 1, seed), photon_rand(path, 0, 2, seed), photon_rand(path, 0, 3, seed),
                        photon_rand(path, 0, 4, seed));
    float time = photon_rand(path, 0, 5, seed);
    float3 origin, dir, power;
    bool alive = prob > 0.0f && sample_light_emission(&s, li, u, time, bounds, &origin, &dir, &power);
    float3 flux = alive ? power * (inv_scale / prob) : (float3)(0.0f);
    alive = alive && max3(flux) > 0.0f && isfinite(flux.x + flux.y + flux.z);
    Ray ray;
    ray.o = origin;
    ray.d = dir;
    ray.tmax = INFINITY;
    ray.time = time;
    bool specular_only = true;  // every bounce so far was a delta lobe
    for (int depth = 0; alive; ++depth) {
        if (depth >= PHOTON_MAX_DEPTH) {
            limit = 1;
            break;
        }
        Hit h;
        ++rays;
        if (!intersect_scene(&s, &ray, &h)) {
            escaped = 1;
            break;
        }
        SurfaceHit sh = surface_at(&s, &ray, &h);
        __global const Material* m = &s.materials[sh.material];
        float3 wo = -normalize(ray.d);
        if (material_active_side(m, sh.front) && has_nondelta_lobe(m, &sh)) {
            int type = depth == 0 ? PHOTON_DIRECT : (specular_only ? PHOTON_CAUSTIC : PHOTON_INDIRECT);
            if (store_mask & (1 << type)) {
#ifdef ILLUM_MAP
                uint texel = illum_texel(&s, &layout, &h, &sh);  // the nrm slot holds the texel instead
                if (texel != ILLUM_NONE) {
                    photon_write(slot_pos, slot_flux, slot_dir, slot_nrm, base + stored, sh.p, flux, type, wo, sh.ng);
                    slot_nrm[base + stored] = texel;
                    ++stored;
                }
#else
                photon_write(slot_pos, slot_flux, slot_dir, slot_nrm, base + stored, sh.p, flux, type, wo, sh.ng);
                ++stored;
#endif
            }
        }
        uint b = (uint)depth + 1u;
        float3 ub = (float3)(photon_rand(path, b, 0, seed), photon_rand(path, b, 1, seed), photon_rand(path, b, 2, seed));
        BsdfSample bs = bsdf_sample(m, &sh, wo, ub);
        // Flux, not radiance, crosses a refraction: undo the radiance scaling 1/eta^2.
        float3 w = bs.weight * bs.eta2;
#ifdef HAS_VERTEX_NORMALS
        if (!bs.delta) {  // the adjoint BSDF with shading normals (Veach 1997, 5.3)
            float den = fabs(dot(wo, sh.ng)) * fabs(dot(bs.wi, sh.ns));
            w *= den > 0.0f ? fabs(dot(wo, sh.ns)) * fabs(dot(bs.wi, sh.ng)) / den : 0.0f;
        }
#endif
        // Russian roulette on the albedo of the chosen event: survive with q, flux * w / q.
        float q = fmin(max3(w), 1.0f);
        if (!(q > 0.0f) || photon_rand(path, b, 3, seed) >= q) {
            absorbed = 1;
            break;
        }
        flux *= w / q;
        if (!isfinite(flux.x + flux.y + flux.z)) {
            bad = 1;
            break;
        }
        specular_only = specular_only && bs.delta;
        ray = spawn_ray(&sh, bs.wi);
    }
    uint reason = escaped ? PATH_ESCAPED : (limit ? PATH_DEPTH_LIMIT : (absorbed ? PATH_ABSORBED : PATH_LOST));
    path_info[gid] = (uint)stored | (reason << 30);
    atomic_add(&counters[PCOUNT_EMITTED], 1);
    if (escaped) atomic_add(&counters[PCOUNT_ESCAPED], 1);
    if (absorbed) atomic_add(&counters[PCOUNT_ABSORBED], 1);
    if (limit) atomic_add(&counters[PCOUNT_DEPTH_LIMIT], 1);
    if (bad) atomic_add(&counters[PCOUNT_NONFINITE], 1);
    if (stored) atomic_add(&counters[PCOUNT_STORED], stored);
    atomic_add(&counters[PCOUNT_RAYS], rays);
}

// counts[k] = records of path k whose type is in `mask` (paths at or past n_paths count 0).
__kernel void photon_count(__global const uint* path_info, __global const half* slot_flux, uint n_paths, uint total,
                           int mask, __global uint* counts) {
    uint k = get_global_id(0);
    if (k >= total) return;
    uint c = 0;
    if (k < n_paths) {
        uint n = path_info[k] & 0xffffu;
        for (uint j = 0; j < n; ++j) {
            int type = (int)vload_half(4 * (k * PHOTON_MAX_DEPTH + j) + 3, slot_flux);
            if (mask & (1 << type)) ++c;
        }
    }
    counts[k] = c;
}

// Packs the records of types in `mask` from path k to offsets[k] ... (offsets: scanned counts).
__kernel void photon_compact(__global const uint* path_info, __global const float* slot_pos,
                             __global const half* slot_flux, __global const uint* slot_dir,
                             __global const uint* slot_nrm, uint n_paths, int mask, __global const uint* offsets,
                             uint out_first, __global float* pos, __global half* flux, __global uint* dir,
                             __global uint* nrm) {
    uint k = get_global_id(0);
    if (k >= n_paths) return;
    uint n = path_info[k] & 0xffffu;
    uint at = out_first + offsets[k];
    for (uint j = 0; j < n; ++j) {
        uint slot = k * PHOTON_MAX_DEPTH + j;
        float4 f = vload_half4(slot, slot_flux);
        if (!(mask & (1 << (int)f.w))) continue;
        vstore3(vload3(slot, slot_pos), at, pos);
        vstore_half4(f, at, flux);
        dir[at] = slot_dir[slot];
        nrm[at] = slot_nrm[slot];
        ++at;
    }
}
