"""Surface optics (kernels/optics.cl): mirror reflection, Snell refraction with total
internal reflection, the dielectric Fresnel term and the Lambert + normalised Phong local
model, against float64 numpy.

EPS is the float32 unit roundoff 2^-24; every bound below is a small multiple of it per
rounding, scaled by the conditioning where one exists (near grazing transmission).
"""

from __future__ import annotations

import numpy as np
import pytest

from clrender.device_scene import flatten
from clrender.scene import load_dict
from clrender.testing import float4, run_kernel

EPS = 2.0**-24

SRC = r"""
__kernel void reflect_k(__global const float4* d, __global const float4* n, __global float4* r,
                        __global float4* rr) {
    int i = get_global_id(0);
    float3 a = reflect_dir(d[i].xyz, n[i].xyz);
    r[i] = (float4)(a, 0.0f);
    rr[i] = (float4)(reflect_dir(a, n[i].xyz), 0.0f);
}

__kernel void refract_k(__global const float4* d, __global const float4* n,
                        __global const float* eta, __global float4* t) {
    int i = get_global_id(0);
    float3 w;
    bool ok = refract_dir(d[i].xyz, n[i].xyz, eta[i], &w);
    t[i] = ok ? (float4)(w, 1.0f) : (float4)(0.0f);
}

__kernel void fresnel_k(__global const float* cos_i, __global const float* eta, __global float* r) {
    int i = get_global_id(0);
    r[i] = fresnel_dielectric(cos_i[i], eta[i]);
}

__kernel void brdf_k(__global const Material* m, __global const int* mat,
                     __global const float4* ns, __global const float4* wl,
                     __global const float4* wv, __global const float4* e, __global float4* out) {
    int i = get_global_id(0);
    float3 f = local_brdf_times_irradiance(&m[mat[i]], ns[i].xyz, wl[i].xyz, wv[i].xyz, e[i].xyz);
    out[i] = (float4)(f, 0.0f);
}
"""


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def f32(a):
    return np.asarray(a, np.float64).astype(np.float32)


def f64(a):
    return np.asarray(a).astype(np.float64)


def dot(a, b):
    return (f64(a) * f64(b)).sum(-1)


def run(device, kernel, arrays, n):
    return run_kernel(SRC, ["optics.cl"], kernel, arrays, n, device=device)


def reflect(device, d, n):
    m = len(d)
    out = run(
        device, "reflect_k", [float4(d), float4(n), np.zeros((m, 4), np.float32), np.zeros((m, 4), np.float32)], m
    )
    return out[2][:, :3], out[3][:, :3]


def refract(device, d, n, eta):
    m = len(d)
    out = run(device, "refract_k", [float4(d), float4(n), f32(eta), np.zeros((m, 4), np.float32)], m)[-1]
    return out[:, :3], out[:, 3] == 1


def incident(rng, n, cos_i):
    """Unit normals and unit directions arriving at angle acos(cos_i) to -n (float32)."""
    nrm = f32(unit(rng.normal(size=(n, 3))))
    tan = unit(np.cross(f64(nrm), rng.normal(size=(n, 3))))
    sin_i = np.sqrt(np.maximum(0.0, 1 - cos_i**2))
    d = f32(unit(-cos_i[:, None] * f64(nrm) + sin_i[:, None] * tan))
    return d, nrm


# ------------------------------------------------------------------------------------------
# reflection


