"""kernels/bsdf.cl on PoCL against numpy: Mitsuba's smooth plastic (HAS_PLASTIC).

- eval against the closed form: kd / (1 - Fdr) (1 - F(cos_o)) (1 - F(cos_i)) / (pi eta^2);
- sample against eval and pdf: the mean sample weight of the diffuse part equals the integral
  of f cos over the hemisphere (quadrature of eval), the mirror part is F(cos_o) * tint, and the
  sampled directions follow the pdf (chi-square, clrender.chi2);
- energy: with kd = 1 and a white coat the albedo is 1 to the accuracy of the Fdr fits (0.5 %);
  no direction returns more energy than arrives (kd = 1, nonlinear or not).
"""

from __future__ import annotations

import numpy as np
import pytest

from clrender.device_scene import flatten
from clrender.scene import load_dict
from clrender.testing import float4, run_kernel

SRC = r"""
inline SurfaceHit flat_hit(float3 n) {
    SurfaceHit sh;
    sh.p = (float3)(0.0f);
    sh.perr = (float3)(0.0f);
    sh.ng = n;
    sh.ns = n;
    sh.uv = (float2)(0.0f);
    sh.front = true;
    sh.material = 0;
    sh.time = 0.0f;
#ifdef HAS_ANISOTROPIC
    sh.dpdu = (float3)(0.8f, 0.6f, 0.0f);  // a tangent off the axes
#endif
    return sh;
}

__kernel void eval_k(__global const Material* m, __global const float4* wo, __global const float4* wi,
                     __global float4* out) {
    int i = get_global_id(0);
    SurfaceHit sh = flat_hit((float3)(0.0f, 0.0f, 1.0f));
    float pdf;
    float3 f = bsdf_eval(m, &sh, wo[i].xyz, wi[i].xyz, &pdf);
    out[i] = (float4)(f, pdf);
}

__kernel void sample_k(__global const Material* m, __global const float4* wo, __global const float4* u,
                       __global float4* wi, __global float4* weight) {
    int i = get_global_id(0);
    SurfaceHit sh = flat_hit((float3)(0.0f, 0.0f, 1.0f));
    BsdfSample bs = bsdf_sample(m, &sh, wo[i].xyz, u[i].xyz);
    wi[i] = (float4)(bs.wi, bs.delta ? 1.0f : 0.0f);
    weight[i] = (float4)(bs.weight, bs.pdf);
}
"""


def plastic(**fields):
    spec = {"type": "plastic", **fields}
    scene = load_dict({"camera": {"eye": [0, 0, 5], "look_at": [0, 0, 0]}, "materials": {"p": spec},
                       "shapes": [{"type": "sphere", "material": "p"}]})  # fmt: skip
    return flatten(scene).materials[:1]


def run(device, kernel, arrays, n):
    return run_kernel(SRC, ["bsdf.cl"], kernel, arrays, n, device=device, defines={"HAS_PLASTIC": True})


def fresnel(c, eta):
    c = np.clip(c, 0, 1)
    s2 = (1 - c**2) / eta**2
    ct = np.sqrt(np.maximum(1 - s2, 0))
    rp = (eta * c - ct) / (eta * c + ct)
    rs = (c - eta * ct) / (c + eta * ct)
    return np.where(s2 >= 1, 1.0, 0.5 * (rp**2 + rs**2))


def fdr(eta):
    if eta < 1:
        return -1.4399 * eta**2 + 0.7099 * eta + 0.6681 + 0.0636 / eta
    x = 1 / eta
    return np.polyval([-1.36881, 4.98554, -7.80989, 6.75335, -3.4793, 0.919317], x)


def hemisphere(rng, n):
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:, 2] = np.abs(v[:, 2])
    return v


