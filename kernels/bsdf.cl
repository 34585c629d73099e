// Scattering for the Monte Carlo methods: every material is a mixture of lobes chosen by their
// weights (a one-sample estimator over the mixture):
//   diffuse   (1 - kr)(1 - kt) kd / pi
//   glossy    (1 - kr)(1 - kt) ks (n + 2) / (2 pi) cos^n         (normalised Phong)
//   reflect   kr       : mirror, or GGX microfacet reflection when roughness > 0
//   transmit  (1 - kr) kt : Snell refraction, or GGX microfacet transmission when roughness > 0
// so the weights never exceed one. Materials with MAT_FRESNEL are dielectrics: reflect and
// transmit are split by the Fresnel term (Walter et al. 2007 for the rough case), tinted by kr, kt.
// Directions: wo towards the viewer, wi towards the light, both unit; sh->ns faces wo.
// Transmitted radiance is scaled by 1/eta^2 (radiance, not importance, is transported).
// requires: types.cl sampling.cl materials.cl

typedef struct {
    float3 wi;
    float3 weight;  // f cos / pdf
    float pdf;      // solid angle; meaningless for delta lobes
    float eta2;     // squared relative index crossed (1 for reflection), for Russian roulette
    bool delta;
} BsdfSample;

// Relative index for light crossing from wo's side into the other side.
inline float relative_eta(__global const Material* m, bool front) {
    float ior = m->ks_ior.w;
    return front ? ior : 1.0f / ior;
}

typedef struct {
    float diffuse, glossy, reflect, transmit;  // selection probabilities, summing to 1 (or all 0)
} LobeChoice;

LobeChoice lobe_choice(__global const Material* m, const SurfaceHit* sh) {
    LobeChoice c;
    float3 kr = material_kr(m, sh), kt = m->kt.xyz;
    if (material_flags(m) & MAT_FRESNEL) {
        c.diffuse = c.glossy = 0.0f;
        c.reflect = 0.5f;  // the split is decided per sample by the Fresnel term
        c.transmit = 0.5f;
        return c;
    }
    float3 local_w = (1.0f - kr) * (1.0f - kt);
    c.diffuse = max3(local_w * material_kd(m, sh));
    c.glossy = max3(local_w * material_ks(m, sh));
    c.reflect = max3(kr);
    c.transmit = max3((1.0f - kr) * kt);
    float sum = c.diffuse + c.glossy + c.reflect + c.transmit;
    if (sum > 0.0f) {
        c.diffuse /= sum;
        c.glossy /= sum;
        c.reflect /= sum;
        c.transmit /= sum;
    }
    return c;
}

inline bool is_smooth(__global const Material* m) { return material_roughness(m) == 0.0f; }

#ifdef HAS_PLASTIC
// Smooth plastic (Mitsuba 3's `plastic`): a dielectric coat over a diffuse base. The coat reflects
// F(cos) of the light as a mirror (tinted by the specular reflectance); the rest enters, scatters
// diffusely below and leaves through the coat:
//   f = kd / (1 - Fdr) * (1 - F(cos_o)) (1 - F(cos_i)) / (pi eta^2)    (kd Fdr with `nonlinear`)
// where Fdr is the coat's diffuse internal reflectance. The mirror is picked with probability
// F(cos_o) w / (F(cos_o) w + (1 - F(cos_o))(1 - w)), w = mean(tint) / (mean(tint) + mean(kd)).

// Hemispherical average of the dielectric Fresnel reflectance (Egan & Hilgeman 1973 below
// eta = 1, d'Eon & Irving 2011 above).
inline float fresnel_diffuse_reflectance(float eta) {
    if (eta < 1.0f) return -1.4399f * eta * eta + 0.7099f * eta + 0.6681f + 0.0636f / eta;
    float x = 1.0f / eta;
    return 0.919317f + x * (-3.4793f + x * (6.75335f + x * (-7.80989f + x * (4.98554f + x * -1.36881f))));
}

