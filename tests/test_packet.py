"""kernels/packet.cl: RAY_PACKET rays per work-item must answer every query exactly as one ray
per work-item does (same hit, same t and barycentrics bit for bit, same transmittance)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pyopencl as cl
import pytest

import clrender
from clrender import device_scene
from clrender.device_scene import upload
from clrender.program import build

LOCAL = 64


def _soup(rng: np.random.Generator, n: int) -> dict:
    centres = rng.uniform(-1, 1, (n, 1, 3))
    tris = centres + rng.normal(0, 0.15, (n, 3, 3))
    tris[: n // 10, 2] = tris[: n // 10, 0] + 1e-7 * rng.normal(size=(n // 10, 3))  # slivers
    verts = tris.reshape(-1, 3)
    return {
        "camera": {"eye": [0, 0, 4], "look_at": [0, 0, 0], "width": 8, "height": 8},
        "materials": {"glass": {"kd": [0, 0, 0], "kt": [0.5, 0.7, 0.9], "ior": 1.0}},
        "shapes": [
            {
                "type": "mesh",
                "vertices": verts.tolist(),
                "triangles": np.arange(3 * n).reshape(n, 3).tolist(),
                "material": "glass",
            }
        ],
    }


def _run(device, dscene, kernel: cl.Kernel, per_item: int, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    n = len(o)
    ctx, q, mf = device.context, device.queue, cl.mem_flags
    ob = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=o)
    db = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=d)
    out = cl.Buffer(ctx, mf.WRITE_ONLY, n * 16)
    kernel.set_args(*dscene.args, ob, db, np.int32(n), out)
    items = -(-n // per_item)
    cl.enqueue_nd_range_kernel(q, kernel, (-(-items // LOCAL) * LOCAL,), (LOCAL,))
    res = np.empty((n, 4), np.float32)
    cl.enqueue_copy(q, res, out)
    return res


@pytest.mark.parametrize("node_width", [4, 8])
@pytest.mark.parametrize("width", [8, 16])
def test_packets_answer_exactly_like_single_rays(width, node_width):
    rng = np.random.default_rng(width)
    scene = clrender.load_dict(_soup(rng, 400))
    device = clrender.get_device()
    dscene = upload(device, scene, bvh_node_width=node_width)
    prog = build(device, ["trace_rays.cl"], {**dscene.defines, "RAY_PACKET": width})
    n = 3000  # not a multiple of the packet width: the last packet is partial
    # coherent (a pinhole fan) then incoherent rays, and axis-parallel directions
    o = np.zeros((n, 4), np.float32)
    d = np.zeros((n, 4), np.float32)
    o[:, :3] = [0, 0, 3]
    grid = rng.uniform(-0.4, 0.4, (n, 2))
    d[: n // 2, :3] = np.c_[grid[: n // 2], -np.ones(n // 2)]
    o[n // 2 :, :3] = rng.uniform(-1.5, 1.5, (n - n // 2, 3))
    d[n // 2 :, :3] = rng.normal(size=(n - n // 2, 3))
    d[n // 2 : n // 2 + 30, :3] = [[0, 0, -1], [1, 0, 0], [0, 1, 0]] * 10
    d[:, 3] = rng.uniform(0.1, 4.0, n)  # segment lengths for the transmittance query
    single = _run(device, dscene, prog.kernel("trace_closest"), 1, o, d)
    packet = _run(device, dscene, prog.kernel("trace_closest_packet"), width, o, d)
    assert (single[:, 3].view(np.int32) >= 0).mean() > 0.3  # a test that hits things
    np.testing.assert_array_equal(packet.view(np.uint32), single.view(np.uint32))
    single = _run(device, dscene, prog.kernel("trace_transmittance"), 1, o, d)
    packet = _run(device, dscene, prog.kernel("trace_transmittance_packet"), width, o, d)
    assert 0.05 < (single[:, 0] < 1).mean() < 0.95
    np.testing.assert_array_equal(packet, single)


@pytest.mark.parametrize("width", [8, 16])
def test_packets_prefer_opaque_surfaces_under_glass_like_single_rays(width):
    """Glass quads lying on an opaque one (bvh.cl prefer_coincident_opaque): packets give way to
    the opaque surface exactly where single rays do, and the rays do meet the coincidence."""
    rng = np.random.default_rng(width + 100)
    d = _soup(rng, 100)
    d["materials"]["wall"] = {"kd": 0.5}
    d["shapes"] += [
        {"type": "quad", "corner": [-2, -2, -1.5], "edge_u": [4, 0, 0], "edge_v": [0, 4, 0], "material": "wall"},
        {
            "type": "quad",
            "corner": [-1, -1.2, -1.5],
            "edge_u": [2.1, 0.4, 0],
            "edge_v": [-0.3, 2, 0],
            "material": "glass",
        },
    ]
    scene = clrender.load_dict(d)
    device = clrender.get_device()
    dscene = upload(device, scene)
    prog = build(device, ["trace_rays.cl"], {**dscene.defines, "RAY_PACKET": width})
    n = 1000
    o = np.zeros((n, 4), np.float32)
    dirs = np.zeros((n, 4), np.float32)
    o[:, :3] = [0, 0, 3]
    dirs[:, :3] = np.c_[rng.uniform(-0.2, 0.2, (n, 2)), -np.ones(n)]
    single = _run(device, dscene, prog.kernel("trace_closest"), 1, o, dirs)
    packet = _run(device, dscene, prog.kernel("trace_closest_packet"), width, o, dirs)
    np.testing.assert_array_equal(packet.view(np.uint32), single.view(np.uint32))
    wall = np.flatnonzero(
        dscene.arrays.tri_mat == scene.materials.index(next(m for m in scene.materials if m.name == "wall"))
    )
    assert np.isin(single[:, 3].view(np.int32), wall).sum() > 300


@pytest.mark.parametrize("width", [8, 16])
def test_degenerate_triangles_stay_out_of_the_bvh(width):
    """Packets skip the degeneracy test, so flatten must leave out exactly the triangles that
    test rejects (repeated, collinear and point-like corners, at scales 2^-8 to 2^8), and the
    rays aimed at them hit nothing there, as single rays."""
    rng = np.random.default_rng(width + 200)
    d = _soup(rng, 200)
    verts = np.array(d["shapes"][0]["vertices"]).reshape(-1, 3, 3)
    n_bad = 60
    p0 = rng.integers(-256, 256, (n_bad, 3)) / 256.0
    e = rng.integers(-256, 256, (n_bad, 3)) / 256.0 * 2.0 ** rng.integers(-8, 9, (n_bad, 1))
    bad = np.stack([p0, p0 + e, p0 + 2 * e], 1)  # collinear, exact in float32
    bad[::3, 1] = bad[::3, 0]  # repeated vertex
    bad[1::3, 1:] = bad[1::3, :1]  # a point
    assert np.array_equal(bad.astype(np.float32).astype(np.float64), bad)  # exactly degenerate in float32
    tris = np.concatenate([verts, bad])
    scene = clrender.load_dict(d)  # the loader drops zero-area triangles: put them back
    mesh = dataclasses.replace(scene.meshes[0], positions=tris.astype(np.float32), normals=None, uvs=None)
    scene = dataclasses.replace(scene, meshes=[mesh])
    device = clrender.get_device()
    dscene = upload(device, scene)
    arrays = dscene.arrays
    degenerate = np.flatnonzero(device_scene.degenerate_triangles(arrays.tri_pos))
    assert set(range(len(verts), len(tris))) <= set(degenerate)  # all of ours, maybe some slivers
    assert not np.isin(arrays.prim_refs, degenerate).any()
    assert np.isin(np.arange(len(arrays.tri_pos)), np.r_[arrays.prim_refs, degenerate]).all()
    prog = build(device, ["trace_rays.cl"], {**dscene.defines, "RAY_PACKET": width})
    n = 2000
    aim = bad[rng.integers(0, n_bad, n), 0] + rng.uniform(0, 2, (n, 1)) * e[rng.integers(0, n_bad, n)]
    o = np.zeros((n, 4), np.float32)
    dirs = np.zeros((n, 4), np.float32)
    o[:, :3] = rng.uniform(-3, 3, (n, 3))
    dirs[:, :3] = aim - o[:, :3]
    single = _run(device, dscene, prog.kernel("trace_closest"), 1, o, dirs)
    packet = _run(device, dscene, prog.kernel("trace_closest_packet"), width, o, dirs)
    np.testing.assert_array_equal(packet.view(np.uint32), single.view(np.uint32))
    assert not np.isin(packet[:, 3].view(np.int32), degenerate).any()


@pytest.mark.parametrize("width", [8, 16])
def test_ties_go_to_the_lowest_triangle_whatever_the_packet(width):
    """Rays through shared edges of a triangulated grid and onto coincident copies of its
    triangles hit two triangles at the same distance: the lower index wins (bvh.cl
    nearer_triangle), for single rays and for packets of any make-up, so a packet path tracer's
    image does not depend on which rays share its packets."""
    rng = np.random.default_rng(width + 300)
    g = 8
    xs = np.arange(g + 1) / g - 0.5
    corners = np.stack(np.meshgrid(xs, xs, indexing="ij"), -1)  # (g+1, g+1, 2), exact in float32
    tris = []
    for i in range(g):
        for j in range(g):
            a, b, c, e = corners[i, j], corners[i + 1, j], corners[i + 1, j + 1], corners[i, j + 1]
            tris += [[a, b, c], [a, c, e]]
    tris = np.concatenate([np.array(tris), np.zeros((2 * g * g, 3, 1))], axis=2)
    n_grid = len(tris)
    tris = np.concatenate([tris, tris[::3]])  # coincident copies, with higher indices
    d = {
        "camera": {"eye": [0, 0, 4], "look_at": [0, 0, 0], "width": 8, "height": 8},
        "materials": {"m": {"kd": 0.5}},
        "shapes": [
            {
                "type": "mesh",
                "vertices": tris.reshape(-1, 3).tolist(),
                "triangles": np.arange(3 * len(tris)).reshape(-1, 3).tolist(),
                "material": "m",
            }
        ],
    }
    scene = clrender.load_dict(d)
    device = clrender.get_device()
    dscene = upload(device, scene)
    assert len(dscene.arrays.tri_pos) == len(tris)
    prog = build(device, ["trace_rays.cl"], {**dscene.defines, "RAY_PACKET": width})
    n = 4000
    # Aim at points on grid lines and diagonals (exact: multiples of 1/64) and anywhere.
    u = rng.integers(0, 64, n) / 64.0 - 0.5
    k = rng.integers(0, g + 1, n) / g - 0.5
    aim = np.stack([u, k, np.zeros(n)], 1)
    aim[n // 4 : n // 2] = aim[n // 4 : n // 2, [1, 0, 2]]
    aim[n // 2 : 3 * n // 4, 1] = aim[n // 2 : 3 * n // 4, 0]  # the diagonal of the cells
    aim[3 * n // 4 :, :2] = rng.uniform(-0.5, 0.5, (n - 3 * n // 4, 2))
    o = np.zeros((n, 4), np.float32)
    dirs = np.zeros((n, 4), np.float32)
    o[:, :3] = np.c_[rng.uniform(-2, 2, (n, 2)), rng.uniform(1, 3, n)]
    dirs[:, :3] = aim - o[:, :3]
    single = _run(device, dscene, prog.kernel("trace_closest"), 1, o, dirs)
    prim = single[:, 3].view(np.int32)
    assert (prim >= 0).mean() > 0.95  # rays through the outer border may miss
    assert not (prim >= n_grid).any()  # a copy never beats the original it coincides with
    for _ in range(3):
        perm = rng.permutation(n)  # other packet make-ups
        packet = _run(device, dscene, prog.kernel("trace_closest_packet"), width, o[perm], dirs[perm])
        np.testing.assert_array_equal(packet[np.argsort(perm)].view(np.uint32), single.view(np.uint32))
