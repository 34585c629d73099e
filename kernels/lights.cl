// Lights: point lights (intensity in W/sr), directional lights (irradiance in W/m^2) and area
// lights (emissive triangle sets and spheres). One sampling routine serves every method: Whitted
// and ray casting take the fixed sample u = 1/2 (a light is one point to them), distributed ray
// tracing jitters u for soft shadows, the path tracer uses it for next-event estimation.
// requires: types.cl numerics.cl sampling.cl scene.cl bvh.cl optics.cl

typedef struct {
    float3 wi;     // unit direction from the shading point towards the light sample
    float3 point;  // the sample on the light (unused for directional lights)
    float3 li;     // incident radiance along wi; for delta lights intensity / d^2 or irradiance
    float pdf;     // solid-angle density of wi (1 for delta lights), without the pick probability
    bool delta;    // point or directional: cannot be hit by a BSDF-sampled ray
    bool infinite; // directional: the shadow ray has no end point
} LightSample;

#if defined(HAS_AREA_LIGHTS) || defined(HAS_ENV_SAMPLING)
// Index of the first cdf entry >= u among entries lo .. hi of those from `first`, given that
// the answer lies there (binary search, at most log2(hi - lo + 1) steps).
inline int cdf_search_between(__global const float* cdf, int first, int lo, int hi, float u) {
    while (lo < hi) {
        int mid = (lo + hi) >> 1;
        if (cdf[first + mid] < u) lo = mid + 1;
        else hi = mid;
    }
    return lo;
}

// Index of the first cdf entry >= u among count entries.
inline int cdf_search(__global const float* cdf, int first, int count, float u) {
    return cdf_search_between(cdf, first, 0, count - 1, u);
}
#endif

#ifdef HAS_ENV_SAMPLING
// cdf_search's answer from the guide of those entries (clrender/textures.py cdf_guide): the
// search runs between the guide's entries for u's bucket, one or two entries apart where
// cdf_search halved 2^9-2^10 (the museum map's 256 rows and 512 columns).
inline int cdf_search_guided(__global const float* cdf, int first, int count, __global const int* guide, float u) {
    int k = min((int)(u * (float)count), count - 1);
    return cdf_search_between(cdf, first, guide[k], guide[k + 1], u);
}

// The environment as a light of the path tracer (Mitsuba samples its envmap emitter so): a
// lat-long map drawn by the piecewise-constant density over its (s, t) grid that
// clrender/textures.py environment_distribution tabulates, t = 1 - theta / pi and
// s = (1 - phi / pi) / 2 in the map's frame (kernels/envmap.cl's coordinates).

// The map-frame direction of (s, t), and its sin theta.
inline float3 latlong_direction(float s, float t, float* sin_theta) {
    float cos_theta, cos_phi;
    *sin_theta = sin_cos_small(M_PI_F * (1.0f - t), &cos_theta);  // theta in [0, pi], phi in [-pi, pi]
    float sin_phi = sin_cos_small(M_PI_F * (1.0f - 2.0f * s), &cos_phi);
    return (float3)(*sin_theta * sin_phi, cos_theta, *sin_theta * cos_phi);
}

// Solid-angle density of a direction in a cell of probability p_cell of the rows x cols grid:
// the cell's share of the (s, t) square over the solid angle dw = 2 pi^2 sin(theta) ds dt.
inline float latlong_cell_pdf(float p_cell, int rows, int cols, float sin_theta) {
    return sin_theta > 0.0f ? p_cell * (float)(rows * cols) / (2.0f * M_PI_F * M_PI_F * sin_theta) : 0.0f;
}

