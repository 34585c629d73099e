// Surface optics: mirror reflection, Snell refraction with total internal reflection, and the
// local Lambert + normalised Phong model of the Whitted ray tracer.
// requires: types.cl

#ifndef M_PI_F
#define M_PI_F 3.14159265358979323846f
#endif

// Mirror direction of incoming direction d (pointing at the surface) about unit normal n.
inline float3 reflect_dir(float3 d, float3 n) { return d - 2.0f * dot(d, n) * n; }

// Refracts unit direction d through unit normal n (facing the incoming side) with relative
// index eta = n_incident / n_transmitted. Returns false on total internal reflection.
bool refract_dir(float3 d, float3 n, float eta, float3* t) {
    float cos_i = -dot(d, n);
    float sin2_t = eta * eta * fmax(0.0f, 1.0f - cos_i * cos_i);
    if (sin2_t >= 1.0f) return false;
    float cos_t = sqrt(1.0f - sin2_t);
    *t = eta * d + (eta * cos_i - cos_t) * n;
    return true;
}

// Local reflection of light arriving from unit direction wl with irradiance E (already
// including the cosine), seen from unit direction wv: Lambert kd/pi plus normalised Phong
// ks (n+2)/(2 pi) cos^n of the angle between the mirrored light direction and the viewer.
// kd and ks are given (textures may vary them over the surface, see material_kd in types.cl).
float3 local_brdf_kd_ks(float3 kd, float3 ks, float exponent, float3 ns, float3 wl, float3 wv, float3 irradiance) {
    float3 f = kd * (1.0f / M_PI_F);
    if (max3(ks) > 0.0f) {
        float cos_a = dot(reflect_dir(-wl, ns), wv);
        if (cos_a > 0.0f) f += ks * ((exponent + 2.0f) * (0.5f / M_PI_F) * pow(cos_a, exponent));
    }
    return f * irradiance;
}

// The same with the material's constant kd and ks.
float3 local_brdf_times_irradiance(__global const Material* m, float3 ns, float3 wl, float3 wv,
                                   float3 irradiance) {
    return local_brdf_kd_ks(m->kd_exponent.xyz, m->ks_ior.xyz, m->kd_exponent.w, ns, wl, wv, irradiance);
}

// Unpolarised Fresnel reflectance of a dielectric; eta = n_transmitted / n_incident.
float fresnel_dielectric(float cos_i, float eta) {
    cos_i = clamp(cos_i, 0.0f, 1.0f);
    float sin2_t = (1.0f - cos_i * cos_i) / (eta * eta);
    if (sin2_t >= 1.0f) return 1.0f;
    float cos_t = sqrt(1.0f - sin2_t);
    float r_par = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    float r_perp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    return 0.5f * (r_par * r_par + r_perp * r_perp);
}
