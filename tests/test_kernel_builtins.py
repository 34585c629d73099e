"""kernels/builtins.cl: the inline forms of OpenCL builtins must compute what the library
builtins compute (reached as clr_lib_name), NaN rules and the rescaling cases included, and
sin_cos_small must match float64 sin/cos within 2 ulp over the samplers' angle range."""

from __future__ import annotations

import numpy as np
import pytest

import clrender
from clrender.program import build, kernel_dir
from clrender.testing import float4, run_kernel, unoptimised_device

cpu_only = pytest.mark.skipif(
    not clrender.get_device().is_cpu, reason="the inline forms are compiled for CPU devices only (INLINE_BUILTINS)"
)

SRC = r"""
__kernel void scalar_k(__global const float* a, __global const float* b, __global float* out) {
    int i = get_global_id(0);
    float x = a[i], y = b[i];
    __global float* o = out + 14 * i;
    o[0] = fmax(x, y);   o[1] = clr_lib_fmax(x, y);
    o[2] = fmin(x, y);   o[3] = clr_lib_fmin(x, y);
    o[4] = fabs(x);      o[5] = clr_lib_fabs(x);
    o[6] = sqrt(fabs(x)); o[7] = clr_lib_sqrt(clr_lib_fabs(x));
    o[8] = mix(x, y, 0.25f); o[9] = clamp(x, -1.0f, 2.0f);
    o[10] = min(x, y);   o[11] = max(x, y);
    o[12] = isfinite(x); o[13] = clr_lib_isfinite(x);
}

__kernel void sqrt8_k(__global const float* a, __global float* out) {
    int i = get_global_id(0);
    float8 x = vload8(i, a);
    vstore8(sqrt(x), 2 * i, out);
    vstore8(clr_lib_sqrt(x), 2 * i + 1, out);
}

__kernel void vector_k(__global const float4* a, __global const float4* b, __global float4* out) {
    int i = get_global_id(0);
    float3 u = a[i].xyz, v = b[i].xyz;
    __global float4* o = out + 6 * i;
    o[0] = (float4)(normalize(u), length(u));
    o[1] = (float4)(clr_lib_normalize(u), clr_lib_length(u));
    o[2] = (float4)(cross(u, v), dot(u, v));
    o[3] = (float4)(clr_lib_cross(u, v), clr_lib_dot(u, v));
    o[4] = (float4)(fmax(u, 0.5f), 0.0f);
    o[5] = (float4)(fabs(u), 0.0f);
}
"""

SINCOS_SRC = r"""
__kernel void sincos_k(__global const float* x, __global float* s, __global float* c) {
    int i = get_global_id(0);
    float cv;
    s[i] = sin_cos_small(x[i], &cv);
    c[i] = cv;
}

__kernel void log1p_k(__global const float* x, __global float* out) {
    int i = get_global_id(0);
    out[i] = log1p_poly(x[i]);
}

__kernel void atan2pi_k(__global const float* y, __global const float* x, __global float* a, __global float* c) {
    int i = get_global_id(0);
    a[i] = atan2pi_poly(y[i], x[i]);
    c[i] = acospi_poly(clamp(x[i], -1.0f, 1.0f));
}
"""


@cpu_only
def test_scalar_forms_match_the_library_including_nan_and_signed_zero():
    rng = np.random.default_rng(1)
    special = np.array([np.nan, -np.nan, np.inf, -np.inf, 0.0, -0.0, 1e-45, -1e-45, 3e38, -3e38], np.float32)
    a = np.concatenate([rng.normal(0, 10, 990).astype(np.float32), special])
    b = np.concatenate([rng.normal(0, 10, 990).astype(np.float32), special[::-1]])
    ab = np.stack(np.meshgrid(special, special), -1).reshape(-1, 2)  # every pair of specials
    a, b = np.concatenate([a, ab[:, 0]]), np.concatenate([b, ab[:, 1]])
    n = a.size
    (out,) = run_kernel(SRC, ["types.cl"], "scalar_k", [a, b, np.zeros(14 * n, np.float32)], n)[2:]
    o = out.reshape(n, 14)
    for ours, lib in ((0, 1), (2, 3), (4, 5), (6, 7), (12, 13)):
        np.testing.assert_array_equal(o[:, ours].view(np.uint32), o[:, lib].view(np.uint32))
    np.testing.assert_array_equal(o[:, 12], np.isfinite(a))
    np.testing.assert_array_equal(o[:, 0], np.fmax(a, b))
    np.testing.assert_array_equal(o[:, 2], np.fmin(a, b))
    finite = np.isfinite(a) & np.isfinite(b) & (np.abs(a) < 1e30) & (np.abs(b) < 1e30)
    fa, fb = a[finite], b[finite]
    np.testing.assert_allclose(o[finite, 8], fa + (fb - fa) * np.float32(0.25), rtol=1e-6)
    ok = ~np.isnan(a)
    np.testing.assert_array_equal(o[ok, 9], np.clip(a, -1, 2)[ok])
    ok = ~(np.isnan(a) | np.isnan(b))
    np.testing.assert_array_equal(o[ok, 10], np.minimum(a, b)[ok])
    np.testing.assert_array_equal(o[ok, 11], np.maximum(a, b)[ok])


