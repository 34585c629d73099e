// Scattering for the Monte Carlo methods. Integrators ask a material what it is and never read
// its coefficients: bsdf_eval (f and the density of sampling wi), bsdf_sample, bsdf_lobes (the
// BSDF_* flags of the lobes it has, after pbrt-v4's BxDFFlags) and bsdf_nondelta_probability.
// Most materials are a mixture of lobes chosen by their weights (a one-sample estimator):
//   diffuse   (1 - kr)(1 - kt) kd / pi
//   glossy    (1 - kr)(1 - kt) ks (n + 2) / (2 pi) cos^n         (normalised Phong)
//   reflect   kr       : mirror, or microfacet reflection when roughness > 0 (GGX, or Beckmann
//                        with MAT_BECKMANN); conductors scale kr by their Fresnel term
//   transmit  (1 - kr) kt : Snell refraction, or microfacet transmission when roughness > 0
// so the weights never exceed one. Materials with MAT_FRESNEL are dielectrics: reflect and
// transmit are split by the Fresnel term (Walter et al. 2007 for the rough case), tinted by kr, kt.
// Plastics (MAT_PLASTIC), thin sheets (MAT_THIN) and masks (MAT_MASK, around any of them) have
// their own sections below. Directions: wo towards the viewer, wi towards the light, both unit;
// sh->ns faces wo. Transmitted radiance is scaled by 1/eta^2 (radiance, not importance).
// Sampling convention every caller relies on: bsdf_sample picks a non-delta lobe exactly when
// u.x < bsdf_nondelta_probability (the photon methods split delta and non-delta paths on it).
// requires: types.cl sampling.cl optics.cl

#define BSDF_DIFFUSE 1
#define BSDF_GLOSSY 2
#define BSDF_SPECULAR 4  // a delta lobe: only sampling the BSDF reaches it
#define BSDF_REFLECTION 8
#define BSDF_TRANSMISSION 16
#define BSDF_NULL 32  // passes light on unchanged (the clear part of a mask)
#define BSDF_NONDELTA (BSDF_DIFFUSE | BSDF_GLOSSY)

typedef struct {
    float3 wi;
    float3 weight;  // f cos / pdf
    float pdf;      // solid angle; meaningless for delta lobes
    float eta2;     // squared relative index crossed (1 for reflection), for Russian roulette
    bool delta;
    int lobe;       // BSDF_* flags of the sampled lobe (0 when nothing was sampled)
} BsdfSample;

// What a sample that found nothing carries: zero weight, no lobe. (Filled through a pointer: an
// inlined function returning a large struct leaves llvm.experimental.noalias.scope.decl behind,
// which Oclgrind's interpreter does not know.)
inline void no_sample(BsdfSample* bs, float3 n) {
    bs->wi = n;
    bs->weight = (float3)(0.0f);
    bs->pdf = 0.0f;
    bs->eta2 = 1.0f;
    bs->delta = false;
    bs->lobe = 0;
}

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

// --- microfacet distributions -------------------------------------------------------------------

typedef struct {
    float alpha;
    bool beckmann;  // else GGX
#ifdef HAS_ANISOTROPIC
    bool anisotropic;
    float alpha_v;  // alpha is then along s, alpha_v along t
    float3 s, t;    // the tangent frame: s = dp/du made orthogonal to the shading normal
#endif
} Microfacet;

inline Microfacet material_microfacet(__global const Material* m, const SurfaceHit* sh) {
    Microfacet d;
    d.alpha = material_roughness(m);
    d.beckmann = (material_flags(m) & MAT_BECKMANN) != 0;
#ifdef HAS_ANISOTROPIC
    d.anisotropic = false;
    float alpha_v = m->kr.w;
    if (alpha_v > 0.0f && d.alpha > 0.0f) {
        float3 n = sh->ns;
        float3 s = sh->dpdu - n * dot(n, sh->dpdu);
        float l2 = dot(s, s);
        if (l2 > 0.0f) {
            d.anisotropic = true;
            d.alpha_v = alpha_v;
            d.s = s * rsqrt(l2);
            d.t = cross(n, d.s);
        } else {  // no tangent (a sphere's pole): the isotropic alpha of the same area
            d.alpha = sqrt(d.alpha * alpha_v);
        }
    }
#endif
    return d;
}

