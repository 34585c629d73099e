"""Sampling routines of kernels/sampling.cl: χ² goodness of fit of every warp against its
claimed density (clrender/chi2.py, Mitsuba's method), the returned pdfs against the pdf_*
functions and float64 formulas, finiteness at the edges of the inputs, make_frame, and the
independent / stratified / Owen-scrambled Sobol sample generators (bit-exact against a numpy
reference, stratification and (0,k,2)-net properties, error on a smooth integral).

The χ² tests draw 1e6 samples each on the device from a fixed seed, so they are deterministic;
their level is Šidák-corrected for the N_CHI2 tests below at alpha = 0.01. The negative
controls show that the same machinery rejects slightly wrong densities.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from clrender import chi2
from clrender.testing import float4, run_kernel

N_SAMPLES = 1_000_000
N_CHI2 = 19  # χ² tests in this file that must pass (the Šidák correction counts them)
ALPHA = 0.01
ONE_MINUS_EPS = np.float32(0.99999994)

SRC = r"""
__kernel void cosine_k(__global const float2* u, __global const float4* n, __global float4* out,
                       __global float* chk) {
    int i = get_global_id(0);
    float pdf;
    float3 w = sample_cosine_hemisphere(u[i], n[i].xyz, &pdf);
    out[i] = (float4)(w, pdf);
    chk[i] = pdf_cosine_hemisphere(n[i].xyz, w);
}

__kernel void sphere_k(__global const float2* u, __global float4* out) {
    int i = get_global_id(0);
    out[i] = (float4)(sample_uniform_sphere(u[i]), pdf_uniform_sphere());
}

__kernel void hemisphere_k(__global const float2* u, __global const float4* n, __global float4* out) {
    int i = get_global_id(0);
    float3 w = sample_uniform_hemisphere(u[i], n[i].xyz);
    out[i] = (float4)(w, pdf_uniform_hemisphere(n[i].xyz, w));
}

__kernel void disk_k(__global const float2* u, __global float2* out) {
    int i = get_global_id(0);
    out[i] = sample_concentric_disk(u[i]);
}

__kernel void phong_k(__global const float2* u, __global const float4* axis, __global const float* e,
                      __global float4* out, __global float* chk) {
    int i = get_global_id(0);
    float pdf;
    float3 w = sample_phong_lobe(u[i], axis[i].xyz, e[i], &pdf);
    out[i] = (float4)(w, pdf);
    chk[i] = pdf_phong_lobe(axis[i].xyz, e[i], w);
}

__kernel void ggx_k(__global const float2* u, __global const float4* n, __global const float* alpha,
                    __global float4* out, __global float* chk) {
    int i = get_global_id(0);
    float pdf;
    float3 h = sample_ggx_normal(u[i], n[i].xyz, alpha[i], &pdf);
    out[i] = (float4)(h, pdf);
    chk[i] = pdf_ggx_normal(n[i].xyz, h, alpha[i]);
}

__kernel void ggx_eval_k(__global const float4* n, __global const float4* v, __global const float4* h,
                         __global const float* alpha, __global float4* out) {
    int i = get_global_id(0);
    float3 nn = n[i].xyz, hh = h[i].xyz;
    out[i] = (float4)(ggx_D(nn, hh, alpha[i]), ggx_G1(nn, v[i].xyz, hh, alpha[i]),
                      pdf_ggx_normal(nn, hh, alpha[i]), 0.0f);
}

__kernel void triangle_k(__global const float2* u, __global const float4* p0, __global const float4* p1,
                         __global const float4* p2, __global float4* out, __global float2* bary) {
    int i = get_global_id(0);
    float2 b;
    out[i] = (float4)(sample_triangle(u[i], p0[i].xyz, p1[i].xyz, p2[i].xyz, &b), 0.0f);
    bary[i] = b;
}

__kernel void sphere_sa_k(__global const float2* u, __global const float4* p, __global const float4* sph,
                          __global float4* out, __global float2* chk) {
    int i = get_global_id(0);
    float pdf;
    float3 w = sample_sphere_solid_angle(u[i], p[i].xyz, sph[i].xyz, sph[i].w, &pdf);
    out[i] = (float4)(w, pdf);
    chk[i] = (float2)(pdf_sphere_solid_angle(p[i].xyz, sph[i].xyz, sph[i].w),
                      pdf_sphere_solid_angle_dir(p[i].xyz, sph[i].xyz, sph[i].w, w));
}

__kernel void sphere_area_k(__global const float2* u, __global const float4* sph, __global float4* out) {
    int i = get_global_id(0);
    out[i] = (float4)(sample_sphere_area(u[i], sph[i].xyz, sph[i].w), 0.0f);
}

__kernel void frame_k(__global const float4* n, __global float4* t, __global float4* b) {
    int i = get_global_id(0);
    float3 tt, bb;
    make_frame(n[i].xyz, &tt, &bb);
    t[i] = (float4)(tt, 0.0f);
    b[i] = (float4)(bb, 0.0f);
}