@cpu_only
def test_eight_lane_sqrt_matches_the_library_bit_for_bit():
    rng = np.random.default_rng(3)
    special = np.array([np.nan, np.inf, 0.0, -0.0, 1e-45, 1.17e-38, 3e38, 1.0], np.float32)
    a = np.concatenate([np.exp(rng.uniform(-90, 88, 8000)).astype(np.float32), np.tile(special, 8)])
    n = a.size // 8
    (out,) = run_kernel(SRC, ["types.cl"], "sqrt8_k", [a, np.zeros(2 * a.size, np.float32)], n)[1:]
    o = out.reshape(n, 2, 8)
    np.testing.assert_array_equal(o[:, 0].view(np.uint32), o[:, 1].view(np.uint32))
    np.testing.assert_array_equal(o[:, 0].ravel().view(np.uint32), np.sqrt(a).view(np.uint32))


@cpu_only
def test_vector_forms_match_the_library_on_tiny_huge_and_zero_vectors():
    rng = np.random.default_rng(2)
    u = rng.normal(size=(1000, 3)).astype(np.float32)
    u[:100] *= np.float32(1e-25)  # squared length underflows: the library's rescaling path
    u[100:200] *= np.float32(1e25)  # squared length overflows
    u[200:210] = 0.0
    u[210:220] = [[1e-45, 0, 0]] * 10
    v = rng.normal(size=(1000, 3)).astype(np.float32)
    n = len(u)
    (out,) = run_kernel(SRC, ["types.cl"], "vector_k", [float4(u), float4(v), np.zeros((6 * n, 4), np.float32)], n)[2:]
    o = out.reshape(n, 6, 4)
    assert np.all(np.isfinite(o[:, 0]))
    np.testing.assert_allclose(o[:, 0], o[:, 1], rtol=3e-7, atol=0)  # within an ulp or so of the library
    unit = u[220:].astype(np.float64) / np.linalg.norm(u[220:].astype(np.float64), axis=1, keepdims=True)
    np.testing.assert_allclose(o[220:, 0, :3], unit, rtol=0, atol=2e-7)
    np.testing.assert_array_equal(o[200:210, 0, :3], 0.0)  # zero stays zero (the specification's rule)
    np.testing.assert_allclose(o[:, 2], o[:, 3], rtol=1e-5, atol=1e-30)
    np.testing.assert_array_equal(o[:, 4, :3], np.fmax(u, np.float32(0.5)))
    np.testing.assert_array_equal(o[:, 5, :3], np.abs(u))


def test_sin_cos_small_is_within_two_ulp_over_the_sampler_range():
    rng = np.random.default_rng(3)
    x = rng.uniform(-4 * np.pi, 4 * np.pi, 200_000).astype(np.float32)
    # quadrant borders, zero, tiny angles and the range ends
    k = np.arange(-8, 9)
    borders = (k * np.pi / 4).astype(np.float32)
    edges = np.concatenate([borders, np.nextafter(borders, np.inf), np.nextafter(borders, -np.inf)])
    x = np.concatenate([x, edges, np.float32([0.0, -0.0, 1e-30, -1e-30, 1e-7, 2 * np.pi])]).astype(np.float32)
    s, c = run_kernel(SINCOS_SRC, ["types.cl"], "sincos_k", [x, np.zeros_like(x), np.zeros_like(x)], x.size)[1:]
    xs = x.astype(np.float64)
    # absolute error in ulps of 1 where the value is small: near a zero of sin or cos the
    # reduced argument carries an absolute error of a few 1e-8, as any float32 reduction does
    for got, exact in ((s, np.sin(xs)), (c, np.cos(xs))):
        err = np.abs(got.astype(np.float64) - exact)
        assert np.all(err <= np.maximum(2 * np.spacing(np.abs(exact).astype(np.float32)), 1.2e-7)), err.max()
    assert s[x.size - 6] == 0.0 and c[x.size - 6] == 1.0
    assert np.all(np.abs(s) <= 1) and np.all(np.abs(c) <= 1)
    np.testing.assert_allclose(s * s + c * c, 1.0, atol=3e-7)