#ifdef HAS_ANISOTROPIC
inline float3 mf_local(const Microfacet* d, float3 n, float3 v) { return (float3)(dot(v, d->s), dot(v, d->t), dot(v, n)); }
#endif

inline float mf_D(const Microfacet* d, float3 n, float3 h) {
#ifdef HAS_ANISOTROPIC
    if (d->anisotropic) {
        float3 hl = mf_local(d, n, h);
        return d->beckmann ? beckmann_D_aniso(hl, d->alpha, d->alpha_v) : ggx_D_aniso(hl, d->alpha, d->alpha_v);
    }
#endif
#ifdef HAS_BECKMANN
    if (d->beckmann) return beckmann_D(n, h, d->alpha);
#endif
    return ggx_D(n, h, d->alpha);
}

inline float mf_G1(const Microfacet* d, float3 n, float3 v, float3 h) {
#ifdef HAS_ANISOTROPIC
    if (d->anisotropic)
        return microfacet_G1_aniso(mf_local(d, n, v), mf_local(d, n, h), d->alpha, d->alpha_v, d->beckmann);
#endif
#ifdef HAS_BECKMANN
    if (d->beckmann) return beckmann_G1(n, v, h, d->alpha);
#endif
    return ggx_G1(n, v, h, d->alpha);
}

// Density of mf_sample: D(h) cos(h), per solid angle of h.
inline float mf_pdf(const Microfacet* d, float3 n, float3 h) {
#ifdef HAS_ANISOTROPIC
    if (d->anisotropic) return mf_D(d, n, h) * fmax(dot(n, h), 0.0f);
#endif
#ifdef HAS_BECKMANN
    if (d->beckmann) return pdf_beckmann_normal(n, h, d->alpha);
#endif
    return pdf_ggx_normal(n, h, d->alpha);
}

inline float3 mf_sample(const Microfacet* d, float2 u, float3 n, float* pdf) {
#ifdef HAS_ANISOTROPIC
    if (d->anisotropic) {
        float3 hl = sample_microfacet_aniso(u, d->alpha, d->alpha_v, d->beckmann);
        float3 h = normalize(hl.x * d->s + hl.y * d->t + hl.z * n);
        *pdf = mf_pdf(d, n, h);
        return h;
    }
#endif
#ifdef HAS_BECKMANN
    if (d->beckmann) return sample_beckmann_normal(u, n, d->alpha, pdf);
#endif
    return sample_ggx_normal(u, n, d->alpha, pdf);
}

// Microfacet reflection f for microfacet normal h (without the Fresnel/tint factor).
inline float mf_reflect_f(const Microfacet* d, float3 n, float3 wo, float3 wi, float3 h) {
    float co = dot(n, wo), ci = dot(n, wi);
    return mf_D(d, n, h) * mf_G1(d, n, wo, h) * mf_G1(d, n, wi, h) / (4.0f * co * ci);
}

// Microfacet transmission f (Walter et al. eq. 21, without (1 - F) and tint), radiance-scaled by
// 1/eta^2.
inline float mf_transmit_f(const Microfacet* d, float3 n, float3 wo, float3 wi, float3 h, float eta) {
    float co = dot(n, wo), ci = dot(n, wi);
    float ho = dot(h, wo), hi = dot(h, wi);
    float denom = hi + ho / eta;
    return mf_D(d, n, h) * mf_G1(d, n, wo, h) * mf_G1(d, n, wi, h) * fabs(hi * ho) /
           (denom * denom * fabs(ci * co)) / (eta * eta);
}

// Density of reflecting wo to wi about a microfacet normal h that a lobe picked with probability
// p samples (p D cos / (4 |wo.h|), rounded in that order).
inline float mf_reflect_pdf(const Microfacet* d, float p, float3 n, float3 wo, float3 h) {
    return p * mf_pdf(d, n, h) / (4.0f * fabs(dot(wo, h)));
}

// Half vector of a refraction pair, on wo's side of the surface (n faces wo).
inline float3 refraction_half(float3 n, float3 wo, float3 wi, float eta) {
    float3 h = normalize(wo + eta * wi);
    return dot(h, n) < 0.0f ? -h : h;
}