typedef struct {
    float eta;
    float3 tint;     // the coat's specular reflectance
    float3 diffuse;  // f of the base as seen through the coat, before the two (1 - F) factors
    float weight;    // w of the mirror's selection probability
} Plastic;

inline Plastic plastic_at(__global const Material* m, const SurfaceHit* sh) {
    Plastic p;
    p.eta = m->ks_ior.w;
    float r = (p.eta - 1.0f) / (p.eta + 1.0f);
    p.tint = material_kr(m, sh) / (r * r);  // kr holds the reflectance at normal incidence
    float3 kd = material_kd(m, sh);
    float fdr = fresnel_diffuse_reflectance(1.0f / p.eta);
    float3 inner = (material_flags(m) & MAT_NONLINEAR) ? 1.0f - kd * fdr : (float3)(1.0f - fdr);
    p.diffuse = kd / inner * (1.0f / (M_PI_F * p.eta * p.eta));
    float s_mean = (p.tint.x + p.tint.y + p.tint.z) / 3.0f, d_mean = (kd.x + kd.y + kd.z) / 3.0f;
    p.weight = s_mean + d_mean > 0.0f ? s_mean / (s_mean + d_mean) : 0.0f;
    return p;
}

inline float plastic_mirror_probability(const Plastic* p, float fo) {
    float ps = fo * p->weight, pd = (1.0f - fo) * (1.0f - p->weight);
    return ps + pd > 0.0f ? ps / (ps + pd) : 0.0f;
}
#endif

// GGX reflection f for microfacet normal h (without the Fresnel/tint factor).
inline float ggx_reflect_f(float3 n, float3 wo, float3 wi, float3 h, float alpha) {
    float co = dot(n, wo), ci = dot(n, wi);
    return ggx_D(n, h, alpha) * ggx_G1(n, wo, h, alpha) * ggx_G1(n, wi, h, alpha) / (4.0f * co * ci);
}

// GGX transmission f (Walter et al. eq. 21, without (1 - F) and tint), radiance-scaled by 1/eta^2.
inline float ggx_transmit_f(float3 n, float3 wo, float3 wi, float3 h, float alpha, float eta) {
    float co = dot(n, wo), ci = dot(n, wi);
    float ho = dot(h, wo), hi = dot(h, wi);
    float denom = hi + ho / eta;
    return ggx_D(n, h, alpha) * ggx_G1(n, wo, h, alpha) * ggx_G1(n, wi, h, alpha) * fabs(hi * ho) /
           (denom * denom * fabs(ci * co)) / (eta * eta);
}

// Half vector of a refraction pair, on wo's side of the surface (n faces wo).
inline float3 refraction_half(float3 n, float3 wo, float3 wi, float eta) {
    float3 h = normalize(wo + eta * wi);
    return dot(h, n) < 0.0f ? -h : h;
}