@pytest.mark.parametrize("nonlinear", [False, True])
def test_eval_is_the_closed_form(device, nonlinear):
    rng = np.random.default_rng(5)
    kd, eta = np.array([0.7, 0.3, 0.1]), 1.6
    mat = plastic(diffuse_reflectance=kd.tolist(), int_ior=1.6, ext_ior=1.0, nonlinear=nonlinear)
    n = 2000
    wo, wi = hemisphere(rng, n), hemisphere(rng, n)
    wi[:100, 2] *= -1  # below the surface: nothing
    out = run(device, "eval_k", [mat, float4(wo), float4(wi), np.zeros((n, 4), np.float32)], n)[-1]
    co, ci = wo[:, 2], wi[:, 2]
    inner = 1 - (kd * fdr(1 / eta) if nonlinear else fdr(1 / eta))
    f = kd / inner * ((1 - fresnel(co, eta)) * (1 - fresnel(ci, eta)) / (np.pi * eta**2))[:, None]
    f[:100] = 0
    np.testing.assert_allclose(out[:, :3], f, rtol=2e-5, atol=1e-7)
    # the pdf: the diffuse share of the lobe choice times cos / pi
    w = 1 / (1 + kd.mean())
    fo = fresnel(co, eta)
    p_mirror = fo * w / (fo * w + (1 - fo) * (1 - w))
    np.testing.assert_allclose(out[100:, 3], ((1 - p_mirror) * ci / np.pi)[100:], rtol=2e-5, atol=1e-7)


def test_sampling_matches_eval_and_the_mirror(device):
    rng = np.random.default_rng(6)
    kd, tint, eta = np.array([0.5, 0.6, 0.2]), np.array([0.9, 0.7, 1.0]), 1.5
    mat = plastic(diffuse_reflectance=kd.tolist(), specular_reflectance=tint.tolist(), int_ior=eta, ext_ior=1.0)
    for cos_o in (0.95, 0.5, 0.12):
        n = 400_000
        wo = np.tile([np.sqrt(1 - cos_o**2), 0, cos_o], (n, 1))
        u = rng.uniform(size=(n, 3))
        wi, weight = run(
            device,
            "sample_k",
            [mat, float4(wo), float4(u), np.zeros((n, 4), np.float32), np.zeros((n, 4), np.float32)],
            n,
        )[-2:]
        delta = wi[:, 3] > 0
        mirror = weight[delta, :3].sum(0) / n
        np.testing.assert_allclose(mirror, fresnel(cos_o, eta) * tint, rtol=0.02)
        np.testing.assert_allclose(wi[delta, :3], np.tile([-wo[0, 0], 0, cos_o], (delta.sum(), 1)), atol=1e-6)
        # the diffuse part's mean weight is the integral of f cos (midpoint quadrature of eval)
        m = 256
        ct, ph = (np.arange(m) + 0.5) / m, 2 * np.pi * (np.arange(2 * m) + 0.5) / (2 * m)
        c, p = np.meshgrid(ct, ph, indexing="ij")
        s = np.sqrt(1 - c**2)
        grid = np.stack([s * np.cos(p), s * np.sin(p), c], -1).reshape(-1, 3)
        k = len(grid)
        f = run(device, "eval_k", [mat, float4(np.tile(wo[0], (k, 1))), float4(grid), np.zeros((k, 4), np.float32)], k)[
            -1
        ]
        integral = (f[:, :3] * grid[:, 2:3]).sum(0) * (1 / m) * (2 * np.pi / (2 * m))  # d(cos) d(phi)
        diffuse = weight[~delta, :3].sum(0) / n
        np.testing.assert_allclose(diffuse, integral, rtol=0.01)


def test_a_white_plastic_conserves_energy(device):
    """kd = 1 under a white coat: albedo F + (1 - F) * (1 - Fdr_ext) / (eta^2 (1 - Fdr_int)) = 1
    to the accuracy of the two Fdr fits; never above 1 + that, linear or nonlinear."""
    rng = np.random.default_rng(7)
    for nonlinear in (False, True):
        mat = plastic(diffuse_reflectance=1.0, int_ior=1.5, ext_ior=1.0, nonlinear=nonlinear)
        for cos_o in (0.9, 0.4, 0.1):
            n = 400_000
            wo = np.tile([np.sqrt(1 - cos_o**2), 0, cos_o], (n, 1))
            u = rng.uniform(size=(n, 3))
            weight = run(
                device,
                "sample_k",
                [mat, float4(wo), float4(u), np.zeros((n, 4), np.float32), np.zeros((n, 4), np.float32)],
                n,
            )[-1]
            albedo = weight[:, :3].mean(0)
            if nonlinear:
                assert (albedo < 1.01).all(), albedo  # Fdr-weighted: no energy gain
            else:
                np.testing.assert_allclose(albedo, 1.0, rtol=0.01)