#ifdef HAS_PLASTIC
// --- plastics (Mitsuba 3's `plastic` and `roughplastic`) -----------------------------------------
// A dielectric coat over a diffuse base. The coat reflects F of the light, as a mirror when smooth
// or as microfacet reflection when rough, tinted by the specular reflectance; the rest enters,
// scatters diffusely below and leaves through the coat:
//   f = kd / (1 - Fdr) * T(cos_o) T(cos_i) / (pi eta^2)    (kd Fdr in place of Fdr with `nonlinear`)
// where Fdr is the coat's internal diffuse reflectance and T(cos) what the coat lets through:
// 1 - F(cos) when smooth; for a rough coat both come from microfacet integrals computed on the
// host (clrender/microfacet.py): T in a 64-entry table over cos in [0, 1], stored in the two
// material rows params.z rows after this one, and Fdr in params.w. The specular lobe is picked
// with probability (1 - T(cos_o)) w / ((1 - T(cos_o)) w + T(cos_o) (1 - w)),
// w = mean(tint) / (mean(tint) + mean(kd)); the diffuse lobe is sampled for u.x below the rest.

#define PLASTIC_TABLE_SIZE 64

// Hemispherical average of the dielectric Fresnel reflectance (Egan & Hilgeman 1973 below
// eta = 1, d'Eon & Irving 2011 above). Written once: this scalar form and kernels/path.cl's
// lane-wide one (F the float type).
#define DEFINE_FRESNEL_DIFFUSE_REFLECTANCE(NAME, F)                                                \
    inline F NAME(F eta) {                                                                         \
        F below = -1.4399f * eta * eta + 0.7099f * eta + 0.6681f + 0.0636f / eta;                  \
        F x = 1.0f / eta;                                                                          \
        F above = 0.919317f + x * (-3.4793f + x * (6.75335f + x * (-7.80989f + x * (4.98554f + x * -1.36881f)))); \
        return eta < 1.0f ? below : above;                                                         \
    }
DEFINE_FRESNEL_DIFFUSE_REFLECTANCE(fresnel_diffuse_reflectance, float)

typedef struct {
    float eta;
    float3 tint;     // the coat's specular reflectance
    float3 diffuse;  // f of the base as seen through the coat, before the two T factors
    float weight;    // w of the specular lobe's selection probability
    bool rough;
    Microfacet mf;
    __global const float* table;  // rough: T over cos = i / (PLASTIC_TABLE_SIZE - 1)
} Plastic;

inline Plastic plastic_at(__global const Material* m, const SurfaceHit* sh) {
    Plastic p;
    p.eta = m->ks_ior.w;
    float r = (p.eta - 1.0f) / (p.eta + 1.0f);
    p.tint = material_kr(m, sh) / (r * r);  // kr holds the reflectance at normal incidence
    p.mf = material_microfacet(m, sh);
    p.rough = p.mf.alpha > 0.0f;
    p.table = (__global const float*)(m + as_int(m->params.z));
    float fdr = p.rough ? m->params.w : fresnel_diffuse_reflectance(1.0f / p.eta);
    float3 kd = material_kd(m, sh);
    float3 inner = (material_flags(m) & MAT_NONLINEAR) ? 1.0f - kd * fdr : (float3)(1.0f - fdr);
    p.diffuse = kd / inner * (1.0f / (M_PI_F * p.eta * p.eta));
    float s_mean = (p.tint.x + p.tint.y + p.tint.z) / 3.0f, d_mean = (kd.x + kd.y + kd.z) / 3.0f;
    p.weight = s_mean + d_mean > 0.0f ? s_mean / (s_mean + d_mean) : 0.0f;
    return p;
}

// T(cos): the share of light from direction cos that the coat lets into the base.
inline float plastic_transmittance(const Plastic* p, float c) {
    if (!p->rough) return 1.0f - fresnel_dielectric(c, p->eta);
    float x = clamp(c, 0.0f, 1.0f) * (float)(PLASTIC_TABLE_SIZE - 1);
    int i = min((int)x, PLASTIC_TABLE_SIZE - 2);
    float t = x - (float)i;
    return (1.0f - t) * p->table[i] + t * p->table[i + 1];
}

inline float plastic_specular_probability(const Plastic* p, float t_o) {
    float ps = (1.0f - t_o) * p->weight, pd = t_o * (1.0f - p->weight);
    return ps + pd > 0.0f ? ps / (ps + pd) : 0.0f;
}

