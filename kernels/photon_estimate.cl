// Radiance estimates from photon maps, final gathering and the FG map (slides 30-36): what the
// camera passes of photon.cl, illumination_map.cl and sppm.cl read the maps with.
//
// Photon density estimation: reflected radiance at x towards wo is sum_p f(wo, wi_p) Phi_p W(d_p)
// over the photons within r, W a 2-D kernel normalised over the disk: box 1/(pi r^2), cone
// 3/(pi r^2) (1 - d/r) (Jensen's cone filter with k = 1), Epanechnikov 2/(pi r^2) (1 - d^2/r^2).
// k-nearest estimates (PHOTON_K > 0) take r as the distance of the k-th nearest photon within the
// lookup radius. The sphere is flattened to a disk: photons farther than PHOTON_DISK * r off the
// tangent plane or stored on a surface facing another way (dot of the normals under 1/2) are
// skipped: those of an adjacent wall at a corner, of the inside of a thin box, of the back of a
// wall, so light does not leak round edges and corners.
//
// Final gathering (slide 35): FG rays from the non-delta lobes read the global map where they
// land, themselves adding direct light there by a shadow ray. Shadow rays are blocked by every
// surface, glass included: light through glass arrives as caustic photons.
// The camera paths of the photon methods are photon_camera.cl's.
// requires: types.cl sampling.cl camera.cl scene.cl bvh.cl optics.cl lights.cl bsdf.cl film.cl photon_grid.cl photon_trace.cl photon_camera.cl

#define FILTER_BOX 0
#define FILTER_CONE 1
#define FILTER_EPANECHNIKOV 2
#ifndef PHOTON_FILTER
#define PHOTON_FILTER FILTER_BOX
#endif
#ifndef PHOTON_K
#define PHOTON_K 0
#endif
#define KNN_MAX 64  // clrender/scene.py PHOTON_K_MAX
#define PHOTON_DISK 0.25f
#define PHOTON_NORMAL_COS 0.5f

// A photon counts at sh when it lies near sh's tangent plane, on a surface facing the same way.
inline bool photon_on_surface(const PhotonMap* map, uint i, float3 q, const SurfaceHit* sh, float r) {
    return fabs(dot(sh->ng, q - sh->p)) <= PHOTON_DISK * r && dot(oct_decode(map->nrm[i]), sh->ng) >= PHOTON_NORMAL_COS;
}
#define FG_SPECULAR_DEPTH 8  // specular bounces an FG ray may follow to a non-specular surface

#define FG_DIM_FIRST 4096    // FG rays' dimensions: 16 per ray
#define FG_DIMS_PER_RAY 16

// Anything on the segment blocks it (glass too: its light is carried by the caustic map).
inline bool occluded(const Scene* s, Ray r) {
    Hit h;
    return intersect_scene(s, &r, &h);
}

inline float filter_weight(float d2, float r2) {
    float inv = 1.0f / (M_PI_F * r2);
#if PHOTON_FILTER == FILTER_CONE
    return 3.0f * inv * fmax(0.0f, 1.0f - sqrt(d2 / r2));
#elif PHOTON_FILTER == FILTER_EPANECHNIKOV
    return 2.0f * inv * fmax(0.0f, 1.0f - d2 / r2);
#else
    return inv;
#endif
}

// The non-delta BSDF for a photon arriving from wi. Pure Lambertian materials skip bsdf_eval.
typedef struct {
    bool lambert;
    float3 f;  // Lambert: the constant f on the reflecting side
} PhotonBsdf;

inline PhotonBsdf photon_bsdf_prepare(__global const Material* m, const SurfaceHit* sh) {
    PhotonBsdf pb;
    pb.lambert = bsdf_lambert(m, sh, &pb.f);
    return pb;
}

inline float3 photon_bsdf(const PhotonBsdf* pb, __global const Material* m, const SurfaceHit* sh, float3 wo,
                          float3 wi) {
    if (pb->lambert) {
        bool ok = dot(sh->ns, wi) > 0.0f && dot(sh->ng, wi) > 0.0f && dot(sh->ns, wo) > 0.0f;
        return ok ? pb->f : (float3)(0.0f);
    }
    float pdf;
    return bsdf_eval(m, sh, wo, wi, &pdf);
}