# --- every material through the one interface: bsdf_eval / bsdf_sample / bsdf_lobes ----------------
# For each material and several viewing angles:
# - chi-square: the non-delta directions bsdf_sample draws follow bsdf_eval's pdf (Mitsuba's test);
# - the share of draws that are non-delta equals the integral of that pdf over the sphere, and the
#   non-delta share of u.x < bsdf_nondelta_probability (the convention the photon methods rely on);
# - each draw's weight is f |cos| / pdf of bsdf_eval at the drawn direction, its pdf eval's pdf;
# - lobe flags: every sampled lobe is among bsdf_lobes, delta exactly when BSDF_SPECULAR;
# - reciprocity f(wo, wi) = f(wi, wo) for the reflecting ones, no energy gain (white furnace).

ALL_DEFINES = {"HAS_PLASTIC": True, "HAS_BECKMANN": True, "HAS_CONDUCTORS": True, "HAS_THIN": True,
               "HAS_MASK": True, "HAS_BLEND": True, "HAS_ANISOTROPIC": True}  # fmt: skip
BSDF_DIFFUSE, BSDF_GLOSSY, BSDF_SPECULAR, BSDF_REFLECTION, BSDF_TRANSMISSION, BSDF_NULL = 1, 2, 4, 8, 16, 32

ALL_SRC = (
    SRC
    + r"""
__kernel void sample_all_k(__global const Material* m, __global const float4* wo, __global float4* u,
                           __global float4* wi, __global float4* weight, __global float4* eval_out,
                           __global int4* info) {
    int i = get_global_id(0);
    SurfaceHit sh = flat_hit((float3)(0.0f, 0.0f, 1.0f));
    BsdfSample bs = bsdf_sample(m, &sh, wo[i].xyz, u[i].xyz);
    wi[i] = (float4)(bs.wi, bs.delta ? 1.0f : 0.0f);
    weight[i] = (float4)(bs.weight, bs.pdf);
    float pdf = 0.0f;
    float3 f = bs.delta ? (float3)(0.0f) : bsdf_eval(m, &sh, wo[i].xyz, bs.wi, &pdf);
    eval_out[i] = (float4)(f, pdf);
    info[i] = (int4)(bs.lobe, bsdf_lobes(m, &sh), 0, 0);
    u[i].w = bsdf_nondelta_probability(m, &sh, wo[i].xyz);
}
"""
)