float3 plastic_eval(__global const Material* m, const SurfaceHit* sh, float3 wo, float3 wi, float* pdf) {
    float3 n = sh->ns;
    float co = dot(n, wo), ci = dot(n, wi);
    if (!(ci > 0.0f && dot(sh->ng, wi) > 0.0f)) return (float3)(0.0f);
    Plastic p = plastic_at(m, sh);
    float t_o = plastic_transmittance(&p, co);
    float ps = plastic_specular_probability(&p, t_o);
    float3 f = p.diffuse * (t_o * plastic_transmittance(&p, ci));
    *pdf = (1.0f - ps) * pdf_cosine_hemisphere(n, wi);
    if (p.rough) {
        float3 h = normalize(wo + wi);
        float fr = fresnel_dielectric(dot(wo, h), p.eta);
        f += p.tint * (fr * mf_reflect_f(&p.mf, n, wo, wi, h));
        *pdf += mf_reflect_pdf(&p.mf, ps, n, wo, h);
    }
    return f;
}

void plastic_sample(__global const Material* m, const SurfaceHit* sh, float3 wo, float3 u, BsdfSample* bs) {
    float3 n = sh->ns;
    no_sample(bs, n);
    Plastic p = plastic_at(m, sh);
    float co = dot(n, wo);
    float ps = plastic_specular_probability(&p, plastic_transmittance(&p, co));
    if (u.x < 1.0f - ps) {
        float q;
        bs->wi = sample_cosine_hemisphere(u.yz, n, &q);
        bs->lobe = BSDF_DIFFUSE | BSDF_REFLECTION;
    } else if (!p.rough) {
        bs->wi = reflect_dir(-wo, n);
        bs->weight = p.tint * (fresnel_dielectric(co, p.eta) / ps);
        bs->pdf = ps;
        bs->delta = true;
        bs->lobe = BSDF_SPECULAR | BSDF_REFLECTION;
        return;
    } else {
        float pdf_h;
        float3 h = mf_sample(&p.mf, u.yz, n, &pdf_h);
        if (dot(h, wo) <= 0.0f) return;
        bs->wi = reflect_dir(-wo, h);
        if (dot(n, bs->wi) <= 0.0f) return;
        bs->lobe = BSDF_GLOSSY | BSDF_REFLECTION;
    }
    float3 f = plastic_eval(m, sh, wo, bs->wi, &bs->pdf);
    if (bs->pdf > 0.0f) bs->weight = f * dot(n, bs->wi) / bs->pdf;
    return;
}
#endif

// --- the surface BSDF (what is left of a mask's light) -------------------------------------------

// f(wo, wi) of the non-delta lobes and the mixture density of sampling wi.
float3 surface_eval(__global const Material* m, const SurfaceHit* sh, float3 wo, float3 wi, float* pdf) {
    *pdf = 0.0f;
    float3 f = (float3)(0.0f);
    if (!material_active_side(m, sh->front)) return f;
    float3 n = sh->ns;
    float co = dot(n, wo), ci = dot(n, wi);
    if (co <= 0.0f) return f;
#ifdef HAS_PLASTIC
    if (material_flags(m) & MAT_PLASTIC) return plastic_eval(m, sh, wo, wi, pdf);
#endif
#ifdef HAS_THIN
    if (material_flags(m) & MAT_THIN) return f;  // two delta lobes
#endif
    LobeChoice c = lobe_choice(m, sh);
    float3 kt = m->kt.xyz;
    bool fresnel = material_flags(m) & MAT_FRESNEL;
    bool reflection = ci > 0.0f && dot(sh->ng, wi) > 0.0f;
    if (reflection) {
        float3 local_w = (1.0f - material_kr(m, sh)) * (1.0f - kt);
        if (c.diffuse > 0.0f) {
            f += local_w * material_kd(m, sh) * (1.0f / M_PI_F);
            *pdf += c.diffuse * pdf_cosine_hemisphere(n, wi);
        }
        if (c.glossy > 0.0f) {
            float exponent = m->kd_exponent.w;
            float3 axis = reflect_dir(-wo, n);
            float cos_a = fmax(dot(axis, wi), 0.0f);
            f += local_w * material_ks(m, sh) * ((exponent + 2.0f) * (0.5f / M_PI_F) * unit_pow(cos_a, exponent));
            *pdf += c.glossy * pdf_phong_lobe(axis, exponent, wi);
        }
    }
    Microfacet mf = material_microfacet(m, sh);
    if (mf.alpha > 0.0f) {
        if (reflection && c.reflect > 0.0f) {
            float3 h = normalize(wo + wi);
            float fr = fresnel ? fresnel_dielectric(dot(wo, h), relative_eta(m, sh->front)) : 1.0f;
            float3 tint = fresnel ? material_kr(m, sh) * fr : material_mirror(m, sh, dot(wo, h));
            f += tint * mf_reflect_f(&mf, n, wo, wi, h);
            *pdf += mf_reflect_pdf(&mf, fresnel ? fr : c.reflect, n, wo, h);
        }
        if (!reflection && ci < 0.0f && c.transmit > 0.0f) {
            float eta = relative_eta(m, sh->front);
            float3 h = refraction_half(n, wo, wi, eta);
            if (dot(h, wo) > 0.0f && dot(h, wi) < 0.0f) {
                float fr = fresnel ? fresnel_dielectric(dot(wo, h), eta) : 0.0f;
                float3 tint = fresnel ? kt * (1.0f - fr) : (1.0f - material_kr(m, sh)) * kt;
                f += tint * mf_transmit_f(&mf, n, wo, wi, h, eta);
                float p = fresnel ? 1.0f - fr : c.transmit;
                float denom = dot(h, wi) + dot(h, wo) / eta;
                *pdf += p * mf_pdf(&mf, n, h) * fabs(dot(h, wi)) / (denom * denom);
            }
        }
    }
    return f;
}