// f(wo, wi) of the non-delta lobes and the mixture density of sampling wi.
float3 bsdf_eval(__global const Material* m, const SurfaceHit* sh, float3 wo, float3 wi, float* pdf) {
    *pdf = 0.0f;
    float3 f = (float3)(0.0f);
    if (!material_active_side(m, sh->front)) return f;
    float3 n = sh->ns;
    float co = dot(n, wo), ci = dot(n, wi);
    if (co <= 0.0f) return f;
#ifdef HAS_PLASTIC
    if (material_flags(m) & MAT_PLASTIC) {
        if (!(ci > 0.0f && dot(sh->ng, wi) > 0.0f)) return f;
        Plastic p = plastic_at(m, sh);
        float fo = fresnel_dielectric(co, p.eta), fi = fresnel_dielectric(ci, p.eta);
        *pdf = (1.0f - plastic_mirror_probability(&p, fo)) * pdf_cosine_hemisphere(n, wi);
        return p.diffuse * ((1.0f - fo) * (1.0f - fi));
    }
#endif
    LobeChoice c = lobe_choice(m, sh);
    float3 kr = material_kr(m, sh), kt = m->kt.xyz;
    bool fresnel = material_flags(m) & MAT_FRESNEL;
    bool reflection = ci > 0.0f && dot(sh->ng, wi) > 0.0f;
    if (reflection) {
        float3 local_w = (1.0f - kr) * (1.0f - kt);
        if (c.diffuse > 0.0f) {
            f += local_w * material_kd(m, sh) * (1.0f / M_PI_F);
            *pdf += c.diffuse * pdf_cosine_hemisphere(n, wi);
        }
        if (c.glossy > 0.0f) {
            float exponent = m->kd_exponent.w;
            float3 axis = reflect_dir(-wo, n);
            float cos_a = fmax(dot(axis, wi), 0.0f);
            f += local_w * material_ks(m, sh) * ((exponent + 2.0f) * (0.5f / M_PI_F) * pow(cos_a, exponent));
            *pdf += c.glossy * pdf_phong_lobe(axis, exponent, wi);
        }
    }
    float alpha = material_roughness(m);
    if (alpha > 0.0f) {
        if (reflection && c.reflect > 0.0f) {
            float3 h = normalize(wo + wi);
            float fr = fresnel ? fresnel_dielectric(dot(wo, h), relative_eta(m, sh->front)) : 1.0f;
            f += (fresnel ? kr * fr : kr) * ggx_reflect_f(n, wo, wi, h, alpha);
            float p = fresnel ? fr : c.reflect;
            *pdf += p * pdf_ggx_normal(n, h, alpha) / (4.0f * fabs(dot(wo, h)));
        }
        if (!reflection && ci < 0.0f && c.transmit > 0.0f) {
            float eta = relative_eta(m, sh->front);
            float3 h = refraction_half(n, wo, wi, eta);
            if (dot(h, wo) > 0.0f && dot(h, wi) < 0.0f) {
                float fr = fresnel ? fresnel_dielectric(dot(wo, h), eta) : 0.0f;
                float3 tint = fresnel ? kt * (1.0f - fr) : (1.0f - kr) * kt;
                f += tint * ggx_transmit_f(n, wo, wi, h, alpha, eta);
                float p = fresnel ? 1.0f - fr : c.transmit;
                float denom = dot(h, wi) + dot(h, wo) / eta;
                *pdf += p * pdf_ggx_normal(n, h, alpha) * fabs(dot(h, wi)) / (denom * denom);
            }
        }
    }
    return f;
}