__kernel void sampler_k(__global const uint* pixel, __global const uint* index, __global const uint* dim,
                        __global float2* out2, __global float* out1, uint seed, int sampler, uint spp) {
    int i = get_global_id(0);
    out2[i] = sample_2d(pixel[i], index[i], dim[i], seed, sampler, spp);
    out1[i] = sample_1d(pixel[i], index[i], dim[i], seed, sampler, spp);
}
"""


def run(device, kernel, arrays, n, scalars=()):
    return run_kernel(SRC, ["sampling.cl"], kernel, arrays, n, device=device, scalars=list(scalars))


def rand_u(n, seed):
    """Uniform [0,1)^2 on the 2^-24 grid, like rand_unit."""
    rng = np.random.default_rng(seed)
    return (rng.integers(0, 1 << 24, size=(n, 2)) * 2.0**-24).astype(np.float32)


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rep4(v, n):
    """One float3 repeated n times, as a float4 buffer."""
    return float4(np.tile(np.asarray(v, np.float32), (n, 1)))


def zeros4(n):
    return np.zeros((n, 4), np.float32)


def check(result):
    ok, pvalue, message = result
    print(message)  # shown with pytest -s / -rP
    assert ok, message
    return pvalue


AXIS = unit([0.3, -0.5, 0.8]).astype(np.float32)


# --- the χ² machinery itself --------------------------------------------------------------------


def test_chi2_sf_matches_closed_forms():
    # Q(k, x) = exp(-x) sum_{i<k} x^i / i! for integer k, i.e. even degrees of freedom.
    for k in (1, 2, 5, 40):
        for x in (0.3, 2.0, 9.0, 45.0, 150.0):
            exact = math.exp(-x) * sum(x**i / math.factorial(i) for i in range(k))
            assert chi2.chi2_sf(2 * x, 2 * k) == pytest.approx(exact, rel=1e-10, abs=1e-300)
    assert chi2.chi2_sf(3.841458820694124, 1) == pytest.approx(0.05, rel=1e-9)
    assert chi2.chi2_sf(5000.0, 5000) == pytest.approx(0.5, abs=0.01)
    assert chi2.sidak_threshold(0.01, 1) == pytest.approx(0.01)
    assert chi2.sidak_threshold(0.01, 10) == pytest.approx(1 - 0.99**0.1)


def test_chi2_on_numpy_samples():
    rng = np.random.default_rng(1)
    s = rng.random((200_000, 2))
    uniform = lambda x, y: np.ones_like(x)  # noqa: E731
    check(chi2.chi2_test(s, uniform, chi2.UNIT_SQUARE, (21, 21)))
    ok, p, msg = chi2.chi2_test(s**1.05, uniform, chi2.UNIT_SQUARE, (21, 21))
    assert not ok and p < 1e-6, msg
    ok, _, msg = chi2.chi2_test(s, lambda x, y: 2.0 * (x < 0.5), chi2.UNIT_SQUARE, (21, 21))
    assert not ok and "zero probability" in msg
    ok, _, msg = chi2.chi2_test(s * 1.1, uniform, chi2.UNIT_SQUARE, (21, 21))
    assert not ok and "outside" in msg
    # Expected counts far below 5 everywhere are pooled rather than blowing up the statistic.
    check(chi2.chi2_test(s[:400], uniform, chi2.UNIT_SQUARE, (21, 21)))


def test_pooled_chi2_merges_sparse_cells():
    stat, dof, pooled = chi2.pooled_chi2(np.array([0, 1, 2, 10, 20]), np.array([0.5, 1.0, 1.5, 10.0, 20.0]))
    # 0.5 + 1 + 1.5 = 3 < 5, so the pool joins the smallest full bin: (13 vs 13), (20 vs 20).
    assert (stat, dof, pooled) == (0.0, 1, 3)
    # Twelve cells expecting 1: groups of 5 and 5 + 2 (the short tail joins the last group).
    stat, dof, pooled = chi2.pooled_chi2(np.r_[np.full(12, 2.0), 10.0], np.r_[np.ones(12), 10.0])
    assert (dof, pooled) == (2, 12) and stat == pytest.approx(5**2 / 5 + 7**2 / 7)


# --- χ² of every warp -------------------------------------------------------------------------


def chi2_run(samples, pdf_fn, domain, res=chi2.DEFAULT_RES, **kw):
    return chi2.chi2_test(samples, pdf_fn, domain, res, alpha=ALPHA, n_tests=N_CHI2, **kw)


def cosine_samples(device, n=N_SAMPLES, seed=11):
    out, _ = run(device, "cosine_k", [rand_u(n, seed), rep4(AXIS, n), zeros4(n), np.zeros(n, np.float32)], n)[2:]
    return out


def test_chi2_cosine_hemisphere(device):
    s = chi2.directions_to_cos_theta_phi(cosine_samples(device), AXIS)
    # Over the whole sphere: the lower half must stay empty.
    check(chi2_run(s, lambda c, phi: np.maximum(c, 0.0) / math.pi, chi2.COS_THETA_PHI_SPHERE))


def test_chi2_uniform_sphere(device):
    n = N_SAMPLES
    out = run(device, "sphere_k", [rand_u(n, 12), zeros4(n)], n)[1]
    s = chi2.directions_to_cos_theta_phi(out, [0.0, 0.0, 1.0])
    check(chi2_run(s, lambda c, phi: np.full_like(c, 1 / (4 * math.pi)), chi2.COS_THETA_PHI_SPHERE))


def test_chi2_uniform_hemisphere(device):
    n = N_SAMPLES
    z = [0.0, 0.0, 1.0]
    out = run(device, "hemisphere_k", [rand_u(n, 13), rep4(z, n), zeros4(n)], n)[2]
    s = chi2.directions_to_cos_theta_phi(out, z)
    check(chi2_run(s, lambda c, phi: np.full_like(c, 1 / (2 * math.pi)), chi2.COS_THETA_PHI_HEMISPHERE))


PHONG_AXIS = unit([-0.2, 0.9, 0.4]).astype(np.float32)


def phong_samples(device, exponent, seed):
    n = N_SAMPLES
    arrays = [
        rand_u(n, seed),
        rep4(PHONG_AXIS, n),
        np.full(n, exponent, np.float32),
        zeros4(n),
        np.zeros(n, np.float32),
    ]
    return run(device, "phong_k", arrays, n)[3]


def phong_theta_pdf(exponent):
    return lambda t, phi: (exponent + 1) / (2 * math.pi) * np.cos(t) ** exponent * np.sin(t)


@pytest.mark.parametrize("exponent", [1.0, 10.0, 100.0])
def test_chi2_phong_lobe(device, exponent):
    s = chi2.directions_to_theta_phi(phong_samples(device, exponent, 20 + int(exponent)), PHONG_AXIS)
    check(chi2_run(s, phong_theta_pdf(exponent), chi2.THETA_PHI_HEMISPHERE))


def ggx_samples(device, alpha, seed):
    n = N_SAMPLES
    arrays = [rand_u(n, seed), rep4(AXIS, n), np.full(n, alpha, np.float32), zeros4(n), np.zeros(n, np.float32)]
    return run(device, "ggx_k", arrays, n)[3]


def ggx_theta_pdf(alpha):
    """D(h) cos θ_h sin θ_h in (θ, φ), D from its textbook form alpha^2 / (pi cos^4 (alpha^2 + tan^2)^2)."""

    def pdf(t, phi):
        c, s = np.cos(t), np.sin(t)
        d = alpha**2 / (math.pi * (alpha**2 * c * c + s * s) ** 2)
        return d * c * s

    return pdf


@pytest.mark.parametrize("alpha", [0.1, 0.5, 1.0])
def test_chi2_ggx_normal(device, alpha):
    s = chi2.directions_to_theta_phi(ggx_samples(device, alpha, 30 + int(10 * alpha)), AXIS)
    check(chi2_run(s, ggx_theta_pdf(alpha), chi2.THETA_PHI_HEMISPHERE, ires=16))


TRIANGLE = np.array([[0.2, -1.0, 3.0], [2.0, 0.5, 2.5], [-1.0, 1.5, 4.0]], np.float32)


def triangle_cell_integral(x0, x1, y0, y1):
    """Probability of [x0,x1] x [y0,y1] under density 2 on {b1, b2 >= 0, b1 + b2 <= 1}."""

    def area(x, y):  # area of [0,x] x [0,y] below the diagonal, x, y in [0, 1]
        x, y = np.clip(x, 0, 1), np.clip(y, 0, 1)
        return x * y - np.maximum(0.0, x + y - 1.0) ** 2 / 2

    return 2.0 * (area(x1, y1) - area(x0, y1) - area(x1, y0) + area(x0, y0))


def test_chi2_triangle(device):
    n = N_SAMPLES
    arrays = [rand_u(n, 40)] + [rep4(p, n) for p in TRIANGLE] + [zeros4(n), np.zeros((n, 2), np.float32)]
    point, bary = run(device, "triangle_k", arrays, n)[4:]
    p = TRIANGLE.astype(np.float64)
    b = bary.astype(np.float64)
    recon = (1 - b[:, :1] - b[:, 1:]) * p[0] + b[:, :1] * p[1] + b[:, 1:] * p[2]
    assert np.abs(point[:, :3] - recon).max() < 1e-6 * np.abs(p).max() * 4
    # 51 x 53: the diagonal b1 + b2 = 1 passes through no grid corner.
    check(chi2_run(bary, None, chi2.UNIT_SQUARE, (51, 53), cell_integral=triangle_cell_integral))


def disk_cell_integral(x0, x1, y0, y1):
    """Probability of the cell under the uniform density 1/pi on the unit disk (exact areas)."""

    def quadrant(x, y):  # area of [0,x] x [0,y] inside the disk, x, y >= 0
        x, y = np.minimum(x, 1.0), np.minimum(y, 1.0)
        xa = np.sqrt(np.maximum(0.0, 1.0 - y * y))  # where the circle is at height y
        g = lambda s: 0.5 * (s * np.sqrt(np.maximum(0.0, 1.0 - s * s)) + np.arcsin(s))  # noqa: E731
        return np.where(x <= xa, x * y, xa * y + g(x) - g(xa))

    def signed(x, y):
        return np.sign(x) * np.sign(y) * quadrant(np.abs(x), np.abs(y))

    return (signed(x1, y1) - signed(x0, y1) - signed(x1, y0) + signed(x0, y0)) / math.pi


def test_chi2_concentric_disk(device):
    n = N_SAMPLES
    out = run(device, "disk_k", [rand_u(n, 50), np.zeros((n, 2), np.float32)], n)[1]
    domain = ((-1.0, 1.0), (-1.0, 1.0))
    assert disk_cell_integral(np.array(-1.0), np.array(1.0), np.array(-1.0), np.array(1.0)) == pytest.approx(1.0)
    check(chi2_run(out, None, domain, (51, 51), cell_integral=disk_cell_integral))


SPHERE = np.array([0.3, -0.2, 0.5, 0.7], np.float32)  # centre, radius


def sphere_sa_samples(device, p, sph=SPHERE, n=N_SAMPLES, seed=60):
    arrays = [rand_u(n, seed), rep4(p, n), np.tile(sph, (n, 1)), zeros4(n), np.zeros((n, 2), np.float32)]
    return run(device, "sphere_sa_k", arrays, n)[3:]


def cone_one_minus_cos_max(p, sph):
    d2 = np.sum((sph[:3].astype(np.float64) - p.astype(np.float64)) ** 2)
    s2 = float(sph[3]) ** 2 / d2
    return s2 / (1 + math.sqrt(1 - s2))


def outside_point(distance):
    return (SPHERE[:3] + distance * SPHERE[3] * unit([0.6, 0.7, -0.4])).astype(np.float32)


@pytest.mark.parametrize(("distance", "seed"), [(1.0001, 63), (1.1, 64), (2.0, 65), (10.0, 66), (1000.0, 67)])
def test_chi2_sphere_solid_angle_outside(device, distance, seed):
    """From outside the directions are uniform in the cone: with s = (1 - cos θ) / (1 - cos θ_max)
    about the axis to the centre, (s, φ) is uniform on [0, 1] x [0, 2π]. 1 - cos θ comes from
    sin^2 / (1 + cos) in float64, so even the 1e-3 rad cone of a sphere 1000 radii away is
    resolved."""
    p = outside_point(distance)
    out, _ = sphere_sa_samples(device, p, seed=seed)
    axis = unit(SPHERE[:3].astype(np.float64) - p)
    w = unit(out[:, :3])
    sin2 = np.sum(np.cross(w, axis) ** 2, axis=1)
    cos = w @ axis
    assert cos.min() > 0
    s = sin2 / (1 + cos) / cone_one_minus_cos_max(p, SPHERE)
    phi = chi2.directions_to_cos_theta_phi(w, axis)[:, 1]
    # s = 1 (the rim) falls mid-cell; the exact cell integral handles the step there.
    domain = ((0.0, 1.01), (0.0, 2 * math.pi))

    def cell(x0, x1, y0, y1):
        return (np.clip(x1, 0, 1) - np.clip(x0, 0, 1)) * (y1 - y0) / (2 * math.pi)

    check(chi2_run(np.stack([s, phi], axis=1), None, domain, cell_integral=cell))


def inside_pdf(p, sph):
    """Solid-angle density at p (inside) of directions to uniform points on the sphere."""
    c, r = sph[:3].astype(np.float64), float(sph[3])
    f = p.astype(np.float64) - c

    def pdf(w):
        b = w @ f
        t = -b + np.sqrt(b * b - (f @ f - r * r))
        return t * t / (4 * math.pi * r * (b + t))

    return pdf


def test_chi2_sphere_solid_angle_inside(device):
    p = (SPHERE[:3] + 0.5 * SPHERE[3] * unit([0.2, -0.3, 0.9])).astype(np.float32)
    out, _ = sphere_sa_samples(device, p, seed=61)
    axis = unit(SPHERE[:3] - p.astype(np.float64))
    s = chi2.directions_to_cos_theta_phi(out, axis)
    check(chi2_run(s, chi2.solid_angle_pdf_in_cos_theta_phi(inside_pdf(p, SPHERE), axis), chi2.COS_THETA_PHI_SPHERE))


def test_chi2_sphere_solid_angle_on_surface(device):
    """From a point on the sphere, uniform area is the cosine distribution about the inward normal."""
    sph = np.array([0.25, -0.5, 0.5, 0.75], np.float32)
    p = np.array([1.0, -0.5, 0.5], np.float32)  # exactly on it: |p - c| = 0.75 in float32
    out, _ = sphere_sa_samples(device, p, sph, seed=62)
    inward = np.array([-1.0, 0.0, 0.0])
    s = chi2.directions_to_cos_theta_phi(out, inward)
    check(chi2_run(s, lambda c, phi: np.maximum(c, 0.0) / math.pi, chi2.COS_THETA_PHI_SPHERE))


def test_chi2_sphere_area(device):
    n = N_SAMPLES
    out = run(device, "sphere_area_k", [rand_u(n, 70), np.tile(SPHERE, (n, 1)), zeros4(n)], n)[2]
    s = chi2.directions_to_cos_theta_phi(out[:, :3] - SPHERE[:3], [0.0, 0.0, 1.0])
    radius = np.linalg.norm(out[:, :3].astype(np.float64) - SPHERE[:3], axis=1)
    assert np.abs(radius - SPHERE[3]).max() < 4e-7
    check(chi2_run(s, lambda c, phi: np.full_like(c, 1 / (4 * math.pi)), chi2.COS_THETA_PHI_SPHERE))


# --- negative controls: the test can fail -----------------------------------------------------


def test_chi2_rejects_cosine_samples_as_uniform(device):
    s = chi2.directions_to_cos_theta_phi(cosine_samples(device, seed=80), AXIS)
    ok, p, msg = chi2_run(s, lambda c, phi: np.full_like(c, 1 / (2 * math.pi)), chi2.COS_THETA_PHI_HEMISPHERE)
    assert not ok and p < 1e-100, msg


def test_chi2_rejects_slightly_wrong_lobes(device):
    # Phong n = 10 tested as n = 11, GGX alpha = 0.5 tested as alpha = 0.52.
    s = chi2.directions_to_theta_phi(phong_samples(device, 10.0, 81), PHONG_AXIS)
    ok, p, msg = chi2_run(s, phong_theta_pdf(11.0), chi2.THETA_PHI_HEMISPHERE)
    assert not ok, msg
    s = chi2.directions_to_theta_phi(ggx_samples(device, 0.5, 82), AXIS)
    ok, p, msg = chi2_run(s, ggx_theta_pdf(0.52), chi2.THETA_PHI_HEMISPHERE)
    assert not ok, msg


def test_chi2_rejects_samples_where_the_pdf_is_zero(device):
    s = chi2.directions_to_cos_theta_phi(cosine_samples(device, n=100_000, seed=83), AXIS)
    ok, _, msg = chi2_run(
        s, lambda c, phi: np.maximum(c, 0.0) / math.pi * 2 * (phi < math.pi), chi2.COS_THETA_PHI_SPHERE
    )
    assert not ok and "zero probability" in msg


# --- returned pdfs agree with the pdf functions and with float64 -------------------------------

N_PDF = 100_000


def random_normals(n, seed):
    return unit(np.random.default_rng(seed).normal(size=(n, 3))).astype(np.float32)


def test_pdf_cosine_matches(device):
    n = N_PDF
    nrm = random_normals(n, 90)
    out, chk = run(device, "cosine_k", [rand_u(n, 91), float4(nrm), zeros4(n), np.zeros(n, np.float32)], n)[2:]
    cos = np.sum(unit(out[:, :3]) * nrm, axis=1)
    assert np.abs(out[:, 3] - chk).max() < 1e-6
    assert np.abs(out[:, 3] - np.maximum(cos, 0) / math.pi).max() < 1e-6
    assert np.abs(np.linalg.norm(out[:, :3], axis=1) - 1).max() < 1e-6


@pytest.mark.parametrize("exponent", [0.0, 1.0, 10.0, 100.0, 1000.0])
def test_pdf_phong_matches(device, exponent):
    n = N_PDF
    axis = random_normals(n, 92)
    arrays = [rand_u(n, 93), float4(axis), np.full(n, exponent, np.float32), zeros4(n), np.zeros(n, np.float32)]
    out, chk = run(device, "phong_k", arrays, n)[3:]
    w = unit(out[:, :3])
    cos = np.clip(np.sum(w * axis, axis=1), 0, 1)
    ref = (exponent + 1) / (2 * math.pi) * cos**exponent
    # cos of the float32 direction is off by ~1e-7, which moves cos^n by n 1e-7 / cos relative.
    tol = 2e-6 + exponent * 3e-7 / np.maximum(cos, 1e-30)
    assert np.all(np.abs(out[:, 3] - chk) <= tol * ref + 1e-30)
    assert np.all(np.abs(out[:, 3] - ref) <= tol * ref + 1e-30)
    assert np.all(cos >= 0)


@pytest.mark.parametrize("alpha", [0.01, 0.1, 0.5, 1.0])
def test_pdf_ggx_matches(device, alpha):
    n = N_PDF
    nrm = random_normals(n, 94)
    arrays = [rand_u(n, 95), float4(nrm), np.full(n, alpha, np.float32), zeros4(n), np.zeros(n, np.float32)]
    out, chk = run(device, "ggx_k", arrays, n)[3:]
    h = unit(out[:, :3])
    c = np.sum(h * nrm, axis=1)
    s2 = np.sum(np.cross(nrm, h) ** 2, axis=1)
    ref = alpha**2 / (math.pi * (alpha**2 * c * c + s2) ** 2) * c
    # The float32 direction is ~1e-7 rad off: D cos moves by 4e-7 / alpha (the lobe's width)
    # relative, and by 1e-7 / cos through cos near the horizon.
    tol = 1e-5 + 4e-7 / alpha + 2e-7 / c
    assert np.all(c > 0)
    assert np.all(np.abs(out[:, 3] - chk) <= tol * ref)
    assert np.all(np.abs(out[:, 3] - ref) <= tol * ref)


def test_ggx_D_and_G1_against_float64(device):
    n = 20_000
    rng = np.random.default_rng(96)
    nrm = random_normals(n, 97)
    h = unit(nrm + 0.7 * rng.normal(size=(n, 3))).astype(np.float32)
    v = random_normals(n, 98)
    alpha = rng.uniform(0.05, 1.0, n).astype(np.float32)
    out = run(device, "ggx_eval_k", [float4(nrm), float4(v), float4(h), alpha, zeros4(n)], n)[4]
    a = alpha.astype(np.float64)
    c = np.sum(h * nrm.astype(np.float64), axis=1)
    cp = np.where(c > 0, c, 1.0)  # the textbook form needs cos > 0; D = 0 elsewhere
    tan2 = (1 - cp * cp) / (cp * cp)
    d = np.where(c > 0, a * a / (math.pi * cp**4 * (a * a + tan2) ** 2), 0.0)
    vn = np.sum(v * nrm.astype(np.float64), axis=1)
    vh = np.sum(v * h.astype(np.float64), axis=1)
    tan2v = (1 - vn * vn) / (vn * vn)
    g1 = np.where(vn * vh > 0, 2 / (1 + np.sqrt(1 + a * a * tan2v)), 0.0)
    keep = np.abs(vn) > 1e-3
    assert np.allclose(out[:, 0], d, rtol=2e-5, atol=1e-6)
    assert np.allclose(out[keep, 1], g1[keep], rtol=2e-5, atol=1e-6)
    assert np.allclose(out[:, 2], d * np.maximum(c, 0), rtol=2e-5, atol=1e-6)
    assert np.all((out[:, 1] >= 0) & (out[:, 1] <= 1))


def test_ggx_D_normalised():
    """∫ D cos dω = 1 for the float64 D used as the χ² reference (a check of the reference)."""
    for alpha in (0.1, 0.5, 1.0):
        probs = chi2.integrate_cells(ggx_theta_pdf(alpha), chi2.THETA_PHI_HEMISPHERE, (51, 3), ires=32)
        assert probs.sum() == pytest.approx(1.0, abs=1e-4)


@pytest.mark.parametrize("distance", [0.0, 0.5, 1.0001, 1.5, 30.0, 1000.0, 1e5])
def test_pdf_sphere_solid_angle_matches(device, distance):
    n = N_PDF
    p = outside_point(distance) if distance > 0 else SPHERE[:3].copy()
    out, chk = sphere_sa_samples(device, p, n=n, seed=99)
    assert np.all(np.isfinite(out)) and np.all(out[:, 3] > 0)
    if distance > 1:
        ref = 1 / (2 * math.pi * cone_one_minus_cos_max(p, SPHERE))
        assert np.all(out[:, 3] == chk[:, 0])
        assert np.allclose(out[:, 3], ref, rtol=1e-5)
        assert np.all(chk[:, 1] == out[:, 3])  # every sampled direction is inside the cone
    else:
        assert np.all(chk[:, 0] == 0)  # no direction-independent density inside
        w = unit(out[:, :3])
        assert np.allclose(out[:, 3], inside_pdf(p, SPHERE)(w), rtol=2e-5)
        assert np.allclose(chk[:, 1], out[:, 3], rtol=2e-5)


def test_sphere_points_on_the_surface_use_area_sampling(device):
    """Shading points on an emitting sphere land a rounding error inside or outside it; all of
    them must take the area-sampling branch (directions into the sphere, pdf from
    pdf_sphere_solid_angle_dir, no cone density), or NEE from the emitter's own surface finds p."""
    n = 4096
    dirs = random_normals(n, 101).astype(np.float64)
    for sph in (SPHERE, np.array([30.0, -12.0, 7.0, 0.25], np.float32)):
        p = (sph[:3] + sph[3] * dirs).astype(np.float32)  # rounded onto either side
        dc = np.linalg.norm(p.astype(np.float64) - sph[:3], axis=1)
        assert (dc > sph[3]).any() and (dc < sph[3]).any()
        arrays = [rand_u(n, 102), float4(p), np.tile(sph, (n, 1)), zeros4(n), np.zeros((n, 2), np.float32)]
        out, chk = run(device, "sphere_sa_k", arrays, n)[3:]
        assert np.all(chk[:, 0] == 0)
        assert np.all(np.isfinite(out)) and np.all(out[:, 3] >= 0)
        inward = np.sum(out[:, :3] * -dirs, axis=1)
        assert inward.min() > -1e-3
        good = out[:, 3] > 0
        assert good.mean() > 0.99
        assert np.allclose(chk[good, 1], out[good, 3], rtol=1e-3)