// Samples wi. u.x picks the lobe (and is reused inside it), u.yz sample the direction.
void surface_sample(__global const Material* m, const SurfaceHit* sh, float3 wo, float3 u, BsdfSample* bs) {
    no_sample(bs, sh->ns);
    if (!material_active_side(m, sh->front)) return;
    float3 n = sh->ns;
    float co = dot(n, wo);
#ifdef HAS_THIN
    if (material_flags(m) & MAT_THIN) {
        // A thin sheet: reflect with probability R, else pass straight through; both delta. Both
        // sides alike, so a view below a tilted shading normal scatters too (as in Mitsuba).
        float r = fresnel_thin(fabs(co), m->ks_ior.w);
        bs->delta = true;
        if (u.x < r) {
            bs->wi = reflect_dir(-wo, n);
            bs->weight = material_kr(m, sh);
            bs->pdf = r;
            bs->lobe = BSDF_SPECULAR | BSDF_REFLECTION;
        } else {
            bs->wi = -wo;
            bs->weight = m->kt.xyz;
            bs->pdf = 1.0f - r;
            bs->lobe = BSDF_SPECULAR | BSDF_TRANSMISSION;
        }
        return;
    }
#endif
    if (co <= 0.0f) return;
    float2 uv = u.yz;
#ifdef HAS_PLASTIC
    if (material_flags(m) & MAT_PLASTIC) {
        plastic_sample(m, sh, wo, u, bs);
        return;
    }
#endif
    float3 kr = material_kr(m, sh), kt = m->kt.xyz;
    LobeChoice c = lobe_choice(m, sh);
    bool fresnel = material_flags(m) & MAT_FRESNEL;
    Microfacet mf = material_microfacet(m, sh);
    float eta = relative_eta(m, sh->front);
    if (fresnel && mf.alpha == 0.0f) {
        // Smooth dielectric: reflect with probability F, else refract; both delta.
        float fr = fresnel_dielectric(co, eta);
        bs->delta = true;
        if (u.x < fr) {
            bs->wi = reflect_dir(-wo, n);
            bs->weight = kr;
            bs->pdf = fr;
            bs->lobe = BSDF_SPECULAR | BSDF_REFLECTION;
        } else {
            refract_dir(-wo, n, 1.0f / eta, &bs->wi);  // fr < 1 here, so no total internal reflection
            bs->weight = kt / (eta * eta);
            bs->eta2 = eta * eta;
            bs->pdf = 1.0f - fr;
            bs->lobe = BSDF_SPECULAR | BSDF_TRANSMISSION;
        }
        return;
    }
    int lobe = BSDF_GLOSSY;  // or diffuse; reflection or transmission is told by wi below
    if (fresnel) {
        // Rough dielectric: a microfacet normal, then the Fresnel term at it picks the event.
        float pdf_h;
        float3 h = mf_sample(&mf, uv, n, &pdf_h);
        float ho = dot(h, wo);
        if (ho <= 0.0f) return;
        float fr = fresnel_dielectric(ho, eta);
        if (u.x < fr) {
            bs->wi = reflect_dir(-wo, h);
            if (dot(n, bs->wi) <= 0.0f) return;  // reflected off the facet into the surface
        } else if (!refract_dir(-wo, h, 1.0f / eta, &bs->wi) || dot(n, bs->wi) >= 0.0f) {
            return;
        }
    } else {
        float x = u.x;
        if (x < c.diffuse) {
            float p;
            bs->wi = sample_cosine_hemisphere(uv, n, &p);
            lobe = BSDF_DIFFUSE;
        } else if ((x -= c.diffuse) < c.glossy) {
            float p;
            bs->wi = sample_phong_lobe(uv, reflect_dir(-wo, n), m->kd_exponent.w, &p);
        } else if ((x -= c.glossy) < c.reflect) {
            if (mf.alpha == 0.0f) {
                bs->wi = reflect_dir(-wo, n);
                bs->weight = material_mirror(m, sh, co) / c.reflect;
                bs->pdf = c.reflect;
                bs->delta = true;
                bs->lobe = BSDF_SPECULAR | BSDF_REFLECTION;
                return;
            }
            float pdf_h;
            float3 h = mf_sample(&mf, uv, n, &pdf_h);
            if (dot(h, wo) <= 0.0f) return;
            bs->wi = reflect_dir(-wo, h);
            if (dot(n, bs->wi) <= 0.0f) return;
        } else if (c.transmit > 0.0f) {
            if (mf.alpha == 0.0f) {
                bs->delta = true;
                bs->pdf = c.transmit;
                if (refract_dir(-wo, n, 1.0f / eta, &bs->wi)) {
                    bs->weight = (1.0f - kr) * kt / (c.transmit * eta * eta);
                    bs->eta2 = eta * eta;
                    bs->lobe = BSDF_SPECULAR | BSDF_TRANSMISSION;
                } else {  // total internal reflection sends the transmitted share back
                    bs->wi = reflect_dir(-wo, n);
                    bs->weight = (1.0f - kr) * kt / c.transmit;
                    bs->lobe = BSDF_SPECULAR | BSDF_REFLECTION;
                }
                return;
            }
            float pdf_h;
            float3 h = mf_sample(&mf, uv, n, &pdf_h);
            if (dot(h, wo) <= 0.0f || !refract_dir(-wo, h, 1.0f / eta, &bs->wi) || dot(n, bs->wi) >= 0.0f) return;
        } else {
            return;
        }
    }
    float3 f = surface_eval(m, sh, wo, bs->wi, &bs->pdf);
    float ci = dot(n, bs->wi);
    if (!(bs->pdf > 0.0f)) return;
    bs->weight = f * fabs(ci) / bs->pdf;
    bs->lobe = lobe | (ci < 0.0f ? BSDF_TRANSMISSION : BSDF_REFLECTION);
    if (ci < 0.0f) bs->eta2 = eta * eta;
    return;
}

