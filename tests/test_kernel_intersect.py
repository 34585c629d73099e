"""Ray-primitive intersection (kernels/intersect.cl) against float64 references.

Every reference takes the float32 inputs the device saw as exact and evaluates in float64, so
a disagreement is the kernel's own error, never input rounding. Tolerances are stated where
they are used; EPS is the float32 unit roundoff 2^-24 (MACHINE_EPS in kernels/numerics.cl).

Each test runs twice: as built for the device (``fp64``: PoCL has cl_khr_fp64, so the double
paths of sphere_roots and the edge re-evaluation of intersect_triangle are taken) and with
``cl_khr_fp64`` undefined, which is what a GPU without doubles compiles (``fp32``).
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from clrender.program import assemble
from clrender.testing import float4, run_kernel

EPS = 2.0**-24  # float32 unit roundoff
EPS64 = 2.0**-53

SRC = r"""
__kernel void sphere_k(__global const float4* o, __global const float4* d,
                       __global const float4* sph, __global const float* tmax,
                       __global float* t_out) {
    int i = get_global_id(0);
    float t;
    t_out[i] = intersect_sphere(o[i].xyz, d[i].xyz, tmax[i], sph[i], &t) ? t : -1.0f;
}

__kernel void tri_k(__global const float4* o, __global const float4* d,
                    __global const float4* v, __global const float* tmax,
                    __global float4* out) {
    int i = get_global_id(0);
    RayShear s = ray_shear(d[i].xyz);
    float t, b1, b2;
    bool hit = intersect_triangle(o[i].xyz, tmax[i], &s, v[3 * i].xyz, v[3 * i + 1].xyz,
                                  v[3 * i + 2].xyz, &t, &b1, &b2);
    out[i] = hit ? (float4)(t, b1, b2, 1.0f) : (float4)(0.0f);
}

// Brute force over a triangle soup: closest hit (t, index) and the number of triangles hit.
__kernel void mesh_k(__global const float4* o, __global const float4* d,
                     __global const float4* v, __global float* t_out, __global int* id_out,
                     __global int* n_out, int ntri) {
    int i = get_global_id(0);
    RayShear s = ray_shear(d[i].xyz);
    float best = INFINITY;
    int id = -1, n = 0;
    for (int k = 0; k < ntri; ++k) {
        float t, b1, b2;
        if (intersect_triangle(o[i].xyz, INFINITY, &s, v[3 * k].xyz, v[3 * k + 1].xyz,
                               v[3 * k + 2].xyz, &t, &b1, &b2)) {
            ++n;
            if (t < best) {
                best = t;
                id = k;
            }
        }
    }
    t_out[i] = id >= 0 ? best : -1.0f;
    id_out[i] = id;
    n_out[i] = n;
}

__kernel void plane_k(__global const float4* o, __global const float4* d,
                      __global const float4* pl, __global const float* tmax,
                      __global float* t_out) {
    int i = get_global_id(0);
    float t;
    t_out[i] = intersect_plane(o[i].xyz, d[i].xyz, tmax[i], pl[i], &t) ? t : -1.0f;
}

__kernel void bounded_plane_k(__global const float4* o, __global const float4* d,
                              __global const float4* pl, __global const float4* bound,
                              __global const float* tmax, __global float* t_out) {
    int i = get_global_id(0);
    float t;
    t_out[i] = intersect_bounded_plane(o[i].xyz, d[i].xyz, tmax[i], pl[i], bound[i], &t) ? t : -1.0f;
}