MATERIALS = {
    "diffuse": {"type": "diffuse", "reflectance": [0.8, 0.5, 0.2]},
    "phong": {"kd": [0.3, 0.3, 0.2], "ks": [0.5, 0.4, 0.3], "exponent": 12.0},
    "au_ggx": {"type": "roughconductor", "material": "Au", "alpha": 0.3},
    "beckmann_conductor": {
        "type": "roughconductor",
        "alpha": 0.25,
        "distribution": "beckmann",
        "eta": [0.2, 0.9, 1.1],
        "k": [3.9, 2.4, 2.1],
    },  # fmt: skip
    "roughplastic_beckmann": {
        "type": "roughplastic",
        "diffuse_reflectance": [0.2, 0.5, 0.8],
        "alpha": 0.2,
        "distribution": "beckmann",
    },  # fmt: skip
    "roughplastic_ggx_nonlinear": {
        "type": "roughplastic",
        "diffuse_reflectance": [0.7, 0.6, 0.1],
        "alpha": 0.45,
        "int_ior": 1.7,
        "nonlinear": True,
    },  # fmt: skip
    "plastic": {"type": "plastic", "diffuse_reflectance": [0.5, 0.2, 0.6]},
    "roughdielectric_beckmann": {
        "type": "roughdielectric",
        "alpha": 0.3,
        "distribution": "beckmann",
        "int_ior": 1.5,
    },  # fmt: skip
    "roughdielectric_ggx": {"type": "roughdielectric", "alpha": 0.2, "int_ior": 1.33},
    "mask": {"type": "diffuse", "reflectance": [0.6, 0.7, 0.8], "opacity": 0.3},
    "thin": {"type": "thindielectric", "int_ior": 1.5},
    "cu": {"type": "conductor", "material": "Cu"},
    "anisotropic_ggx": {"type": "roughconductor", "material": "Ag", "alpha_u": 0.08, "alpha_v": 0.5},
    "anisotropic_beckmann": {"type": "roughconductor", "alpha_u": 0.4, "alpha_v": 0.1, "distribution": "beckmann"},
    "anisotropic_dielectric": {"type": "roughdielectric", "alpha_u": 0.1, "alpha_v": 0.35, "int_ior": 1.5},
    "blend_diffuse_conductor": {
        "type": "blend",
        "weight": 0.3,
        "bsdf_0": {"type": "diffuse", "reflectance": 0.7},
        "bsdf_1": {"type": "roughconductor", "material": "Al", "alpha": 0.25},
    },  # fmt: skip
    "blend_with_deltas": {
        "type": "blend",
        "weight": 0.6,
        "opacity": 0.8,
        "bsdf_0": {"type": "plastic", "diffuse_reflectance": [0.3, 0.6, 0.2]},
        "bsdf_1": {"type": "dielectric", "int_ior": 1.5},
    },  # fmt: skip
}
REFLECTING = {"diffuse", "phong", "au_ggx", "beckmann_conductor", "roughplastic_beckmann",
              "roughplastic_ggx_nonlinear", "plastic", "mask", "blend_diffuse_conductor", "anisotropic_ggx",
              "anisotropic_beckmann"}  # fmt: skip
COS_O = (0.9, 0.45, 0.12)
N_BSDF = 200_000
N_CHI2_BSDF = len(MATERIALS) * len(COS_O)


def material_rows(spec: dict) -> np.ndarray:
    scene = load_dict({"camera": {"eye": [0, 0, 5], "look_at": [0, 0, 0]}, "materials": {"m": spec},
                       "shapes": [{"type": "sphere", "material": "m"}]})  # fmt: skip
    return flatten(scene).materials  # the material, then any tables it points to


def run_all(device, kernel, arrays, n):
    return run_kernel(ALL_SRC, ["bsdf.cl"], kernel, arrays, n, device=device, defines=ALL_DEFINES)


def eval_at(device, mat, wo, dirs):
    k = len(dirs)
    out = run_all(device, "eval_k", [mat, float4(np.tile(wo, (k, 1))), float4(dirs), np.zeros((k, 4), np.float32)], k)
    return out[-1]


def draw(device, mat, cos_o, seed):
    rng = np.random.default_rng(seed)
    n = N_BSDF
    wo = np.array([np.sqrt(1 - cos_o**2), 0.0, cos_o])
    u = np.zeros((n, 4), np.float32)
    u[:, :3] = rng.uniform(size=(n, 3))
    z = lambda: np.zeros((n, 4), np.float32)  # noqa: E731
    _, _, u, wi, weight, ev, info = run_all(
        device, "sample_all_k", [mat, float4(np.tile(wo, (n, 1))), u, z(), z(), z(), np.zeros((n, 4), np.int32)], n
    )
    return wo, u, wi, weight, ev, info