// BSDF_* flags of the surface's lobes at sh (0 on the inactive side of a one-sided material).
int surface_lobes(__global const Material* m, const SurfaceHit* sh) {
    if (!material_active_side(m, sh->front)) return 0;
    int rough = is_smooth(m) ? BSDF_SPECULAR : BSDF_GLOSSY;
#ifdef HAS_PLASTIC
    if (material_flags(m) & MAT_PLASTIC) return BSDF_DIFFUSE | rough | BSDF_REFLECTION;
#endif
#ifdef HAS_THIN
    if (material_flags(m) & MAT_THIN) return BSDF_SPECULAR | BSDF_REFLECTION | BSDF_TRANSMISSION;
#endif
    if (material_flags(m) & MAT_FRESNEL) return rough | BSDF_REFLECTION | BSDF_TRANSMISSION;
    LobeChoice c = lobe_choice(m, sh);
    int lobes = 0;
    if (c.diffuse > 0.0f) lobes |= BSDF_DIFFUSE | BSDF_REFLECTION;
    if (c.glossy > 0.0f) lobes |= BSDF_GLOSSY | BSDF_REFLECTION;
    if (c.reflect > 0.0f) lobes |= rough | BSDF_REFLECTION;
    if (c.transmit > 0.0f) lobes |= rough | BSDF_TRANSMISSION;
    return lobes;
}