__kernel void box_k(__global const float4* o, __global const float4* d,
                    __global const float4* lo, __global const float4* hi,
                    __global const float* tmax, __global float2* out) {
    int i = get_global_id(0);
    float te;
    float3 inv_d = 1.0f / d[i].xyz;
    bool hit = intersect_box(o[i].xyz, inv_d, tmax[i], lo[i].xyz, hi[i].xyz, &te);
    out[i] = (float2)(hit ? 1.0f : 0.0f, te);
}
"""

_NOFP64_PROGRAMS: dict = {}


def _launch(device, kernel_name, arrays, n, scalars=(), fp64=True):
    if fp64:
        return run_kernel(SRC, ["intersect.cl"], kernel_name, arrays, n, device=device, scalars=list(scalars))
    key = id(device.context)
    if key not in _NOFP64_PROGRAMS:
        # What a device without doubles compiles: every `#ifdef cl_khr_fp64` path is off.
        source = "#undef cl_khr_fp64\n" + assemble(["intersect.cl"], SRC)
        program = cl.Program(device.context, source).build(options=["-cl-std=CL1.2"])
        _NOFP64_PROGRAMS[key] = {k.function_name: k for k in program.all_kernels()}
    kernel = _NOFP64_PROGRAMS[key][kernel_name]
    ctx, q = device.context, device.queue
    host = [np.ascontiguousarray(a) for a in arrays]
    mf = cl.mem_flags
    bufs = [cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=a) for a in host]
    kernel.set_args(*bufs, *scalars)
    cl.enqueue_nd_range_kernel(q, kernel, (n,), None)
    for a, b in zip(host, bufs, strict=True):
        cl.enqueue_copy(q, a, b)
    q.finish()
    return host


@pytest.fixture(params=["fp64", "fp32"])
def fp64(request, device):
    if request.param == "fp64" and not device.has_fp64:
        pytest.skip("device has no cl_khr_fp64")
    return request.param == "fp64"


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rand_dirs(rng, n):
    return unit(rng.normal(size=(n, 3)))


def f32(a):
    return np.asarray(a, np.float64).astype(np.float32)


def f64(a):
    return np.asarray(a).astype(np.float64)


# ------------------------------------------------------------------------------------------
# ray-sphere


def sphere_ref(o, d, sph):
    """float64 roots (t0 <= t1, NaN without real roots) of the float32 inputs, the signed
    distance of the ray line from the surface (< 0: the line crosses the sphere) and |f|."""
    o, d, c, r = f64(o)[:, :3], f64(d)[:, :3], f64(sph)[:, :3], f64(sph)[:, 3]
    f = o - c
    a = (d * d).sum(1)
    b = -(f * d).sum(1)
    perp = f + (b / a)[:, None] * d
    dist_line = np.sqrt((perp * perp).sum(1))
    disc = (r - dist_line) * (r + dist_line)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = b + np.copysign(np.sqrt(a * disc), b)
        cc = (f * f).sum(1) - r * r
        ta, tb = cc / q, q / a
    t0, t1 = np.fmin(ta, tb), np.fmax(ta, tb)
    t0[disc < 0] = np.nan
    t1[disc < 0] = np.nan
    return t0, t1, dist_line - r, np.linalg.norm(f, axis=1)


def sphere_tolerance(fp64, t, f_len, r, d_len, cos_hit):
    """Bound on |t_device - t_ref|. The root's condition number is (|f| + r) / (|d| cos), cos
    the angle between ray and normal at the hit: the hit point moves along the normal by the
    error of f = o - c and of the discriminant (a few roundings of |f|, r), and along the ray
    by that over cos. With doubles that error is ~2^-53 and the root is rounded to float once
    (<= 1 ulp, 2 allowed); without doubles the float evaluation's error is ~16 EPS (|f| + r)
    (f, b, perp, |perp|^2 and the square root each add a few EPS |f|)."""
    work = 64 * EPS64 if fp64 else 16 * EPS
    return 4 * EPS * np.abs(t) + work * (f_len + r) / (d_len * np.maximum(cos_hit, 1e-12))


def run_spheres(device, fp64, o, d, sph, tmax=None):
    n = len(o)
    tmax = np.full(n, np.inf, np.float32) if tmax is None else f32(tmax)
    out = _launch(
        device,
        "sphere_k",
        [float4(o), float4(d), f32(sph), tmax, np.zeros(n, np.float32)],
        n,
        fp64=fp64,
    )[-1]
    return out, tmax


def check_spheres(device, fp64, o, d, sph, tmax=None, *, what, min_hits=0.2):
    """Runs intersect_sphere and compares it with the float64 nearest root in (0, tmax].

    Hit or miss must agree unless the float32 inputs leave the answer within their own rounding:
    the line within tol_g = 2^-22 (|f| + r) of tangency, a root within tol_g / |d| of t = 0 (the
    origin on the surface) or a root within 4 EPS of tmax. Returns (device t, reference t)."""
    o, d, sph = f32(o)[:, :3], f32(d)[:, :3], f32(sph)
    t_dev, tmax = run_spheres(device, fp64, o, d, sph, tmax)
    t0, t1, margin, f_len = sphere_ref(o, d, sph)
    tmax64 = tmax.astype(np.float64)
    r = sph[:, 3].astype(np.float64)
    d_len = np.linalg.norm(d.astype(np.float64), axis=1)
    tol_g = 2.0**-22 * (f_len + r)
    with np.errstate(invalid="ignore"):
        t_ref = np.where((t0 > 0) & (t0 <= tmax64), t0, np.where((t1 > 0) & (t1 <= tmax64), t1, np.nan))
        amb = np.abs(margin) <= tol_g
        for tr in (t0, t1):
            amb |= np.abs(tr) * d_len <= tol_g
            amb |= np.isfinite(tmax64) & (np.abs(tr - tmax64) <= 4 * EPS * np.abs(tmax64))
    hit_dev = t_dev > 0
    hit_ref = ~np.isnan(t_ref)
    wrong = ~amb & (hit_dev != hit_ref)
    idx = np.flatnonzero(wrong)[:5]
    assert not wrong.any(), (
        f"{what}: {wrong.sum()} of {len(o)} rays disagree with float64 on hit/miss, e.g. "
        + "; ".join(f"o={o[i]} d={d[i]} s={sph[i]} t={t_dev[i]} ref={t_ref[i]}" for i in idx)
    )
    both = hit_dev & hit_ref & ~amb
    p = o.astype(np.float64) + t_ref[:, None] * d.astype(np.float64)
    with np.errstate(invalid="ignore"):
        cos_hit = np.abs(((p - sph[:, :3]) * d).sum(1)) / (r * d_len)
    tol = sphere_tolerance(fp64, t_ref, f_len, r, d_len, cos_hit)
    err = np.abs(t_dev.astype(np.float64) - t_ref)
    bad = both & ~(err <= tol)
    idx = np.flatnonzero(bad)[:5]
    assert not bad.any(), f"{what}: {bad.sum()} hits with t beyond the bound, e.g. " + "; ".join(
        f"t={t_dev[i]!r} ref={t_ref[i]!r} err/tol={err[i] / tol[i]:.3g}" for i in idx
    )
    assert both.sum() >= min_hits * len(o), f"{what}: only {both.sum()} unambiguous hits"
    return t_dev, t_ref


def test_sphere_random_rays(device, fp64):
    rng = np.random.default_rng(101)
    n = 4096
    c = rng.uniform(-10, 10, (n, 3))
    r = 10 ** rng.uniform(-2, 1, n)
    o = rng.uniform(-20, 20, (n, 3))
    # Aim at points around the sphere so that about half the rays hit; direction lengths vary.
    aim = c + 1.2 * r[:, None] * rand_dirs(rng, n) * rng.uniform(0, 1, (n, 1)) ** 0.5
    d = unit(aim - o) * 10 ** rng.uniform(-1, 1, (n, 1))
    d[: n // 8] = rand_dirs(rng, n // 8)  # some completely random directions
    tmax = np.where(rng.uniform(size=n) < 0.25, rng.uniform(0, 40, n), np.inf)
    sph = np.c_[c, r]
    check_spheres(device, fp64, o, d, sph, tmax, what="random rays")


def test_sphere_axis_aligned_directions(device, fp64):
    rng = np.random.default_rng(102)
    n = 1024
    sph = np.c_[rng.uniform(-3, 3, (n, 3)), rng.uniform(0.5, 2, n)]
    axis = rng.integers(0, 3, n)
    sign = rng.choice([-1.0, 1.0], n)
    d = np.zeros((n, 3))
    d[np.arange(n), axis] = sign
    o = sph[:, :3] - 10 * d + rng.uniform(-2, 2, (n, 3)) * (1 - np.abs(d))
    check_spheres(device, fp64, o, d, sph, what="axis-aligned")


def test_sphere_grazing_rays(device, fp64):
    """Rays whose line passes at r (1 + e) from the centre, e down to 0: where the float64
    answer is beyond the inputs' rounding (tol_g) the device agrees, and every device hit lies
    on the sphere to within that rounding."""
    rng = np.random.default_rng(103)
    eps_rel = np.array([-1e-2, -1e-4, -1e-6, -1e-7, 0.0, 1e-7, 1e-6, 1e-4, 1e-2])
    m = 512
    n = m * len(eps_rel)
    r = np.repeat(10 ** rng.uniform(-3, 5, m), len(eps_rel))
    c = rng.uniform(-1, 1, (n, 3)) * r[:, None] * 3
    d = rand_dirs(rng, n)
    u = unit(np.cross(d, rand_dirs(rng, n)))
    e = np.tile(eps_rel, m)
    o = c + (r * (1 + e))[:, None] * u - (r * rng.uniform(2, 10, n))[:, None] * d
    sph = np.c_[c, r]
    t_dev, _ = check_spheres(device, fp64, o, d, sph, what="grazing", min_hits=0.1)
    o32, d32, s32 = f32(o), f32(d), f32(sph)
    hit = t_dev > 0
    p = f64(o32) + f64(t_dev)[:, None] * f64(d32)
    residual = np.abs(np.linalg.norm(p - f64(s32[:, :3]), axis=1) - f64(s32[:, 3]))
    f_len = np.linalg.norm(f64(o32) - f64(s32[:, :3]), axis=1)
    bound = 16 * EPS * (f_len + f64(s32[:, 3]))
    assert (residual[hit] <= bound[hit]).all(), "a grazing hit lies off the sphere"
    # Both answers occur near tangency, and clear cases are decided as float64 decides.
    assert hit[e == -1e-2].all() and not hit[e == 1e-2].any()


def test_sphere_origin_inside_returns_far_root(device, fp64):
    rng = np.random.default_rng(104)
    n = 4096
    r = 10 ** rng.uniform(-3, 5, n)
    c = rng.uniform(-1, 1, (n, 3)) * 10 ** rng.uniform(-2, 4, (n, 1))
    o = c + (r * rng.uniform(0, 0.999, n))[:, None] * rand_dirs(rng, n)
    d = rand_dirs(rng, n) * 10 ** rng.uniform(-1, 1, (n, 1))
    sph = np.c_[c, r]
    t_dev, t_ref = check_spheres(device, fp64, o, d, sph, what="inside")
    t0, t1, _, _ = sphere_ref(f32(o), f32(d), f32(sph))
    assert (t0 < 0).all() and (t_dev > 0).all()
    np.testing.assert_array_equal(t_ref, t1)
    # The far root is beyond tmax: no hit at all (the near root is behind the origin).
    t_short, _ = run_spheres(device, fp64, f32(o), f32(d), f32(sph), f32(t1) * (1 - 1e-3))
    assert (t_short < 0).all()


SMALLPT_WALLS = np.array(
    [
        [1e5 + 1, 40.8, 81.6, 1e5],  # left
        [-1e5 + 99, 40.8, 81.6, 1e5],  # right
        [50, 40.8, 1e5, 1e5],  # back
        [50, 40.8, -1e5 + 170, 1e5],  # front
        [50, 1e5, 81.6, 1e5],  # bottom
        [50, -1e5 + 81.6, 81.6, 1e5],  # top
    ]
)


def test_sphere_huge_radius_smallpt_walls(device, fp64):
    """Radius-1e5 walls seen from inside the smallpt box and from its camera (50, 52, 295.6):
    the bound is sphere_tolerance's, i.e. 2 ulps of t with doubles. (Before sphere_roots was
    evaluated in double, t was off by up to 8000 ulps here.)"""
    rng = np.random.default_rng(105)
    m = 1024
    o = np.r_[
        rng.uniform([2, 2, 2], [98, 80, 168], (m - 64, 3)),
        np.array([50, 52, 295.6]) + rng.uniform(-1, 1, (64, 3)),
    ]
    o = np.repeat(o, len(SMALLPT_WALLS), 0)
    sph = np.tile(SMALLPT_WALLS, (m, 1))
    d = rand_dirs(rng, len(o))
    t_dev, t_ref = check_spheres(device, fp64, o, d, sph, what="smallpt walls")
    rel = np.abs(f64(t_dev) - t_ref) / t_ref
    ok = np.isfinite(rel)
    if fp64:
        assert rel[ok].max() <= 2 * 2 * EPS


def test_sphere_tiny_radius(device, fp64):
    rng = np.random.default_rng(106)
    n = 4096
    c = rng.uniform(-1, 1, (n, 3))
    r = np.full(n, 1e-3)
    o = c + rand_dirs(rng, n) * 10 ** rng.uniform(-2, 1, (n, 1))
    aim = c + 1.2 * r[:, None] * rand_dirs(rng, n) * rng.uniform(0, 1, (n, 1))
    d = aim - o
    check_spheres(device, fp64, o, d, np.c_[c, r], what="radius 1e-3")


def test_sphere_far_from_origin(device, fp64):
    """Radius 1 with the centre 1e5 away: f = o - c alone rounds by ~4e-3 = 0.4 % of r."""
    rng = np.random.default_rng(107)
    n = 4096
    c = 1e5 * rand_dirs(rng, n)
    r = np.ones(n)
    o = rng.uniform(-1, 1, (n, 3))
    aim = c + 1.3 * rand_dirs(rng, n) * rng.uniform(0, 1, (n, 1))
    check_spheres(device, fp64, o, aim - o, np.c_[c, r], what="far sphere")
    # ... and rays starting next to it, in all directions.
    o2 = c + rand_dirs(rng, n) * rng.uniform(1.01, 3, (n, 1))
    check_spheres(device, fp64, o2, rand_dirs(rng, n), np.c_[c, r], what="far sphere, near", min_hits=0.05)


SPHERE_LANES_SRC = r"""
#define PCAT_(a, b) a##b
#define PCAT(a, b) PCAT_(a, b)
#define floatW PCAT(float, RAY_PACKET)
#define intW PCAT(int, RAY_PACKET)
// Rays (and spheres) RAY_PACKET * i onwards, one per lane, through the packets' sphere test.
__kernel void sphere_lanes_k(__global const float4* o, __global const float4* d,
                             __global const float4* sph, __global const float* tmax,
                             __global float* t_out) {
    int base = get_global_id(0) * RAY_PACKET;
    float ox[RAY_PACKET], oy[RAY_PACKET], oz[RAY_PACKET], dx[RAY_PACKET], dy[RAY_PACKET],
        dz[RAY_PACKET], cx[RAY_PACKET], cy[RAY_PACKET], cz[RAY_PACKET], r[RAY_PACKET], tm[RAY_PACKET];
    for (int j = 0; j < RAY_PACKET; ++j) {
        ox[j] = o[base + j].x; oy[j] = o[base + j].y; oz[j] = o[base + j].z;
        dx[j] = d[base + j].x; dy[j] = d[base + j].y; dz[j] = d[base + j].z;
        cx[j] = sph[base + j].x; cy[j] = sph[base + j].y; cz[j] = sph[base + j].z;
        r[j] = sph[base + j].w; tm[j] = tmax[base + j];
    }
#define LOADW(a) (*(floatW*)(a))
    PCAT(vec3x, RAY_PACKET) vo = {LOADW(ox), LOADW(oy), LOADW(oz)}, vd = {LOADW(dx), LOADW(dy), LOADW(dz)},
                            vc = {LOADW(cx), LOADW(cy), LOADW(cz)};
    floatW t;
    intW hit = PCAT(intersect_sphere_x, RAY_PACKET)(vo, vd, LOADW(tm), vc, LOADW(r), (intW)(-1), &t);
    for (int j = 0; j < RAY_PACKET; ++j) t_out[base + j] = ((int*)&hit)[j] ? ((float*)&t)[j] : -1.0f;
}
"""


@pytest.mark.parametrize("width", [8, 16])
def test_sphere_test_at_packet_widths_matches_the_scalar_test_bit_for_bit(device, fp64, width):
    """intersect_sphere_x8/x16 (one lane per ray, kernels/packet.cl's sphere test) against
    intersect_sphere, on the hard cases above mixed: random, grazing, inside, huge and tiny
    radii, far centres, tmax cutting the roots, rays starting on the surface."""
    rng = np.random.default_rng(120 + width)
    n = 4096
    r = 10 ** rng.uniform(-3, 5, n)
    c = rng.uniform(-1, 1, (n, 3)) * 10 ** rng.uniform(-2, 5, (n, 1))
    kind = rng.integers(0, 4, n)
    dirs = rand_dirs(rng, n)
    o = np.where((kind == 0)[:, None], c + 3 * r[:, None] * dirs, c + (r * rng.uniform(0, 1.001, n))[:, None] * dirs)
    o[kind == 3] = (c + r[:, None] * dirs)[kind == 3]  # on the surface (to float rounding)
    aim = c + 1.05 * r[:, None] * rand_dirs(rng, n) * rng.uniform(0.9, 1, (n, 1))  # many near tangency
    d = np.where((kind == 1)[:, None], rand_dirs(rng, n), aim - o) * 10 ** rng.uniform(-1, 1, (n, 1))
    tmax = np.where(rng.uniform(size=n) < 0.3, rng.uniform(0, 4, n) * r, np.inf)
    args = [float4(f32(o)), float4(f32(d)), f32(np.c_[c, r]), f32(tmax), np.zeros(n, np.float32)]
    scalar = _launch(device, "sphere_k", [a.copy() for a in args], n, fp64=fp64)[-1]
    if fp64:
        lanes = run_kernel(
            SPHERE_LANES_SRC,
            ["intersect.cl"],
            "sphere_lanes_k",
            args,
            n // width,
            device=device,
            defines={"RAY_PACKET": width},
        )[-1]
    else:
        source = f"#undef cl_khr_fp64\n#define RAY_PACKET {width}\n" + assemble(["intersect.cl"], SPHERE_LANES_SRC)
        kernel = cl.Program(device.context, source).build(options=["-cl-std=CL1.2"]).sphere_lanes_k
        bufs = [
            cl.Buffer(device.context, cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR, hostbuf=a) for a in args
        ]
        kernel.set_args(*bufs)
        cl.enqueue_nd_range_kernel(device.queue, kernel, (n // width,), None)
        lanes = np.empty(n, np.float32)
        cl.enqueue_copy(device.queue, lanes, bufs[-1])
        device.queue.finish()
    assert 0.2 < (scalar > 0).mean() < 0.9  # hits and misses both
    np.testing.assert_array_equal(lanes.view(np.uint32), scalar.view(np.uint32))


# ------------------------------------------------------------------------------------------
# ray-triangle


def moller_trumbore(o, d, p0, p1, p2):
    """float64 Möller–Trumbore: (t, b0, b1, b2), NaN where the ray is parallel."""
    o, d, p0, p1, p2 = (f64(a) for a in (o, d, p0, p1, p2))
    e1, e2 = p1 - p0, p2 - p0
    pv = np.cross(d, e2)
    det = (e1 * pv).sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = o - p0
        b1 = (s * pv).sum(-1) / det
        qv = np.cross(s, e1)
        b2 = (d * qv).sum(-1) / det
        t = (e2 * qv).sum(-1) / det
    return t, 1 - b1 - b2, b1, b2


def triangle_tolerance(o, d, p0, p1, p2, t_ref):
    """Bound on |t_device - t_ref|: the sheared vertex coordinates carry errors of a few EPS
    times their distance from the origin, which moves the hit point along the normal by that
    much and along the ray by that over cos (angle between ray and normal); plus 4 EPS t."""
    o, d, p0, p1, p2 = (f64(a) for a in (o, d, p0, p1, p2))
    reach = np.max([np.abs(p - o).max(-1) for p in (p0, p1, p2)], axis=0)
    n = unit(np.cross(p1 - p0, p2 - p0))
    d_len = np.linalg.norm(d, axis=-1)
    cos = np.abs((n * d).sum(-1)) / d_len
    return 4 * EPS * np.abs(t_ref) + 32 * EPS * reach / (d_len * cos)


def run_triangles(device, fp64, o, d, tris, tmax=None):
    n = len(o)
    tmax = np.full(n, np.inf, np.float32) if tmax is None else f32(tmax)
    v = float4(f32(tris).reshape(-1, 3))
    out = _launch(device, "tri_k", [float4(o), float4(d), v, tmax, np.zeros((n, 4), np.float32)], n, fp64=fp64)[-1]
    return out, tmax


def run_mesh(device, fp64, o, d, tris):
    n = len(o)
    v = float4(f32(tris).reshape(-1, 3))
    arrays = [float4(o), float4(d), v, np.zeros(n, np.float32), np.zeros(n, np.int32)]
    arrays.append(np.zeros(n, np.int32))
    out = _launch(device, "mesh_k", arrays, n, scalars=[np.int32(len(tris))], fp64=fp64)
    return out[3], out[4], out[5]


def random_triangles(rng, n, size=1.0):
    centre = rng.uniform(-2, 2, (n, 1, 3))
    return centre + size * rng.uniform(-1, 1, (n, 3, 3))


def test_triangle_random_vs_moller_trumbore(device, fp64):
    rng = np.random.default_rng(201)
    n = 4096
    tris = f32(random_triangles(rng, n))
    o = f32(rng.uniform(-6, 6, (n, 3)))
    # Aim at barycentric points inside and outside the triangle.
    b = rng.uniform(-0.3, 1.0, (n, 2))
    aim = tris[:, 0] + b[:, :1] * (tris[:, 1] - tris[:, 0]) + b[:, 1:] * (tris[:, 2] - tris[:, 0])
    d = f32((aim - o) * 10 ** rng.uniform(-1, 1, (n, 1)))
    # Some axis-aligned directions (zero components) and exact negatives exercise ray_shear.
    k = n // 8
    ax = rng.integers(0, 3, k)
    d[:k] = 0
    d[np.arange(k), ax] = rng.choice([-1, 1], k)
    o[:k] = aim[:k] - 5 * d[:k]
    tmax = f32(np.where(rng.uniform(size=n) < 0.2, rng.uniform(0, 3, n), np.inf))
    out, _ = run_triangles(device, fp64, o, d, tris, tmax)
    t_ref, b0, b1, b2 = moller_trumbore(o, d, tris[:, 0], tris[:, 1], tris[:, 2])
    margin = np.fmin(np.fmin(b0, b1), b2)
    hit_ref = (margin > 0) & (t_ref > 0) & (t_ref <= tmax)
    hit_dev = out[:, 3] == 1
    tol = triangle_tolerance(o, d, tris[:, 0], tris[:, 1], tris[:, 2], t_ref)
    with np.errstate(invalid="ignore"):
        clear = (np.abs(margin) > 1e-4) & (t_ref > tol) & (np.abs(t_ref - tmax) > tol)
    wrong = clear & (hit_dev != hit_ref)
    assert not wrong.any(), f"{wrong.sum()} rays disagree with Möller–Trumbore away from edges"
    both = clear & hit_dev & hit_ref
    assert both.sum() > n // 4
    err_t = np.abs(f64(out[:, 0]) - t_ref)
    assert (err_t[both] <= tol[both]).all(), "t beyond the bound"
    # Barycentrics b_i = e_i / det: each edge function is a 2x2 determinant of sheared
    # coordinates (at most 2 reach in size) and carries an error of a few EPS reach^2; det is
    # twice the sheared area, |cross(p1 - p0, p2 - p0) . d| / |d_z|. 64 EPS reach^2 / |det|.
    p0, p1, p2 = (f64(tris[:, i]) for i in range(3))
    reach = np.max([np.abs(p - f64(o)).max(-1) for p in (p0, p1, p2)], axis=0)
    dz = np.abs(f64(d)).max(-1)
    det = np.abs((np.cross(p1 - p0, p2 - p0) * f64(d)).sum(-1)) / dz
    tol_b = 64 * EPS * reach**2 / det
    assert (np.abs(f64(out[:, 1]) - b1)[both] <= tol_b[both]).all()
    assert (np.abs(f64(out[:, 2]) - b2)[both] <= tol_b[both]).all()


def mesh_edges(faces):
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


@pytest.mark.parametrize("scale, offset", [(1.0, 0.0), (1e-4, 0.0), (1e5, 0.0), (1.0, 1e4), (1e-4, 1.0)])
def test_closed_jittered_sphere_is_watertight(device, fp64, icosphere, scale, offset):
    """A closed icosphere (1280 triangles, shared vertices jittered, so every edge is shared
    bit for bit) shot from random interior points: random directions and directions aimed
    exactly at its vertices and edge midpoints. Not a single ray may escape."""
    rng = np.random.default_rng(202)
    verts, faces = icosphere(3)
    verts = verts * (1 + 0.05 * rng.uniform(-1, 1, (len(verts), 1)))
    verts += 0.01 * rng.uniform(-1, 1, verts.shape)
    centre = offset * np.array([1.0, -0.7, 0.3])
    verts32 = f32(verts * scale + centre)
    tris = verts32[faces]
    edges = mesh_edges(faces)
    n = 4096
    o = f32(centre + scale * rng.uniform(-1, 1, (n, 1)) ** 3 * 0.5 * rand_dirs(rng, n))
    targets = np.concatenate(
        [
            f64(verts32)[rng.integers(0, len(verts32), n // 4)],
            (f64(verts32)[edges[:, 0]] + f64(verts32)[edges[:, 1]])[rng.integers(0, len(edges), n // 4)] / 2,
        ]
    )
    d = np.concatenate([f32(targets - f64(o[: n // 2])), f32(rand_dirs(rng, n - n // 2))])
    t, ids, nhit = run_mesh(device, fp64, o, d, tris)
    misses = int((nhit == 0).sum())
    assert misses == 0, f"{misses} of {n} rays escaped the closed mesh"
    # The closest hit is on the mesh: between the two radii the jitter allows.
    p = f64(o) + f64(t)[:, None] * f64(d)
    rad = np.linalg.norm(p - centre, axis=1) / scale
    assert rad.min() > 0.93 and rad.max() < 1.07


def test_shared_edges_and_vertices_never_both_miss(device, fp64):
    """A jittered heightfield grid: rays aimed exactly at interior vertices, interior edge
    midpoints and from axis-aligned directions through vertices always hit something."""
    rng = np.random.default_rng(203)
    k = 24
    gx, gy = np.meshgrid(np.arange(k + 1, dtype=float), np.arange(k + 1, dtype=float))
    pts = np.stack([gx, gy, np.zeros_like(gx)], -1).reshape(-1, 3)
    pts[:, :2] += 0.3 * rng.uniform(-1, 1, (len(pts), 2))
    pts[:, 2] = 0.5 * rng.uniform(-1, 1, len(pts))
    idx = np.arange((k + 1) ** 2).reshape(k + 1, k + 1)
    a, b, c, dd = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    flip = rng.uniform(size=a.shape) < 0.5  # both diagonals
    f1 = np.where(flip[..., None], np.stack([a, b, c], -1), np.stack([a, b, dd], -1))
    f2 = np.where(flip[..., None], np.stack([a, c, dd], -1), np.stack([b, c, dd], -1))
    faces = np.concatenate([f1.reshape(-1, 3), f2.reshape(-1, 3)])
    # Rotate the whole grid so no coordinate stays integral.
    q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    verts32 = f32(pts @ q.T * 3.7 + np.array([5.0, -2.0, 11.0]))
    tris = verts32[faces]
    interior = idx[1:-1, 1:-1].ravel()
    edges = mesh_edges(faces)
    vin = np.isin(edges, interior).all(1)  # both ends interior: shared by two triangles
    inner_edges = edges[vin]
    n = 4096
    up = q @ np.array([0, 0, 1.0])
    tv = f64(verts32)[rng.choice(interior, n // 2)]
    te = f64(verts32)[inner_edges[rng.integers(0, len(inner_edges), n // 2)]]
    targets = np.concatenate([tv, te.mean(1)])
    side = rng.choice([-1.0, 1.0], (n, 1))
    o = f32(targets + side * (up * 5 + rng.uniform(-2, 2, (n, 3))))
    d = f32(targets - f64(o))
    # A quarter of the vertex rays come along the nearest coordinate axis to the normal.
    ax = np.argmax(np.abs(up))
    m = n // 8
    o[:m] = f32(tv[:m])
    o[:m, ax] += 7 * side[:m, 0]
    d[:m] = 0
    d[:m, ax] = -side[:m, 0]
    t, ids, nhit = run_mesh(device, fp64, o, d, tris)
    misses = int((nhit == 0).sum())
    assert misses == 0, f"{misses} of {n} rays through shared edges/vertices hit nothing"


def test_degenerate_triangles_never_hit(device, fp64):
    """Zero area from a repeated vertex, three equal vertices, or three exactly collinear
    corners (p0, p0 + e, p0 + k e, all exact in float32): rays aimed at points of them, and
    random rays, never hit. Translation and shear round collinear corners apart, so the
    sheared determinant can be rounding noise; the kernel must not report that as a hit."""
    rng = np.random.default_rng(204)
    n = 6144
    p0 = rng.integers(-1024, 1024, (n, 3)) / 256.0
    e = rng.integers(-1024, 1024, (n, 3)) / 256.0
    kk = rng.integers(2, 4, (n, 1))
    kind = np.arange(n) % 3
    p1 = np.where((kind == 0)[:, None], p0, p0 + e)  # repeated vertex
    p2 = np.where((kind == 2)[:, None], p0 + kk * e, p0 + e)  # collinear / repeated
    p1 = np.where((kind == 1)[:, None], p0, p1)
    p2 = np.where((kind == 1)[:, None], p0, p2)  # a point
    tris = np.stack([p0, p1, p2], 1)
    assert np.array_equal(f64(f32(tris)), tris)  # exact
    cross = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    assert not cross.any()
    aim = p0 + rng.uniform(-0.1, 3.1, (n, 1)) * e
    o = rng.uniform(-8, 8, (n, 3))
    d = aim - o
    d[n // 2 :] = rand_dirs(rng, n - n // 2)
    out, _ = run_triangles(device, fp64, o, d, tris)
    hits = out[:, 3] == 1
    assert not hits.any(), (
        f"{hits.sum()} hits on degenerate triangles "
        f"(repeated {hits[kind == 0].sum()}, point {hits[kind == 1].sum()}, "
        f"collinear {hits[kind == 2].sum()})"
    )


def test_triangle_hits_are_scale_invariant(device, fp64):
    """The same soup and rays scaled by s: for powers of two the result is bit for bit the
    same with t scaled exactly; for s = 1e-4 and 1e5 (coordinates round differently) rays
    that are clear of every edge (float64 barycentric margin > 1e-4 on all triangles they
    cross) hit the same triangle and t / s agrees to the t bound."""
    rng = np.random.default_rng(205)
    tris = random_triangles(rng, 200, size=0.7)
    n = 2048
    o = rng.uniform(-5, 5, (n, 3))
    aim = tris[rng.integers(0, len(tris), n), 0] + rng.uniform(-0.5, 0.5, (n, 3))
    d = aim - o
    t1, id1, _ = run_mesh(device, fp64, f32(o), f32(d), f32(tris))
    assert (id1 >= 0).mean() > 0.5
    for s in (2.0**-13, 2.0**17):
        ts, ids, _ = run_mesh(device, fp64, f32(o * s), f32(d), f32(tris * s))
        np.testing.assert_array_equal(ids, id1)
        np.testing.assert_array_equal(ts[id1 >= 0], t1[id1 >= 0] * np.float32(s))
    # Inexact scales: clear rays only.
    for s in (1e-4, 1e5):
        o_s, d_s, tri_s = f32(o * s), f32(d), f32(tris * s)
        ts, ids, _ = run_mesh(device, fp64, o_s, d_s, tri_s)
        clear = np.ones(n, bool)
        t_ref = np.full(n, np.inf)
        for k in range(len(tris)):
            for oo, tt in ((f32(o), f32(tris)), (o_s, tri_s)):
                t_k, b0, b1, b2 = moller_trumbore(oo, d_s, tt[k, 0], tt[k, 1], tt[k, 2])
                m = np.fmin(np.fmin(b0, b1), b2)
                with np.errstate(invalid="ignore"):
                    clear &= ~((np.abs(m) <= 1e-4) & (t_k > 0))
            t_k, b0, b1, b2 = moller_trumbore(o_s, d_s, tri_s[k, 0], tri_s[k, 1], tri_s[k, 2])
            with np.errstate(invalid="ignore"):
                inside = (np.fmin(np.fmin(b0, b1), b2) > 0) & (t_k > 0)
            t_ref = np.where(inside & (t_k < t_ref), t_k, t_ref)
        assert clear.mean() > 0.9
        np.testing.assert_array_equal(ids[clear], id1[clear])
        hit = clear & (id1 >= 0)
        rel = np.abs(f64(ts[hit]) - t_ref[hit]) / t_ref[hit]
        rel1 = np.abs(f64(ts[hit]) / s - f64(t1[hit])) / f64(t1[hit])
        assert rel.max() < 1e-4 and rel1.max() < 1e-4


def test_triangle_t_range(device, fp64):
    """Hits only in (0, tmax]: triangles behind the origin and beyond tmax are misses."""
    rng = np.random.default_rng(206)
    n = 2048
    tris = f32(random_triangles(rng, n, size=0.5) + np.array([0, 0, 10.0]))
    centroid = tris.mean(1)
    o = f32(rng.uniform(-1, 1, (n, 3)))
    d = f32(centroid - o)
    t_ref = moller_trumbore(o, d, tris[:, 0], tris[:, 1], tris[:, 2])[0]
    out, _ = run_triangles(device, fp64, o, d, tris)
    assert (out[:, 3] == 1).all()
    tol = triangle_tolerance(o, d, tris[:, 0], tris[:, 1], tris[:, 2], t_ref)
    assert (np.abs(f64(out[:, 0]) - t_ref) <= tol).all()
    out, _ = run_triangles(device, fp64, o, -d, tris)
    assert not (out[:, 3] == 1).any()
    out, _ = run_triangles(device, fp64, o, d, tris, t_ref * (1 - 1e-4))
    assert not (out[:, 3] == 1).any()
    out, _ = run_triangles(device, fp64, o, d, tris, t_ref * (1 + 1e-4))
    assert (out[:, 3] == 1).all()


# ------------------------------------------------------------------------------------------
# planes and boxes


def test_plane_random_rays(device, fp64):
    rng = np.random.default_rng(301)
    n = 4096
    nrm = f32(rand_dirs(rng, n))
    w = f32(rng.uniform(-10, 10, n))
    pl = np.c_[nrm, w]
    o = f32(rng.uniform(-20, 20, (n, 3)))
    d = f32(rand_dirs(rng, n) * 10 ** rng.uniform(-1, 1, (n, 1)))
    tmax = f32(np.where(rng.uniform(size=n) < 0.25, rng.uniform(0, 30, n), np.inf))
    run = _launch(device, "plane_k", [float4(o), float4(d), f32(pl), tmax, np.zeros(n, np.float32)], n, fp64=fp64)[-1]
    n64, w64, o64, d64 = f64(nrm), f64(w), f64(o), f64(d)
    denom = (n64 * d64).sum(1)
    num = w64 - (n64 * o64).sum(1)
    t_ref = num / denom
    # Both dot products round by a few EPS of the sum of their terms' magnitudes; the
    # numerator's error decides near-zero t, the denominator's is relative to |n.d| and grows
    # for rays near parallel to the plane.
    tol_num = 8 * EPS * (np.abs(n64 * o64).sum(1) + np.abs(w64))
    tol_den = 8 * EPS * np.abs(n64 * d64).sum(1)
    tol = 4 * EPS * np.abs(t_ref) + (tol_num + np.abs(t_ref) * tol_den) / np.abs(denom)
    hit_ref = (t_ref > 0) & (t_ref <= f64(tmax))
    clear = (np.abs(num) > tol_num) & (np.abs(t_ref - f64(tmax)) > tol)
    hit = run > 0
    assert not (clear & (hit != hit_ref)).any()
    both = clear & hit & hit_ref
    assert both.sum() > n // 4
    assert (np.abs(f64(run) - t_ref)[both] <= tol[both]).all()


def test_bounded_plane_is_the_plane_within_its_disk(device, fp64):
    """intersect_bounded_plane: the plane's hit where o + t d lies within the radius of the
    centre (a disk), the plane's own hit where the radius is +inf; random planes, disks and rays
    (half of them aimed inside the rim, half outside), away from the rim's rounding."""
    rng = np.random.default_rng(302)
    n = 4096
    nrm = f32(rand_dirs(rng, n))
    centre = f32(rng.uniform(-5, 5, (n, 3)))
    radius = f32(np.where(rng.uniform(size=n) < 0.2, np.inf, rng.uniform(0.1, 4, n)))
    w = f32((f64(nrm) * f64(centre)).sum(1))
    # aim at a point of the plane at a random distance from the centre, 0 to 2 radii
    u = np.cross(f64(nrm), rng.normal(size=(n, 3)))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    reach = np.where(np.isinf(radius), rng.uniform(0, 4, n), f64(radius) * rng.uniform(0, 2, n))
    target = f64(centre) + u * reach[:, None]
    o = f32(target + f64(nrm) * rng.uniform(-6, 6, (n, 1)) + rng.normal(size=(n, 3)))
    d = f32(target - f64(o))
    tmax = np.full(n, np.inf, np.float32)
    bound = np.c_[centre, f64(radius) ** 2].astype(np.float32)
    args = [float4(o), float4(d), np.c_[nrm, w].astype(np.float32), bound, tmax, np.zeros(n, np.float32)]
    got = _launch(device, "bounded_plane_k", args, n, fp64=fp64)[-1]
    plane = _launch(
        device,
        "plane_k",
        [float4(o), float4(d), np.c_[nrm, w].astype(np.float32), tmax, np.zeros(n, np.float32)],
        n,
        fp64=fp64,
    )[-1]
    inside = np.linalg.norm(target - f64(centre), axis=1) <= f64(radius)
    clear = np.isinf(radius) | (
        np.abs(np.linalg.norm(target - f64(centre), axis=1) - f64(radius)) > 1e-4 * f64(radius) + 1e-5
    )
    assert ((got > 0) == ((plane > 0) & inside))[clear].all()
    np.testing.assert_array_equal(got[got > 0], plane[got > 0])  # the plane's own t
    assert (got > 0).sum() > n // 4 and ((plane > 0) & ~inside & clear).sum() > n // 8


def test_plane_parallel_and_behind(device, fp64):
    n = 4
    pl = np.array([[0, 1, 0, 2.0]] * n)
    o = np.array([[0, 0, 0], [5, 1, 2], [0, 2, 0], [0, 3, 0]], float)
    d = np.array([[1, 0, 0], [0, 0, -1], [1, 0, 0], [0, 1, 0]], float)
    t = _launch(
        device,
        "plane_k",
        [float4(o), float4(d), f32(pl), np.full(n, np.inf, np.float32), np.zeros(n, np.float32)],
        n,
        fp64=fp64,
    )[-1]
    # parallel below, parallel below, parallel in the plane, moving away: all misses
    np.testing.assert_array_equal(t, -1)


def box_ref(o, d, lo, hi, tmax):
    """Closed-slab test in float64 (a parallel ray is inside a slab iff lo <= o <= hi):
    (hit, t_enter, t_exit)."""
    o, d, lo, hi, tmax = (f64(a) for a in (o, d, lo, hi, tmax))
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (lo - o) / d
        t1 = (hi - o) / d
    par = d == 0
    inside = (lo <= o) & (o <= hi)
    tn = np.where(par, np.where(inside, -np.inf, np.inf), np.fmin(t0, t1))
    tf = np.where(par, np.where(inside, np.inf, -np.inf), np.fmax(t0, t1))
    t_enter = np.maximum(tn.max(1), 0)
    t_exit = np.minimum(tf.min(1), tmax)
    return t_enter <= t_exit, t_enter, t_exit


def run_boxes(device, fp64, o, d, lo, hi, tmax):
    n = len(o)
    out = _launch(
        device,
        "box_k",
        [float4(o), float4(d), float4(lo), float4(hi), f32(tmax), np.zeros((n, 2), np.float32)],
        n,
        fp64=fp64,
    )[-1]
    return out[:, 0] == 1, out[:, 1]


def test_box_is_conservative(device, fp64):
    """Every box the float64 slab test hits is hit, with t_enter no later than the true entry;
    boxes missed by a clear relative margin are missed."""
    rng = np.random.default_rng(302)
    n = 8192
    lo = f32(rng.uniform(-5, 5, (n, 3)))
    hi = f32(lo + 10 ** rng.uniform(-3, 0.5, (n, 3)))
    lo[: n // 8, 0] = hi[: n // 8, 0]  # flat boxes, as a planar triangle's
    o = f32(rng.uniform(-10, 10, (n, 3)))
    aim = lo + (hi - lo) * rng.uniform(-0.2, 1.2, (n, 3))
    d = f32((aim - o) * 10 ** rng.uniform(-1, 1, (n, 1)))
    tmax = f32(np.where(rng.uniform(size=n) < 0.25, rng.uniform(0, 2, n), np.inf))
    hit, te = run_boxes(device, fp64, o, d, lo, hi, tmax)
    ref, t_enter, t_exit = box_ref(o, d, lo, hi, tmax)
    missed = ref & ~hit
    assert not missed.any(), f"{missed.sum()} boxes missed that the ray enters"
    assert (f64(te[ref]) <= t_enter[ref] * (1 + 8 * EPS)).all()
    # Misses by more than a relative 1e-5 of the distances involved are misses.
    scale = np.maximum(np.abs(t_enter), np.abs(t_exit))
    with np.errstate(invalid="ignore"):
        clear_miss = ~ref & (t_enter - t_exit > 1e-5 * np.where(np.isfinite(scale), scale, 0))
    assert clear_miss.sum() > n // 10
    assert not hit[clear_miss].any()


def test_box_ray_on_slab_plane(device, fp64):
    """Rays parallel to an axis whose origin lies exactly on one of the box's planes on that
    axis (the slab distance is 0 * inf = NaN there): inside the closed slab, so the box must
    be hit wherever the other axes allow. Occurs for axis-aligned rays (camera rows with
    d.y == 0, zero direction components) skimming axis-aligned faces, e.g. a box's top."""
    lo = np.array([-1.0, -1, -1])
    hi = np.array([1.0, 1, 1])
    rows = []
    for ax in range(3):  # the axis the ray is parallel to, its origin on lo or hi of it
        for plane in (lo[ax], hi[ax]):
            for travel in {0, 1, 2} - {ax}:
                for sgn in (1.0, -1.0):
                    for zero in (0.0, -0.0):
                        for start in (-5 * sgn, 0.0):  # outside, approaching / inside
                            o = np.array([0.25, -0.5, 0.5])
                            o[ax] = plane
                            o[travel] = start
                            d = np.zeros(3)
                            d[travel] = sgn
                            d[ax] = zero
                            rows.append((o, d))
    o = np.array([r[0] for r in rows])
    d32 = f32(np.array([r[1] for r in rows]))
    n = len(o)
    hit, te = run_boxes(device, fp64, o, d32, np.tile(lo, (n, 1)), np.tile(hi, (n, 1)), np.full(n, np.inf))
    ref, t_enter, _ = box_ref(o, d32, np.tile(lo, (n, 1)), np.tile(hi, (n, 1)), np.full(n, np.inf))
    assert ref.all()
    assert hit.all(), f"{(~hit).sum()} of {n} rays lying in a box face plane miss the box"
    np.testing.assert_allclose(te, t_enter, rtol=1e-6)
