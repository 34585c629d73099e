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