// Radiance reflected towards wo at sh by the photons of `map` whose type is in type_mask, within r.
float3 photon_estimate(const PhotonMap* map, __global const Material* m, const SurfaceHit* sh, float3 wo, float r,
                       int type_mask) {
    float3 sum = (float3)(0.0f);
    if (map->count == 0 || !(r > 0.0f) || !material_active_side(m, sh->front)) return sum;
    PhotonBsdf pb = photon_bsdf_prepare(m, sh);
    float r2 = r * r;
    GridIter it;
    grid_begin(map, sh->p, r, &it);
    uint i;
#if PHOTON_K > 0
    // The k nearest in a max-heap on distance, then the estimate over them with r = the k-th distance.
    float hd[KNN_MAX];
    uint hi[KNN_MAX];
    int n = 0;
    while (grid_next(map, &it, &i)) {
        float3 q = photon_position(map, i);
        float d2 = photon_dist2(q, sh->p);
        if (d2 > r2 || !photon_on_surface(map, i, q, sh, r)) continue;
        int type = (int)vload_half(4 * i + 3, map->flux);
        if (!(type_mask & (1 << type))) continue;
        int at;
        if (n < PHOTON_K) {
            at = n++;
            while (at > 0 && hd[(at - 1) >> 1] < d2) {  // sift up
                hd[at] = hd[(at - 1) >> 1];
                hi[at] = hi[(at - 1) >> 1];
                at = (at - 1) >> 1;
            }
        } else {
            if (d2 >= hd[0]) continue;
            at = 0;  // replace the farthest, sift down
            for (;;) {
                int c = 2 * at + 1;
                if (c >= n) break;
                if (c + 1 < n && hd[c + 1] > hd[c]) ++c;
                if (hd[c] <= d2) break;
                hd[at] = hd[c];
                hi[at] = hi[c];
                at = c;
            }
        }
        hd[at] = d2;
        hi[at] = i;
    }
    if (n == 0) return sum;
    float rk2 = n == PHOTON_K ? fmax(hd[0], FLT_MIN) : r2;
    for (int k = 0; k < n; ++k) {
        float4 fl = vload_half4(hi[k], map->flux);
        float3 f = photon_bsdf(&pb, m, sh, wo, oct_decode(map->dir[hi[k]]));
        sum += f * fl.xyz * filter_weight(hd[k], rk2);
    }
#else
    while (grid_next(map, &it, &i)) {
        float3 q = photon_position(map, i);
        float d2 = photon_dist2(q, sh->p);
        if (d2 > r2 || !photon_on_surface(map, i, q, sh, r)) continue;
        float4 fl = vload_half4(i, map->flux);
        if (!(type_mask & (1 << (int)fl.w))) continue;
        float3 f = photon_bsdf(&pb, m, sh, wo, oct_decode(map->dir[i]));
        sum += f * fl.xyz * filter_weight(d2, r2);
    }
#endif
    return sum * map->scale;
}

// Direct light at sh by one shadow ray to one light picked uniformly (u: pick, then the point).
float3 direct_shadow_ray(const Scene* s, __global const Material* m, const SurfaceHit* sh, float3 wo, float3 u,
                         int* rays) {
    if (s->num_lights == 0) return (float3)(0.0f);
    int i = min((int)(u.x * s->num_lights), s->num_lights - 1);
    LightSample ls = sample_one_light(s, i, sh->p, u.yz, sh->time);
    if (!(ls.pdf > 0.0f) || !(max3(ls.li) > 0.0f)) return (float3)(0.0f);
    float pdf_b;
    float3 f = bsdf_eval(m, sh, wo, ls.wi, &pdf_b);
    if (!(max3(f) > 0.0f)) return (float3)(0.0f);
    *rays += 1;
    if (occluded(s, shadow_ray(sh, &ls))) return (float3)(0.0f);
    return f * ls.li * (fabs(dot(sh->ns, ls.wi)) * (float)s->num_lights / ls.pdf);
}