def test_pdf_sphere_solid_angle_dir_rejects_misses(device):
    """Directions outside the cone (and away from the sphere) get density 0."""
    n = 4
    p = outside_point(2.0)
    axis = unit(SPHERE[:3] - p.astype(np.float64))
    t, b, _ = chi2.frame(axis)
    sin_max = 0.5  # distance 2 radii
    ws = [axis, -axis, unit(axis + 1.2 * sin_max * t), unit(axis + 0.9 * sin_max * b)]
    src = r"""
    __kernel void k(__global const float4* p, __global const float4* sph, __global const float4* w,
                    __global float* out) {
        int i = get_global_id(0);
        out[i] = pdf_sphere_solid_angle_dir(p[i].xyz, sph[i].xyz, sph[i].w, w[i].xyz);
    }
    """
    arrays = [rep4(p, n), np.tile(SPHERE, (n, 1)), float4(np.array(ws)), np.zeros(n, np.float32)]
    out = run_kernel(src, ["sampling.cl"], "k", arrays, n, device=device)[3]
    ref = 1 / (2 * math.pi * (1 - math.sqrt(0.75)))
    assert out[0] == pytest.approx(ref, rel=1e-5)
    assert out[1] == 0 and out[2] == 0
    assert out[3] == pytest.approx(ref, rel=1e-5)