// Density of map-frame unit direction m at (s, t) = latlong_st(m).
inline float latlong_pdf(__global const float* cdf, float3 m, float2 st) {
    int rows = as_int(cdf[0]), cols = as_int(cdf[1]);
    int i = clamp((int)(st.x * (float)cols), 0, cols - 1), j = clamp((int)(st.y * (float)rows), 0, rows - 1);
    __global const float* marginal = cdf + 2;
    __global const float* row = cdf + 2 + rows + j * cols;
    float p_row = marginal[j] - (j > 0 ? marginal[j - 1] : 0.0f);
    float p_col = row[i] - (i > 0 ? row[i - 1] : 0.0f);
    return latlong_cell_pdf(p_row * p_col, rows, cols, sqrt(m.x * m.x + m.z * m.z));  // (exact near the poles)
}

// Solid-angle density with which sample_environment draws world direction d (any length).
float environment_pdf(const Scene* s, float3 d) {
    float3 m = environment_frame(s->maps.env, d);
    return latlong_pdf(s->maps.env_cdf, m, latlong_st(m));
}

// Radiance arriving along -d (any length) from the environment, and (*pdf) the density with
// which sample_environment draws d: environment_lookup and environment_pdf, the direction's
// (s, t) found once.
float3 environment_arrival(const Scene* s, float3 d, float* pdf) {
    float3 m = environment_frame(s->maps.env, d);
    float2 st = latlong_st(m);
    *pdf = latlong_pdf(s->maps.env_cdf, m, st);
    return latlong_radiance(s->maps.env, s->maps.texels, st);
}

// A direction towards the environment from u: the row by u.x, the column by u.y, each reused
// inside its cell. Its radiance is the map's at the (s, t) drawn, its density the drawn cell's
// (what environment_pdf gives the direction but where rounding moves it across a cell edge).
LightSample sample_environment(const Scene* s, float3 p, float2 u) {
    __global const float* cdf = s->maps.env_cdf;
    int rows = as_int(cdf[0]), cols = as_int(cdf[1]);
    __global const int* guides = (__global const int*)(cdf + 2 + rows + rows * cols);  // rows', then each row's
    int j = cdf_search_guided(cdf, 2, rows, guides, u.x);
    float r0 = j > 0 ? cdf[2 + j - 1] : 0.0f, r1 = cdf[2 + j];
    float fy = clamp((u.x - r0) / fmax(r1 - r0, FLT_MIN), 0.0f, 0x1.fffffep-1f);
    int first = 2 + rows + j * cols;
    int i = cdf_search_guided(cdf, first, cols, guides + (rows + 1) + j * (cols + 1), u.y);
    float c0 = i > 0 ? cdf[first + i - 1] : 0.0f, c1 = cdf[first + i];
    float fx = clamp((u.y - c0) / fmax(c1 - c0, FLT_MIN), 0.0f, 0x1.fffffep-1f);
    float2 st = (float2)(((float)i + fx) / (float)cols, ((float)j + fy) / (float)rows);
    float sin_theta;
    float3 m = latlong_direction(st.x, st.y, &sin_theta);
    __global const Environment* env = s->maps.env;  // back to the world: rot is a rotation
    LightSample ls;
    ls.wi = normalize(m.x * env->rot[0].xyz + m.y * env->rot[1].xyz + m.z * env->rot[2].xyz);
    ls.point = p + ls.wi;
    ls.li = latlong_radiance(env, s->maps.texels, st);
    ls.pdf = latlong_cell_pdf((r1 - r0) * (c1 - c0), rows, cols, sin_theta);
    ls.delta = false;
    ls.infinite = true;
    return ls;
}
#endif

#ifdef HAS_AREA_LIGHTS
// Solid-angle density of reaching point x (unit normal nl) on area light l from p by light sampling.
float area_light_pdf(const Scene* s, const Light* l, float3 p, float3 x, float3 nl, float time) {
    if ((int)l->pos_type.w == LIGHT_AREA_SPHERE) {
#ifdef HAS_SPHERES
        float4 sp = sphere_at(s, as_int(l->shape.x), time);
        return pdf_sphere_solid_angle_dir(p, sp.xyz, sp.w, normalize(x - p));
#endif
    }
    float3 to = x - p;
    float d2 = dot(to, to);
    float cos_l = fabs(dot(nl, to)) / sqrt(d2);
    return cos_l > 0.0f ? d2 / (cos_l * l->shape.z) : 0.0f;
}
#endif

