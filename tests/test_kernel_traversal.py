"""Scene-level device code: BVH traversal (kernels/bvh.cl: intersect_scene, transmittance)
against brute force, and re-intersection of rays spawned from hits (kernels/scene.cl
surface_at + kernels/numerics.cl spawn_ray) on spheres, triangles and planes.

Also direct_light (kernels/lights.cl), the consumer of spawn_ray_to and transmittance.

Scenes are built with clrender.scene.load_dict and uploaded with clrender.device_scene.upload;
test kernels take SCENE_PARAMS first and call the scene functions, launched by run_scene()
below. The brute-force kernels call the same intersect_* functions over every primitive, so
hit or miss and t must agree bit for bit, and which of several primitives at the same t wins
follows one rule (the smaller kind, then the smaller index) in both.
"""

from __future__ import annotations

import copy

import numpy as np
import pyopencl as cl
import pytest

import clrender
from clrender import device_scene
from clrender.device_scene import BVH_STACK, flatten, leaf_positions, pack_bvh, upload
from clrender.program import assemble, build, define_options
from clrender.scene import load_dict
from clrender.testing import float4, launch, run_kernel

EPS = 2.0**-24

SRC = r"""
// One closest-hit query per ray: t (-1 on a miss), kind and index of what `trace` found.
#define CLOSEST_KERNEL(name, trace)                                                               \
    __kernel void name(SCENE_PARAMS, __global const float4* o, __global const float4* d,          \
                       __global float* t_out, __global int* kind_out, __global int* idx_out) {    \
        int i = get_global_id(0);                                                                 \
        SCENE_INIT(s);                                                                            \
        Ray r;                                                                                    \
        r.o = o[i].xyz;                                                                           \
        r.d = d[i].xyz;                                                                           \
        r.tmax = d[i].w;                                                                          \
        Hit h;                                                                                    \
        bool hit = trace(&s, &r, &h);                                                             \
        t_out[i] = hit ? h.t : -1.0f;                                                             \
        kind_out[i] = hit ? h.kind : PRIM_NONE;                                                   \
        idx_out[i] = hit ? h.index : -1;                                                          \
    }
CLOSEST_KERNEL(closest_k, intersect_scene)

// The closest-hit rule, written out again as the specification: the smaller t wins; at equal t
// the smaller kind (triangle < sphere < plane), then the smaller index. Counts in *ties how
// many primitives lie at exactly the nearest t.
inline void brute_offer(float t, int k, int j, float* best, int* kind, int* idx, int* ties) {
    if (t < *best) {
        *best = t;
        *kind = k;
        *idx = j;
        *ties = 1;
    } else if (t == *best) {
        *ties += 1;
        if (k < *kind || (k == *kind && j < *idx)) {
            *kind = k;
            *idx = j;
        }
    }
}

// Every primitive, no BVH: the closest by the rule above, how many tie at its t, and, for
// (kind, index) in probe, that primitive's own t.
__kernel void brute_k(SCENE_PARAMS, __global const float4* o, __global const float4* d,
                      __global const int2* probe, __global float* t_out, __global int* kind_out,
                      __global int* idx_out, __global float* t_probe, __global int* ties_out, int ntri,
                      int nsph, int opaque_only) {
    int i = get_global_id(0);
    SCENE_INIT(s);
    float3 ro = o[i].xyz, rd = d[i].xyz;
    float tmax = d[i].w;
    float best = INFINITY;
    int kind = PRIM_NONE, idx = -1, ties = 0;
    float tp = -1.0f;
#ifdef HAS_PLANES
    for (int k = 0; k < s.num_planes; ++k) {
        float t;
        if (opaque_only && material_transmits(&s, s.plane_mat[k])) continue;
        if (intersect_bounded_plane(ro, rd, tmax, s.planes[2 * k], s.planes[2 * k + 1], &t)) {
            brute_offer(t, PRIM_PLANE, k, &best, &kind, &idx, &ties);
            if (probe[i].x == PRIM_PLANE && probe[i].y == k) tp = t;
        }
    }
#endif
#ifdef HAS_TRIANGLES
    RayShear sh = ray_shear(rd);
    for (int k = 0; k < ntri; ++k) {
        float t, b1, b2;
        float3 p0, p1, p2;
        if (opaque_only && material_transmits(&s, s.tri_mat[k])) continue;
        triangle_vertices(&s, k, 0.0f, &p0, &p1, &p2);
        if (intersect_triangle(ro, tmax, &sh, p0, p1, p2, &t, &b1, &b2)) {
            brute_offer(t, PRIM_TRIANGLE, k, &best, &kind, &idx, &ties);
            if (probe[i].x == PRIM_TRIANGLE && probe[i].y == k) tp = t;
        }
    }
#endif
#ifdef HAS_SPHERES
    for (int k = 0; k < nsph; ++k) {
        float t;
        if (opaque_only && material_transmits(&s, s.sphere_mat[k])) continue;
        if (intersect_sphere(ro, rd, tmax, s.spheres[k], &t)) {
            brute_offer(t, PRIM_SPHERE, k, &best, &kind, &idx, &ties);
            if (probe[i].x == PRIM_SPHERE && probe[i].y == k) tp = t;
        }
    }
#endif
    t_out[i] = kind != PRIM_NONE ? best : -1.0f;
    kind_out[i] = kind;
    idx_out[i] = idx;
    t_probe[i] = tp;
    ties_out[i] = ties;
}

__kernel void transmit_k(SCENE_PARAMS, __global const float4* o, __global const float4* d,
                         __global float4* out) {
    int i = get_global_id(0);
    SCENE_INIT(s);
    Ray r;
    r.o = o[i].xyz;
    r.d = d[i].xyz;
    r.tmax = d[i].w;
    out[i] = (float4)(transmittance(&s, r), 0.0f);
}

// Brute-force transmittance: every crossing of every primitive within (0, tmax].
__kernel void brute_transmit_k(SCENE_PARAMS, __global const float4* o, __global const float4* d,
                               __global float4* out, int ntri, int nsph) {
    int i = get_global_id(0);
    SCENE_INIT(s);
    float3 ro = o[i].xyz, rd = d[i].xyz;
    float tmax = d[i].w;
    float3 tr = (float3)(1.0f);
#ifdef HAS_PLANES
    for (int k = 0; k < s.num_planes; ++k) {
        float t;
        if (intersect_bounded_plane(ro, rd, tmax, s.planes[2 * k], s.planes[2 * k + 1], &t)) tr *= s.materials[s.plane_mat[k]].kt.xyz;
    }
#endif
#ifdef HAS_TRIANGLES
    RayShear sh = ray_shear(rd);
    for (int k = 0; k < ntri; ++k) {
        float t, b1, b2;
        float3 p0, p1, p2;
        triangle_vertices(&s, k, 0.0f, &p0, &p1, &p2);
        if (intersect_triangle(ro, tmax, &sh, p0, p1, p2, &t, &b1, &b2))
            tr *= s.materials[s.tri_mat[k]].kt.xyz;
    }
#endif
#ifdef HAS_SPHERES
    for (int k = 0; k < nsph; ++k) {
        float4 sp = s.spheres[k];
        float t0, t1;
        if (!sphere_roots(ro, rd, sp.xyz, sp.w, &t0, &t1)) continue;
        float3 kt = s.materials[s.sphere_mat[k]].kt.xyz;
        if (t0 > sphere_root_floor(ro, rd, sp.xyz, sp.w, t0) && t0 <= tmax) tr *= kt;
        if (t1 > sphere_root_floor(ro, rd, sp.xyz, sp.w, t1) && t1 <= tmax) tr *= kt;
    }
#endif
    out[i] = (float4)(tr, 0.0f);
}

// The SurfaceHit of each primary hit.
__kernel void surface_k(SCENE_PARAMS, __global const float4* o, __global const float4* d,
                        __global float4* p, __global float4* perr, __global float4* ng,
                        __global float4* ns, __global float4* misc) {
    int i = get_global_id(0);
    SCENE_INIT(s);
    Ray r;
    r.o = o[i].xyz;
    r.d = d[i].xyz;
    r.tmax = INFINITY;
    Hit h;
    if (!intersect_scene(&s, &r, &h)) {
        misc[i] = (float4)(0.0f, 0.0f, 0.0f, -1.0f);
        return;
    }
    SurfaceHit sh = surface_at(&s, &r, &h);
    p[i] = (float4)(sh.p, h.t);
    perr[i] = (float4)(sh.perr, (float)h.kind);
    ng[i] = (float4)(sh.ng, (float)h.index);
    ns[i] = (float4)(sh.ns, sh.front ? 1.0f : 0.0f);
    misc[i] = (float4)(sh.uv, h.b1, (float)sh.material);
}

// Primary ray -> hit -> SurfaceHit -> nw rays spawned in directions given in the hit's local
// frame (z along the oriented geometric normal) -> closest hit of each.
__kernel void respawn_k(SCENE_PARAMS, __global const float4* o, __global const float4* d,
                        __global const float4* frame, int nw, __global int* kind0,
                        __global float4* sp, __global float4* sng, __global float4* sperr,
                        __global float4* o2, __global float4* w2, __global float* t2,
                        __global int* kind2, __global int* idx2) {
    int i = get_global_id(0);
    SCENE_INIT(s);
    Ray r;
    r.o = o[i].xyz;
    r.d = d[i].xyz;
    r.tmax = INFINITY;
    Hit h;
    bool hit = intersect_scene(&s, &r, &h);
    kind0[i] = hit ? h.kind : PRIM_NONE;
    if (!hit) return;
    SurfaceHit sh = surface_at(&s, &r, &h);
    sp[i] = (float4)(sh.p, 0.0f);
    sng[i] = (float4)(sh.ng, (float)h.index);
    sperr[i] = (float4)(sh.perr, 0.0f);
    float3 n = sh.ng;
    float3 a = fabs(n.x) > 0.5f ? (float3)(0.0f, 1.0f, 0.0f) : (float3)(1.0f, 0.0f, 0.0f);
    float3 u = normalize(cross(a, n));
    float3 v = cross(n, u);
    for (int k = 0; k < nw; ++k) {
        float3 l = frame[k].xyz;
        float3 w = l.x * u + l.y * v + l.z * n;
        Ray r2 = spawn_ray(&sh, w);
        Hit h2;
        bool hit2 = intersect_scene(&s, &r2, &h2);
        int j = i * nw + k;
        o2[j] = (float4)(r2.o, 0.0f);
        w2[j] = (float4)(w, 0.0f);
        t2[j] = hit2 ? h2.t : -1.0f;
        kind2[j] = hit2 ? h2.kind : PRIM_NONE;
        idx2[j] = hit2 ? h2.index : -1;
    }
}

#ifdef HAS_REFRACTION
// trace_closest_opaque: the nearest hit among opaque primitives.
CLOSEST_KERNEL(closest_opaque_k, trace_closest_opaque)

// Per ray: the plain closest hit (trace_closest_hit), the nearest opaque one along the whole ray
// (trace_closest_opaque) and what intersect_scene answers (with prefer_coincident_opaque), as
// (t, kind, index, material); the last also its SurfaceHit point and error bound.
__kernel void coincident_k(SCENE_PARAMS, __global const float4* o, __global const float4* d,
                           __global float4* raw, __global float4* opaque, __global float4* final,
                           __global float4* p_out, __global float4* perr_out) {
    int i = get_global_id(0);
    SCENE_INIT(s);
    Ray r;
    r.o = o[i].xyz;
    r.d = d[i].xyz;
    r.tmax = INFINITY;
    r.time = 0.0f;
    Hit h;
    Ray r1 = r;
    raw[i] = trace_closest_hit(&s, &r1, &h) ? (float4)(h.t, h.kind, h.index, hit_material(&s, &h))
                                            : (float4)(-1.0f);
    Ray r2 = r;
    opaque[i] = trace_closest_opaque(&s, &r2, &h) ? (float4)(h.t, h.kind, h.index, hit_material(&s, &h))
                                                  : (float4)(-1.0f);
    Ray r3 = r;
    if (intersect_scene(&s, &r3, &h)) {
        final[i] = (float4)(h.t, h.kind, h.index, hit_material(&s, &h));
        SurfaceHit sh = surface_at(&s, &r3, &h);
        p_out[i] = (float4)(sh.p, sh.front ? 1.0f : 0.0f);
        perr_out[i] = (float4)(sh.perr, 0.0f);
    } else {
        final[i] = (float4)(-1.0f);
    }
}

// Per ray: its closest hit's (kind, index, whether it transmits, whether prefer_coincident_opaque
// asks: may_coincide and near_contact) and whether the segment a ray spawned there jumps over
// (jumped_segment) meets an opaque primitive: the query it makes, here at every glass hit.
__kernel void jumped_k(SCENE_PARAMS, __global const float4* o, __global const float4* d, __global int4* out,
                       __global int* found) {
    int i = get_global_id(0);
    SCENE_INIT(s);
    Ray r = {o[i].xyz, d[i].xyz, INFINITY, 0.0f};
    Hit h;
    out[i] = (int4)(0);
    found[i] = 0;
    if (!trace_closest_hit(&s, &r, &h)) return;
    bool glass = material_transmits(&s, hit_material(&s, &h));
    SurfaceHit sh;
    surface_point(&s, &r, &h, &sh);
    out[i] = (int4)(h.kind, h.index, glass, may_coincide(&s, &h) && near_contact(&s, &h, sh.p));
    if (!glass) return;
    Ray across = jumped_segment(&sh);
    Hit opaque;
    found[i] = trace_closest_opaque(&s, &across, &opaque);
}
#endif
"""

