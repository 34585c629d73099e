"""kernels/media.cl: the nested media a Whitted / distributed ray carries (media_cross,
interface_iors), against a numpy model of the documented rules, and the media around a point
(media_around, the camera's start) in nested spheres and meshes."""

from __future__ import annotations

import numpy as np
import pytest

from clrender.device_scene import upload
from clrender.program import build
from clrender.scene import load_dict
from clrender.testing import float4, launch

MEDIA_DEPTH = 4
STEPS = 12

SRC = r"""
// Each work-item crosses the surfaces of ops[i * STEPS ..] in order: (material, entering), a
// material of -1 ends the list. Per step: (near, far, n after, dropped) and the media after.
__kernel void cross_k(SCENE_PARAMS, __global const int2* ops, __global float4* iors, __global int4* mats,
                      __global const int4* start, int relative) {
    int i = get_global_id(0);
    SCENE_INIT(s);
    Media md = media_from_record(start[i]);
    for (int k = 0; k < STEPS; ++k) {
        int2 op = ops[i * STEPS + k];
        if (op.x < 0) break;
        int dropped;
        float2 n;
        if (relative) {
            SurfaceHit sh;
            sh.material = op.x;
            sh.front = op.y != 0;
            n = interface_iors(&s, &sh, &md, &dropped);
        } else {
            n = media_cross(&s, &md, op.x, op.y != 0, &dropped);
        }
        iors[i * STEPS + k] = (float4)(n, (float)md.n, (float)dropped);
        mats[i * STEPS + k] = media_record(&md);
    }
}

__kernel void around_k(SCENE_PARAMS, __global const float4* points, __global int4* out) {
    int i = get_global_id(0);
    SCENE_INIT(s);
    int rays = 0;
    Media md = media_around(&s, points[i].xyz, 0.0f, &rays);
    out[i] = media_record(&md);
}
""".replace("STEPS", str(STEPS))

IORS = {"air_like": 1.0, "water": 1.33, "glass": 1.5, "flint": 1.7, "diamond": 2.42, "oil": 1.47}