// A point light's cone (Mitsuba's spot): full intensity within beam_width (power.w) of the axis
// (shape.xyz), falling linearly in angle to 0 at cutoff (shape.w). Plain point lights have cutoff
// pi: no cone. w is the unit direction from the light.
inline float spot_falloff(const Light* l, float3 w) {
#ifdef HAS_SPOT_LIGHTS
    float cutoff = l->shape.w, beam = l->power.w;
    if (cutoff >= M_PI_F) return 1.0f;
    float c = dot(l->shape.xyz, w);
    if (!(c > cos(cutoff))) return 0.0f;
    if (c >= cos(beam) || !(cutoff > beam)) return 1.0f;
    return (cutoff - acos(fmin(c, 1.0f))) / (cutoff - beam);
#else
    return 1.0f;
#endif
}

// Samples light i as seen from p at time `time` (u in [0,1)^2).
LightSample sample_one_light(const Scene* s, int i, float3 p, float2 u, float time) {
    Light l = s->lights[i];
    int kind = (int)l.pos_type.w;
    LightSample ls;
    ls.delta = true;
    ls.infinite = false;
    ls.pdf = 1.0f;
    if (kind == LIGHT_DIRECTIONAL) {
        ls.wi = -normalize(l.pos_type.xyz);
        ls.point = p + ls.wi;
        ls.li = l.power.xyz;
        ls.infinite = true;
        return ls;
    }
    if (kind == LIGHT_POINT) {
        float3 to = l.pos_type.xyz - p;
        float d2 = dot(to, to);
        ls.wi = to / sqrt(d2);
        ls.point = l.pos_type.xyz;
        ls.li = l.power.xyz * spot_falloff(&l, -ls.wi) / d2;  // exactly power / d2 without a cone
        return ls;
    }
    ls.delta = false;
    ls.li = (float3)(0.0f);
    ls.pdf = 0.0f;
#ifdef HAS_AREA_LIGHTS
    __global const Material* m = &s->materials[as_int(l.shape.w)];
    float3 x, nl;
    Hit on_light;  // which primitive the sample lies on (textured emission looks it up)
    on_light.kind = PRIM_NONE;
    if (kind == LIGHT_AREA_TRIANGLES) {
#ifdef HAS_TRIANGLES
        int first = as_int(l.shape.x), count = as_int(l.shape.y);
        int k = cdf_search(s->light_cdf, first, count, u.x);
        float c0 = k > 0 ? s->light_cdf[first + k - 1] : 0.0f;
        float c1 = s->light_cdf[first + k];
        u.x = clamp((u.x - c0) / fmax(c1 - c0, FLT_MIN), 0.0f, 0x1.fffffep-1f);  // reuse u.x inside the triangle
        float3 p0, p1, p2;
        triangle_vertices(s, s->light_tris[first + k], time, &p0, &p1, &p2);
        float2 bary;
        x = sample_triangle(u, p0, p1, p2, &bary);
        nl = normalize(cross(p1 - p0, p2 - p0));
        on_light.kind = PRIM_TRIANGLE;
        on_light.index = s->light_tris[first + k];
        on_light.b1 = bary.x;
        on_light.b2 = bary.y;
#endif
    } else {
#ifdef HAS_SPHERES
        float4 sp = sphere_at(s, as_int(l.shape.x), time);
        float pdf;
        float3 w = sample_sphere_solid_angle(u, p, sp.xyz, sp.w, &pdf);
        float t0, t1;
        if (!sphere_roots(p, w, sp.xyz, sp.w, &t0, &t1)) return ls;
        // From a point on the sphere itself (within rounding of its surface) the near root is
        // that point: the light sample is where the ray leaves again.
        bool outside = sphere_seen_from_outside(length(p - sp.xyz), sp.xyz, sp.w);  // the sampler's own test
        x = p + (!outside || !(t0 > 0.0f) ? t1 : t0) * w;
        nl = normalize(x - sp.xyz);
        on_light.kind = PRIM_SPHERE;
        on_light.index = as_int(l.shape.x);
#endif
    }
    float3 to = x - p;
    float d2 = dot(to, to);
    if (!(d2 > 0.0f)) return ls;
    ls.wi = to / sqrt(d2);
    ls.point = x;
    bool front = dot(nl, ls.wi) < 0.0f;  // the light's normal faces the shading point
    if (!material_active_side(m, front)) return ls;
    ls.pdf = area_light_pdf(s, &l, p, x, nl, time);
    if (ls.pdf > 0.0f) ls.li = m->emission.xyz;
#ifdef HAS_TEXTURES
    if (ls.pdf > 0.0f && on_light.kind != PRIM_NONE) {  // textured emission at the sample point
        SurfaceHit at;
        at.p = x;
        at.ng = nl;
        at.material = as_int(l.shape.w);
        texture_surface(&s->maps, m, &on_light, &at);
        ls.li = at.emission;
    }
#endif
#endif
    return ls;
}