# --- edge inputs never give NaN or infinity ----------------------------------------------------

EDGE_U = np.array([0.0, 1e-30, 0.5, ONE_MINUS_EPS, 1.0, np.nan], np.float32)
# Axis normals, and one in the xy plane with z = -0.0 (copysign sees the sign of zero).
EDGE_N = np.array([[0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0.6, 0.8, -0.0]], np.float32)


def edge_inputs():
    u = np.array([[a, b] for a in EDGE_U for b in EDGE_U], np.float32)
    u = np.repeat(u, len(EDGE_N), axis=0)
    return u, np.tile(EDGE_N, (len(EDGE_U) ** 2, 1))


def assert_directions(out, pdf_finite=True):
    assert np.all(np.isfinite(out)), out[~np.all(np.isfinite(out), axis=1)]
    assert np.abs(np.linalg.norm(out[:, :3], axis=1) - 1).max() < 1e-6
    assert np.all(out[:, 3] >= 0)


def test_edges_cosine_sphere_hemisphere_disk(device):
    u, nrm = edge_inputs()
    n = len(u)
    out, chk = run(device, "cosine_k", [u, float4(nrm), zeros4(n), np.zeros(n, np.float32)], n)[2:]
    assert_directions(out)
    assert np.all(np.isfinite(chk))
    assert_directions(run(device, "sphere_k", [u, zeros4(n)], n)[1])
    hemi = run(device, "hemisphere_k", [u, float4(nrm), zeros4(n)], n)[2]
    assert_directions(hemi)
    assert np.all(np.sum(hemi[:, :3] * nrm, axis=1) > 0)
    disk = run(device, "disk_k", [u, np.zeros((n, 2), np.float32)], n)[1]
    assert np.all(np.isfinite(disk)) and np.all(np.linalg.norm(disk, axis=1) <= 1 + 1e-6)