// Radiance arriving at a non-specular point along an FG ray: the ray follows specular bounces to a
// non-specular surface B and returns B's direct light (shadow ray) plus B's global-map estimate
// (all photons after the first bounce, caustic ones included). Emitters it hits add nothing: they
// are direct light or caustics of the gathering point, counted there.
float3 fg_radiance(const Scene* s, const PhotonMap* gmap, float gr, Ray r, uint pixel, uint index, uint seed, uint dim,
                   int* rays) {
    float3 L = (float3)(0.0f), tp = (float3)(1.0f);
    for (int k = 0; k < FG_SPECULAR_DEPTH; ++k) {
        Hit h;
        *rays += 1;
        if (!intersect_scene(s, &r, &h)) break;
        SurfaceHit bh = surface_at(s, &r, &h);
        __global const Material* mb = &s->materials[bh.material];
        if (!material_active_side(mb, bh.front)) break;
        float3 wob = -normalize(r.d);
        uint d = dim + 4u * (uint)k;
        if (has_nondelta_lobe(mb, &bh)) {
            float3 ul = (float3)(pgather_rand(pixel, index, seed, d), pgather_rand(pixel, index, seed, d + 1),
                                 pgather_rand(pixel, index, seed, d + 2));
            L += tp * (direct_shadow_ray(s, mb, &bh, wob, ul, rays) +
                       photon_estimate(gmap, mb, &bh, wob, gr, (1 << PHOTON_CAUSTIC) | (1 << PHOTON_INDIRECT)));
        }
        if (bsdf_nondelta_probability(mb, &bh, wob) >= 1.0f) break;
        float3 ub = (float3)(pgather_rand(pixel, index, seed, d + 3), pgather_rand(pixel, index, seed, d + 64),
                             pgather_rand(pixel, index, seed, d + 65));
        BsdfSample bs = bsdf_sample(mb, &bh, wob, ub);
        if (!bs.delta || !(max3(bs.weight) > 0.0f)) break;
        tp *= bs.weight;
        r = spawn_ray(&bh, bs.wi);
    }
    return L;
}

// Final gathering at sh: n rays drawn from the non-delta lobes of the BSDF (samples of a delta
// lobe count zero: the camera path follows those), each reading fg_radiance.
float3 final_gather(const Scene* s, const PhotonMap* gmap, float gr, __global const Material* m,
                    const SurfaceHit* sh, float3 wo, int n, uint pixel, uint index, uint seed, int* rays) {
    float3 sum = (float3)(0.0f);
    for (int j = 0; j < n; ++j) {
        uint dim = FG_DIM_FIRST + (uint)j * FG_DIMS_PER_RAY * 8u;
        float3 u = (float3)(pgather_rand(pixel, index, seed, dim), pgather_rand(pixel, index, seed, dim + 1),
                            pgather_rand(pixel, index, seed, dim + 2));
        BsdfSample bs = bsdf_sample(m, sh, wo, u);
        if (bs.delta || !(max3(bs.weight) > 0.0f)) continue;
        sum += bs.weight * fg_radiance(s, gmap, gr, spawn_ray(sh, bs.wi), pixel, index, seed, dim + 3, rays);
    }
    return sum / (float)max(n, 1);
}

// FG map (an irradiance cache of FG results): irradiance at sparse points, interpolated at
// Lambertian surfaces. Weights fall off linearly with distance (radius fr), need nearly the same
// normal (cos >= FGMAP_COS) and the same plane (offset along the normal under FGMAP_PLANE * fr).
#define FGMAP_COS 0.95f
#define FGMAP_PLANE 0.1f
#define FGMAP_MIN_WEIGHT 1e-3f