// Shadow segment for a light sample: to its point, or along wi without end for directional lights.
inline Ray shadow_ray(const SurfaceHit* sh, const LightSample* ls) {
    return ls->infinite ? spawn_ray(sh, ls->wi) : spawn_ray_to(sh, ls->point);
}

// Whitted's and ray casting's local illumination, each light sampled once at u: Whitted and ray
// casting pass u = 1/2 (an area light is one point to them), distributed ray tracing a jittered u
// (soft shadows). With shadows off every light facing the surface is assumed visible (ray
// casting's simplification); with shadows on a shadow segment to each light is attenuated by
// the transmission colours it crosses.
float3 direct_light(const Scene* s, const SurfaceHit* sh, float3 wv, bool shadows, float2 u, int* rays) {
    float3 sum = (float3)(0.0f);
    __global const Material* m = &s->materials[sh->material];
    if (!material_active_side(m, sh->front)) return sum;
    for (int i = 0; i < s->num_lights; ++i) {
        LightSample ls = sample_one_light(s, i, sh->p, u, sh->time);
        if (!(ls.pdf > 0.0f)) continue;
        float cos_l = dot(sh->ns, ls.wi);
        if (cos_l <= 0.0f || dot(sh->ng, ls.wi) <= 0.0f) continue;
        float3 e = ls.li / ls.pdf;  // irradiance from the light's direction, per unit cosine
        if (shadows) {
#ifdef HAS_SHADOW_MAPS
            float3 tr = (float3)(scene_shadow_visibility(s, i, sh, ls.wi, ls.point));  // scanline: shadow maps
#else
            *rays += 1;
            float3 tr = transmittance(s, shadow_ray(sh, &ls));
#endif
            if (max3(tr) <= 0.0f) continue;
            e *= tr;
        }
        sum += local_brdf_kd_ks(material_kd(m, sh), material_ks(m, sh), m->kd_exponent.w, sh->ns, ls.wi, wv, e * cos_l);
    }
    return sum;
}