def test_reflect_properties(device):
    rng = np.random.default_rng(401)
    n = 4096
    d, nrm = incident(rng, n, rng.uniform(-1, 1, n))
    d[: n // 4] *= f32(rng.uniform(0.1, 10, (n // 4, 1)))  # any length
    r, rr = reflect(device, d, nrm)
    ref = f64(d) - 2 * dot(d, nrm)[:, None] * f64(nrm)
    scale = np.linalg.norm(f64(d), axis=1)
    err = np.linalg.norm(f64(r) - ref, axis=1)
    assert (err <= 8 * EPS * scale).all()
    # length kept, normal component flipped, tangential component kept
    assert (np.abs(np.linalg.norm(f64(r), axis=1) - scale) <= 8 * EPS * scale).all()
    assert (np.abs(dot(r, nrm) + dot(d, nrm)) <= 8 * EPS * scale).all()
    # reflecting twice gives the direction back
    assert (np.linalg.norm(f64(rr) - f64(d), axis=1) <= 16 * EPS * scale).all()


def test_reflect_normal_incidence(device):
    rng = np.random.default_rng(402)
    nrm = f32(unit(rng.normal(size=(256, 3))))
    r, _ = reflect(device, -nrm, nrm)
    assert (np.linalg.norm(f64(r) - f64(nrm), axis=1) <= 8 * EPS).all()
    axes = f32(np.eye(3))
    r, _ = reflect(device, -axes, axes)
    np.testing.assert_array_equal(r, axes)


# ------------------------------------------------------------------------------------------
# refraction


def snell_ref(d, nrm, eta):
    """float64 refraction of the float32 inputs: (t, sin^2 of the transmitted angle)."""
    d, nrm, eta = f64(d), f64(nrm), f64(eta)
    cos_i = -(d * nrm).sum(-1)
    sin2_t = eta**2 * np.maximum(0.0, 1 - cos_i**2)
    cos_t = np.sqrt(np.maximum(0.0, 1 - sin2_t))
    t = eta[:, None] * d + (eta * cos_i - cos_t)[:, None] * nrm
    return t, sin2_t, cos_t


def test_refract_normal_incidence(device):
    rng = np.random.default_rng(403)
    n = 1024
    nrm = f32(unit(rng.normal(size=(n, 3))))
    eta = f32(rng.uniform(0.3, 3, n))
    t, ok = refract(device, -nrm, nrm, eta)
    assert ok.all()
    assert (np.linalg.norm(f64(t) + f64(nrm), axis=1) <= 16 * EPS * (1 + f64(eta))).all()
    axes = f32(np.eye(3))
    t, ok = refract(device, -axes, axes, f32([1.5, 1 / 1.33, 2.4]))
    assert ok.all()
    np.testing.assert_allclose(t, -axes, atol=4e-7)


@pytest.mark.parametrize("eta_range", [(1 / 2.5, 1.0), (1.0, 2.5)], ids=["into-denser", "into-rarer"])
def test_refract_snell_law(device, eta_range):
    """Away from the critical angle: Snell's law sin_t = eta sin_i, t in the plane of d and n
    on the far side, unit length, equal to the float64 direction. Near grazing transmission
    cos_t = sqrt(1 - sin_t^2) amplifies the rounding of sin_t^2 by 1 / cos_t."""
    rng = np.random.default_rng(404)
    n = 8192
    eta = f32(rng.uniform(*eta_range, n))
    d, nrm = incident(rng, n, rng.uniform(0, 1, n) ** 0.5)
    t, ok = refract(device, d, nrm, eta)
    t_ref, sin2_t, cos_t = snell_ref(d, nrm, eta)
    e = f64(eta)
    clear = sin2_t < 1 - 1e-5
    assert clear.mean() > 0.3
    assert ok[clear].all(), "refraction reported as total internal reflection"
    tol = 16 * EPS * (1 + e) * (1 + 1 / np.maximum(cos_t, 1e-30))
    c = clear
    assert (np.linalg.norm(f64(t) - t_ref, axis=1)[c] <= tol[c]).all()
    assert (np.abs(np.linalg.norm(f64(t), axis=1) - 1)[c] <= tol[c]).all()
    sin_i = np.linalg.norm(np.cross(f64(d), f64(nrm)), axis=1)
    sin_t = np.linalg.norm(np.cross(f64(t), f64(nrm)), axis=1)
    assert (np.abs(sin_t - e * sin_i)[c] <= tol[c]).all(), "Snell's law"
    plane = unit(np.cross(f64(d), f64(nrm)) + 1e-30)
    assert (np.abs(dot(t, plane))[c] <= tol[c]).all(), "t leaves the plane of incidence"
    assert (dot(t, nrm)[c] < 0).all(), "t must cross to the other side"
    # Reciprocity: the reversed ray refracts back along -d.
    t2, ok2 = refract(device, f32(-f64(t)), f32(-f64(nrm)), f32(1 / e))
    c2 = c & (cos_t > 1e-2)
    assert ok2[c2].all()
    assert (np.linalg.norm(f64(t2) + f64(d), axis=1)[c2] <= 8 * tol[c2]).all()


def test_total_internal_reflection(device):
    """At the critical angle (as close as float32 inputs get to sin_i = 1 / eta) the result
    is either total internal reflection or a transmitted ray grazing the surface (cos_t below
    the sqrt of sin_t^2's rounding, about 1e-3 eta); beyond it always total reflection."""
    rng = np.random.default_rng(405)
    n = 4096
    eta = f32(rng.uniform(1.05, 3, n))
    e = f64(eta)
    crit = np.arcsin(1 / e)
    for offset, must_tir in ((0.0, None), (1e-4, True), (1e-2, True), (None, True)):
        angle = crit + offset if offset is not None else rng.uniform(crit, np.pi / 2)
        d, nrm = incident(rng, n, np.cos(angle))
        t, ok = refract(device, d, nrm, eta)
        _, sin2_t, _ = snell_ref(d, nrm, eta)
        if must_tir:
            assert (sin2_t > 1).all()
            assert not ok.any(), f"transmission beyond the critical angle (+{offset})"
        else:
            assert (np.abs(sin2_t - 1) < 1e-5).all()
            cos_t = -dot(t, nrm)
            assert (np.abs(cos_t)[ok] <= 1e-3 * e[ok]).all()
            length_err = np.abs(np.linalg.norm(f64(t), axis=1) - 1)
            assert (length_err[ok] <= (16 * EPS * (1 + e) ** 2)[ok]).all()
    # Exactly grazing incidence from the dense side.
    d = f32([[1, 0, 0], [0, 0, 1]])
    nrm = f32([[0, 1, 0], [1, 0, 0]])
    _, ok = refract(device, d, nrm, f32([1.5, 1.01]))
    assert not ok.any()
    # Grazing incidence from the rare side is never total reflection.
    _, ok = refract(device, d, nrm, f32([1 / 1.5, 1 / 1.01]))
    assert ok.all()


def fresnel(device, cos_i, eta):
    n = len(cos_i)
    return f64(run(device, "fresnel_k", [f32(cos_i), f32(eta), np.zeros(n, np.float32)], n)[-1])


def fresnel_ref(cos_i, eta):
    """Unpolarised dielectric reflectance, eta = n_transmitted / n_incident (float64)."""
    cos_i, eta = f64(cos_i), f64(eta)
    sin2_t = (1 - cos_i**2) / eta**2
    with np.errstate(invalid="ignore"):
        cos_t = np.sqrt(1 - sin2_t)
        r_par = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
        r_perp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    return np.where(sin2_t >= 1, 1.0, 0.5 * (r_par**2 + r_perp**2)), sin2_t


def test_fresnel_dielectric(device):
    """Against float64 (eta = n_t / n_i here, the reciprocal of refract_dir's eta): normal
    incidence ((eta - 1) / (eta + 1))^2, 1 at grazing incidence and under total internal
    reflection, zero parallel reflectance at Brewster's angle, and the same reflectance from
    both sides of an interface at Snell-related angles."""
    rng = np.random.default_rng(407)
    n = 8192
    cos_i = f32(rng.uniform(0, 1, n))
    eta = f32(np.where(rng.uniform(size=n) < 0.5, rng.uniform(1.0, 2.5, n), 1 / rng.uniform(1.0, 2.5, n)))
    r = fresnel(device, cos_i, eta)
    ref, sin2_t = fresnel_ref(cos_i, eta)
    clear = np.abs(sin2_t - 1) > 1e-4  # near the critical angle cos_t = sqrt(1 - sin2_t) is ill-conditioned
    np.testing.assert_allclose(r[clear], ref[clear], rtol=1e-5, atol=1e-6)
    assert ((r >= 0) & (r <= 1)).all()
    assert (r[sin2_t > 1] == 1).all()
    e = f32(rng.uniform(1.05, 2.5, 256))
    np.testing.assert_allclose(fresnel(device, np.ones(256), e), ((f64(e) - 1) / (f64(e) + 1)) ** 2, rtol=1e-5)
    np.testing.assert_allclose(fresnel(device, np.zeros(256), e), 1.0, atol=1e-6)
    # Brewster: tan(theta_B) = eta, only the perpendicular part reflects
    cos_b = f32(1 / np.sqrt(1 + f64(e) ** 2))
    rb = fresnel(device, cos_b, e)
    cos_t = np.sqrt(1 - (1 - f64(cos_b) ** 2) / f64(e) ** 2)
    r_perp = ((f64(cos_b) - f64(e) * cos_t) / (f64(cos_b) + f64(e) * cos_t)) ** 2
    np.testing.assert_allclose(rb, 0.5 * r_perp, rtol=1e-4)
    # reciprocity: inside at the transmitted angle, eta inverted
    c = f32(rng.uniform(0.05, 1, 256))
    ct = f32(np.sqrt(1 - (1 - f64(c) ** 2) / f64(e) ** 2))
    np.testing.assert_allclose(fresnel(device, c, e), fresnel(device, ct, f32(1 / f64(e))), rtol=1e-4, atol=1e-6)


# ------------------------------------------------------------------------------------------
# local model


def device_materials(specs):
    """The device Material array for material tables ``specs`` (dicts of scene-format
    fields), made the way scenes make it (load_dict + flatten), so the test follows the
    struct layout; and float64 (kd, ks, exponent) of what the device received."""
    table = {f"m{i}": spec for i, spec in enumerate(specs)}
    shapes = [{"type": "sphere", "material": "m0"}]
    scene = load_dict({"camera": {"eye": [0, 0, 5], "look_at": [0, 0, 0]}, "materials": table, "shapes": shapes})
    mats = scene.materials[: len(specs)]
    kd = f64(f32([m.kd for m in mats]))
    ks = f64(f32([m.ks for m in mats]))
    expo = f64(f32([m.exponent for m in mats]))
    return flatten(scene).materials, kd, ks, expo


def random_materials(rng, m):
    specs = []
    for i in range(m):
        spec = {"kd": rng.uniform(0, 1, 3).tolist(), "exponent": float([0, 1][i] if i < 2 else 10 ** rng.uniform(0, 3))}
        if i % 4:  # every fourth material has no specular lobe
            spec["ks"] = rng.uniform(0, 1, 3).tolist()
        specs.append(spec)
    return device_materials(specs)


def brdf(device, mat, idx, ns, wl, wv, e):
    n = len(idx)
    arrays = [mat, idx.astype(np.int32), float4(ns), float4(wl), float4(wv), float4(e), np.zeros((n, 4), np.float32)]
    return run(device, "brdf_k", arrays, n)[-1][:, :3]


def test_local_model_vs_numpy(device):
    rng = np.random.default_rng(406)
    m, n = 16, 8192
    mat, kd_m, ks_m, expo_m = random_materials(rng, m)
    idx = rng.integers(0, m, n)
    ns = f32(unit(rng.normal(size=(n, 3))))
    wl = f32(unit(rng.normal(size=(n, 3))))
    wv = f32(unit(rng.normal(size=(n, 3))))
    e = f32(rng.uniform(0, 5, (n, 3)))
    out = f64(brdf(device, mat, idx, ns, wl, wv, e))
    kd, ks, expo = kd_m[idx], ks_m[idx], expo_m[idx]
    mirror = -f64(wl) + 2 * dot(wl, ns)[:, None] * f64(ns)
    cos_a = dot(mirror, wv)
    lobe = np.where(cos_a > 0, (expo + 2) / (2 * np.pi) * np.maximum(cos_a, 0) ** expo, 0)
    ref = (kd / np.pi + ks * lobe[:, None]) * f64(e)
    # pow(cos_a, n) inherits cos_a's rounding (a few EPS) times n / cos_a; the rest is ~8 EPS.
    rel = 32 * EPS * (1 + expo * 8 / np.maximum(np.abs(cos_a), 1e-30))
    tol = 32 * EPS * kd * f64(e) + ks * lobe[:, None] * f64(e) * rel[:, None]
    near_zero = np.abs(cos_a) < 1e-5  # the lobe's cut at cos_a = 0 decides on rounding
    bad = (np.abs(out - ref) > tol + 1e-30) & ~near_zero[:, None]
    assert not bad.any()
    pure_lambert = (ks == 0).all(1)
    np.testing.assert_allclose(out[pure_lambert], (kd / np.pi * f64(e))[pure_lambert], rtol=1e-6)


@pytest.mark.parametrize("exponent", [0.0, 1.0, 20.0, 200.0])
def test_phong_lobe_is_normalised(device, exponent):
    """Viewed along the normal the normalised Phong lobe integrates (against the cosine) to
    exactly 1 over the hemisphere, and Lambert to kd: midpoint rule in (theta, phi)."""
    nt, nphi = 4000, 4
    th = (np.arange(nt) + 0.5) * (np.pi / 2) / nt
    ph = (np.arange(nphi) + 0.5) * 2 * np.pi / nphi
    th, ph = np.meshgrid(th, ph, indexing="ij")
    wl = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1).reshape(-1, 3)
    n = len(wl)
    w = (np.sin(th) * (np.pi / 2 / nt) * (2 * np.pi / nphi)).ravel()
    mat = device_materials([{"ks": 1.0, "exponent": exponent}, {"kd": 0.7}])[0]  # specular, Lambert
    up = np.tile([0, 0, 1.0], (n, 1))
    for k, expected in ((0, 1.0), (1, 0.7)):
        out = f64(brdf(device, mat, np.full(n, k), up, wl, up, np.tile(wl[:, 2:], (1, 3))))
        integral = (out[:, 0] * w).sum()
        assert abs(integral - expected) < 2e-4 * (1 + exponent / 50), (k, integral)