@pytest.mark.parametrize("exponent", [0.0, 1.0, 1e4, 1e38, -1.0, np.inf])
def test_edges_phong(device, exponent):
    u, nrm = edge_inputs()
    n = len(u)
    arrays = [u, float4(nrm), np.full(n, exponent, np.float32), zeros4(n), np.zeros(n, np.float32)]
    out, chk = run(device, "phong_k", arrays, n)[3:]
    assert_directions(out)
    assert np.all(np.isfinite(chk)) and np.all(chk >= 0)


@pytest.mark.parametrize("alpha", [0.0, 1e-9, 1e-4, 0.5, 1.0, 1e3])
def test_edges_ggx(device, alpha):
    u, nrm = edge_inputs()
    n = len(u)
    arrays = [u, float4(nrm), np.full(n, alpha, np.float32), zeros4(n), np.zeros(n, np.float32)]
    out, chk = run(device, "ggx_k", arrays, n)[3:]
    assert_directions(out)
    assert np.all(np.isfinite(chk)) and np.all(chk >= 0)
    assert np.all(np.sum(out[:, :3] * nrm, axis=1) >= 0)
    # D and G1 at the sampled normals, with v = n and v grazing.
    ev = run(device, "ggx_eval_k", [float4(nrm), float4(nrm), out.copy(), np.full(n, alpha, np.float32), zeros4(n)], n)[
        4
    ]
    assert np.all(np.isfinite(ev)) and np.all(ev >= 0)


