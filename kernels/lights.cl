// Lights: point lights (intensity in W/sr, inverse-square falloff) and directional lights
// (irradiance in W/m^2). Direct illumination with or without shadow rays.
// requires: types.cl numerics.cl scene.cl bvh.cl materials.cl

// Direction towards light i from p, its distance (INFINITY for directional lights) and the
// irradiance it would deliver on a surface facing it.
inline float3 light_incidence(const Light* l, float3 p, float3* wl, float* dist) {
    if ((int)l->pos_type.w == LIGHT_DIRECTIONAL) {
        *wl = -normalize(l->pos_type.xyz);
        *dist = INFINITY;
        return l->power.xyz;
    }
    float3 to = l->pos_type.xyz - p;
    float d2 = dot(to, to);
    *dist = sqrt(d2);
    *wl = to / *dist;
    return l->power.xyz / d2;
}

// Sum over lights of the local model. With shadows off every light facing the surface is
// assumed visible (ray casting's simplification); with shadows on a shadow segment to each
// light is attenuated by what it crosses.
float3 direct_light(const Scene* s, const SurfaceHit* sh, float3 wv, bool shadows, int* rays) {
    float3 sum = (float3)(0.0f);
    __global const Material* m = &s->materials[sh->material];
    for (int i = 0; i < s->num_lights; ++i) {
        Light l = s->lights[i];
        float3 wl;
        float dist;
        float3 e = light_incidence(&l, sh->p, &wl, &dist);
        float cos_l = dot(sh->ns, wl);
        if (cos_l <= 0.0f || dot(sh->ng, wl) <= 0.0f) continue;
        if (shadows) {
            Ray sr;
            if (isinf(dist)) {
                sr = spawn_ray(sh, wl);
            } else {
                sr = spawn_ray_to(sh, l.pos_type.xyz);
            }
            *rays += 1;
            float3 tr = transmittance(s, sr);
            if (max3(tr) <= 0.0f) continue;
            e *= tr;
        }
        sum += local_brdf_times_irradiance(m, sh->ns, wl, wv, e * cos_l);
    }
    return sum;
}