@pytest.mark.parametrize("name", list(MATERIALS))
def test_bsdf_sampling_matches_eval(device, name):
    from clrender import chi2

    mat = material_rows(MATERIALS[name])
    for j, cos_o in enumerate(COS_O):
        wo, u, wi, weight, ev, info = draw(device, mat, cos_o, 100 + j)
        delta = wi[:, 3] > 0
        lobe, lobes = info[:, 0], info[:, 1]
        valid = lobe != 0
        nondelta = valid & ~delta
        assert np.isfinite(weight).all() and (weight[:, :3] >= 0).all()
        # lobe flags: what was sampled is among the material's lobes; delta iff specular
        assert ((lobe & ~lobes[0]) == 0).all() and (lobes == lobes[0]).all()
        np.testing.assert_array_equal(delta[valid], (lobe[valid] & BSDF_SPECULAR) != 0)
        # the convention: non-delta exactly for u.x < bsdf_nondelta_probability
        p_nd = u[:, 3]
        np.testing.assert_array_equal(delta[valid], u[valid, 0] >= p_nd[valid])
        # weights and pdfs of the non-delta draws are bsdf_eval's
        if nondelta.any():
            cos_i = np.abs(wi[nondelta, 2])
            np.testing.assert_allclose(weight[nondelta, 3], ev[nondelta, 3], rtol=1e-4)
            np.testing.assert_allclose(
                weight[nondelta, :3], ev[nondelta, :3] * (cos_i / ev[nondelta, 3])[:, None], rtol=2e-4, atol=1e-6
            )
        if not (lobes[0] & (BSDF_DIFFUSE | BSDF_GLOSSY)):
            assert not nondelta.any()
            continue

        # chi-square of the non-delta directions against eval's pdf over the sphere, in (cos, phi)
        def pdf(c, phi, wo=wo):
            dirs = chi2.cos_theta_phi_to_directions(c.ravel(), phi.ravel(), np.array([0.0, 0.0, 1.0]))
            return eval_at(device, mat, wo, dirs)[:, 3].reshape(c.shape).astype(np.float64)

        domain = chi2.COS_THETA_PHI_SPHERE
        total = chi2.integrate_cells(pdf, domain).sum()
        share = nondelta.mean()
        # the pdf's integral is the chance of a non-delta draw (binomial spread + quadrature error)
        assert abs(share - total) < 5 * np.sqrt(total * (1 - total) / N_BSDF) + 3e-3 * total, (cos_o, share, total)
        s = chi2.directions_to_cos_theta_phi(wi[nondelta, :3].astype(np.float64), np.array([0.0, 0.0, 1.0]))
        result = chi2.chi2_test(
            s, lambda c, phi, total=total: pdf(c, phi) / total, domain, alpha=0.01, n_tests=N_CHI2_BSDF
        )
        assert result.ok, f"{name} at cos {cos_o}: {result.message}"


@pytest.mark.parametrize("name", sorted(REFLECTING))
def test_bsdf_reciprocity(device, name):
    rng = np.random.default_rng(11)
    mat = material_rows(MATERIALS[name])
    n = 4000
    a, b = hemisphere(rng, n), hemisphere(rng, n)
    z = np.zeros((n, 4), np.float32)
    fab = run_all(device, "eval_k", [mat, float4(a), float4(b), z], n)[-1][:, :3]
    fba = run_all(device, "eval_k", [mat, float4(b), float4(a), z.copy()], n)[-1][:, :3]
    np.testing.assert_allclose(fab, fba, rtol=2e-4, atol=1e-6)


@pytest.mark.parametrize("name", list(MATERIALS))
def test_bsdf_white_furnace(device, name):
    """Made white (every reflectance and transmittance 1), no material returns more light than
    arrives: the mean sample weight (the albedo) is at most 1 at every angle; lossless ones keep
    all of it (smooth and thin dielectrics, white mirrors, the mask's clear part)."""
    spec = dict(MATERIALS[name])
    for key in ("reflectance", "diffuse_reflectance", "kd"):
        if key in spec:
            spec[key] = 1.0
    if "ks" in spec:
        spec["kd"], spec["ks"] = 0.5, 0.5
    if name == "cu":
        spec = {"type": "conductor"}  # kr = 1 and no Fresnel: a perfect mirror
    if name in ("au_ggx", "beckmann_conductor", "anisotropic_ggx", "anisotropic_beckmann"):
        spec = {k: v for k, v in spec.items() if k not in ("material", "eta", "k")}
    mat = material_rows(spec)
    for j, cos_o in enumerate(COS_O):
        _, _, wi, weight, _, _ = draw(device, mat, cos_o, 300 + j)
        albedo = weight[:, :3].astype(np.float64).mean(0)
        sigma = weight[:, :3].astype(np.float64).std(0) / np.sqrt(N_BSDF)
        assert (albedo <= 1 + 5 * sigma + 2e-3).all(), (name, cos_o, albedo)
        if name in ("thin", "cu", "diffuse", "mask"):
            np.testing.assert_allclose(albedo, 1.0, atol=5 * sigma.max() + 1e-3)