def test_atan2pi_and_acospi_polynomials_are_within_two_and_a_half_ulp():
    """atan2pi_poly(y, x) = atan2(y, x) / pi and acospi_poly(c) = acos(c) / pi (the lat-long
    maps' angles) within 2.5 ulp of float64's (2.29 seen: the ratio's division, the fit and the
    final multiply by 1/pi each round), over directions of every octant, the octant
    borders, the axes (signed zeros), tiny and huge ratios and cosines near +-1."""
    rng = np.random.default_rng(5)
    d = rng.normal(size=(200_000, 2))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t8 = np.float32(np.tan(np.pi / 8))
    edges = [(0, 1), (0, -1), (1, 0), (-1, 0), (-0.0, 1), (-0.0, -1), (1, 1), (-1, 1), (1, -1), (-1, -1),
             (t8, 1), (np.nextafter(t8, 1), 1), (np.nextafter(t8, 0), 1), (1e-30, 1), (1, 1e-30), (-1e-30, -1),
             (3e38, 1), (1, 3e38), (1e-45, 1e-45), (0.5, 1.0), (1.0, 0.9999999)]  # fmt: skip
    y = np.concatenate([d[:, 0], [e[0] for e in edges]]).astype(np.float32)
    x = np.concatenate([d[:, 1], [e[1] for e in edges]]).astype(np.float32)
    cos = np.float32(
        [1.0, -1.0, 0.0, -0.0, 0.5, -0.5, np.nextafter(np.float32(1), 0), np.nextafter(np.float32(-1), 0), 1e-8]
    )
    x = np.concatenate([x, cos]).astype(np.float32)
    y = np.concatenate([y, np.ones_like(cos)]).astype(np.float32)
    a, c = run_kernel(SINCOS_SRC, ["types.cl"], "atan2pi_k", [y, x, np.zeros_like(x), np.zeros_like(x)], x.size)[2:]
    # the sign of a zero is not read: atan2(-0, -1) is pi here, the seam's other side
    unsigned = [np.where(v == 0, 0.0, v.astype(np.float64)) for v in (y, x)]
    exact = np.arctan2(*unsigned) / np.pi
    err = np.abs(a.astype(np.float64) - exact)
    ulps = err / np.spacing(np.abs(exact).astype(np.float32))
    assert np.all(ulps <= 2.5), ulps.max()
    cx = np.clip(x, -1, 1).astype(np.float64)
    exact_c = np.arccos(cx) / np.pi
    err_c = np.abs(c.astype(np.float64) - exact_c)
    # near c = 1 the result's own ulp is tiny; the rounding of c itself bounds it there
    bound = np.maximum(2.5 * np.spacing(exact_c.astype(np.float32)), 2 * np.spacing(np.float32(1)) / np.pi)
    assert np.all(err_c <= bound), (err_c / bound).max()
    assert c[x.size - 9] == 0.0 and c[x.size - 8] == 1.0 and c[x.size - 7] == 0.5 and c[x.size - 6] == 0.5
    assert np.all((a >= -1) & (a <= 1)) and np.all((c >= 0) & (c <= 1))


def test_log1p_polynomial_is_within_two_and_a_half_ulp():
    """log1p_poly (Beckmann's sampler takes log1p(-u), u in [0, 1)) within 2.5 ulp of float64's
    log1p over (-1, 1], tiny arguments (log1p x = x) and the ends of the mantissa reduction
    (1 + x near sqrt(1/2) and sqrt(2)); -inf at -1, NaN below -1 and at NaN, +inf at +inf."""
    rng = np.random.default_rng(6)
    x = np.concatenate([-rng.random(200_000), -(10 ** rng.uniform(-30, 0, 50_000)), rng.random(50_000),
                        10 ** rng.uniform(-30, 0, 20_000)])  # fmt: skip
    borders = np.float32([np.sqrt(0.5) - 1, np.sqrt(2) - 1, -0.5, 0.0, -0.0, 1.0, 1e-45, -1e-45])
    near = np.concatenate([borders, np.nextafter(borders, np.float32(1)), np.nextafter(borders, np.float32(-1))])
    x = np.concatenate([x.astype(np.float32), near, [np.nextafter(np.float32(-1), np.float32(0))]]).astype(np.float32)
    x = x[x > -1]
    (got,) = run_kernel(SINCOS_SRC, ["types.cl"], "log1p_k", [x, np.zeros_like(x)], x.size)[1:]
    exact = np.log1p(x.astype(np.float64))
    ulps = np.abs(got - exact) / np.spacing(np.abs(exact).astype(np.float32))
    assert np.all(ulps <= 2.5), (ulps.max(), x[np.argmax(ulps)])
    assert np.all(got[np.abs(x) < 1e-8] == x[np.abs(x) < 1e-8])
    special = np.float32([-1.0, -1.5, np.nan, np.inf])
    (got,) = run_kernel(SINCOS_SRC, ["types.cl"], "log1p_k", [special, np.zeros_like(special)], 4)[1:]
    assert got[0] == -np.inf and np.isnan(got[1]) and np.isnan(got[2]) and got[3] == np.inf


@pytest.mark.parametrize("name", sorted(p.name for p in kernel_dir().glob("*.cl")))
def test_every_kernel_file_builds_with_the_library_builtins(name):
    """What a GPU compiles: no inline forms (INLINE_BUILTINS off), every feature on. Built
    without optimisation: the compiler's checks are the same, and the files build in 11 s
    instead of 26 (cold, one process, AMD EPYC Zen 5)."""
    features = ["TRIANGLES", "SPHERES", "PLANES", "VERTEX_NORMALS", "REFLECTION", "REFRACTION", "AREA_LIGHTS"]
    defines = {f"HAS_{f}": True for f in features} | {"INLINE_BUILTINS": False}
    assert build(unoptimised_device(), [name], defines).program is not None
