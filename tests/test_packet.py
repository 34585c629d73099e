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


@pytest.mark.parametrize("width", [8, 16])
def test_packets_answer_exactly_like_single_rays(width):
    rng = np.random.default_rng(width)
    scene = clrender.load_dict(_soup(rng, 400))
    device = clrender.get_device()
    dscene = upload(device, scene)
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