def test_edges_triangle_and_spheres(device):
    u, _ = edge_inputs()
    n = len(u)
    tri = [rep4(p, n) for p in TRIANGLE]
    point, bary = run(device, "triangle_k", [u, *tri, zeros4(n), np.zeros((n, 2), np.float32)], n)[4:]
    assert np.all(np.isfinite(point)) and np.all(np.isfinite(bary))
    assert np.all(bary >= 0) and np.all(bary.sum(axis=1) <= 1)
    degenerate = [rep4(TRIANGLE[0], n)] * 3
    point = run(device, "triangle_k", [u, *degenerate, zeros4(n), np.zeros((n, 2), np.float32)], n)[4]
    assert np.allclose(point[:, :3], TRIANGLE[0], atol=1e-6)
    # Sphere sampling from the centre, the surface, far away, and degenerate spheres.
    cases = [
        (SPHERE[:3], SPHERE),
        (np.array([1.0, -0.5, 0.5], np.float32), np.array([0.25, -0.5, 0.5, 0.75], np.float32)),
        (outside_point(1e6), SPHERE),
        (outside_point(1e30), SPHERE),
        (outside_point(2.0), np.array([*SPHERE[:3], 0.0], np.float32)),
        (SPHERE[:3], np.array([*SPHERE[:3], 0.0], np.float32)),
        (outside_point(2.0), np.array([*SPHERE[:3], np.inf], np.float32)),
    ]
    for p, sph in cases:
        out, chk = sphere_sa_samples(device, p, sph, n=n)
        assert np.all(np.isfinite(out)) and np.all(np.isfinite(chk)), (p, sph)
        assert np.abs(np.linalg.norm(out[:, :3], axis=1) - 1).max() < 1e-6
        assert np.all(out[:, 3] >= 0) and np.all(chk >= 0)
    area = run(device, "sphere_area_k", [u, np.tile(SPHERE, (n, 1)), zeros4(n)], n)[2]
    assert np.all(np.isfinite(area))