LIGHT_SRC = r"""
// Direct light (kernels/lights.cl) at the primary hit, with and without shadow rays.
__kernel void direct_k(SCENE_PARAMS, __global const float4* o, __global const float4* d,
                       __global float4* lit, __global float4* unshadowed, __global float4* p_out) {
    int i = get_global_id(0);
    SCENE_INIT(s);
    Ray r;
    r.o = o[i].xyz;
    r.d = d[i].xyz;
    r.tmax = INFINITY;
    Hit h;
    if (!intersect_scene(&s, &r, &h)) {
        p_out[i] = (float4)(0.0f, 0.0f, 0.0f, -1.0f);
        return;
    }
    SurfaceHit sh = surface_at(&s, &r, &h);
    int rays = 0;
    float3 wv = -normalize(r.d);
    lit[i] = (float4)(direct_light(&s, &sh, wv, true, (float2)(0.5f), &rays), (float)rays);
    unshadowed[i] = (float4)(direct_light(&s, &sh, wv, false, (float2)(0.5f), &rays), 0.0f);
    p_out[i] = (float4)(sh.p, (float)(h.kind * 100000 + h.index));
}
"""

CAMERA = {"eye": [0, 0, 10], "look_at": [0, 0, 0]}
SHADING_DEFINES = ("HAS_REFLECTION", "HAS_REFRACTION")  # only used by the integrators
# ... and HAS_REFRACTION by intersect_scene (glass lying on opaque surfaces) and these kernels:
OPAQUE_KERNELS = ("closest_opaque_k", "coincident_k", "jumped_k")


_NOFP64: dict = {}


def scene_kernel(device, ds, name, fp64=True):
    """Kernel ``name`` (of SRC, over kernels/bvh.cl; direct_k of LIGHT_SRC, over lights.cl)
    built with the scene's defines (those of the integrators aside, so more scenes share a
    program, except for the kernels that need transmitting materials: OPAQUE_KERNELS).
    fp64=False builds with cl_khr_fp64 undefined: the code a device without doubles runs."""
    entry, source = (["lights.cl"], LIGHT_SRC) if name == "direct_k" else (["bvh.cl"], SRC)
    keep = ("HAS_REFRACTION",) if name in OPAQUE_KERNELS else ()
    defines = {k: v for k, v in ds.defines.items() if k not in SHADING_DEFINES or k in keep}
    if fp64:
        return build(device, entry, defines, extra_source=source).kernel(name)
    key = (id(device.context), entry[0], tuple(sorted(k for k, v in defines.items() if v)))
    if key not in _NOFP64:
        text = "#undef cl_khr_fp64\n" + assemble(entry, source)
        cpu = {"INLINE_BUILTINS": True} if device.is_cpu else {}  # as program.build adds
        options = [*define_options({**defines, **cpu}), "-cl-std=CL1.2"]
        program = cl.Program(device.context, text).build(options=options)
        _NOFP64[key] = {k.function_name: k for k in program.all_kernels()}
    return _NOFP64[key][name]


def run_scene(device, ds, kernel, arrays, n, scalars=(), fp64=True):
    """Launch ``kernel`` of SRC with the scene's buffers first, then ``arrays`` (copied in and
    back out) and ``scalars``."""
    return launch(device, scene_kernel(device, ds, kernel, fp64), arrays, n, leading=ds.args, scalars=tuple(scalars))


@pytest.fixture(params=["fp64", "fp32"])
def fp64(request, device):
    if request.param == "fp64" and not device.has_fp64:
        pytest.skip("device has no cl_khr_fp64")
    return request.param == "fp64"


def f32(a):
    return np.asarray(a, np.float64).astype(np.float32)


def f64(a):
    return np.asarray(a).astype(np.float64)


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rays(o, d, tmax=None):
    """(N,4) origin and direction buffers, tmax in the direction's w."""
    d4 = float4(f32(d))
    d4[:, 3] = np.inf if tmax is None else f32(tmax)
    return float4(f32(o)), d4


def mesh(tris, material=None):
    tris = np.asarray(tris, float)
    shape = {
        "type": "mesh",
        "vertices": tris.reshape(-1, 3).tolist(),
        "triangles": np.arange(3 * len(tris)).reshape(-1, 3).tolist(),
    }
    if material is not None:
        shape["material"] = material
    return shape


def counts(ds):
    return np.int32(len(ds.arrays.tri_pos)), np.int32(len(ds.arrays.spheres))


# ------------------------------------------------------------------------------------------
# closest hit: BVH vs brute force


def closest_vs_brute(device, ds, o, d, tmax=None, opaque=False):
    """closest_k (or with opaque, closest_opaque_k: transmitting primitives skipped) against brute_k."""
    n = len(o)
    o4, d4 = rays(o, d, tmax)
    kernel = "closest_opaque_k" if opaque else "closest_k"
    t, kind, idx = run_scene(
        device, ds, kernel, [o4, d4, np.zeros(n, np.float32), np.zeros(n, np.int32), np.zeros(n, np.int32)], n
    )[2:]
    probe = np.stack([kind, idx], 1).astype(np.int32)
    arrays = [o4, d4, probe, np.zeros(n, np.float32), np.zeros(n, np.int32), np.zeros(n, np.int32)]
    arrays += [np.zeros(n, np.float32), np.zeros(n, np.int32)]
    bt, bkind, bidx, tprobe, nties = run_scene(device, ds, "brute_k", arrays, n, (*counts(ds), np.int32(opaque)))[3:]
    hit = kind != 0
    np.testing.assert_array_equal(hit, bkind != 0, err_msg="BVH and brute force disagree on hit/miss")
    # The BVH's primitive really is hit at the reported t ...
    np.testing.assert_array_equal(t[hit], tprobe[hit])
    # ... and it is the closest: t equal bit for bit, unless a near tie (a few ulps) let the
    # conservative entry-distance culling keep the other one.
    assert (t[hit] >= bt[hit]).all()
    near_tie = t[hit] > bt[hit]
    assert (f64(t[hit]) <= f64(bt[hit]) * (1 + 8 * EPS)).all()
    # At exactly equal t both pick the same primitive by the (t, kind, index) rule, whatever
    # order the BVH visited them in: every exact tie must be resolved identically.
    same = (kind[hit] == bkind[hit]) & (idx[hit] == bidx[hit])
    exact = ~near_tie
    np.testing.assert_array_equal(same[exact], True, err_msg="an exact tie resolved differently from brute force")
    ties = exact & (nties[hit] > 1)  # rays with several primitives at exactly the nearest t
    return t, kind, idx, {"hits": int(hit.sum()), "ties": int(ties.sum()), "near": int(near_tie.sum())}