// The probability that surface_sample picks a non-delta lobe (it does so for u.x below it).
float surface_nondelta_probability(__global const Material* m, const SurfaceHit* sh, float3 wo) {
    int lobes = surface_lobes(m, sh);
    if (!(lobes & BSDF_SPECULAR)) return 1.0f;
    if (!(lobes & BSDF_NONDELTA)) return 0.0f;
#ifdef HAS_PLASTIC
    if (material_flags(m) & MAT_PLASTIC) {  // a smooth coat: the mirror is picked above 1 - ps
        Plastic p = plastic_at(m, sh);
        return 1.0f - plastic_specular_probability(&p, plastic_transmittance(&p, dot(sh->ns, wo)));
    }
#endif
    LobeChoice c = lobe_choice(m, sh);
    return c.diffuse + c.glossy;
}

// --- what integrators call: blends of two surfaces, seen through a mask ---------------------------
// A blend (MAT_BLEND, Mitsuba's blendbsdf) is (1 - w) this record's surface + w its partner's,
// sampled by picking one with those weights; its non-delta draws carry the whole mixture's f and
// pdf (one-sample MIS over the two). To keep the u.x convention, u.x first covers both parts'
// non-delta shares, then both delta shares. A mask of opacity a scatters a of the light by the
// surface and lets 1 - a pass straight through (a delta lobe, BSDF_NULL; sampled for u.x >= a,
// Mitsuba's mask). Shadow rays stop at a mask, as they do in Mitsuba: light through its clear
// part arrives by BSDF sampling.

inline float material_opacity(__global const Material* m) {
#ifdef HAS_MASK
    if (material_flags(m) & MAT_MASK) return m->params.w;
#endif
    return 1.0f;
}

#ifdef HAS_BLEND
inline bool is_blend(__global const Material* m) { return (material_flags(m) & MAT_BLEND) != 0; }
inline __global const Material* blend_partner(__global const Material* m) { return m + as_int(m->k.w); }

// The hit as the partner sees it: textures belong to the blend's first part, so the partner's
// coefficients are its constants (clrender/scene.py puts a textured part first).
inline SurfaceHit partner_hit(__global const Material* m2, const SurfaceHit* sh) {
    SurfaceHit h = *sh;
#ifdef HAS_TEXTURES
    h.kd = m2->kd_exponent.xyz;
    h.ks = m2->ks_ior.xyz;
    h.kr = m2->kr.xyz;
    h.emission = m2->emission.xyz;
#endif
    return h;
}
#endif

float3 blend_eval(__global const Material* m, const SurfaceHit* sh, float3 wo, float3 wi, float* pdf) {
    float3 f = surface_eval(m, sh, wo, wi, pdf);
#ifdef HAS_BLEND
    if (is_blend(m)) {
        float w = m->eta.w, pdf2;
        __global const Material* m2 = blend_partner(m);
        SurfaceHit sh2 = partner_hit(m2, sh);
        float3 f2 = surface_eval(m2, &sh2, wo, wi, &pdf2);
        f = (1.0f - w) * f + w * f2;
        *pdf = (1.0f - w) * *pdf + w * pdf2;
    }
#endif
    return f;
}

void blend_sample(__global const Material* m, const SurfaceHit* sh, float3 wo, float3 u, BsdfSample* bs) {
#ifdef HAS_BLEND
    if (is_blend(m)) {
        __global const Material* m2 = blend_partner(m);
        SurfaceHit sh2 = partner_hit(m2, sh);
        float w = m->eta.w, w1 = 1.0f - w;
        float p1 = surface_nondelta_probability(m, sh, wo), p2 = surface_nondelta_probability(m2, &sh2, wo);
        float x = u.x;
        bool second;
        if (x < w1 * p1) {
            second = false, u.x = x / w1;
        } else if ((x -= w1 * p1) < w * p2) {
            second = true, u.x = x / w;
        } else if ((x -= w * p2) < w1 * (1.0f - p1)) {
            second = false, u.x = p1 + x / w1;
        } else {
            second = true, u.x = p2 + (x - w1 * (1.0f - p1)) / w;
        }
        u.x = fmin(u.x, 0x1.fffffep-1f);
        if (second) {
            surface_sample(m2, &sh2, wo, u, bs);
        } else {
            surface_sample(m, sh, wo, u, bs);
        }
        if (bs->delta) {
            bs->pdf *= second ? w : w1;
        } else if (bs->lobe != 0) {
            float3 f = blend_eval(m, sh, wo, bs->wi, &bs->pdf);
            bs->weight = bs->pdf > 0.0f ? f * fabs(dot(sh->ns, bs->wi)) / bs->pdf : (float3)(0.0f);
        }
        return;
    }
#endif
    surface_sample(m, sh, wo, u, bs);
}