# --- make_frame -------------------------------------------------------------------------------


def test_make_frame_orthonormal(device):
    special = [[0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [1e-8, 0, -1], [0, 1e-4, -1]]
    special = unit(np.array(special, np.float64)).astype(np.float32)
    nrm = np.concatenate([special, np.array([[0.6, 0.8, -0.0]], np.float32), random_normals(100_000, 100)])
    n = len(nrm)
    t, b = run(device, "frame_k", [float4(nrm), zeros4(n), zeros4(n)], n)[1:]
    t, b, m = t[:, :3].astype(np.float64), b[:, :3].astype(np.float64), nrm.astype(np.float64)
    for v in (t, b):
        assert np.abs(np.linalg.norm(v, axis=1) - 1).max() < 1e-6
    for x, y in ((t, b), (t, m), (b, m)):
        assert np.abs(np.sum(x * y, axis=1)).max() < 1e-6
    assert np.abs(np.cross(t, b) - m).max() < 2e-6  # right-handed: t x b = n


# --- sample generators ------------------------------------------------------------------------

U32 = np.uint32


def _u32(x):
    return np.atleast_1d(np.asarray(x, dtype=np.uint64) & 0xFFFFFFFF).astype(U32)


def hash_u32_ref(x):
    x = _u32(x).copy()
    x ^= x >> 16
    x *= U32(0x7FEB352D)
    x ^= x >> 15
    x *= U32(0x846CA68B)
    x ^= x >> 16
    return x


def hash4_ref(a, b, c, d):
    return hash_u32_ref(_u32(a) ^ hash_u32_ref(_u32(b) ^ hash_u32_ref(_u32(c) ^ hash_u32_ref(d))))


def unit_ref(x):
    return ((x >> 8).astype(np.float64) * 2.0**-24).astype(np.float32)


def bit_reverse_ref(x):
    x = _u32(x)
    bits = (x[:, None] >> np.arange(32, dtype=U32)) & U32(1)
    return (bits << np.arange(31, -1, -1, dtype=U32)).sum(axis=1, dtype=np.uint64).astype(U32)


def lk_ref(x, seed):
    x, seed = _u32(x).copy(), _u32(seed)
    x ^= x * U32(0x3D20ADEA)
    x += seed
    x *= (seed >> 16) | U32(1)
    x ^= x * U32(0x05526C56)
    x ^= x * U32(0x53A22864)
    return x


def owen_ref(x, seed):
    return bit_reverse_ref(lk_ref(bit_reverse_ref(x), seed))


def sobol_dim1_ref(index):
    index = _u32(index)
    x = np.zeros_like(index)
    v = 0x80000000
    for bit in range(32):
        x ^= np.where((index >> bit) & 1, U32(v), U32(0))
        v ^= v >> 1
    return x


def kensler_ref(i, l, p):
    i, p = _u32(i).copy(), np.broadcast_to(_u32(p), i.shape).copy()
    w = l - 1
    for s in (1, 2, 4, 8, 16):
        w |= w >> s
    w = U32(w)
    todo = np.ones(len(i), bool)
    for _ in range(1024):
        x, q = i[todo], p[todo]
        x ^= q
        x *= U32(0xE170893D)
        x ^= q >> 16
        x ^= (x & w) >> 4
        x ^= q >> 8
        x *= U32(0x0929EB3F)
        x ^= q >> 23
        x ^= (x & w) >> 1
        x *= U32(1) | q >> 27
        x *= U32(0x6935FA69)
        x ^= (x & w) >> 11
        x *= U32(0x74DCB303)
        x ^= (x & w) >> 2
        x *= U32(0x9E501CC3)
        x ^= (x & w) >> 2
        x *= U32(0xC860A3DF)
        x &= w
        x ^= x >> 5
        i[todo] = x
        todo[todo] = x >= l
        if not todo.any():
            break
    return (i + p) % U32(l)


def stratum_ref(c, n, j):
    c, j = c.astype(np.uint64), j.astype(np.uint64)
    lo = ((c << 24) + n - 1) // n
    hi = (((c + 1) << 24) + n - 1) // n
    return (lo + (((hi - lo) * j) >> 24)).astype(np.float64) * 2.0**-24


def jitter_ref(pixel, index, dim, seed, axis):
    return hash4_ref(_u32(pixel) ^ U32(0x0DDBA11), index, dim, hash_u32_ref(seed ^ axis)) >> 8


def sampler_ref(pixel, index, dim, seed, sampler, spp):
    """numpy reference of sample_2d / sample_1d: (N, 2) and (N,) float32."""
    pixel, index, dim = _u32(pixel), _u32(index), _u32(dim)
    indep2 = np.stack(
        [unit_ref(hash4_ref(pixel, index, dim, seed)), unit_ref(hash4_ref(pixel, index, dim + 1, seed))], 1
    )
    indep1 = unit_ref(hash4_ref(pixel, index, dim, seed))
    if sampler == 2:
        key = hash4_ref(pixel, dim, seed, 0x50B01)
        i = owen_ref(index, hash_u32_ref(key ^ 1))
        x = bit_reverse_ref(lk_ref(i, hash_u32_ref(key ^ 2)))
        y = owen_ref(sobol_dim1_ref(i), hash_u32_ref(key ^ 3))
        key1 = hash4_ref(pixel, dim, seed, 0x50B02)
        i1 = owen_ref(index, hash_u32_ref(key1 ^ 1))
        x1 = bit_reverse_ref(lk_ref(i1, hash_u32_ref(key1 ^ 2)))
        return np.stack([unit_ref(x), unit_ref(y)], 1), unit_ref(x1)
    if sampler == 1:
        n = math.isqrt(spp)
        out2, out1 = indep2.copy(), indep1.copy()
        m = index < n * n
        if m.any():
            cell = kensler_ref(index[m], n * n, hash4_ref(pixel[m], dim[m], seed, 0x5CA1AB1E))
            jx = jitter_ref(pixel[m], index[m], dim[m], seed, 0)
            jy = jitter_ref(pixel[m], index[m], dim[m], seed, 1)
            out2[m] = np.stack([stratum_ref(cell % U32(n), n, jx), stratum_ref(cell // U32(n), n, jy)], 1)
        m = index < spp
        if m.any():
            cell = kensler_ref(index[m], spp, hash4_ref(pixel[m], dim[m], seed, 0x5CA1AB1E ^ 1))
            out1[m] = stratum_ref(cell, spp, jitter_ref(pixel[m], index[m], dim[m], seed, 2))
        return out2.astype(np.float32), out1.astype(np.float32)
    return indep2, indep1


def grid(pixels, spp, dims, first=0):
    """Every (pixel, index, dim) with pixel-major order: arrays of shape (P * spp * D,)."""
    p, i, d = np.meshgrid(np.arange(pixels), np.arange(first, first + spp), np.asarray(dims), indexing="ij")
    return p.ravel().astype(U32), i.ravel().astype(U32), d.ravel().astype(U32)


def run_sampler(device, pixel, index, dim, seed, sampler, spp):
    n = len(pixel)
    arrays = [pixel, index, dim, np.zeros((n, 2), np.float32), np.zeros(n, np.float32)]
    return run(device, "sampler_k", arrays, n, [U32(seed), np.int32(sampler), U32(spp)])[3:]


@pytest.mark.parametrize(("sampler", "spp"), [(0, 64), (1, 64), (1, 200), (2, 64)])
def test_samplers_bit_exact_against_numpy(device, sampler, spp):
    """The generators are integer arithmetic: every device must give these exact bits."""
    pixel, index, dim = grid(16, spp + 8, [0, 1, 5, 1000])
    pixel = pixel * U32(2654435761)  # large pixel ids as well
    out2, out1 = run_sampler(device, pixel, index, dim, 7, sampler, spp)
    again2, again1 = run_sampler(device, pixel, index, dim, 7, sampler, spp)
    ref2, ref1 = sampler_ref(pixel, index, dim, 7, sampler, spp)
    assert np.array_equal(out2, again2) and np.array_equal(out1, again1)
    assert np.array_equal(out2, ref2) and np.array_equal(out1, ref1)
    assert out2.min() >= 0 and out2.max() < 1 and out1.min() >= 0 and out1.max() < 1
    if sampler == 0:  # the independent sampler is rand_unit at dims (dim, dim + 1)
        assert np.array_equal(out2[:, 0], out1)


@pytest.mark.parametrize("spp", [256, 200])
def test_stratified_covers_every_stratum_once(device, spp):
    pixels, dims = 64, [0, 2, 9]
    n = math.isqrt(spp)
    pixel, index, dim = grid(pixels, spp, dims)
    out2, out1 = run_sampler(device, pixel, index, dim, 3, 1, spp)
    out2 = out2.reshape(pixels, spp, len(dims), 2)
    out1 = out1.reshape(pixels, spp, len(dims))
    cells = np.floor(out2[:, : n * n, :, 0] * n) * n + np.floor(out2[:, : n * n, :, 1] * n)
    assert np.all(np.sort(cells, axis=1) == np.arange(n * n)[None, :, None])
    strata1 = np.floor(out1.astype(np.float64) * spp)
    assert np.all(np.sort(strata1, axis=1) == np.arange(spp)[None, :, None])
    # Dimensions and pixels permute their strata differently.
    assert not np.array_equal(cells[:, :, 0], cells[:, :, 1])
    assert not np.array_equal(cells[0], cells[1])


@pytest.mark.parametrize(("k", "first"), [(4, 0), (8, 0), (8, 256), (10, 0)])
def test_sobol_elementary_intervals(device, k, first):
    """Points first .. first + 2^k - 1 of each pixel and dimension, after scrambling and
    shuffling, put exactly one point in each of the 2^k elementary intervals of every shape
    2^-a x 2^-(k-a): a (0, k, 2)-net. The 1-D sequence is stratified in 2^k intervals."""
    pixels, dims, m = 16, [0, 3, 8], 1 << k
    pixel, index, dim = grid(pixels, m, dims, first)
    out2, out1 = run_sampler(device, pixel, index, dim, 5, 2, 0)
    xy = out2.astype(np.float64).reshape(pixels, m, len(dims), 2)
    for a in range(k + 1):
        cell = np.floor(xy[..., 0] * 2**a) * 2 ** (k - a) + np.floor(xy[..., 1] * 2 ** (k - a))
        assert np.all(np.sort(cell, axis=1) == np.arange(m)[None, :, None]), a
    x1 = out1.astype(np.float64).reshape(pixels, m, len(dims))
    assert np.all(np.sort(np.floor(x1 * m), axis=1) == np.arange(m)[None, :, None])
    # Scrambled: pixels do not share points.
    assert not np.array_equal(xy[0], xy[1])


def integration_errors(device, sampler, pixels=2048, spp=256):
    """RMS error over pixels of the 256-sample estimates of ∫∫ x e^(xy) = e - 2 and ∫ e^x = e - 1."""
    pixel, index, dim = grid(pixels, spp, [4])
    out2, out1 = run_sampler(device, pixel, index, dim, 11, sampler, spp)
    x, y = out2[:, 0].astype(np.float64), out2[:, 1].astype(np.float64)
    est2 = (x * np.exp(x * y)).reshape(pixels, spp).mean(axis=1)
    est1 = np.exp(out1.astype(np.float64)).reshape(pixels, spp).mean(axis=1)
    return math.sqrt(np.mean((est2 - (math.e - 2)) ** 2)), math.sqrt(np.mean((est1 - (math.e - 1)) ** 2))


def test_stratified_and_sobol_beat_independent(device):
    indep = integration_errors(device, 0)
    strat = integration_errors(device, 1)
    sobol = integration_errors(device, 2)
    # Independent: sigma / 16 (sigma of x e^(xy) ~ 0.49, of e^x ~ 0.49); unbiased estimates.
    assert 0.02 < indep[0] < 0.04 and 0.02 < indep[1] < 0.04
    for err in (strat, sobol):
        assert err[0] < indep[0] / 10, (indep, strat, sobol)
        assert err[1] < indep[1] / 10, (indep, strat, sobol)