def random_scene(rng, ntri=400, nsph=60, plane=True):
    centres = rng.uniform(-8, 8, (ntri, 1, 3))
    tris = centres + rng.uniform(-0.7, 0.7, (ntri, 3, 3))
    shapes = [mesh(tris)]
    for c, r in zip(rng.uniform(-8, 8, (nsph, 3)), 10 ** rng.uniform(-1.5, 0, nsph), strict=True):
        shapes.append({"type": "sphere", "center": c.tolist(), "radius": float(r)})
    shapes.append({"type": "box", "min": [-3, -3, -3], "max": [-2, -2, -2]})
    if plane:
        shapes.append({"type": "plane", "point": [0, -9, 0], "normal": [0.1, 1, 0.05]})
    return load_dict({"camera": CAMERA, "shapes": shapes})


@pytest.fixture(params=[4, 8], ids=["bvh4", "bvh8"])
def node_width(request):
    """Children per BVH node (kernels/bvh.cl BVH_WIDTH): CPUs take 8, GPUs 4."""
    return request.param


def test_bvh_equals_brute_force_random_scene(device, node_width):
    rng = np.random.default_rng(601)
    ds = upload(device, random_scene(rng), bvh_node_width=node_width)
    n = 8192
    o = rng.uniform(-12, 12, (n, 3))
    d = unit(rng.normal(size=(n, 3))) * 10 ** rng.uniform(-1, 1, (n, 1))
    # a quarter aimed exactly at triangle vertices (shared-vertex ties, many hits)
    tp = ds.arrays.tri_pos.reshape(-1, 3)
    aim = tp[rng.integers(0, len(tp), n // 4)]
    d[: n // 4] = aim - o[: n // 4]
    tmax = np.where(rng.uniform(size=n) < 0.2, rng.uniform(0, 10, n), np.inf)
    _, kind, _, stats = closest_vs_brute(device, ds, o, d, tmax)
    assert stats["hits"] > n // 3
    assert {1, 2, 3} <= set(np.unique(kind))


def test_bvh_equals_brute_force_closed_mesh(device, node_width, icosphere):
    """A closed jittered mesh (ties at shared edges) with spheres inside, shot from inside."""
    rng = np.random.default_rng(602)
    verts, faces = icosphere(3)
    verts = verts * (1 + 0.05 * rng.uniform(-1, 1, (len(verts), 1))) * 5
    shapes = [mesh(verts[faces])]
    for c in rng.uniform(-2, 2, (20, 3)):
        shapes.append({"type": "sphere", "center": c.tolist(), "radius": 0.3})
    ds = upload(device, load_dict({"camera": CAMERA, "shapes": shapes}), bvh_node_width=node_width)
    n = 8192
    o = rng.uniform(-1, 1, (n, 3)) * 2.5
    edges_mid = (verts[faces[:, 0]] + verts[faces[:, 1]]) / 2
    d = unit(rng.normal(size=(n, 3)))
    d[: n // 2] = edges_mid[rng.integers(0, len(faces), n // 2)] - o[: n // 2]
    t, kind, _, stats = closest_vs_brute(device, ds, o, d)
    assert (kind != 0).all()  # closed: everything hits something


def test_bvh_axis_aligned_rays_on_box_faces(device, node_width):
    """Axis-aligned boxes and rays with zero direction components lying exactly in their face
    planes (box bounds equal the origin's coordinate): the slab test must not cull them."""
    shapes = []
    for i in range(4):
        for j in range(4):
            shapes.append({"type": "box", "min": [3 * i, 0, 3 * j], "max": [3 * i + 1, 1, 3 * j + 1]})
    shapes.append({"type": "sphere", "center": [20, 5, 20], "radius": 1})
    ds = upload(device, load_dict({"camera": CAMERA, "shapes": shapes}), bvh_node_width=node_width)
    o, d = [], []
    for y in (0.0, 1.0, 0.5):
        for z in np.arange(4) * 3 + np.array([[0.0], [0.5], [1.0]]):
            for zz in z:
                o.append([-5, y, zz])
                d.append([1, 0, 0])
                o.append([20, y, zz])
                d.append([-1, -0.0, 0])
    o, d = np.array(o), np.array(d)
    o = np.concatenate([o, o[:, [2, 1, 0]]])
    d = np.concatenate([d, d[:, [2, 1, 0]]])
    t, kind, _, _ = closest_vs_brute(device, ds, o, d)
    assert (kind == 1).all()


def test_bvh_equals_brute_force_awkward_scene(device, node_width):
    """What stresses a builder and the traversal's culling: 50 copies of one sphere and of one
    triangle (coincident centroids), a flat patch of coplanar triangles (zero-thickness boxes)
    shot along its plane and through it, a cluster 1e5 away, tiny and huge primitives."""
    rng = np.random.default_rng(607)
    shapes = [{"type": "sphere", "center": [1, 2, 3], "radius": 0.5} for _ in range(50)]
    tri = np.array([[0, 0, -4.0], [1, 0, -4], [0, 1, -4]])
    shapes.append(mesh([tri] * 50))
    flat = rng.uniform(-3, 3, (300, 1, 3)) + rng.uniform(-0.3, 0.3, (300, 3, 3))
    flat[..., 2] = 0
    shapes.append(mesh(flat))
    far = np.array([1e5, -5e4, 2e4])
    shapes.append(mesh(far + rng.uniform(-2, 2, (100, 1, 3)) + rng.uniform(-0.3, 0.3, (100, 3, 3))))
    for c in far + rng.uniform(-2, 2, (30, 3)):
        shapes.append({"type": "sphere", "center": c.tolist(), "radius": 0.2})
    shapes.append({"type": "sphere", "center": [-4, 0, 0], "radius": 1e-3})
    shapes.append({"type": "sphere", "center": [0, 0, 1e5 + 10], "radius": 1e5})
    ds = upload(device, load_dict({"camera": CAMERA, "shapes": shapes}), bvh_node_width=node_width)
    n = 4096
    o = rng.uniform(-6, 6, (n, 3))
    d = unit(rng.normal(size=(n, 3)))
    k = n // 8
    d[:k] = [1, 2, 3] + 0.6 * unit(rng.normal(size=(k, 3))) - o[:k]  # the stacked spheres
    d[k : 2 * k] = [0.3, 0.3, -4] - o[k : 2 * k]  # the stacked triangles
    o[2 * k : 3 * k, 2] = 0  # in the flat patch's plane, moving within it
    d[2 * k : 3 * k, 2] = 0
    d[3 * k : 4 * k] = np.c_[rng.uniform(-3, 3, (k, 2)), np.zeros(k)] - o[3 * k : 4 * k]
    o[4 * k : 5 * k] = far + rng.uniform(-6, 6, (k, 3))
    d[5 * k : 6 * k] = [-4, 0, 0] + 2e-3 * rng.uniform(-1, 1, (k, 3)) - o[5 * k : 6 * k]
    _, kind, _, stats = closest_vs_brute(device, ds, o, d)
    assert stats["ties"] > 0 and (kind != 0).mean() > 0.5


# ------------------------------------------------------------------------------------------
# opaque surfaces under glass (kernels/bvh.cl trace_closest_opaque, prefer_coincident_opaque)


def test_closest_opaque_equals_brute_force_skipping_glass(device, node_width):
    """TRACE_OPAQUE mode looks through transmitting spheres, quads, planes (and the 4-wide leaf
    lanes of their triangles) to the nearest opaque primitive, as brute force does."""
    rng = np.random.default_rng(611)
    ds = upload(device, transmit_scene(rng), bvh_node_width=node_width)
    a = ds.arrays
    mat = {1: a.tri_mat, 2: a.sphere_mat, 3: a.plane_mat}
    kt = np.array([m.kt.max() for m in ds.scene.materials])
    n = 8192
    o = rng.uniform(-8, 8, (n, 3))
    d = unit(rng.normal(size=(n, 3)))
    # half of them aimed at opaque spheres and triangles, through whatever glass is in the way
    aims = np.concatenate([a.spheres[kt[a.sphere_mat] == 0, :3], a.tri_pos[kt[a.tri_mat] == 0].mean(1)[:, :3]])
    d[: n // 2] = aims[rng.integers(0, len(aims), n // 2)] - o[: n // 2]
    _, kind, idx, stats = closest_vs_brute(device, ds, o, d, opaque=True)
    assert stats["hits"] > n // 3
    assert {1, 2} <= set(np.unique(kind))
    assert all(kt[mat[k][i]] == 0 for k, i in zip(kind, idx, strict=True) if k)


def coincident(device, ds, o, d):
    """coincident_k over the rays: raw, opaque, final as (t, kind, index, material) and the final
    hit's point and error bound."""
    n = len(o)
    o4, d4 = rays(o, d)
    out = [np.zeros((n, 4), np.float32) for _ in range(5)]
    return run_scene(device, ds, "coincident_k", [o4, d4, *out], n)[2:]


GLASS_ON_WALL = {
    "camera": CAMERA,
    "materials": {"glass": {"kt": 1.0, "ior": 1.0}, "wall": {"kd": 0.5}, "tint": {"kt": 0.5, "ior": 1.3}},
    "shapes": [
        # an opaque wall z = -0.5 with a glass box's back face and a glass quad lying on it
        {"type": "quad", "corner": [-2, -2, -0.5], "edge_u": [4, 0, 0], "edge_v": [0, 4, 0], "material": "wall"},
        {"type": "box", "min": [-1.3, -0.9, -0.5], "max": [-0.2, 0.7, 0.5], "material": "glass"},
        {
            "type": "quad",
            "corner": [0.1, -1.1, -0.5],
            "edge_u": [1.2, 0.3, 0],
            "edge_v": [-0.2, 1.5, 0],
            "material": "tint",
        },
        # an opaque floor plane y = -1.5 with a glass quad on it; coincident opaque and glass spheres
        {"type": "plane", "point": [0, -1.5, 0], "normal": [0, 1, 0], "material": "wall"},
        {"type": "quad", "corner": [-1, -1.5, 1], "edge_u": [2, 0, 0], "edge_v": [0, 0, -2], "material": "glass"},
        {"type": "sphere", "center": [2.5, 1, 0], "radius": 0.7, "material": "glass"},  # wins exact ties: lower index
        {"type": "sphere", "center": [2.5, 1, 0], "radius": 0.7, "material": "wall"},
    ],
}


def test_glass_lying_on_an_opaque_surface_gives_way_to_it(device):
    """Rays at coincident glass and opaque surfaces (triangles on triangles, on a plane, a sphere on
    a sphere), from both sides: intersect_scene always answers the opaque one, at the glass's t
    (the same point within its error bound; a sphere at its own root). The cases the test must
    meet: the glass came first with exactly the opaque surface's t (an exact tie) and with a
    smaller t (1-3 ulps: coplanar triangles round their distances differently), and the opaque
    surface came first."""
    rng = np.random.default_rng(612)
    scene = load_dict(GLASS_ON_WALL)
    ds = upload(device, scene)
    opaque_mat = scene.materials.index(next(m for m in scene.materials if m.name == "wall"))
    n = 6000
    targets = np.concatenate(
        [
            np.c_[rng.uniform(-1.9, 1.9, (n // 3, 2)), np.full(n // 3, -0.5)],  # the wall
            np.c_[rng.uniform(-0.9, 0.9, n // 6), np.full(n // 6, -1.5), rng.uniform(-0.9, 0.9, n // 6)],  # floor
            [2.5, 1, 0] + 0.7 * unit(rng.normal(size=(n // 6, 3))),  # the spheres
        ]
    )
    m = len(targets)
    o = targets + unit(rng.normal(size=(m, 3))) * rng.uniform(0.5, 4, (m, 1))
    o[: m // 6] = [-0.7, -0.1, 0.2]  # from inside the glass box
    keep = ~((np.abs(targets[:, 2] + 0.5) < 1e-9) & (o[:, 2] < -0.5))  # the wall from behind: no glass there
    o, targets = o[keep], targets[keep]
    raw, opaque, final, p, perr = coincident(device, ds, o, targets - o)
    hit = (final[:, 1] > 0) & (np.abs(raw[:, 0] - 1) < 1e-5)  # the first surface is the target's
    assert hit.sum() > 1000
    # the glass hides nothing: every answer is the opaque surface
    assert (final[hit, 3] == opaque_mat).all(), f"{int((final[hit, 3] != opaque_mat).sum())} hits on glass"
    glass_first = hit & (raw[:, 3] != opaque_mat)
    flat = glass_first & (final[:, 1] != 2)  # triangles and planes keep the glass's t,
    np.testing.assert_array_equal(final[flat, 0], raw[flat, 0])
    ball = glass_first & (final[:, 1] == 2)  # a sphere gets its own root (the same here)
    np.testing.assert_allclose(final[ball, 0], raw[ball, 0], rtol=4 * EPS)
    exact = glass_first & (raw[:, 0] == opaque[:, 0])
    near = glass_first & (raw[:, 0] < opaque[:, 0])
    assert exact.sum() > 50 and near.sum() > 50, (int(exact.sum()), int(near.sum()))
    assert (hit & ~glass_first).sum() > 50
    assert {1, 2, 3} <= set(final[glass_first, 1].astype(int))  # triangles, spheres, the plane
    # the point is the opaque surface's, within its error bound (the wall's plane, the floor's)
    on_wall = hit & (np.abs(targets[:, 2] + 0.5) < 1e-9)
    assert (np.abs(p[on_wall, 2] + 0.5) <= perr[on_wall, 2]).all()
    on_floor = hit & (np.abs(targets[:, 1] + 1.5) < 1e-9)
    assert (np.abs(p[on_floor, 1] + 1.5) <= perr[on_floor, 1]).all()


@pytest.mark.parametrize(("gap", "first"), [(1e-4, "glass"), (4e-6, "glass"), (1e-7, "wall"), (-1e-6, "wall")])
def test_glass_near_an_opaque_surface(device, gap, first):
    """A glass quad `gap` in front of a wall: farther than the glass point's error bound (about
    5e-7 here) it is what the ray hits; within it (1e-7) the two cannot be told apart and the
    wall wins; behind the wall, the wall is hit first and nothing is replaced."""
    rng = np.random.default_rng(613)
    z = -0.5 + gap
    d = copy.deepcopy(GLASS_ON_WALL)
    d["shapes"] = [
        d["shapes"][0],
        {"type": "quad", "corner": [-1.3, -0.9, z], "edge_u": [1.1, 0, 0], "edge_v": [0, 1.6, 0], "material": "glass"},
    ]
    scene = load_dict(d)
    ds = upload(device, scene)
    n = 2000
    targets = np.c_[rng.uniform(-1.2, -0.3, n), rng.uniform(-0.8, 0.6, n), np.full(n, -0.5)]
    o = targets + np.c_[rng.uniform(-1, 1, (n, 2)), rng.uniform(0.5, 3, n)]
    raw, _, final, _, _ = coincident(device, ds, o, targets - o)
    assert (final[:, 1] > 0).all()
    names = [scene.materials[int(m)].name for m in final[:, 3]]
    assert set(names) == {first}
    if gap >= 4e-6 or gap < 0:
        np.testing.assert_array_equal(final, raw)  # nothing replaced


def test_glass_skips_the_coincidence_query_only_where_nothing_opaque_is_near(device, fp64):
    """device_scene.coincident_candidates lets a hit on glass skip prefer_coincident_opaque's
    query (may_coincide or near_contact false) only where that query finds nothing: glass
    quads, boxes and spheres at gaps from 0 to 1e-2 in front of an opaque wall, on an opaque
    floor plane and touching an opaque sphere, hit at random points. Every hit whose jumped
    segment meets an opaque surface asks; the glass farthest from everything does not, nor the
    touching sphere away from its contact point (the saving)."""
    rng = np.random.default_rng(614)
    shapes = [
        {"type": "quad", "corner": [-4, -4, -0.5], "edge_u": [8, 0, 0], "edge_v": [0, 8, 0], "material": "wall"},
        {"type": "plane", "point": [0, -3, 0], "normal": [0, 1, 0], "material": "wall"},
        {"type": "sphere", "center": [3, 2, 1], "radius": 0.5, "material": "wall"},
        {"type": "sphere", "center": [3, 2, 2], "radius": 0.5, "material": "glass"},  # touches it
        {"type": "sphere", "center": [-3, 2, 2], "radius": 0.5, "material": "glass"},  # alone
        {"type": "box", "min": [-1, -3, 1], "max": [0, -2, 2], "material": "glass"},  # on the floor
    ]
    gaps = [0.0, 1e-7, 3e-7, 5e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2]  # the error bound here: about 5e-7
    for k, gap in enumerate(gaps):
        x = -3.8 + 0.85 * k
        z = -0.5 + gap * rng.choice([-1, 1])
        shapes.append(
            {"type": "quad", "corner": [x, -1, z], "edge_u": [0.8, 0, 0], "edge_v": [0.1, 1.5, 0], "material": "glass"}
        )
    d = {"camera": CAMERA, "materials": GLASS_ON_WALL["materials"], "shapes": shapes}
    ds = upload(device, load_dict(d))
    n = 24000
    targets = np.concatenate(
        [
            np.c_[rng.uniform(-3.9, 3.9, (n // 2, 1)), rng.uniform(-1, 0.5, n // 2), np.full(n // 2, -0.5)],
            np.c_[rng.uniform(-1.2, 0.2, n // 4), np.full(n // 4, -3), rng.uniform(0.8, 2.2, n // 4)],
            [3, 2, 1.5] + [[0.3, 0.3, 0.5]] * unit(rng.normal(size=(n // 8, 3))),
            [-3, 2, 2] + 0.5 * unit(rng.normal(size=(n // 8, 3))),
        ]
    )
    o = targets + unit(rng.normal(size=(n, 3)) + [0, 0, 1.5]) * rng.uniform(0.5, 3, (n, 1))
    # and rays in planes z = 1.5 + dz by the spheres' contact point (within its error bound)
    k = n // 16
    angle = rng.uniform(0, 2 * np.pi, k)
    o[-k:] = np.c_[3 + 2 * np.cos(angle), 2 + 2 * np.sin(angle), np.full(k, 1.5)]
    targets[-k:] = [3, 2, 1.5] + np.c_[np.zeros((k, 2)), rng.uniform(-1e-6, 3e-6, k)]
    out = np.zeros((n, 4), np.int32)
    found = np.zeros(n, np.int32)
    out, found = run_scene(device, ds, "jumped_k", [float4(o), float4(targets - o), out, found], n, fp64=fp64)[2:]
    kind, index, glass, asks = out.T
    assert glass.sum() > n // 3 and found.sum() > 200, (int(glass.sum()), int(found.sum()))
    skipped = found & (asks == 0)
    assert not skipped.any(), f"{int(skipped.sum())} glass hits skip a query that finds an opaque surface"
    a = ds.arrays
    tri, ball = (glass == 1) & (kind == 1), (glass == 1) & (kind == 2)
    np.testing.assert_array_equal(asks[tri], a.tri_coincident[index[tri]])
    assert asks[tri].min() == 0  # some glass triangles skip the query
    contact = a.sphere_contact[:, 0, 0] <= a.sphere_contact[:, 1, 0]
    assert contact.tolist() == [False, True, False]  # the opaque sphere, the touching glass, the lone glass
    touching = ball & (index == 1)
    assert 0 < asks[touching].sum() < 0.5 * touching.sum()  # only near the contact point [3, 2, 1.5]
    assert (found & touching).any()
    assert not asks[ball & (index == 2)].any()
    quads = a.tri_coincident[-2 * len(gaps) :].reshape(-1, 2).max(axis=1)
    assert quads[:7].all() and not quads[-1]  # within the margin (gap <= 1e-4), then 1e-2 away
    wall = [m.name for m in ds.scene.materials].index("wall")
    assert a.tri_coincident[a.tri_mat == wall].sum() == 0  # opaque triangles are never flagged


def test_leaf_positions_follow_the_bvh_slots():
    """device_scene.leaf_positions: slot k of prim_refs holds its triangle's corners at rows
    3k .. 3k + 2 (a sphere's slot triangle 0's), which the traversal reads instead of tri_pos."""
    rng = np.random.default_rng(615)
    arrays = flatten(random_scene(rng))
    rows = leaf_positions(arrays).reshape(-1, 3, 4)
    refs = arrays.prim_refs
    assert len(rows) == len(refs) and (refs < 0).any() and (refs >= 0).any()
    np.testing.assert_array_equal(rows[refs >= 0, :, :3], arrays.tri_pos[refs[refs >= 0]])
    np.testing.assert_array_equal(rows[refs < 0, :, :3], np.broadcast_to(arrays.tri_pos[0], ((refs < 0).sum(), 3, 3)))
    assert (rows[..., 3] == 0).all()


def test_node_width_by_device_and_motion(device):
    """CPUs get 8-wide nodes, GPUs 4; scenes that move keep 4 (device_scene.bvh_width)."""
    still = {"camera": CAMERA, "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1}]}
    moving = {"camera": CAMERA, "shapes": [{**still["shapes"][0], "motion": {"translate": [1, 0, 0]}}]}
    assert upload(device, load_dict(still)).defines["BVH_WIDTH"] == (8 if device.is_cpu else 4)
    assert upload(device, load_dict(moving)).defines["BVH_WIDTH"] == 4
    assert upload(device, load_dict(still), bvh_node_width=4).defines["BVH_WIDTH"] == 4


@pytest.mark.parametrize("width", [4, 8])
def test_packed_records_hold_every_primitive_once_inside_its_boxes(width):
    """pack_bvh(width): walking the records from the root reaches every prim_refs slot exactly
    once, every child box holds its subtree's primitives, empty slots are inverted boxes, and
    the depth fits the device stack."""
    rng = np.random.default_rng(616 + width)
    arrays = flatten(random_scene(rng, ntri=3000, nsph=200))
    rec = pack_bvh(arrays.bvh, width).reshape(-1, 8, width)
    ints = rec.view(np.int32)
    corners = leaf_positions(arrays).reshape(-1, 3, 4)[..., :3]
    sph = arrays.spheres
    seen = np.zeros(len(arrays.prim_refs), int)
    stack, deepest = [(0, 1)], 0
    while stack:
        node, depth = stack.pop()
        deepest = max(deepest, depth)
        used = ints[node, 7] >= 0
        assert used[: used.sum()].all()  # slots fill from the first (packet.cl stops at an empty one)
        for c in range(width):
            lo, hi, count, ref = rec[node, 0:6:2, c], rec[node, 1:6:2, c], ints[node, 7, c], ints[node, 6, c]
            if count < 0:
                assert (lo == np.inf).all() and (hi == -np.inf).all()
                continue
            if count == 0:
                stack.append((ref, depth + 1))
                sub = [ref]
                while sub:  # the child's subtree must lie in its box
                    n = sub.pop()
                    for cc in range(width):
                        k = ints[n, 7, cc]
                        if k == 0:
                            sub.append(ints[n, 6, cc])
                        elif k > 0:
                            assert (rec[n, 0:6:2, cc] >= lo).all() and (rec[n, 1:6:2, cc] <= hi).all()
                continue
            slots = np.arange(ref, ref + count)
            seen[slots] += 1
            for k in slots:
                p = arrays.prim_refs[k]
                pts = corners[k] if p >= 0 else sph[~p, :3] + np.array([[-1.0], [1.0]]) * sph[~p, 3]
                assert (pts >= lo - 1e-6 * np.abs(lo)).all() and (pts <= hi + 1e-6 * np.abs(hi)).all()
    assert (seen == 1).all()
    assert (width - 1) * (deepest + 1) <= BVH_STACK[width]


def test_coincident_candidates_on_the_host():
    """Which glass primitives keep the query: none without opaque surfaces, those near an opaque
    plane, and every glass primitive once anything moves (swept boxes are not tracked)."""

    def contact(arrays):
        return arrays.sphere_contact[:, 0, 0] <= arrays.sphere_contact[:, 1, 0]

    glass_ball = {"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "glass"}
    glass_quad = {"type": "quad", "corner": [3, -1, 0], "edge_u": [1, 0, 0], "edge_v": [0, 1, 0], "material": "glass"}
    base = {"camera": CAMERA, "materials": GLASS_ON_WALL["materials"]}
    alone = flatten(load_dict({**base, "shapes": [glass_ball, glass_quad]}))
    assert not contact(alone).any() and alone.tri_coincident.tolist() == [0, 0]
    floor = {"type": "plane", "point": [0, -1, 0], "normal": [0, 1, 0], "material": "wall"}
    on_plane = flatten(load_dict({**base, "shapes": [glass_ball, glass_quad, floor]}))
    assert contact(on_plane).all() and on_plane.tri_coincident.tolist() == [1, 1]
    high = {**floor, "point": [0, -1.01, 0]}
    above = flatten(load_dict({**base, "shapes": [glass_ball, {**glass_quad, "corner": [3, 0, 0]}, high]}))
    assert not contact(above).any() and above.tri_coincident.tolist() == [0, 0]
    wall = {"type": "quad", "corner": [-5, -5, -9], "edge_u": [10, 0, 0], "edge_v": [0, 10, 0], "material": "wall"}
    moving = {**glass_ball, "motion": {"translate": [0.1, 0, 0]}}
    swept = flatten(load_dict({**base, "shapes": [moving, glass_quad, wall]}))
    assert contact(swept).all() and swept.tri_coincident.tolist() == [1, 1, 0, 0]
    np.testing.assert_array_equal(swept.sphere_contact[0, :, :3], [[-np.inf] * 3, [np.inf] * 3])
    opaque_ball = {**glass_ball, "material": "wall"}
    opaque = flatten(load_dict({**base, "shapes": [opaque_ball, {**glass_quad, "material": "wall"}, floor]}))
    assert not contact(opaque).any() and opaque.tri_coincident.tolist() == [0, 0]
    assert opaque.sphere_contact.shape == (1, 2, 4)


def test_corner_bounds_and_row_max_equal_numpy_reductions():
    """device_scene's column-wise bounds: numpy's min / max over the corners, exactly, with
    infinities, NaN (kept, as min and max keep it) and signed zeros among random corners."""
    rng = np.random.default_rng(5)
    for dtype in (np.float32, np.float64):
        pts = (rng.normal(size=(500, 3, 3)) * 10.0 ** rng.integers(-30, 30, (500, 1, 1))).astype(dtype)
        pts[0, 1, 2], pts[1, 0, 0], pts[2, 2, 1], pts[3, :, 0] = np.inf, -np.inf, np.nan, [0.0, -0.0, 0.0]
        lo, hi = device_scene.corner_bounds(pts)
        np.testing.assert_array_equal(lo, pts.min(axis=1))
        np.testing.assert_array_equal(hi, pts.max(axis=1))
        assert lo.dtype == dtype and hi.shape == (500, 3)
        np.testing.assert_array_equal(device_scene.row_max(pts[:, 0]), pts[:, 0].max(axis=1))
    one = rng.normal(size=(7, 1, 3))
    np.testing.assert_array_equal(device_scene.corner_bounds(one)[0], one[:, 0])


def test_degenerate_triangles_is_the_float64_cross_product_test():
    """device_scene.degenerate_triangles against the cross product of float64 edges formed as
    one array, on random triangles with exact and near-degenerate ones among them: collinear
    corners on a lattice, coincident corners, corners an ulp apart, triangles in axis planes (two
    components of the cross product zero), tiny and huge scales."""
    rng = np.random.default_rng(11)
    n = 4000
    tri = rng.normal(size=(n, 3, 3)) * 10.0 ** rng.integers(-20, 20, (n, 1, 1))
    tri[0::7, 2] = tri[0::7, 1]  # coincident corners
    t = rng.integers(-4, 5, (n, 1))
    tri[1::7, 2] = tri[1::7, 0] + (t[1::7] * (tri[1::7, 1] - tri[1::7, 0]))  # collinear on a lattice
    tri[3::7, :, 0] = tri[3::7, :1, 0]  # in a plane x = const: two of the three components are 0
    tri[4::7, :, 2] = 0.0  # in z = 0
    tri = tri.astype(np.float32)
    tri[2::7, 2] = np.nextafter(tri[2::7, 1], np.float32(np.inf))  # an ulp from a corner
    p = tri.astype(np.float64)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    expected = (np.cross(e1, e2) == 0).all(axis=1)
    got = device_scene.degenerate_triangles(tri)
    assert 0 < expected.sum() < n
    np.testing.assert_array_equal(got, expected)


# ------------------------------------------------------------------------------------------
# transmittance


def transmit_scene(rng):
    mats = {
        "glass": {"kt": [0.9, 0.8, 0.7]},
        "tint": {"kt": [0.5, 0.9, 0.3]},
        "faint": {"kt": 0.95},
        "opaque": {"kd": 0.5},
    }
    shapes = []
    for c, r, m in zip(
        rng.uniform(-6, 6, (40, 3)),
        rng.uniform(0.3, 1.2, 40),
        rng.choice(["glass", "tint", "faint", "opaque"], 40, p=[0.3, 0.3, 0.3, 0.1]),
        strict=True,
    ):
        shapes.append({"type": "sphere", "center": c.tolist(), "radius": float(r), "material": str(m)})
    for _ in range(30):
        corner = rng.uniform(-6, 6, 3)
        eu, ev = rng.normal(size=3) * 1.5, rng.normal(size=3) * 1.5
        m = str(rng.choice(["glass", "tint", "faint", "opaque"], p=[0.3, 0.3, 0.3, 0.1]))
        shapes.append(
            {"type": "quad", "corner": corner.tolist(), "edge_u": eu.tolist(), "edge_v": ev.tolist(), "material": m}
        )
    shapes.append({"type": "plane", "point": [0, 0.5, 0], "normal": [0.2, 1, 0.1], "material": "faint"})
    return load_dict({"camera": CAMERA, "materials": mats, "shapes": shapes})


def transmit_ref(ds, o, d, tmax, skip_triangles=()):
    """float64 product of kt over every crossing in (0, tmax], and a flag for segments whose
    crossings are numerically ambiguous (an end point, edge or tangency within 1e-5)."""
    arrays = ds.arrays
    o, d = f64(o), f64(d)
    n = len(o)
    kt = f64(f32([m.kt for m in ds.scene.materials]))
    tr = np.ones((n, 3))
    amb = np.zeros(n, bool)
    dl = np.linalg.norm(d, axis=1)
    for pl, m in zip(f64(arrays.planes), arrays.plane_mat, strict=True):
        den = d @ pl[:3]
        t = (pl[3] - o @ pl[:3]) / den
        cross = (t > 0) & (t <= tmax)
        amb |= (np.abs(t) * dl < 1e-5) | (np.abs(t - tmax) * dl < 1e-5)
        tr[cross] *= kt[m]
    for s, m in zip(f64(arrays.spheres), arrays.sphere_mat, strict=True):
        f = o - s[:3]
        a = (d * d).sum(1)
        b = -(f * d).sum(1)
        perp = f + (b / a)[:, None] * d
        line_dist = np.linalg.norm(perp, axis=1)
        through = line_dist < s[3]
        amb |= np.abs(line_dist - s[3]) < 1e-5 * s[3]
        disc = np.maximum(s[3] ** 2 - line_dist**2, 0)
        for t in ((b - np.sqrt(a * disc)) / a, (b + np.sqrt(a * disc)) / a):
            cross = through & (t > 0) & (t <= tmax)
            amb |= through & ((np.abs(t) * dl < 1e-5) | (np.abs(t - tmax) * dl < 1e-5))
            tr[cross] *= kt[m]
    tri = f64(arrays.tri_pos)
    for k, ((p0, p1, p2), m) in enumerate(zip(tri, arrays.tri_mat, strict=True)):
        if k in skip_triangles:
            continue
        e1, e2 = p1 - p0, p2 - p0
        pv = np.cross(d, e2)
        det = pv @ e1
        s = o - p0
        b1 = (s * pv).sum(1) / det
        q = np.cross(s, e1)
        b2 = (d * q).sum(1) / det
        t = (q @ e2) / det
        bmin = np.minimum(np.minimum(b1, b2), 1 - b1 - b2)
        cross = (bmin > 0) & (t > 0) & (t <= tmax)
        amb |= (np.abs(bmin) < 1e-5) & (t > 0) & (t <= tmax)
        amb |= (bmin > -1e-5) & ((np.abs(t) * dl < 1e-5) | (np.abs(t - tmax) * dl < 1e-5))
        tr[cross] *= kt[m]
    return tr, amb


def test_transmittance_equals_brute_force(device, node_width):
    """Shadow segments through semi-transparent spheres (two crossings each), quads and a
    plane: the product of kt over all crossings; exactly 0 through anything opaque."""
    rng = np.random.default_rng(603)
    ds = upload(device, transmit_scene(rng), bvh_node_width=node_width)
    n = 8192
    a = rng.uniform(-8, 8, (n, 3))
    b = rng.uniform(-8, 8, (n, 3))
    o4, d4 = rays(a, b - a, np.ones(n))
    tr = run_scene(device, ds, "transmit_k", [o4, d4, np.zeros((n, 4), np.float32)], n)[2][:, :3]
    brute = run_scene(device, ds, "brute_transmit_k", [o4, d4, np.zeros((n, 4), np.float32)], n, counts(ds))[2][:, :3]
    # Same crossings; the products may be formed in another order (a few roundings apart).
    np.testing.assert_allclose(tr, brute, rtol=32 * EPS * 8, atol=0)
    np.testing.assert_array_equal(tr == 0, brute == 0)
    ref, amb = transmit_ref(ds, f64(o4[:, :3]), f64(d4[:, :3]), 1.0)
    ok = ~amb
    assert ok.mean() > 0.95
    np.testing.assert_allclose(tr[ok], ref[ok], rtol=1e-5, atol=0)
    blocked = (ref == 0).all(1)
    assert 0.05 < blocked[ok].mean() < 0.95 and (tr[ok & blocked] == 0).all()
    partial = (ref < 1).any(1) & ~blocked
    assert partial[ok].mean() > 0.2
    # tmax shorter than the segment only counts the crossings before it.
    tm = rng.uniform(0, 1, n)
    o4, d4 = rays(a, b - a, tm)
    tr = run_scene(device, ds, "transmit_k", [o4, d4, np.zeros((n, 4), np.float32)], n)[2][:, :3]
    ref, amb = transmit_ref(ds, f64(o4[:, :3]), f64(d4[:, :3]), f64(d4[:, 3]))
    np.testing.assert_allclose(tr[~amb], ref[~amb], rtol=1e-5, atol=0)


def test_direct_light_shadows(device):
    """direct_light on a Lambertian floor lit by a point and a directional light, with an
    opaque and a glass sphere and a tinted quad casting (coloured) shadows: the radiance is
    sum over lights of kd / pi * E * cos * T, T the float64 product of kt along the shadow
    segment (1 without shadow rays)."""
    rng = np.random.default_rng(608)
    mats = {
        "floor": {"kd": [0.6, 0.5, 0.4]},
        "opaque": {"kd": 0.5},
        "glass": {"kt": [0.5, 0.7, 0.9]},
        "tint": {"kt": [0.9, 0.3, 0.6]},
    }
    shapes = [
        {"type": "quad", "corner": [-6, 0, 6], "edge_u": [12, 0, 0], "edge_v": [0, 0, -12], "material": "floor"},
        {"type": "sphere", "center": [1.5, 1.5, 0], "radius": 0.5, "material": "opaque"},
        {"type": "sphere", "center": [-1.5, 1.5, 0.5], "radius": 0.6, "material": "glass"},
        {"type": "quad", "corner": [-1, 2.5, -4], "edge_u": [3, 0, 0], "edge_v": [0, 0, 3], "material": "tint"},
    ]
    lights = [
        {"type": "point", "position": [0, 4, 0], "intensity": [10, 8, 6]},
        {"type": "directional", "direction": [0.3, -1, 0.2], "irradiance": [0.5, 0.6, 0.7]},
    ]
    scene = load_dict({"camera": CAMERA, "materials": mats, "shapes": shapes, "lights": lights})
    ds = upload(device, scene)
    n = 4096
    target = np.c_[rng.uniform(-5, 5, n), np.zeros(n), rng.uniform(-5, 5, n)]
    o = target + [0.0, 10.0, 0.0] + rng.uniform(-1, 1, (n, 3)) * [1, 0, 1]
    o4, d4 = rays(o, target - o)
    zeros = [np.zeros((n, 4), np.float32) for _ in range(3)]
    lit, unshadowed, p = run_scene(device, ds, "direct_k", [o4, d4, *zeros], n)[2:]
    floor = p[:, 3] == 100000 * 1 + 0  # triangle 0 or 1 of the floor quad
    floor |= p[:, 3] == 100000 * 1 + 1
    assert floor.mean() > 0.8
    pf = f64(p[floor, :3])
    kd = f64(f32(scene.materials[0].kd))
    expect = np.zeros((len(pf), 3))
    expect_unshadowed = np.zeros((len(pf), 3))
    amb = np.zeros(len(pf), bool)
    for light in scene.lights:
        if light.kind == "point":
            to = light.vector - pf
            dist2 = (to * to).sum(1)
            wl = to / np.sqrt(dist2)[:, None]
            e = light.power / dist2[:, None]
            seg, tmax = to, 1 - 1e-4
        else:
            wl = np.tile(-light.vector / np.linalg.norm(light.vector), (len(pf), 1))
            e = np.tile(light.power, (len(pf), 1))
            seg, tmax = wl * 100, 1.0  # everything lies within 100 of the floor
        cos = np.maximum(wl[:, 1], 0)
        tr, a = transmit_ref(ds, pf, seg, tmax, skip_triangles=(0, 1))  # not the floor itself
        amb |= a
        expect += kd / np.pi * e * cos[:, None] * tr
        expect_unshadowed += kd / np.pi * e * cos[:, None]
    ok = ~amb
    assert ok.mean() > 0.9
    np.testing.assert_allclose(unshadowed[floor, :3], expect_unshadowed, rtol=1e-5)
    np.testing.assert_allclose(lit[floor, :3][ok], expect[ok], rtol=1e-5, atol=1e-7)
    # some points in full shadow of the opaque sphere, some behind coloured glass, most lit
    shadowed = (expect < expect_unshadowed * 0.999).any(1)
    assert 0.05 < shadowed[ok].mean() < 0.7
    np.testing.assert_array_equal(lit[floor, 3], 2)  # one shadow ray per light


def test_surface_at(device, icosphere):
    """SurfaceHit fields against float64: p on the surface within its error bound (and at the
    ray's hit point), unit normals facing the incoming ray, front = the ray hit the side the
    surface normal (triangle winding, sphere outside, plane normal) points to, the shading
    normal from the interpolated vertex normals on ng's side, uv, material."""
    rng = np.random.default_rng(609)
    verts, faces = icosphere(2)
    verts = verts * 2 + [4.0, 0, 0]
    normals = unit(verts - [4.0, 0, 0] + 0.3 * rng.normal(size=verts.shape))  # tilted
    shapes = [
        {
            "type": "mesh",
            "vertices": verts.tolist(),
            "triangles": faces.tolist(),
            "normals": normals.tolist(),
            "material": {"kd": 0.1},
        },
        {"type": "sphere", "center": [-4, 0, 0], "radius": 1.5, "material": {"kd": 0.2}},
        {"type": "plane", "point": [0, -3, 0], "normal": [0, 1, 0.2], "material": {"kd": 0.3}},
    ]
    scene = load_dict({"camera": CAMERA, "shapes": shapes})
    ds = upload(device, scene)
    n = 4096
    which = np.arange(n) % 3
    centre = np.array([[4.0, 0, 0], [-4, 0, 0], [0, -3, 0]])[which]
    target = centre + rng.uniform(-1, 1, (n, 3)) * np.array([1.0, 0.9, 3.0])[which, None]
    target[which == 2, 1] = -3 - 0.2 * target[which == 2, 2]
    inside = (rng.uniform(size=n) < 0.3) & (which < 2)
    o = np.where(inside[:, None], centre + 0.3 * rng.normal(size=(n, 3)), target + 8 * unit(rng.normal(size=(n, 3))))
    o[which == 2] = target[which == 2] + rng.choice([-1, 1], (int((which == 2).sum()), 1)) * [0, 4, 0]
    o4, d4 = rays(o, target - o)
    outs = [np.zeros((n, 4), np.float32) for _ in range(5)]
    p, perr, ng, ns, misc = run_scene(device, ds, "surface_k", [o4, d4, *outs], n)[2:]
    hit = misc[:, 3] >= 0
    assert hit.mean() > 0.95
    kind = perr[:, 3].astype(int)
    index = ng[:, 3].astype(int)
    d64 = f64(d4[:, :3])
    for a in (ng, ns):
        assert (np.abs(np.linalg.norm(f64(a[hit, :3]), axis=1) - 1) < 4e-7).all()
        assert ((f64(a[hit, :3]) * d64[hit]).sum(1) <= 0).all(), "normal facing away from the ray"
    assert ((f64(ns[:, :3]) * f64(ng[:, :3])).sum(1)[hit] >= 0).all()
    box = (np.abs(f64(ng[:, :3])) * f64(perr[:, :3])).sum(1)
    front = ns[:, 3] == 1
    mat = misc[:, 3].astype(int)
    # the hit point agrees with the ray's: |o + t d - p| within the error bound and t's rounding
    along = np.linalg.norm(f64(o4[:, :3]) + f64(p[:, 3:4]) * d64 - f64(p[:, :3]), axis=1)
    reach = np.abs(f64(o4[:, :3])).max(1) + np.abs(f64(p[:, :3])).max(1)
    # triangles
    tri = hit & (kind == 1)
    tp = f64(ds.arrays.tri_pos[index[tri]])
    nrm_w = np.cross(tp[:, 1] - tp[:, 0], tp[:, 2] - tp[:, 0])
    nrm_w /= np.linalg.norm(nrm_w, axis=1, keepdims=True)
    dist = np.abs(((f64(p[tri, :3]) - tp[:, 0]) * nrm_w).sum(1))
    assert (dist <= box[tri]).all()
    np.testing.assert_allclose(np.abs((f64(ng[tri, :3]) * nrm_w).sum(1)), 1, atol=1e-6)
    np.testing.assert_array_equal(front[tri], (d64[tri] * nrm_w).sum(1) < 0)
    b1, b2 = f64(misc[tri, 0]), f64(misc[tri, 1])
    np.testing.assert_array_equal(misc[tri, 0], misc[tri, 2])  # uv = (b1, b2)
    bary = np.c_[1 - b1 - b2, b1, b2]
    np.testing.assert_allclose(f64(p[tri, :3]), np.einsum("ni,nij->nj", bary, tp), atol=1e-5)
    tn = f64(ds.arrays.tri_nrm[index[tri], :, :3])
    interp = unit(np.einsum("ni,nij->nj", bary, tn))
    interp *= np.where((interp * f64(ng[tri, :3])).sum(1) < 0, -1, 1)[:, None]
    np.testing.assert_allclose(f64(ns[tri, :3]), interp, atol=1e-5)
    assert (mat[tri] == 0).all()
    # spheres
    sph = hit & (kind == 2)
    c, r = f64(ds.arrays.spheres[0, :3]), f64(ds.arrays.spheres[0, 3])
    dist = np.abs(np.linalg.norm(f64(p[sph, :3]) - c, axis=1) - r)
    assert (dist <= box[sph]).all()
    outward = (f64(p[sph, :3]) - c) / r
    np.testing.assert_allclose(np.abs((f64(ng[sph, :3]) * outward).sum(1)), 1, atol=1e-5)
    np.testing.assert_array_equal(front[sph], (d64[sph] * outward).sum(1) < 0)
    np.testing.assert_array_equal(front[sph], np.linalg.norm(f64(o4[sph, :3]) - c, axis=1) > r)
    # (a sphere's uv is texture_surface's, tests/test_texture.py)
    assert (mat[sph] == 1).all()
    # plane
    pln = hit & (kind == 3)
    pl = f64(ds.arrays.planes[0])
    dist = np.abs(f64(p[pln, :3]) @ pl[:3] - pl[3]) / np.linalg.norm(pl[:3])
    assert (dist <= box[pln]).all()
    np.testing.assert_array_equal(front[pln], d64[pln] @ pl[:3] < 0)
    assert (mat[pln] == 2).all()
    assert tri.sum() > 500 and sph.sum() > 500 and pln.sum() > 500
    assert (along[hit] <= 1e-5 * reach[hit]).all()


# ------------------------------------------------------------------------------------------
# re-intersection


def local_directions(rng):
    """Directions in a hit's local frame (z along the normal on the side the ray came from):
    both hemispheres, cos down to 1e-6 either side of the tangent plane, and random."""
    z = np.array([1, 0.7, 0.3, 0.1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6])
    z = np.r_[z, -z, rng.uniform(-1, 1, 14)]
    phi = rng.uniform(0, 2 * np.pi, len(z))
    s = np.sqrt(1 - z**2)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], 1)


def run_respawn(device, ds, o, d, local, fp64=True):
    n, nw = len(o), len(local)
    o4, d4 = rays(o, d)
    outs = [np.zeros(n, np.int32)] + [np.zeros((n, 4), np.float32) for _ in range(3)]
    outs += [np.zeros((n * nw, 4), np.float32) for _ in range(2)]
    outs += [np.zeros(n * nw, np.float32), np.zeros(n * nw, np.int32), np.zeros(n * nw, np.int32)]
    k = scene_kernel(device, ds, "respawn_k", fp64)
    ctx, q = device.context, device.queue
    mf = cl.mem_flags
    ins = [cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a) for a in (o4, d4, float4(f32(local)))]
    bufs = [cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=a) for a in outs]
    k.set_args(*ds.args, *ins, np.int32(nw), *bufs)
    cl.enqueue_nd_range_kernel(q, k, (n,), None)
    for a, b in zip(outs, bufs, strict=True):
        cl.enqueue_copy(q, a, b)
    q.finish()
    kind0, sp, sng, sperr, o2, w2, t2, kind2, idx2 = outs
    keep = kind0 != 0  # primary rays that hit the shape (a few may graze past it)
    assert keep.mean() > 0.9
    keep2 = np.repeat(keep, nw)
    nk = int(keep.sum())
    return {
        "p": f64(sp[keep, :3]),
        "ng": f64(sng[keep, :3]),
        "perr": f64(sperr[keep, :3]),
        "o2": f64(o2[keep2, :3]),
        "w2": f64(w2[keep2, :3]),
        "t2": f64(t2[keep2]),
        "kind2": kind2[keep2],
        "idx2": idx2[keep2],
        "rep": lambda a: np.repeat(a, nw, 0),
        "n": nk,
    }


def check_error_bound(r, signed_distance):
    """surface_at's error bound covers the point: its float64 distance from the surface is at
    most the error box's extent along the normal."""
    box = (np.abs(r["ng"]) * r["perr"]).sum(1)
    dist = np.abs(signed_distance(r["p"]))
    bad = dist > box
    assert not bad.any(), f"{bad.sum()} hit points farther from the surface than their error bound"


SPHERES = [
    ("r=1e-3", [0.3, -0.2, 0.5], 1e-3),
    ("r=1", [1.0, 2.0, -3.0], 1.0),
    ("r=1 far", [6e4, -8e4, 0.0], 1.0),
    ("r=1e5 smallpt", [1e5 + 1, 40.8, 81.6], 1e5),
]


@pytest.mark.parametrize("name, centre, radius", SPHERES, ids=[s[0] for s in SPHERES])
def test_sphere_reintersection(device, fp64, name, centre, radius):
    """Rays spawned from sphere hits (hit from outside and from inside), in both hemispheres
    and grazing: leaving the sphere they hit nothing; entering it they hit its far side where
    the float64 root from the spawned origin is (the chord), never at ~0."""
    rng = np.random.default_rng(604)
    ds = upload(
        device, load_dict({"camera": CAMERA, "shapes": [{"type": "sphere", "center": centre, "radius": radius}]})
    )
    c32, r32 = f64(ds.arrays.spheres[0, :3]), f64(ds.arrays.spheres[0, 3])
    n = 512
    surf = c32 + r32 * unit(rng.normal(size=(n, 3)))
    if radius >= 1e5:  # inside smallpt's box, looking at the wall
        o = rng.uniform([2, 2, 2], [98, 80, 168], (n, 3))
        o[: n // 2] = np.array([50, 52, 295.6]) + rng.uniform(-1, 1, (n // 2, 3))
        d = unit(rng.normal(size=(n, 3)))
    else:
        o = np.where(
            (np.arange(n) % 2 == 0)[:, None],
            c32 + r32 * rng.uniform(1.5, 20, (n, 1)) * unit(rng.normal(size=(n, 3))),  # outside
            c32 + r32 * rng.uniform(0, 0.9, (n, 1)) * unit(rng.normal(size=(n, 3))),  # inside
        )
        d = surf - o
    local = local_directions(rng)
    r = run_respawn(device, ds, o, d, local, fp64)

    def signed(x):
        return np.linalg.norm(x - c32, axis=1) - r32

    check_error_bound(r, signed)
    ng, rep = r["ng"], r["rep"]
    cos = (r["w2"] * rep(ng)).sum(1)
    clear = np.abs(cos) > 1e-6
    outward_normal = np.sign(((r["p"] - c32) * ng).sum(1))  # +1: ng points out of the sphere
    leaving = rep(outward_normal) * np.sign(cos) > 0  # w goes to the outside
    s_o = signed(r["o2"])
    wrong_side = clear & ((leaving & (s_o <= 0)) | (~leaving & (s_o >= 0)))
    assert not wrong_side.any(), f"{wrong_side.sum()} spawned origins on the wrong side"
    # float64 hit of the spawned ray (po, w)
    f = r["o2"] - c32
    w = r["w2"]
    a = (w * w).sum(1)
    b = -(f * w).sum(1)
    perp = f + (b / a)[:, None] * w
    disc = (r32 - np.linalg.norm(perp, axis=1)) * (r32 + np.linalg.norm(perp, axis=1))
    sq = np.sqrt(np.maximum(disc, 0) * a)
    q = b + np.copysign(sq, b)
    roots = np.sort(np.stack([((f * f).sum(1) - r32 * r32) / q, q / a], 1), axis=1)
    t_ref = np.where(
        disc < 0, np.nan, np.where(roots[:, 0] > 0, roots[:, 0], np.where(roots[:, 1] > 0, roots[:, 1], np.nan))
    )
    hit = r["kind2"] == 2
    t2 = r["t2"]
    # Inside after spawning: exactly one root ahead, the far side.
    inside = s_o < 0
    assert (~np.isnan(t_ref[inside])).all()
    missed = inside & ~hit
    assert not missed.any(), f"{missed.sum()} rays spawned into the sphere miss its far side"
    f_len = np.linalg.norm(f, axis=1)
    tol = 4 * EPS * t_ref + 64 * 2.0**-53 * (f_len + r32) / np.maximum(np.abs(cos), 1e-12)
    if not fp64:  # float roots: error of a few EPS (|f| + r), amplified by 1 / cos
        tol = 4 * EPS * t_ref + 16 * EPS * (f_len + r32) / np.maximum(np.abs(cos), 1e-3)
    # Every hit is a real root of the spawned ray, to the t bound of the intersection tests
    # (with doubles: 2 ulps plus the double's conditioning term): a re-hit of the surface just
    # left at t ~ 0 has no float64 root there.
    err = np.abs(t2 - t_ref)
    bad = hit & ~(err <= tol)
    assert not bad.any(), (
        f"{bad.sum()} hits that are not the spawned ray's float64 root, e.g. t = {t2[bad][:3]}, "
        f"float64 {t_ref[bad][:3]}"
    )
    # Outside after spawning, leaving: nothing to hit (the sphere is the only shape).
    outside_leaving = ~inside & (s_o > 0) & leaving & clear
    rehit = outside_leaving & hit
    assert not rehit.any(), f"{rehit.sum()} rays leaving the sphere hit it again, t = {t2[rehit][:5]}"


TRIANGLES = [
    ("tilted", 1.0, 0.0, False),
    ("tilted 1e-4", 1e-4, 0.0, False),
    ("tilted 1e5", 1e5, 0.0, False),
    ("tilted size 1 at 1e5", 1.0, 1e5, False),
    ("floor y=0", 1.0, 0.0, True),
    ("floor y=0 1e-4", 1e-4, 0.0, True),
    ("floor y=0 1e5", 1e5, 0.0, True),
]


@pytest.mark.parametrize("name, scale, offset, floor", TRIANGLES, ids=[t[0] for t in TRIANGLES])
def test_triangle_reintersection(device, fp64, name, scale, offset, floor):
    """A tilted triangle, or a quad in the plane y = 0 (a floor: every hit point has p.y == 0
    exactly, so its error bound along the normal is zero and the spawned origin stays in the
    plane), hit from both sides: no spawned ray hits it again (a flat surface cannot be
    re-entered once left), grazing directions included."""
    rng = np.random.default_rng(605)
    if floor:
        shape = {
            "type": "quad",
            "corner": [-6 * scale, 0, 6 * scale],
            "edge_u": [12 * scale, 0, 0],
            "edge_v": [0, 0, -12 * scale],
        }
    else:
        q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        tri = (np.array([[-1, -1, 0.0], [1.2, -0.8, 0], [0.1, 1.1, 0]]) @ q.T) * scale
        shape = mesh([tri + offset * np.array([0.6, -0.8, 0.3])])
    ds = upload(device, load_dict({"camera": CAMERA, "shapes": [shape]}))
    p0, p1, p2 = f64(ds.arrays.tri_pos[0])
    nrm = unit(np.cross(p1 - p0, p2 - p0))
    n = 512
    tri = f64(ds.arrays.tri_pos[rng.integers(0, len(ds.arrays.tri_pos), n)])
    target = np.einsum("ni,nij->nj", rng.dirichlet([2, 2, 2], n), tri)
    side = rng.choice([-1.0, 1.0], (n, 1))
    o = target + side * scale * (nrm * rng.uniform(0.5, 5, (n, 1)) + rng.uniform(-2, 2, (n, 3)))
    r = run_respawn(device, ds, o, target - o, local_directions(rng), fp64)

    def signed(x):
        return (x - p0) @ nrm

    check_error_bound(r, signed)
    cos = (r["w2"] * r["rep"](r["ng"])).sum(1)
    clear = np.abs(cos) > 1e-6
    s_o = signed(r["o2"])
    w_side = np.sign(r["w2"] @ nrm)
    # Strictly on w's side, or exactly in the plane where the hit point itself is exact.
    exact = r["rep"]((np.abs(r["ng"]) * r["perr"]).sum(1) == 0)
    assert (np.sign(s_o) * w_side >= 0)[clear].all(), "spawned origin on the wrong side"
    assert ((s_o != 0) | exact)[clear].all(), "spawned origin left in the plane"
    hit = r["kind2"] != 0
    assert not (hit & clear).any(), f"{(hit & clear).sum()} of {clear.sum()} spawned rays re-hit the surface"
    # within the rounding of the tangent plane a hit must at least be far from the origin
    offset_len = np.linalg.norm(r["o2"] - r["rep"](r["p"]), axis=1)
    assert not (hit & (r["t2"] <= 10 * offset_len)).any()


PLANES = [
    ("through origin", [0, 0, 0], [0.3, 1, -0.2]),
    ("offset 1e5", [3e4, 1e5, -2e4], [0.3, 1, -0.2]),
    ("offset 1e-3", [1e-3, 2e-3, -1e-3], [0, 0, 1]),
    # Mitsuba's disk rotated -90 degrees about x: the normal's z is cos(pi/2) in float64
    ("near-axis normal", [0, 0, 0], [0, 1, 6.123234e-17]),
]


@pytest.mark.parametrize("name, point, normal", PLANES, ids=[p[0] for p in PLANES])
def test_plane_reintersection(device, name, point, normal):
    rng = np.random.default_rng(606)
    ds = upload(device, load_dict({"camera": CAMERA, "shapes": [{"type": "plane", "point": point, "normal": normal}]}))
    pl = f64(ds.arrays.planes[0])
    n = 512
    scale = max(1.0, float(np.abs(point).max()))
    u = unit(np.cross(pl[:3], rng.normal(size=(n, 3))))
    target = np.array(point) + u * scale * rng.uniform(0, 10, (n, 1))
    side = rng.choice([-1.0, 1.0], (n, 1))
    o = target + side * (pl[:3] * scale * rng.uniform(0.1, 5, (n, 1)) + scale * rng.uniform(-3, 3, (n, 3)))
    r = run_respawn(device, ds, o, target - o, local_directions(rng))

    def signed(x):
        return (x @ pl[:3] - pl[3]) / np.linalg.norm(pl[:3])

    check_error_bound(r, signed)
    cos = (r["w2"] * r["rep"](r["ng"])).sum(1)
    clear = np.abs(cos) > 1e-6
    s_o = signed(r["o2"])
    assert (np.sign(s_o)[clear] == np.sign(r["w2"] @ pl[:3])[clear]).all()
    hit = r["kind2"] != 0
    assert not (hit & clear).any(), f"{(hit & clear).sum()} spawned rays re-hit the plane"
    offset_len = np.linalg.norm(r["o2"] - r["rep"](r["p"]), axis=1)
    assert not (hit & (r["t2"] <= 10 * offset_len)).any()


PUSH_SRC = r"""
// push_hit_children on one node's lanes per work-item, below one entry already on the stack.
__kernel void push_k(__global const float* tn_in, __global const int* hit_in, __global int* nearest_out,
                     __global int* top_out, __global int* code_out, __global float* t_out) {
    int i = get_global_id(0);
    floatN tn = BCAT(vload, BVH_WIDTH)(i, tn_in);
    intN hits = BCAT(vload, BVH_WIDTH)(i, hit_in);
    intN child = (intN)(1000 * i) + LANE_IDS_N;
    int stack_code[BVH_WIDTH + 1];
    float stack_t[BVH_WIDTH + 1];
    stack_code[0] = -5;
    stack_t[0] = 0.25f;
    int top = 1;
    nearest_out[i] = push_hit_children(hits, tn, child, popcount(HIT_BITS_N(hits)), stack_code, stack_t, &top);
    top_out[i] = top;
    for (int j = 0; j < top; ++j) {
        code_out[i * BVH_WIDTH + j] = stack_code[j];
        t_out[i * BVH_WIDTH + j] = stack_t[j];
    }
}
"""


def push_cases(width: int, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Entry distances (some equal, some 0, some adjacent floats) and hit masks of >= 2 lanes."""
    tn = rng.choice([0.0, 1.0, 1e-30, 3e5], (n, width)) * rng.uniform(0.5, 2.0, (n, width))
    tn[::3] = np.float32(1.5)  # every lane at one distance: the lanes decide
    tn[1::7, 1] = np.nextafter(np.float32(tn[1::7, 0]), np.float32(np.inf))  # within the dropped bits
    tn = tn.astype(np.float32)
    hits = rng.random((n, width)) < rng.uniform(0.2, 1.0, (n, 1))
    few = hits.sum(axis=1) < 2
    hits[few, :2] = True
    return tn, np.where(hits, -1, 0).astype(np.int32)


@pytest.mark.parametrize("width", [4, 8])
@pytest.mark.parametrize("device_name", ["default", "oclgrind"])
def test_hit_children_go_on_the_stack_farthest_first(width: int, device_name: str, device) -> None:
    """push_hit_children against numpy: the nearest hit lane is returned (ties to the lower
    lane: entry distances compare with their lowest log2(width) bits dropped), the other hit
    children go onto the stack farthest first with their rounded-down distances, the entry
    below stays, and top grows by nhit - 1. On Oclgrind (no AVX2) the eight-wide push permutes
    through memory instead of with vpermd."""
    if device_name == "oclgrind":
        if not any("oclgrind" in p.name.lower() for p in cl.get_platforms()):
            pytest.skip("Oclgrind is not installed (pip: the test extra)")
        device = clrender.get_device("oclgrind")
    rng = np.random.default_rng(70 + width)
    n = 300 if device_name == "default" else 40
    tn, hits = push_cases(width, n, rng)
    arrays = [tn.ravel(), hits.ravel(), np.zeros(n, np.int32), np.zeros(n, np.int32)]
    arrays += [np.zeros(n * width, np.int32), np.zeros(n * width, np.float32)]
    nearest, top, codes, ts = run_kernel(
        PUSH_SRC, ["bvh.cl"], "push_k", arrays, n, defines={"BVH_WIDTH": width}, device=device
    )[2:]
    codes, ts = codes.reshape(n, width), ts.reshape(n, width)
    for i in range(n):
        lanes = np.flatnonzero(hits[i])
        key = (tn[i].view(np.int32) & ~(width - 1)) | np.arange(width)
        order = lanes[np.argsort(key[lanes])]  # nearest first
        assert nearest[i] == order[0]
        assert top[i] == len(lanes)  # 1 below + nhit - 1
        assert codes[i, 0] == -5 and ts[i, 0] == np.float32(0.25)
        np.testing.assert_array_equal(codes[i, 1 : top[i]], 1000 * i + order[:0:-1])
        np.testing.assert_array_equal(ts[i, 1 : top[i]].view(np.int32), key[order[:0:-1]] & ~(width - 1))