// Interpolated irradiance at (p, n), or false where no cache point is close enough.
bool fg_map_lookup(const PhotonMap* fm, float3 p, float3 n, float fr, float3* E) {
    GridIter it;
    grid_begin(fm, p, fr, &it);
    uint i;
    float wsum = 0.0f;
    float3 sum = (float3)(0.0f);
    float r2 = fr * fr;
    while (grid_next(fm, &it, &i)) {
        float3 q = photon_position(fm, i);
        float d2 = photon_dist2(q, p);
        if (d2 > r2) continue;
        float3 ni = oct_decode(fm->nrm[i]);
        float c = dot(n, ni);
        if (c < FGMAP_COS || fabs(dot(ni, p - q)) > FGMAP_PLANE * fr) continue;
        float w = (1.0f - sqrt(d2 / r2)) * ((c - FGMAP_COS) / (1.0f - FGMAP_COS));
        wsum += w;
        sum += w * vload_half4(i, fm->flux).xyz;
    }
    if (!(wsum > FGMAP_MIN_WEIGHT)) return false;
    *E = sum * (fm->scale / wsum);
    return true;
}

// FG-map points: one per `spacing` x `spacing` pixel block, at the first non-specular surface
// seen through the block's centre (following delta lobes), with the irradiance of n FG rays
// drawn cosine-distributed about the shading normal. type 0 marks a valid point, 7 none.
__kernel void fg_map_points(SCENE_PARAMS, __global const Camera* camera, int width, int height, int spacing,
                            PHOTON_MAP_PARAMS(gmap), float gr, int n, uint seed, __global float* out_pos,
                            __global half* out_flux, __global uint* out_dir, __global uint* out_nrm,
                            __global int* counters) {
    int bw = (width + spacing - 1) / spacing, bh = (height + spacing - 1) / spacing;
    int id = get_global_id(0);
    if (id >= bw * bh) return;
    SCENE_INIT(s);
    PHOTON_MAP_INIT(g, gmap);
    Camera cam = *camera;
    float px = min((float)((id % bw) * spacing) + 0.5f * spacing, (float)width - 0.5f);
    float py = min((float)((id / bw) * spacing) + 0.5f * spacing, (float)height - 0.5f);
    Ray ray = camera_ray(&cam, px, py, (float2)(0.5f), 0.5f);
    uint key = (uint)id ^ 0xf9a90000u;
    int rays = 0;
    bool found = false;
    for (int depth = 0; depth < FG_SPECULAR_DEPTH && !found; ++depth) {
        Hit h;
        ++rays;
        if (!intersect_scene(&s, &ray, &h)) break;
        SurfaceHit sh = surface_at(&s, &ray, &h);
        __global const Material* m = &s.materials[sh.material];
        if (!material_active_side(m, sh.front)) break;
        float3 wo = -normalize(ray.d);
        if (has_nondelta_lobe(m, &sh)) {
            float3 sum = (float3)(0.0f);
            for (int j = 0; j < n; ++j) {
                uint dim = (uint)j * FG_DIMS_PER_RAY * 8u;
                float pdf;
                float3 wi = sample_cosine_hemisphere(
                    (float2)(pgather_rand(key, 0, seed, dim), pgather_rand(key, 0, seed, dim + 1)), sh.ns, &pdf);
                if (!(pdf > 0.0f) || dot(wi, sh.ng) <= 0.0f) continue;
                sum += fg_radiance(&s, &g, gr, spawn_ray(&sh, wi), key, 0, seed, dim + 3, &rays);
            }
            float3 E = sum * (M_PI_F / (float)max(n, 1));  // irradiance: pi times the mean radiance
            vstore3(sh.p, id, out_pos);
            vstore_half4_rte((float4)(E, 0.0f), id, out_flux);
            out_dir[id] = oct_encode(sh.ns);
            out_nrm[id] = oct_encode(sh.ns);
            found = true;
            break;
        }
        float3 u = (float3)(pgather_rand(key, 1, seed, depth), pgather_rand(key, 2, seed, depth),
                            pgather_rand(key, 3, seed, depth));
        BsdfSample bs = bsdf_sample(m, &sh, wo, u);
        if (!bs.delta) break;
        ray = spawn_ray(&sh, bs.wi);
    }
    if (!found) {
        vstore3((float3)(0.0f), id, out_pos);
        vstore_half4((float4)(0.0f, 0.0f, 0.0f, 7.0f), id, out_flux);
        out_dir[id] = 0;
        out_nrm[id] = 0;
    }
    atomic_add(&counters[0], rays);
}