// Photon emission (kernels/photon_trace.cl; clrender/photon_map.py light_powers computes the same powers on
// the host for the power-proportional light pick). One photon ray leaves light i: u.xy picks the
// point on the light, u.zw the direction. *power is the light's whole emitted power in W (rgb):
// point 4 pi I (a spot: its cone's solid angle times I times the falloff of each photon's direction,
// whose mean is the spot's power), directional E pi R^2 over the disk of the scene's bounding sphere (bounds = centre,
// radius), area lights pi Le A per emitting side, so with the point uniform by area and the
// direction cosine-distributed every photon of a light carries the same share. Emission textures
// are not applied. *origin is already offset off the light's surface; false when nothing leaves.
bool sample_light_emission(const Scene* s, int i, float4 u, float time, float4 bounds, float3* origin, float3* dir,
                           float3* power) {
    Light l = s->lights[i];
    int kind = (int)l.pos_type.w;
    *power = (float3)(0.0f);
    if (kind == LIGHT_POINT) {
        *origin = l.pos_type.xyz;
#ifdef HAS_SPOT_LIGHTS
        if (l.shape.w < M_PI_F) {  // a spot: uniform in its cone, the falloff carried by the photon
            float cos_cut = cos(l.shape.w);
            float cos_t = 1.0f - u.z * (1.0f - cos_cut);
            float sin_t = sqrt(fmax(0.0f, 1.0f - cos_t * cos_t));
            *dir = frame_to_world(l.shape.xyz, spherical_direction(sin_t, cos_t, 2.0f * M_PI_F * u.w));
            *power = (2.0f * M_PI_F * (1.0f - cos_cut) * spot_falloff(&l, *dir)) * l.power.xyz;
            return true;
        }
#endif
        *dir = sample_uniform_sphere(u.zw);
        *power = (4.0f * M_PI_F) * l.power.xyz;
        return true;
    }
    if (kind == LIGHT_DIRECTIONAL) {
        float3 d = normalize(l.pos_type.xyz);
        float2 disk = sample_concentric_disk(u.xy) * bounds.w;
        *origin = bounds.xyz + frame_to_world(d, (float3)(disk, -bounds.w));  // a disk behind the scene
        *dir = d;
        *power = (M_PI_F * bounds.w * bounds.w) * l.power.xyz;
        return true;
    }
#ifdef HAS_AREA_LIGHTS
    __global const Material* m = &s->materials[as_int(l.shape.w)];
    bool two_sided = (material_flags(m) & MAT_TWO_SIDED) != 0;
    float3 x, n, perr;
    if (kind == LIGHT_AREA_TRIANGLES) {
#ifdef HAS_TRIANGLES
        int first = as_int(l.shape.x), count = as_int(l.shape.y);
        float ux = u.x;
        int k = cdf_search(s->light_cdf, first, count, ux);
        float c0 = k > 0 ? s->light_cdf[first + k - 1] : 0.0f;
        float c1 = s->light_cdf[first + k];
        ux = clamp((ux - c0) / fmax(c1 - c0, FLT_MIN), 0.0f, 0x1.fffffep-1f);
        float3 p0, p1, p2;
        triangle_vertices(s, s->light_tris[first + k], time, &p0, &p1, &p2);
        float2 bary;
        x = sample_triangle((float2)(ux, u.y), p0, p1, p2, &bary);
        float b0 = 1.0f - bary.x - bary.y;
        perr = gamma_n(7) * (fabs(b0 * p0) + fabs(bary.x * p1) + fabs(bary.y * p2));
        n = normalize(cross(p1 - p0, p2 - p0));
#else
        return false;
#endif
    } else {
#ifdef HAS_SPHERES
        float4 sp = sphere_at(s, as_int(l.shape.x), time);
        n = sample_uniform_sphere(u.xy);
        x = sp.xyz + sp.w * n;
        perr = gamma_n(6) * (fabs(sp.xyz) + fabs(x - sp.xyz));
#else
        return false;
#endif
    }
    float2 uw = u.zw;
    if (two_sided) {  // each side emits: pick one, reusing u.z
        bool back = uw.x < 0.5f;
        uw.x = back ? 2.0f * uw.x : 2.0f * uw.x - 1.0f;
        if (back) n = -n;
    }
    float pdf;
    *dir = sample_cosine_hemisphere(uw, n, &pdf);
    if (!(pdf > 0.0f)) return false;
    *origin = offset_ray_origin(x, perr, n, *dir);
    *power = (M_PI_F * l.shape.z * (two_sided ? 2.0f : 1.0f)) * m->emission.xyz;
    return true;
#else
    return false;
#endif
}