def test_delta_lobes_match_their_fresnel_terms(device):
    """Smooth conductor: weight F_conductor(cos) per channel (numpy's closed form); thin sheet:
    reflects with probability 2F / (1 + F) and passes straight through otherwise."""

    def fresnel_conductor(c, eta, k):
        c2, s2 = c * c, 1 - c * c
        t0 = eta**2 - k**2 - s2
        a2b2 = np.sqrt(t0**2 + 4 * eta**2 * k**2)
        a = np.sqrt(0.5 * (a2b2 + t0))
        t1, t2 = a2b2 + c2, 2 * c * a
        rs = (t1 - t2) / (t1 + t2)
        t3, t4 = c2 * a2b2 + s2 * s2, t2 * s2
        return 0.5 * (rs + rs * (t3 - t4) / (t3 + t4))

    from clrender.conductors import CONDUCTORS

    eta, k = (np.array(v) for v in CONDUCTORS["Cu"])
    cu, thin = material_rows(MATERIALS["cu"]), material_rows(MATERIALS["thin"])
    for j, cos_o in enumerate(COS_O):
        wo, _, wi, weight, _, info = draw(device, cu, cos_o, 500 + j)
        np.testing.assert_allclose(weight[:, :3], np.tile(fresnel_conductor(cos_o, eta, k), (N_BSDF, 1)), rtol=2e-5)
        np.testing.assert_allclose(wi[:, :3], np.tile([-wo[0], 0, wo[2]], (N_BSDF, 1)), atol=1e-6)
        wo, _, wi, weight, _, info = draw(device, thin, cos_o, 600 + j)
        f = fresnel(cos_o, 1.5)
        r = 2 * f / (1 + f)
        reflected = (info[:, 0] & BSDF_REFLECTION) != 0
        assert abs(reflected.mean() - r) < 5 * np.sqrt(r * (1 - r) / N_BSDF)
        np.testing.assert_allclose(wi[~reflected, :3], np.tile(-wo, ((~reflected).sum(), 1)), atol=1e-6)
        np.testing.assert_allclose(weight[:, :3], 1.0)


@pytest.mark.parametrize(
    "alpha, eta, beckmann, mitsuba_fdr",
    # Mitsuba 3.9.1's own estimate of the same integral: 2 mean(eval_reflectance(., wi, 1/eta) mu)
    [(0.1, 1.49, True, 0.57491), (0.3, 1.49, False, 0.40901), (0.6, 1.6, True, 0.45145), (0.02, 1.3, False, 0.4351)],
)
def test_rough_plastic_tables(alpha, eta, beckmann, mitsuba_fdr):
    """clrender/microfacet.py: the coat's internal reflectance agrees with Mitsuba's (its own
    quadrature, 1e-4 apart), and a nearly smooth coat transmits 1 - F(cos) away from grazing."""
    from clrender import microfacet

    table, fdr = microfacet.plastic_tables(alpha, eta, beckmann)
    assert abs(fdr - mitsuba_fdr) < 3e-4
    assert table.shape == (microfacet.TABLE_SIZE,) and ((table > 0) & (table <= 1)).all()
    smooth, _ = microfacet.plastic_tables(1e-3, eta, beckmann)
    mu = microfacet.cosines()
    away = mu > 0.3
    np.testing.assert_allclose(smooth[away], 1 - fresnel(mu[away], eta), atol=2e-3)
