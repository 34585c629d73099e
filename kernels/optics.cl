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
        if (cos_a > 0.0f) f += ks * ((exponent + 2.0f) * (0.5f / M_PI_F) * unit_pow(cos_a, exponent));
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

// Unpolarised Fresnel reflectance of a conductor of complex relative index eta + i k, per channel
// (the closed form of Mitsuba's and pbrt-v3's conductor, with a^2 + b^2 from one square root).
// Written once: the scalar form (C the cosine's type, F float3) and kernels/lanes.cl's, channel
// by channel (both floatL); CLAMP01, MAX and SQRT are their clamp to [0, 1], fmax and sqrt.
#define DEFINE_FRESNEL_CONDUCTOR(NAME, C, F, CLAMP01, MAX, SQRT)                                   \
    inline F NAME(C cos_i, F eta, F k) {                                                           \
        C c = CLAMP01(cos_i);                                                                      \
        C c2 = c * c, s2 = 1.0f - c2;                                                              \
        F t0 = eta * eta - k * k - s2;                                                             \
        F a2pb2 = SQRT(t0 * t0 + 4.0f * eta * eta * k * k);                                        \
        F a = SQRT(MAX(0.5f * (a2pb2 + t0), (F)(0.0f)));                                           \
        F t1 = a2pb2 + c2, t2 = 2.0f * c * a;                                                      \
        F rs = (t1 - t2) / (t1 + t2);                                                              \
        F t3 = c2 * a2pb2 + s2 * s2, t4 = t2 * s2;                                                 \
        F rp = rs * (t3 - t4) / (t3 + t4);                                                         \
        return 0.5f * (rs + rp);                                                                   \
    }
inline float clamp01(float x) { return clamp(x, 0.0f, 1.0f); }
DEFINE_FRESNEL_CONDUCTOR(fresnel_conductor, float, float3, clamp01, fmax, sqrt)

// Reflectance of a thin dielectric sheet: light bounces between its two faces, so of the F
// reflected by one face the sheet returns R = F + (1 - F)^2 F / (1 - F^2) = 2F / (1 + F) and
// transmits 1 - R straight through (Mitsuba's thindielectric).
// Written once: this scalar form and kernels/lanes.cl's (F the float type, DIELECTRIC its
// fresnel_dielectric).
#define DEFINE_FRESNEL_THIN(NAME, F, DIELECTRIC)                 \
    inline F NAME(F cos_i, F eta) {                              \
        F f = DIELECTRIC(cos_i, eta);                            \
        return f < 1.0f ? 2.0f * f / (1.0f + f) : (F)(1.0f);     \
    }
DEFINE_FRESNEL_THIN(fresnel_thin, float, fresnel_dielectric)

// The mirror coefficient of a reflection at cosine cos_i (to the normal, or to the microfacet
// normal of a rough lobe): kr, scaled by the Fresnel term of a conductor (MAT_CONDUCTOR).
inline float3 material_mirror(__global const Material* m, const SurfaceHit* sh, float cos_i) {
    float3 kr = material_kr(m, sh);
#ifdef HAS_CONDUCTORS
    if (material_flags(m) & MAT_CONDUCTOR) kr *= fresnel_conductor(cos_i, m->eta.xyz, m->k.xyz);
#endif
    return kr;
}