def material_scene(extra_shapes=(), materials=None):
    mats = materials or {name: {"kt": 1.0, "ior": ior} for name, ior in IORS.items()}
    shapes = list(extra_shapes) or [{"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "material": "glass"}]
    return load_dict({"camera": {"eye": [0, 0, 5], "look_at": [0, 0, 0]}, "materials": mats, "shapes": shapes})


def program(device, ds):
    return build(device, ["media.cl"], ds.defines, extra_source=SRC)


def run(device, ds, kernel, arrays, n, scalars=()):
    return launch(device, program(device, ds).kernel(kernel), arrays, n, leading=ds.args, scalars=tuple(scalars))


def model_cross(stack: list[int], m: int, entering: bool, ior) -> tuple[float, float, int]:
    """The rules of media_cross, in Python: returns (near, far, dropped), updates stack."""
    top = ior[stack[-1]] if stack else 1.0
    if entering:
        dropped = len(stack) >= MEDIA_DEPTH
        if not dropped:
            stack.append(m)
        return top, ior[m], int(dropped)
    if m not in stack:
        return ior[m], top, 0  # leaving a medium it was never seen to enter
    k = len(stack) - 1 - stack[::-1].index(m)  # the innermost entry
    del stack[k]
    return top, ior[stack[-1]] if stack else 1.0, 0


def case(stack: list[int], m: int, entering: bool, dropped: int) -> str:
    """Which rule of media_cross a step exercises."""
    if entering:
        return "enter-full" if dropped else "enter"
    if m not in stack:
        return "leave-unknown"
    return "leave-top" if stack[-1] == m else "leave-buried"


def cross(device, ds, sequences, starts=None, relative=False):
    n = len(sequences)
    ops = np.full((n, STEPS, 2), -1, np.int32)
    for i, seq in enumerate(sequences):
        ops[i, : len(seq)] = seq
    start = np.full((n, 4), -1, np.int32)
    for i, st in enumerate(starts or [[]] * n):
        start[i, : len(st)] = st
    iors = np.zeros((n * STEPS, 4), np.float32)
    mats = np.zeros((n * STEPS, 4), np.int32)
    iors, mats = run(device, ds, "cross_k", [ops.reshape(-1, 2), iors, mats, start], n, [np.int32(relative)])[1:3]
    return iors.reshape(n, STEPS, 4), mats.reshape(n, STEPS, 4)


def test_media_cross_follows_the_stack_rules(device):
    """Random walks in and out of six media (well nested, leaving unknown or buried media,
    overflowing the four slots): every step's indices, stack and dropped flag as the model says."""
    scene = material_scene()
    ds = upload(device, scene)
    ior = np.float32([m.ior for m in scene.materials])
    rng = np.random.default_rng(5)
    seqs, starts = [], []
    for _ in range(400):
        stack = [int(m) for m in rng.integers(0, len(ior), rng.integers(0, 3))]
        starts.append(list(stack))
        seq = []
        for _ in range(STEPS):
            if stack and rng.uniform() < 0.5:  # leave: mostly the innermost, sometimes another
                m = stack[-1] if rng.uniform() < 0.7 else int(rng.integers(0, len(ior)))
                seq.append((m, 0))
                if m in stack:
                    stack.remove(m)  # (only to steer the walk; the model below is the reference)
            else:
                m = int(rng.integers(0, len(ior)))
                seq.append((m, 1))
                stack.append(m)
        seqs.append(seq)
    got_iors, got_mats = cross(device, ds, seqs, starts)
    kinds = set()
    for i, (seq, start) in enumerate(zip(seqs, starts, strict=True)):
        stack = [int(m) for m in start]
        for k, (m, entering) in enumerate(seq):
            was = list(stack)
            near, far, dropped = model_cross(stack, m, bool(entering), ior)
            kinds.add(case(was, m, entering, dropped))
            assert got_iors[i, k, 0] == np.float32(near) and got_iors[i, k, 1] == np.float32(far), (seq, k)
            assert got_iors[i, k, 2] == len(stack) and got_iors[i, k, 3] == dropped
            assert list(got_mats[i, k, : len(stack)]) == stack and (got_mats[i, k, len(stack) :] == -1).all()
    assert kinds == {"enter", "enter-full", "leave-unknown", "leave-top", "leave-buried"}


def test_media_cross_glass_in_water_by_hand(device):
    """Air -> water -> glass -> water -> air: the indices of each side, eta = near / far."""
    scene = material_scene()
    ds = upload(device, scene)
    w, g = (next(i for i, m in enumerate(scene.materials) if m.name == name) for name in ("water", "glass"))
    iors, mats = cross(device, ds, [[(w, 1), (g, 1), (g, 0), (w, 0)]])
    np.testing.assert_array_equal(iors[0, :4, :2], np.float32([[1, 1.33], [1.33, 1.5], [1.5, 1.33], [1.33, 1]]))
    np.testing.assert_array_equal(iors[0, :4, 2], [1, 2, 1, 0])
    # a fifth medium is not recorded (dropped), yet the ray leaves it into the fourth
    f = next(i for i, m in enumerate(scene.materials) if m.name == "flint")
    iors, mats = cross(device, ds, [[(f, 1), (f, 0), (g, 0)]], starts=[[w, g, w, g]])
    assert list(iors[0, :3, 3]) == [1, 0, 0]
    np.testing.assert_array_equal(iors[0, :3, :2], np.float32([[1.5, 1.7], [1.7, 1.5], [1.5, 1.33]]))
    assert list(mats[0, 2]) == [w, g, w, -1]


def test_interface_iors_of_mitsuba_dielectrics_ignore_the_stack(device):
    """A `dielectric` (int_ior / ext_ior) refracts by its own ratio whatever media the ray is in,
    but its inside still counts as a medium of index int_ior for what lies within."""
    mats = {
        "lone": {"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.33},  # glass in implied water
        "water": {"kt": 1.0, "ior": 1.33},
        "inner": {"kt": 1.0, "ior": 1.6},
    }
    scene = material_scene(materials=mats, extra_shapes=[{"type": "sphere", "material": "lone"}])
    ds = upload(device, scene)
    lone, water, inner = (next(i for i, m in enumerate(scene.materials) if m.name == n) for n in mats)
    iors, got = cross(device, ds, [[(lone, 1), (inner, 1), (inner, 0), (lone, 0)]], relative=True)
    ratio = np.float32(1.5 / 1.33)  # stored as the material's ior
    np.testing.assert_array_equal(iors[0, :4, :2], np.float32([[1, ratio], [1.5, 1.6], [1.6, 1.5], [ratio, 1]]))
    assert list(got[0, 1]) == [lone, inner, -1, -1]
    iors, _ = cross(device, ds, [[(lone, 1)]], starts=[[water]], relative=True)
    np.testing.assert_array_equal(iors[0, 0, :2], np.float32([1, ratio]))


def nested_spheres(radii, mats, centre=(0.0, 0.0, 0.0)):
    return [
        {"type": "sphere", "center": list(centre), "radius": r, "material": m} for r, m in zip(radii, mats, strict=True)
    ]


def around(device, ds, points):
    out = np.zeros((len(points), 4), np.int32)
    return run(device, ds, "around_k", [float4(np.asarray(points, np.float32)), out], len(points))[1]


@pytest.mark.parametrize("mesh", [False, True], ids=["spheres", "meshes"])
def test_media_around_nested_objects(device, icosphere, mesh):
    """Points in each shell of water > glass > flint (with an opaque ball and a separate glass
    ball on the way out, which the probe passes through): the enclosing media, outermost first."""
    radii, names = [3.0, 2.0, 1.0], ["water", "glass", "flint"]
    if mesh:
        v, f = icosphere(2)
        shapes = [
            {"type": "mesh", "vertices": (v * r).tolist(), "triangles": f.tolist(), "material": m}
            for r, m in zip(radii, names, strict=True)
        ]
    else:
        shapes = nested_spheres(radii, names)
    materials = {n: {"kt": 1.0, "ior": IORS[n]} for n in names} | {"opaque": {"kd": 0.5}}
    shapes += [
        {"type": "sphere", "center": [0.9, 1.6, 2.1], "radius": 0.2, "material": "opaque"},
        {"type": "sphere", "center": [1.3, 2.4, 3.1], "radius": 0.3, "material": "glass"},
        {"type": "box", "min": [-0.2, -0.2, -0.2], "max": [0.2, 0.2, 0.2], "material": "opaque"},
    ]
    scene = material_scene(shapes, materials)
    ds = upload(device, scene)
    idx = {m.name: i for i, m in enumerate(scene.materials)}
    points = [[0.3, 0.1, 0.4], [0.1, 1.4, 0.2], [-2.4, 0.3, 0.1], [5.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    expected = [["water", "glass", "flint"], ["water", "glass"], ["water"], [], ["water", "glass", "flint"]]
    got = around(device, ds, points)
    for g, e in zip(got, expected, strict=True):
        assert list(g) == [idx[n] for n in e] + [-1] * (4 - len(e))


def test_media_around_keeps_the_innermost_four(device):
    """Six nested media around the point: the innermost four are kept, outermost of them first."""
    names = ["air_like", "water", "glass", "flint", "diamond", "oil"]
    scene = material_scene(nested_spheres([6, 5, 4, 3, 2, 1], names))
    ds = upload(device, scene)
    idx = {m.name: i for i, m in enumerate(scene.materials)}
    got = around(device, ds, [[0.1, 0.2, 0.3]])
    assert list(got[0]) == [idx[n] for n in names[2:]]
