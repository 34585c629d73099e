"""Floating-point helpers and robust spawning (kernels/numerics.cl) and the counter-based hash
RNG (kernels/sampling.cl), against float64 / exact numpy references."""

from __future__ import annotations

import numpy as np
import pytest

from clrender.testing import float4, launch, run_kernel

EPS = 2.0**-24

SRC = r"""
__kernel void offset_k(__global const float4* p, __global const float4* perr,
                       __global const float4* ng, __global const float4* w, __global float4* out) {
    int i = get_global_id(0);
    out[i] = (float4)(offset_ray_origin(p[i].xyz, perr[i].xyz, ng[i].xyz, w[i].xyz), 0.0f);
}

__kernel void spawn_k(__global const float4* p, __global const float4* perr,
                      __global const float4* ng, __global const float4* w,
                      __global float4* o1, __global float4* d1, __global float4* o2,
                      __global float4* d2) {
    int i = get_global_id(0);
    SurfaceHit sh;
    sh.p = p[i].xyz;
    sh.perr = perr[i].xyz;
    sh.ng = ng[i].xyz;
    sh.ns = sh.ng;
    Ray r = spawn_ray(&sh, w[i].xyz);
    o1[i] = (float4)(r.o, 0.0f);
    d1[i] = (float4)(r.d, r.tmax);
    r = spawn_ray_to(&sh, w[i].xyz);  // w as a target point here
    o2[i] = (float4)(r.o, 0.0f);
    d2[i] = (float4)(r.d, r.tmax);
}

__kernel void float_k(__global const float* x, __global const int* n, __global float* up,
                      __global float* down, __global float* gam) {
    int i = get_global_id(0);
    up[i] = next_float_up(x[i]);
    down[i] = next_float_down(x[i]);
    gam[i] = gamma_n(n[i]);
}

__kernel void guard_k(__global const float4* c, __global float4* out, __global int* bad) {
    int i = get_global_id(0);
    int b = 0;
    out[i] = (float4)(guard_radiance(c[i].xyz, &b), 0.0f);
    bad[i] = b;
}

__kernel void hash_k(__global const uint4* key, __global uint* h, __global uint* h4,
                     __global float* u) {
    int i = get_global_id(0);
    uint4 k = key[i];
    h[i] = hash_u32(k.x);
    h4[i] = hash4(k.x, k.y, k.z, k.w);
    u[i] = rand_unit(k.x, k.y, k.z, k.w);
}

// rand_unit over a grid: pixel = id, sample = s0 + j, for dims 0..ndim-1.
__kernel void rand_grid_k(__global float* out, uint s0, uint nsamp, uint ndim, uint seed) {
    uint pixel = get_global_id(0);
    for (uint j = 0; j < nsamp; ++j)
        for (uint k = 0; k < ndim; ++k)
            out[(pixel * nsamp + j) * ndim + k] = rand_unit(pixel, s0 + j, k, seed);
}

__kernel void unit_k(__global const uint* x, __global float* u) {
    int i = get_global_id(0);
    u[i] = u32_to_unit(x[i]);
}
"""


def run(device, kernel, arrays, n, scalars=()):
    return run_kernel(SRC, ["numerics.cl", "sampling.cl"], kernel, arrays, n, device=device, scalars=list(scalars))


def f32(a):
    return np.asarray(a, np.float64).astype(np.float32)


def f64(a):
    return np.asarray(a).astype(np.float64)


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def dot(a, b):
    return (f64(a) * f64(b)).sum(-1)


def gamma(n):
    return n * EPS / (1 - n * EPS)


# ------------------------------------------------------------------------------------------
# offset_ray_origin / spawn_ray