// Samples wi. u.x picks the lobe (and is reused inside it), u.yz sample the direction.
BsdfSample bsdf_sample(__global const Material* m, const SurfaceHit* sh, float3 wo, float3 u) {
    BsdfSample bs;
    bs.weight = (float3)(0.0f);
    bs.pdf = 0.0f;
    bs.eta2 = 1.0f;
    bs.delta = false;
    bs.wi = sh->ns;
    if (!material_active_side(m, sh->front)) return bs;
    float3 n = sh->ns;
    float co = dot(n, wo);
    if (co <= 0.0f) return bs;
    float2 uv = u.yz;
#ifdef HAS_PLASTIC
    if (material_flags(m) & MAT_PLASTIC) {
        Plastic p = plastic_at(m, sh);
        float fo = fresnel_dielectric(co, p.eta);
        float ps = plastic_mirror_probability(&p, fo);
        if (u.x < ps) {
            bs.wi = reflect_dir(-wo, n);
            bs.weight = p.tint * (fo / ps);
            bs.pdf = ps;
            bs.delta = true;
            return bs;
        }
        float q;
        bs.wi = sample_cosine_hemisphere(uv, n, &q);
        float3 f = bsdf_eval(m, sh, wo, bs.wi, &bs.pdf);
        if (bs.pdf > 0.0f) bs.weight = f * dot(n, bs.wi) / bs.pdf;
        return bs;
    }
#endif
    LobeChoice c = lobe_choice(m, sh);
    bool fresnel = material_flags(m) & MAT_FRESNEL;
    float alpha = material_roughness(m);
    float eta = relative_eta(m, sh->front);
    float3 kr = material_kr(m, sh), kt = m->kt.xyz;
    if (fresnel && alpha == 0.0f) {
        // Smooth dielectric: reflect with probability F, else refract; both delta.
        float fr = fresnel_dielectric(co, eta);
        bs.delta = true;
        bs.pdf = 1.0f;
        if (u.x < fr) {
            bs.wi = reflect_dir(-wo, n);
            bs.weight = kr;
        } else {
            refract_dir(-wo, n, 1.0f / eta, &bs.wi);  // fr < 1 here, so no total internal reflection
            bs.weight = kt / (eta * eta);
            bs.eta2 = eta * eta;
        }
        return bs;
    }
    if (fresnel) {
        // Rough dielectric: a microfacet normal, then the Fresnel term at it picks the event.
        float pdf_h;
        float3 h = sample_ggx_normal(uv, n, alpha, &pdf_h);
        float ho = dot(h, wo);
        if (ho <= 0.0f) return bs;
        float fr = fresnel_dielectric(ho, eta);
        if (u.x < fr) {
            bs.wi = reflect_dir(-wo, h);
            if (dot(n, bs.wi) <= 0.0f) return bs;  // reflected off the facet into the surface
        } else if (!refract_dir(-wo, h, 1.0f / eta, &bs.wi) || dot(n, bs.wi) >= 0.0f) {
            return bs;
        }
    } else {
        float x = u.x;
        if (x < c.diffuse) {
            float p;
            bs.wi = sample_cosine_hemisphere(uv, n, &p);
        } else if ((x -= c.diffuse) < c.glossy) {
            float p;
            bs.wi = sample_phong_lobe(uv, reflect_dir(-wo, n), m->kd_exponent.w, &p);
        } else if ((x -= c.glossy) < c.reflect) {
            if (alpha == 0.0f) {
                bs.wi = reflect_dir(-wo, n);
                bs.weight = kr / c.reflect;
                bs.pdf = c.reflect;
                bs.delta = true;
                return bs;
            }
            float pdf_h;
            float3 h = sample_ggx_normal(uv, n, alpha, &pdf_h);
            if (dot(h, wo) <= 0.0f) return bs;
            bs.wi = reflect_dir(-wo, h);
            if (dot(n, bs.wi) <= 0.0f) return bs;
        } else if (c.transmit > 0.0f) {
            if (alpha == 0.0f) {
                bs.delta = true;
                bs.pdf = c.transmit;
                if (refract_dir(-wo, n, 1.0f / eta, &bs.wi)) {
                    bs.weight = (1.0f - kr) * kt / (c.transmit * eta * eta);
                    bs.eta2 = eta * eta;
                } else {  // total internal reflection sends the transmitted share back
                    bs.wi = reflect_dir(-wo, n);
                    bs.weight = (1.0f - kr) * kt / c.transmit;
                }
                return bs;
            }
            float pdf_h;
            float3 h = sample_ggx_normal(uv, n, alpha, &pdf_h);
            if (dot(h, wo) <= 0.0f || !refract_dir(-wo, h, 1.0f / eta, &bs.wi) || dot(n, bs.wi) >= 0.0f) return bs;
        } else {
            return bs;
        }
    }
    float3 f = bsdf_eval(m, sh, wo, bs.wi, &bs.pdf);
    float ci = fabs(dot(n, bs.wi));
    if (!(bs.pdf > 0.0f)) return bs;
    bs.weight = f * ci / bs.pdf;
    if (dot(n, bs.wi) < 0.0f) bs.eta2 = eta * eta;
    return bs;
}

// True when the material has no lobe light sampling can reach (pure mirrors and smooth glass).
inline bool bsdf_is_delta(__global const Material* m, const SurfaceHit* sh) {
    LobeChoice c = lobe_choice(m, sh);
    return is_smooth(m) && c.diffuse == 0.0f && c.glossy == 0.0f;
}