int blend_lobes(__global const Material* m, const SurfaceHit* sh) {
    int lobes = surface_lobes(m, sh);
#ifdef HAS_BLEND
    if (is_blend(m)) {
        SurfaceHit sh2 = partner_hit(blend_partner(m), sh);
        lobes |= surface_lobes(blend_partner(m), &sh2);
    }
#endif
    return lobes;
}

float blend_nondelta_probability(__global const Material* m, const SurfaceHit* sh, float3 wo) {
    float p = surface_nondelta_probability(m, sh, wo);
#ifdef HAS_BLEND
    if (is_blend(m)) {
        SurfaceHit sh2 = partner_hit(blend_partner(m), sh);
        p = (1.0f - m->eta.w) * p + m->eta.w * surface_nondelta_probability(blend_partner(m), &sh2, wo);
    }
#endif
    return p;
}

float3 bsdf_eval(__global const Material* m, const SurfaceHit* sh, float3 wo, float3 wi, float* pdf) {
    float3 f = blend_eval(m, sh, wo, wi, pdf);
#ifdef HAS_MASK
    float a = material_opacity(m);
    *pdf *= a;
    f *= a;
#endif
    return f;
}

BsdfSample bsdf_sample(__global const Material* m, const SurfaceHit* sh, float3 wo, float3 u) {
#ifdef HAS_MASK
    float a = material_opacity(m);
    if (u.x >= a) {
        BsdfSample bs;
        no_sample(&bs, -wo);
        bs.weight = (float3)(1.0f);
        bs.pdf = 1.0f - a;
        bs.delta = true;
        bs.lobe = BSDF_NULL | BSDF_SPECULAR | BSDF_TRANSMISSION;
        return bs;
    }
    u.x /= a;
    BsdfSample bs;
    blend_sample(m, sh, wo, u, &bs);
    bs.pdf *= a;
    return bs;
#else
    BsdfSample bs;
    blend_sample(m, sh, wo, u, &bs);
    return bs;
#endif
}

int bsdf_lobes(__global const Material* m, const SurfaceHit* sh) {
    int lobes = blend_lobes(m, sh);
    if (material_opacity(m) < 1.0f) lobes |= BSDF_NULL | BSDF_SPECULAR | BSDF_TRANSMISSION;
    return lobes;
}

float bsdf_nondelta_probability(__global const Material* m, const SurfaceHit* sh, float3 wo) {
    return material_opacity(m) * blend_nondelta_probability(m, sh, wo);
}

// True when no lobe can be reached by light sampling (mirrors, smooth glass, thin sheets).
inline bool bsdf_is_delta(__global const Material* m, const SurfaceHit* sh) {
    return !(bsdf_lobes(m, sh) & BSDF_NONDELTA);
}

// True when the non-delta part of the BSDF is the Lambertian (1 - kr)(1 - kt) kd / pi (on its
// active side), *f set to it: what the photon estimates may evaluate without bsdf_eval (a smooth
// mixture without glossy lobes; its mirror and refraction are delta lobes no estimate reaches).
inline bool bsdf_lambert(__global const Material* m, const SurfaceHit* sh, float3* f) {
    *f = (1.0f - material_kr(m, sh)) * (1.0f - m->kt.xyz) * material_kd(m, sh) * (1.0f / M_PI_F);
    if (material_flags(m) & (MAT_FRESNEL | MAT_PLASTIC | MAT_THIN | MAT_MASK | MAT_BLEND)) return false;
    return is_smooth(m) && !(bsdf_lobes(m, sh) & BSDF_GLOSSY);
}