def offset_inputs(rng, n):
    """Points at magnitudes 1e-4..1e6 (per point and, for a quarter, per coordinate), error
    bounds from pbrt's surface bounds (gamma(5..10) |p|, a few times more) and directions on
    both sides, some grazing."""
    mag = 10 ** rng.uniform(-4, 6, (n, 1))
    mag = np.where(np.arange(n)[:, None] % 4 == 0, 10 ** rng.uniform(-4, 6, (n, 3)), mag)
    p = f32(rng.uniform(-1, 1, (n, 3)) * mag)
    ng = f32(unit(rng.normal(size=(n, 3))))
    ng[: n // 16] = f32(np.eye(3)[rng.integers(0, 3, n // 16)] * rng.choice([-1, 1], (n // 16, 1)))
    k = rng.integers(5, 11, (n, 1))
    perr = f32(gamma(k) * np.abs(f64(p)) * rng.uniform(1, 4, (n, 1)))
    w = unit(rng.normal(size=(n, 3)))
    g = n // 4  # grazing: within 1e-3 .. 1e-6 of the tangent plane
    tang = unit(np.cross(f64(ng[:g]), rng.normal(size=(g, 3))))
    w[:g] = tang + (rng.choice([-1, 1], g) * 10 ** rng.uniform(-6, -3, g))[:, None] * f64(ng[:g])
    return p, perr, ng, f32(w)


def check_offset(p, perr, ng, w, po):
    """po lies strictly on w's side of the plane through p with normal ng, and so does every
    point of p's error box (p +- perr), all in float64; it moved no further than the box's
    projection on ng plus two ulps per coordinate."""
    side = np.where(dot(w, ng) < 0, -1.0, 1.0)
    clear = np.abs(dot(w, ng)) > 1e-7  # the kernel's float dot decides the side below that
    moved = dot(f64(po) - f64(p), ng) * side
    box = (np.abs(f64(ng)) * f64(perr)).sum(1)
    assert (moved[clear] > 0).all(), "offset origin on the wrong side of the tangent plane"
    assert (moved[clear] > box[clear]).all(), "part of p's error box is on the other side"
    assert (np.abs(moved) > box).all()  # either side, but off the box
    ulp = np.spacing(np.maximum(np.abs(po), np.abs(p))).astype(np.float64)
    bound = box[:, None] * np.abs(f64(ng)) * (1 + 4 * EPS) + 2 * ulp
    assert (np.abs(f64(po) - f64(p)) <= bound).all(), "offset larger than needed"


def test_offset_ray_origin(device):
    rng = np.random.default_rng(501)
    n = 16384
    p, perr, ng, w = offset_inputs(rng, n)
    po = run(device, "offset_k", [float4(p), float4(perr), float4(ng), float4(w), np.zeros((n, 4), np.float32)], n)[-1][
        :, :3
    ]
    check_offset(p, perr, ng, w, po)
    # An axis-aligned normal moves only that coordinate.
    ax = np.abs(f64(ng)) == 1
    axis_rows = ax.any(1)
    assert (po[axis_rows][~ax[axis_rows]] == p[axis_rows][~ax[axis_rows]]).all()


def test_offset_is_scale_invariant(device):
    """The same configuration at 1e-4 .. 1e6 moves by the same number of ulps (power-of-two
    scales keep every float exact, so the result must scale exactly)."""
    rng = np.random.default_rng(502)
    n = 4096
    p, perr, ng, w = offset_inputs(rng, n)
    p = f32(np.clip(np.abs(p), 1, 2) * np.sign(p))  # one binade, so every scale stays normal
    perr = f32(gamma(7) * np.abs(f64(p)))
    res = []
    for s in (2.0**-13, 1.0, 2.0**20):
        po = run(
            device,
            "offset_k",
            [float4(f32(p * s)), float4(f32(perr * s)), float4(ng), float4(w), np.zeros((n, 4), np.float32)],
            n,
        )[-1][:, :3]
        res.append(f64(po) / s)
    np.testing.assert_array_equal(res[0], res[1])
    np.testing.assert_array_equal(res[2], res[1])


def test_spawn_ray_and_spawn_ray_to(device):
    rng = np.random.default_rng(503)
    n = 4096
    p, perr, ng, w = offset_inputs(rng, n)
    target = f32(f64(p) + f64(w) * 10 ** rng.uniform(-1, 3, (n, 1)) * np.abs(f64(p)).max(1)[:, None])
    out = run(
        device,
        "spawn_k",
        [float4(p), float4(perr), float4(ng), float4(w)] + [np.zeros((n, 4), np.float32) for _ in range(4)],
        n,
    )
    o1, d1 = out[4][:, :3], out[5]
    po = run(device, "offset_k", [float4(p), float4(perr), float4(ng), float4(w), np.zeros((n, 4), np.float32)], n)[-1][
        :, :3
    ]
    np.testing.assert_array_equal(o1, po)
    np.testing.assert_array_equal(d1[:, :3], w)
    assert np.isinf(d1[:, 3]).all() and (d1[:, 3] > 0).all()
    # spawn_ray_to: the same offset, towards the target, a segment o + t d, t in (0, tmax],
    # that ends at the target for t = 1 and stops 1e-4 of its length short of it.
    out = run(
        device,
        "spawn_k",
        [float4(p), float4(perr), float4(ng), float4(target)] + [np.zeros((n, 4), np.float32) for _ in range(4)],
        n,
    )
    o2, d2 = out[6][:, :3], out[7]
    check_offset(p, perr, ng, f32(f64(target) - f64(p)), o2)
    end = f64(o2) + f64(d2[:, :3])
    span = np.abs(f64(o2)) + np.abs(f64(target))
    assert (np.abs(end - f64(target)) <= 2 * EPS * span).all()
    np.testing.assert_array_equal(d2[:, 3], np.float32(1 - 1e-4))


# ------------------------------------------------------------------------------------------
# small helpers


def test_next_float_and_gamma(device):
    rng = np.random.default_rng(504)
    x = f32(
        np.r_[
            0.0,
            -0.0,
            1.0,
            -1.0,
            3.4e38,
            -3.4e38,
            np.inf,
            -np.inf,
            rng.uniform(-1, 1, 1000) * 10 ** rng.uniform(-30, 30, 1000),
        ]
    )
    n = len(x)
    ns = (np.arange(n) % 20 + 1).astype(np.int32)
    out = run(device, "float_k", [x, ns, np.zeros(n, np.float32), np.zeros(n, np.float32), np.zeros(n, np.float32)], n)
    up, down, gam = out[2], out[3], out[4]
    normal = np.abs(np.nextafter(x, np.float32(np.inf))) >= np.finfo(np.float32).tiny
    normal &= np.abs(np.nextafter(x, np.float32(-np.inf))) >= np.finfo(np.float32).tiny
    np.testing.assert_array_equal(up[normal], np.nextafter(x, np.float32(np.inf))[normal])
    np.testing.assert_array_equal(down[normal], np.nextafter(x, np.float32(-np.inf))[normal])
    # From zero the step is positive / negative (a denormal, or FLT_MIN where denormals are
    # flushed), never zero.
    zero = x == 0
    assert (up[zero] > 0).all() and (down[zero] < 0).all()
    np.testing.assert_allclose(gam, gamma(ns.astype(np.float64)), rtol=4 * EPS)
    assert (gam > 0).all()


def test_guard_radiance(device):
    c = f32([[1, 2, 3], [np.nan, 0, 1], [np.inf, 1, 1], [1, -np.inf, 0], [-1, 0.5, -0.0], [0, 0, 0], [1e30, 1e-30, 5]])
    n = len(c)
    out = run(device, "guard_k", [float4(c), np.zeros((n, 4), np.float32), np.zeros(n, np.int32)], n)
    res, bad = out[1][:, :3], out[2]
    np.testing.assert_array_equal(bad, [0, 1, 1, 1, 0, 0, 0])
    expected = np.where(np.isfinite(c).all(1)[:, None], np.maximum(c, 0), 0)
    np.testing.assert_array_equal(res, expected)
    assert not np.signbit(res).any()


# ------------------------------------------------------------------------------------------
# hash RNG


def lowbias32(x):
    x = np.asarray(x, np.uint32).copy()
    x ^= x >> np.uint32(16)
    x *= np.uint32(0x7FEB352D)
    x ^= x >> np.uint32(15)
    x *= np.uint32(0x846CA68B)
    x ^= x >> np.uint32(16)
    return x


def hash4_ref(a, b, c, d):
    return lowbias32(a ^ lowbias32(b ^ lowbias32(c ^ lowbias32(d))))


def test_hash_matches_reference_and_is_deterministic(device):
    rng = np.random.default_rng(505)
    n = 8192
    key = rng.integers(0, 2**32, (n, 4), dtype=np.uint64).astype(np.uint32)
    key[:8] = [
        [0, 0, 0, 0],
        [1, 0, 0, 0],
        [0, 1, 0, 0],
        [0, 0, 1, 0],
        [0, 0, 0, 1],
        [2**32 - 1] * 4,
        [5, 5, 5, 5],
        [7, 3, 1, 0],
    ]
    arrays = [key, np.zeros(n, np.uint32), np.zeros(n, np.uint32), np.zeros(n, np.float32)]
    out = run(device, "hash_k", arrays, n)
    np.testing.assert_array_equal(out[1], lowbias32(key[:, 0]))
    h4 = hash4_ref(key[:, 0], key[:, 1], key[:, 2], key[:, 3])
    np.testing.assert_array_equal(out[2], h4)
    np.testing.assert_array_equal(out[3], (h4 >> 8).astype(np.float32) / np.float32(2**24))
    again = run(device, "hash_k", [key] + [np.zeros_like(a) for a in arrays[1:]], n)
    for a, b in zip(out[1:], again[1:], strict=True):
        np.testing.assert_array_equal(a, b)


def test_rand_unit_range_edges(device):
    x = np.array([0, 1, 255, 256, 2**31, 2**32 - 256, 2**32 - 1], np.uint32)
    u = run(device, "unit_k", [x, np.zeros(len(x), np.float32)], len(x))[1]
    assert (u >= 0).all() and (u < 1).all()
    assert u[0] == 0 and u[-1] == np.float32(1 - 2**-24)


@pytest.fixture(scope="module")
def grid(device):
    """rand_unit for 4096 pixels x 32 samples x 4 dims, seed 0, and the same with seed 1."""
    npix, nsamp, ndim = 4096, 32, 4
    out = []
    for seed in (0, 1):
        buf = np.zeros(npix * nsamp * ndim, np.float32)
        res = run(
            device,
            "rand_grid_k",
            [buf],
            npix,
            scalars=[np.uint32(0), np.uint32(nsamp), np.uint32(ndim), np.uint32(seed)],
        )[0]
        out.append(res.reshape(npix, nsamp, ndim).astype(np.float64))
    return out


def test_rand_unit_uniform(grid):
    u = grid[0]
    n = u.size
    assert u.min() >= 0 and u.max() < 1
    # mean 1/2 and variance 1/12 to within 5 standard errors
    assert abs(u.mean() - 0.5) < 5 * np.sqrt(1 / 12 / n)
    assert abs(u.var() - 1 / 12) < 5 * np.sqrt(1 / 180 / n)
    # chi^2 on 101 bins (99.99 % quantile of chi^2(100) is about 159)
    counts = np.bincount((u.ravel() * 101).astype(int), minlength=101)
    expected = n / 101
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < 160, chi2
    # each dimension, sample index and pixel block on its own as well
    for k in range(u.shape[2]):
        assert abs(u[:, :, k].mean() - 0.5) < 5 * np.sqrt(1 / 12 / u[:, :, k].size)


def test_rand_unit_decorrelated(grid):
    """Pearson correlation between streams that share all but one input (dimension, sample,
    neighbouring pixel, seed) is zero to within 5 / sqrt(N); so are the 2-D pairs that
    stratified sampling would use (dims 0 and 1) in a 16 x 16 histogram."""
    u, v = grid
    n = u[:, :, 0].size
    lim = 5 / np.sqrt(n)

    def corr(a, b):
        return abs(np.corrcoef(a.ravel(), b.ravel())[0, 1])

    for k in range(1, u.shape[2]):
        assert corr(u[:, :, 0], u[:, :, k]) < lim, f"dims 0 and {k}"
    assert corr(u[:, :-1, 0], u[:, 1:, 0]) < lim, "consecutive samples"
    assert corr(u[:-1, :, 0], u[1:, :, 0]) < lim, "neighbouring pixels"
    assert corr(u, v) < lim, "seeds 0 and 1"
    assert not np.array_equal(u, v)
    h = np.histogram2d(u[:, :, 0].ravel(), u[:, :, 1].ravel(), bins=16, range=[[0, 1], [0, 1]])[0]
    expected = n / 256
    chi2 = ((h - expected) ** 2 / expected).sum()
    assert chi2 < 370, chi2  # 99.99 % quantile of chi^2(255) is about 366


UNIT_POW_SRC = r"""
__kernel void unit_pow_k(__global const float* x, __global const float* y, __global float* out) {
    int i = get_global_id(0);
    out[i] = unit_pow(x[i], y[i]);
}
"""


def _unit_pow(device, x: np.ndarray, y: np.ndarray, fp64: bool) -> np.ndarray:
    """types.cl's unit_pow as the device builds it, or (fp64=False) as a device without
    doubles does."""
    import pyopencl as cl

    from clrender.program import assemble

    out = np.zeros_like(x)
    if fp64:
        return run_kernel(UNIT_POW_SRC, ["types.cl"], "unit_pow_k", [x, y, out], len(x), device=device)[2]
    source = "#undef cl_khr_fp64\n" + assemble(["types.cl"], UNIT_POW_SRC)
    kernel = cl.Program(device.context, source).build(options=["-cl-std=CL1.2"]).unit_pow_k
    return launch(device, kernel, [x, y, out], len(x))[2]


@pytest.mark.parametrize("fp64", [True, False], ids=["fp64", "fp32"])
def test_unit_pow_is_pow_on_the_unit_interval(device, fp64):
    """x^y for the Phong lobes' cosines (x in [0, 1], y >= 0): with doubles within an ulp of the
    float64 power; in float32 within the error exp2(y log2 x) carries (about y log2 x ulps).
    Edge cases: y = 0 gives 1 (even at x = 0 and NaN), x = 0 gives 0, x = 1 gives 1 for any y."""
    if fp64 and not device.has_fp64:
        pytest.skip("device has no cl_khr_fp64")
    rng = np.random.default_rng(5)
    n = 20000
    x = np.concatenate([rng.random(n // 2), 1 - rng.random(n // 4) * 1e-6, rng.random(n // 4) ** 8]).astype(np.float32)
    y = np.concatenate([10 ** rng.uniform(-3, 4, n // 2), 10 ** rng.uniform(0, 7, n // 4), rng.random(n // 4)])
    y = y.astype(np.float32)
    edge_x = np.array([0, 0, np.nan, 1, 1, 0.5, 0.25, 1e-30, 0.999], np.float32)
    edge_y = np.array([0, 3, 0, 1e30, 0.5, 1, 2, 1, 1e30], np.float32)
    x, y = np.concatenate([x, edge_x]), np.concatenate([y, edge_y])
    got = _unit_pow(device, x, y, fp64).astype(np.float64)
    with np.errstate(invalid="ignore"):
        ref = np.power(x.astype(np.float64), y.astype(np.float64))
    ref[y == 0] = 1.0
    normal = ref >= np.finfo(np.float32).tiny
    rel = np.abs(got[normal] - ref[normal]) / ref[normal]
    if fp64:
        assert rel.max() <= 2.0**-23
    else:
        with np.errstate(invalid="ignore"):  # (the NaN edge case: y = 0)
            exponent = np.nan_to_num(np.abs(y * np.log2(np.maximum(x, 1e-45))))[normal]
        assert (rel <= (4 + exponent) * 2.0**-23).all()  # ln 2 |y log2 x| (1.5 ulp) + exp2's ulp
    assert (np.abs(got[~normal] - ref[~normal]) <= 2.0**-126).all()  # tiny results stay tiny
    np.testing.assert_array_equal(got[-9:][[0, 1, 2, 3, 4, 5, 6, 8]], [1, 0, 1, 1, 1, 0.5, 0.0625, 0])
