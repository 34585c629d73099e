"""Scene validation: every bad value is one line naming the file, the field path and the value.

Each case mutates a small valid scene (``BASE``) and checks the exact message that
``clrender.load_dict(..., source="x.toml")`` raises. Nothing here touches an OpenCL device.
"""

from __future__ import annotations

import copy
import math
import re
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

import clrender
from clrender import SceneError
from clrender.scene import METHODS

REPO = Path(__file__).resolve().parents[1]
SCENES = sorted((REPO / "scenes").glob("*.toml"))
CUBE_OBJ = REPO / "tests" / "data" / "cube.obj"

# shapes[3] is the sphere and shapes[4] the inline mesh, so messages read like the spec's
# example "x.toml: shapes[3].radius: must be > 0, got -1".
BASE: dict[str, Any] = {
    "camera": {"eye": [0, 0, 5], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov": 40, "width": 16, "height": 16},
    "materials": {
        "white": {"kd": 0.5, "ks": 0.1, "exponent": 10, "kr": 0, "kt": 0, "ior": 1.5, "emission": 0},
        "mirror": {"kr": 0.9},
    },
    "shapes": [
        {"type": "plane", "point": [0, -1, 0], "normal": [0, 1, 0], "material": "white"},
        {"type": "quad", "corner": [-1, -1, -2], "edge_u": [2, 0, 0], "edge_v": [0, 2, 0], "material": "mirror"},
        {
            "type": "box",
            "min": [-0.5, -0.5, -0.5],
            "max": [0.5, 0.5, 0.5],
            "material": {"kd": [0.2, 0.3, 0.4]},
            "transform": [{"rotate": {"axis": [0, 1, 0], "angle": 30}}, {"translate": [1, 0, 0]}],
        },
        {"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "white", "transform": {"scale": 2}},
        {
            "type": "mesh",
            "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]],
            "triangles": [[0, 1, 2], [1, 3, 2]],
            "normals": [[0, 0, 1]] * 4,
            "uvs": [[0, 0], [1, 0], [0, 1], [1, 1]],
            "material": "white",
        },
    ],
    "lights": [
        {"type": "point", "position": [0, 5, 5], "intensity": 10},
        {"type": "directional", "direction": [0, -1, 0], "irradiance": 0.5},
    ],
    "render": {"method": "whitted", "spp": 1, "max_depth": 4, "seed": 0, "background": [0, 0, 0], "ambient": 0.1},
}


def base() -> dict[str, Any]:
    return copy.deepcopy(BASE)


_STEP = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def _steps(path: str) -> list[str | int]:
    return [int(i) if i else key for key, i in _STEP.findall(path)]


def _parent(d: dict[str, Any], path: str) -> tuple[Any, str | int]:
    *head, last = _steps(path)
    node: Any = d
    for step in head:
        node = node[step]
    return node, last


def set_(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    """A mutation: set ``path`` ("shapes[3].radius") to ``value``."""

    def mutate(d: dict[str, Any]) -> None:
        node, last = _parent(d, path)
        node[last] = copy.deepcopy(value)

    return mutate


def del_(path: str) -> Callable[[dict[str, Any]], None]:
    def mutate(d: dict[str, Any]) -> None:
        node, last = _parent(d, path)
        del node[last]

    return mutate


def add_shape(shape: dict[str, Any]) -> Callable[[dict[str, Any]], None]:
    """A mutation: append a shape (it becomes shapes[5])."""
    return lambda d: d["shapes"].append(copy.deepcopy(shape))


def both(*mutations: Callable[[dict[str, Any]], None]) -> Callable[[dict[str, Any]], None]:
    def mutate(d: dict[str, Any]) -> None:
        for m in mutations:
            m(d)

    return mutate


def load_error(mutate: Callable[[dict[str, Any]], None], **kwargs: Any) -> SceneError:
    d = base()
    mutate(d)
    with pytest.raises(SceneError) as info:
        clrender.load_dict(d, source="x.toml", **kwargs)
    err = info.value
    text = str(err)
    assert "\n" not in text and "\r" not in text, f"message is not one line: {text!r}"
    assert text.startswith("x.toml: "), text
    assert err.source == "x.toml"
    assert text == f"{err.source}: {err.field}: {err.message}"
    return err


def test_base_scene_is_valid() -> None:
    scene = clrender.load_dict(base(), source="x.toml")
    assert scene.warnings == []
    assert len(scene.spheres) == 1 and scene.spheres[0].radius == pytest.approx(2.0)
    assert len(scene.planes) == 1
    assert scene.triangle_count == 2 + 12 + 2  # quad, box, mesh
    assert len(scene.lights) == 2


NAN, INF = math.nan, math.inf
S, M = "shapes[3]", "shapes[4]"  # the sphere and the inline mesh

# (mutation, exact message). The bad value appears in every message.
CASES: dict[str, tuple[Callable[[dict[str, Any]], None], str]] = {
    # --- numbers: range, type, finiteness
    "radius-negative": (set_(f"{S}.radius", -1), "x.toml: shapes[3].radius: must be > 0, got -1"),
    "radius-zero": (set_(f"{S}.radius", 0), "x.toml: shapes[3].radius: must be > 0, got 0"),
    "radius-string": (set_(f"{S}.radius", "1"), "x.toml: shapes[3].radius: must be a number, got '1'"),
    "radius-bool": (set_(f"{S}.radius", True), "x.toml: shapes[3].radius: must be a number, got True"),
    "radius-list": (set_(f"{S}.radius", [1]), "x.toml: shapes[3].radius: must be a number, got [1]"),
    "radius-nan": (set_(f"{S}.radius", NAN), "x.toml: shapes[3].radius: must be finite, got nan"),
    "radius-inf": (set_(f"{S}.radius", INF), "x.toml: shapes[3].radius: must be finite, got inf"),
    "radius-too-small-for-float32": (
        set_(f"{S}.radius", 1e-20),
        "x.toml: shapes[3].radius: must be >= 1e-18 in world units (float32 on the device), got 2e-20",
    ),
    "radius-huge-int": (
        set_(f"{S}.radius", 10**400),
        "x.toml: shapes[3].radius: must be within +-1e+18 (the device computes in float32), got "
        + repr(10**400)[:57]
        + "...",
    ),
    "center-nan": (set_(f"{S}.center", [0, NAN, 0]), "x.toml: shapes[3].center[1]: must be finite, got nan"),
    "center-inf": (set_(f"{S}.center", [-INF, 0, 0]), "x.toml: shapes[3].center[0]: must be finite, got -inf"),
    "center-beyond-float32": (
        set_(f"{S}.center", [0, 0, 1e30]),
        "x.toml: shapes[3].center[2]: must be within +-1e+18 (the device computes in float32), got 1e+30",
    ),
    "center-string-element": (
        set_(f"{S}.center", [0, "0", 0]),
        "x.toml: shapes[3].center[1]: must be a number, got '0'",
    ),
    "center-bool-element": (
        set_(f"{S}.center", [0, 0, False]),
        "x.toml: shapes[3].center[2]: must be a number, got False",
    ),
    "center-wrong-length": (
        set_(f"{S}.center", [0, 0]),
        "x.toml: shapes[3].center: must be a list of 3 numbers, got [0, 0]",
    ),
    "center-too-long": (
        set_(f"{S}.center", [0, 0, 0, 1]),
        "x.toml: shapes[3].center: must be a list of 3 numbers, got [0, 0, 0, 1]",
    ),
    "center-string": (
        set_(f"{S}.center", "0 0 0"),
        "x.toml: shapes[3].center: must be a list of 3 numbers, got '0 0 0'",
    ),
    "sphere-out-of-range-after-transform": (
        both(set_(f"{S}.center", [1e18, 0, 0]), set_(f"{S}.transform", {"translate": [1e18, 0, 0]})),
        "x.toml: shapes[3]: sphere at [2e+18, 0.0, 0.0] with radius 1 reaches beyond +-1e+18"
        " (the device computes in float32)",
    ),
    "light-position-beyond-float32": (
        set_("lights[0].position", [0, 1e19, 0]),
        "x.toml: lights[0].position[1]: must be within +-1e+18 (the device computes in float32), got 1e+19",
    ),
    "intensity-negative": (
        set_("lights[0].intensity", -1),
        "x.toml: lights[0].intensity: channels must be >= 0, got [-1, -1, -1]",
    ),
    "irradiance-nan": (
        set_("lights[1].irradiance", [1, NAN, 1]),
        "x.toml: lights[1].irradiance[1]: must be finite, got nan",
    ),
    "kd-above-one": (
        set_("materials.white.kd", 2),
        "x.toml: materials.white.kd: channels must be <= 1.0, got [2, 2, 2]",
    ),
    "kd-negative-channel": (
        set_("materials.white.kd", [0.1, -1, 0]),
        "x.toml: materials.white.kd: channels must be >= 0, got [0.1, -1, 0]",
    ),
    "ior-zero": (set_("materials.white.ior", 0), "x.toml: materials.white.ior: must be > 0, got 0"),
    "exponent-negative": (
        set_("materials.white.exponent", -1),
        "x.toml: materials.white.exponent: must be >= 0, got -1",
    ),
    "inline-material-bad": (
        set_("shapes[2].material.kd", [0.2, 0.3, -0.4]),
        "x.toml: shapes[2].material.kd: channels must be >= 0, got [0.2, 0.3, -0.4]",
    ),
    "material-number": (
        set_(f"{S}.material", 5),
        "x.toml: shapes[3].material: must be a material name or an inline table, got 5",
    ),
    # --- structure
    "camera-missing": (del_("camera"), "x.toml: camera: is required"),
    "eye-missing": (del_("camera.eye"), "x.toml: camera.eye: is required"),
    "shape-type-missing": (del_(f"{S}.type"), "x.toml: shapes[3].type: is required"),
    "shapes-not-a-list": (set_("shapes", {"a": 1}), "x.toml: shapes: must be a list, got {'a': 1}"),
    "shape-not-a-table": (set_("shapes[1]", 5), "x.toml: shapes[1]: must be a table, got 5"),
    "camera-not-a-table": (set_("camera", [1, 2]), "x.toml: camera: must be a table, got [1, 2]"),
    "materials-entry-not-a-table": (set_("materials.gold", 1), "x.toml: materials.gold: must be a table, got 1"),
    "lights-not-a-list": (set_("lights", "sun"), "x.toml: lights: must be a list, got 'sun'"),
    # --- unknown keys, with did-you-mean
    "unknown-shape-key": (
        set_(f"{S}.radus", 2),
        "x.toml: shapes[3].radus: unknown key (did you mean 'radius'?)",
    ),
    "unknown-top-level-key": (set_("shape", []), "x.toml: shape: unknown key (did you mean 'shapes'?)"),
    "unknown-camera-key": (set_("camera.fovy", 30), "x.toml: camera.fovy: unknown key (did you mean 'fov'?)"),
    "unknown-render-key": (
        set_("render.max_dpeth", 4),
        "x.toml: render.max_dpeth: unknown key (did you mean 'max_depth'?)",
    ),
    "unknown-material-key": (
        set_("materials.mirror.kdd", 0.1),
        "x.toml: materials.mirror.kdd: unknown key (did you mean 'kd'?)",
    ),
    "unknown-light-key": (
        set_("lights[0].postion", [0, 1, 0]),
        "x.toml: lights[0].postion: unknown key (did you mean 'position'?)",
    ),
    "unknown-key-misspelt-transform": (
        both(del_(f"{S}.transform"), set_(f"{S}.transfrom", {"scale": 2})),
        "x.toml: shapes[3].transfrom: unknown key (did you mean 'transform'?)",
    ),
    "unknown-key-no-suggestion": (set_("camera.zzz", 1), "x.toml: camera.zzz: unknown key"),
    "unknown-key-quoted": (set_("camera.a b", 1), 'x.toml: camera."a b": unknown key'),
    "unknown-transform-step": (
        set_(f"{S}.transform", {"translat": [1, 0, 0]}),
        "x.toml: shapes[3].transform.translat: unknown transform step (did you mean 'translate'?):"
        " use one of translate, scale, rotate, matrix",
    ),
    "unknown-rotate-key": (
        set_("shapes[2].transform[0].rotate.angel", 3),
        "x.toml: shapes[2].transform[0].rotate.angel: unknown key (did you mean 'angle'?)",
    ),
    "unknown-material-reference": (
        set_(f"{S}.material", "whte"),
        "x.toml: shapes[3].material: unknown material 'whte' (did you mean 'white'?)",
    ),
    "unknown-material-reference-no-match": (
        set_(f"{S}.material", "gold"),
        "x.toml: shapes[3].material: unknown material 'gold'",
    ),
    "unknown-shape-type": (
        set_(f"{S}.type", "sphre"),
        "x.toml: shapes[3].type: must be one of sphere, plane, quad, rectangle, box, mesh, got 'sphre'"
        " (did you mean 'sphere'?)",
    ),
    "shape-type-not-string": (set_(f"{S}.type", 1), "x.toml: shapes[3].type: must be a string, got 1"),
    "unknown-light-type": (
        set_("lights[0].type", "pont"),
        "x.toml: lights[0].type: must be one of point, spot, directional, got 'pont' (did you mean 'point'?)",
    ),
    "unknown-method": (
        set_("render.method", "whited"),
        f"x.toml: render.method: must be one of {', '.join(METHODS)}, got 'whited' (did you mean 'whitted'?)",
    ),
    # --- geometry
    "quad-zero-area": (
        set_("shapes[1].edge_v", [4, 0, 0]),
        "x.toml: shapes[1].edge_v: edges [2.0, 0.0, 0.0] and [4.0, 0.0, 0.0] span zero area",
    ),
    "quad-zero-edge": (
        set_("shapes[1].edge_u", [0, 0, 0]),
        "x.toml: shapes[1].edge_v: edges [0.0, 0.0, 0.0] and [0.0, 2.0, 0.0] span zero area",
    ),
    "rectangle-zero-area": (
        add_shape({"type": "rectangle", "edge_u": [1, 1, 0], "edge_v": [-2, -2, 0]}),
        "x.toml: shapes[5].edge_v: edges [1.0, 1.0, 0.0] and [-2.0, -2.0, 0.0] span zero area",
    ),
    "box-flat": (
        set_("shapes[2].max", [0.5, -0.5, 0.5]),
        "x.toml: shapes[2].max: must exceed min on every axis, got min [-0.5, -0.5, -0.5] max [0.5, -0.5, 0.5]",
    ),
    "plane-zero-normal": (
        set_("shapes[0].normal", [0, 0, 0]),
        "x.toml: shapes[0].normal: must not be the zero vector, got [0, 0, 0]",
    ),
    "directional-zero-direction": (
        set_("lights[1].direction", [0, 0, 0]),
        "x.toml: lights[1].direction: must not be the zero vector, got [0, 0, 0]",
    ),
    # --- transforms
    "transform-zero-scale": (
        set_(f"{M}.transform", {"scale": [1, 0, 1]}),
        "x.toml: shapes[4].transform: transform is not invertible (zero scale or a singular matrix):"
        " scale factors [1, 1, 0]",
    ),
    "transform-zero-uniform-scale": (
        set_(f"{S}.transform", {"scale": 0}),
        "x.toml: shapes[3].transform: transform is not invertible (zero scale or a singular matrix):"
        " scale factors [0, 0, 0]",
    ),
    "transform-singular-matrix": (
        set_(f"{M}.transform", {"matrix": [[1, 1, 0, 0], [1, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}),
        "x.toml: shapes[4].transform: transform is not invertible (zero scale or a singular matrix):"
        " scale factors [2, 1, 0]",
    ),
    "transform-steps-cancel": (
        set_("shapes[2].transform", [{"scale": [2, 1, 1]}, {"scale": [0, 1, 1]}]),
        "x.toml: shapes[2].transform: transform is not invertible (zero scale or a singular matrix):"
        " scale factors [1, 1, 0]",
    ),
    "transform-not-affine": (
        set_(f"{M}.transform", {"matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]}),
        "x.toml: shapes[4].transform.matrix: last row must be [0, 0, 0, 1] (affine), got [0.0, 0.0, 1.0, 1.0]",
    ),
    "transform-matrix-3-rows": (
        set_(f"{M}.transform", {"matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]}),
        "x.toml: shapes[4].transform.matrix: must be 4 rows of 4 numbers (row-major),"
        " got [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]",
    ),
    "transform-matrix-nan": (
        set_(f"{M}.transform", {"matrix": [[1, 0, 0, NAN], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}),
        "x.toml: shapes[4].transform.matrix[0][3]: must be finite, got nan",
    ),
    "transform-two-steps-in-one": (
        set_(f"{S}.transform", {"scale": 2, "translate": [1, 0, 0]}),
        "x.toml: shapes[3].transform: each transform step takes exactly one of translate, scale, rotate, matrix,"
        " got translate and scale (write a list of steps to combine them)",
    ),
    "transform-empty-step": (
        set_(f"{S}.transform", [{"scale": 2}, {}]),
        "x.toml: shapes[3].transform[1]: needs one of translate, scale, rotate, matrix, got an empty table",
    ),
    "transform-not-a-table": (set_(f"{S}.transform", 2), "x.toml: shapes[3].transform: must be a table, got 2"),
    "transform-rotate-zero-axis": (
        set_("shapes[2].transform[0].rotate.axis", [0, 0, 0]),
        "x.toml: shapes[2].transform[0].rotate.axis: must not be the zero vector, got [0, 0, 0]",
    ),
    "disk-radius-negative": (set_("shapes[0].radius", -1), "x.toml: shapes[0].radius: must be > 0, got -1"),
    "disk-radius-inf": (set_("shapes[0].radius", INF), "x.toml: shapes[0].radius: must be finite, got inf"),
    "disk-non-uniform-scale": (
        lambda d: (set_("shapes[0].radius", 2)(d), set_("shapes[0].transform", {"scale": [1, 1, 3]})(d)),
        "x.toml: shapes[0].transform: a disk (a plane with a radius) allows only uniform scaling, got [3, 1, 1]",
    ),
    "sphere-non-uniform-scale": (
        set_(f"{S}.transform", {"scale": [1, 2, 1]}),
        "x.toml: shapes[3].transform: a sphere allows only uniform scaling, got scale factors [2, 1, 1]"
        " (use a mesh for ellipsoids)",
    ),
    "sphere-non-uniform-scale-in-list": (
        set_(f"{S}.transform", [{"rotate": {"axis": [1, 1, 0], "angle": 45}}, {"scale": [3, 3, 1]}]),
        "x.toml: shapes[3].transform: a sphere allows only uniform scaling, got scale factors [3, 3, 1]"
        " (use a mesh for ellipsoids)",
    ),
    # --- camera
    "eye-equals-look-at": (
        set_("camera.look_at", [0, 0, 5]),
        "x.toml: camera.look_at: must differ from eye, both are [0.0, 0.0, 5.0]",
    ),
    "up-parallel-to-view": (
        set_("camera.up", [0, 0, 2]),
        "x.toml: camera.up: must not be parallel to the viewing direction [0.0, 0.0, -5.0], got [0.0, 0.0, 2.0]",
    ),
    "up-antiparallel-to-view": (
        both(set_("camera.eye", [0, 3, 0]), set_("camera.up", [0, 1, 0])),
        "x.toml: camera.up: must not be parallel to the viewing direction [0.0, -3.0, 0.0], got [0.0, 1.0, 0.0]",
    ),
    "up-zero": (set_("camera.up", [0, 0, 0]), "x.toml: camera.up: must not be the zero vector, got [0, 0, 0]"),
    "up-wrong-length": (set_("camera.up", [0, 1]), "x.toml: camera.up: must be a list of 3 numbers, got [0, 1]"),
    "eye-string": (set_("camera.eye", "0 0 5"), "x.toml: camera.eye: must be a list of 3 numbers, got '0 0 5'"),
    "fov-zero": (set_("camera.fov", 0), "x.toml: camera.fov: must be > 0, got 0"),
    "fov-negative": (set_("camera.fov", -10), "x.toml: camera.fov: must be > 0, got -10"),
    "fov-180": (set_("camera.fov", 180), "x.toml: camera.fov: must be <= 179, got 180"),
    "fov-string": (set_("camera.fov", "40"), "x.toml: camera.fov: must be a number, got '40'"),
    "width-zero": (set_("camera.width", 0), "x.toml: camera.width: must be >= 1, got 0"),
    "width-float": (set_("camera.width", 16.5), "x.toml: camera.width: must be an integer, got 16.5"),
    "width-bool": (set_("camera.width", True), "x.toml: camera.width: must be an integer, got True"),
    "width-huge": (set_("camera.width", 100000), "x.toml: camera.width: must be <= 16384, got 100000"),
    "height-negative": (set_("camera.height", -1), "x.toml: camera.height: must be >= 1, got -1"),
    # --- render settings
    "spp-zero": (set_("render.spp", 0), "x.toml: render.spp: must be >= 1, got 0"),
    "spp-string": (set_("render.spp", "4"), "x.toml: render.spp: must be an integer, got '4'"),
    "spp-float": (set_("render.spp", 4.0), "x.toml: render.spp: must be an integer, got 4.0"),
    "max-depth-too-large": (set_("render.max_depth", 65), "x.toml: render.max_depth: must be <= 64, got 65"),
    "max-depth-negative": (set_("render.max_depth", -1), "x.toml: render.max_depth: must be >= 0, got -1"),
    "seed-negative": (set_("render.seed", -1), "x.toml: render.seed: must be >= 0, got -1"),
    "seed-too-large": (set_("render.seed", 2**32), "x.toml: render.seed: must be <= 4294967295, got 4294967296"),
    "ambient-negative": (
        set_("render.ambient", [0, -0.1, 0]),
        "x.toml: render.ambient: channels must be >= 0, got [0, -0.1, 0]",
    ),
    # --- inline meshes
    "mesh-nan-vertex": (
        set_(f"{M}.vertices[2]", [0, NAN, 0]),
        "x.toml: shapes[4].vertices[2][1]: must be finite, got nan",
    ),
    "mesh-inf-vertex": (
        set_(f"{M}.vertices[3]", [1, 1, INF]),
        "x.toml: shapes[4].vertices[3][2]: must be finite, got inf",
    ),
    "mesh-vertex-beyond-float32": (
        set_(f"{M}.vertices[1]", [1e300, 0, 0]),
        "x.toml: shapes[4].vertices[1][0]: must be within +-1e+18 (the device computes in float32), got 1e+300",
    ),
    "mesh-vertex-string": (
        set_(f"{M}.vertices[1]", [1, "0", 0]),
        "x.toml: shapes[4].vertices[1][1]: must be a number, got '0'",
    ),
    "mesh-vertex-bool": (
        set_(f"{M}.vertices[1]", [1, 0, True]),
        "x.toml: shapes[4].vertices[1][2]: must be a number, got True",
    ),
    "mesh-vertex-short-row": (
        set_(f"{M}.vertices[1]", [1, 0]),
        "x.toml: shapes[4].vertices[1]: must be a list of 3 numbers, got [1, 0]",
    ),
    "mesh-vertices-flat": (
        set_(f"{M}.vertices", [0, 0, 0]),
        "x.toml: shapes[4].vertices[0]: must be a list of 3 numbers, got 0",
    ),
    "mesh-vertices-empty": (
        set_(f"{M}.vertices", []),
        "x.toml: shapes[4].vertices: must hold at least one row of 3 numbers, got []",
    ),
    "mesh-triangles-empty": (
        set_(f"{M}.triangles", []),
        "x.toml: shapes[4].triangles: must hold at least one row of 3 integers, got []",
    ),
    "mesh-index-out-of-range": (
        set_(f"{M}.triangles[1]", [1, 4, 2]),
        "x.toml: shapes[4].triangles[1][1]: index 4 out of range (mesh has 4 vertices: 0..3)",
    ),
    "mesh-index-negative": (
        set_(f"{M}.triangles[0]", [-1, 1, 2]),
        "x.toml: shapes[4].triangles[0][0]: index -1 out of range (mesh has 4 vertices: 0..3)",
    ),
    "mesh-index-beyond-int64": (
        set_(f"{M}.triangles[0]", [0, 1, 2**70]),
        f"x.toml: shapes[4].triangles[0][2]: index {2**70} out of range (mesh has 4 vertices: 0..3)",
    ),
    "mesh-index-not-integer": (
        set_(f"{M}.triangles[1]", [1, 3, 1.5]),
        "x.toml: shapes[4].triangles[1][2]: must be an integer index, got 1.5",
    ),
    "mesh-index-integral-float": (
        set_(f"{M}.triangles[1]", [1, 3.0, 2]),
        "x.toml: shapes[4].triangles[1][1]: must be an integer index, got 3.0",
    ),
    "mesh-index-bool": (
        set_(f"{M}.triangles[0]", [0, True, 2]),
        "x.toml: shapes[4].triangles[0][1]: must be an integer index, got True",
    ),
    "mesh-index-string": (
        set_(f"{M}.triangles[0]", [0, "1", 2]),
        "x.toml: shapes[4].triangles[0][1]: must be an integer index, got '1'",
    ),
    "mesh-quad-row": (
        set_(f"{M}.triangles[0]", [0, 1, 3, 2]),
        "x.toml: shapes[4].triangles[0]: must be a list of 3 integers, got [0, 1, 3, 2]",
    ),
    "mesh-normals-count": (
        set_(f"{M}.normals", [[0, 0, 1]] * 3),
        "x.toml: shapes[4].normals: needs one normal per vertex (4), got 3",
    ),
    "mesh-normal-nan": (
        set_(f"{M}.normals[1]", [0, 0, NAN]),
        "x.toml: shapes[4].normals[1][2]: must be finite, got nan",
    ),
    "mesh-uvs-count": (
        set_(f"{M}.uvs", [[0, 0]] * 5),
        "x.toml: shapes[4].uvs: needs one uv per vertex (4), got 5",
    ),
    "mesh-uv-wrong-width": (
        set_(f"{M}.uvs[0]", [0, 0, 0]),
        "x.toml: shapes[4].uvs[0]: must be a list of 2 numbers, got [0, 0, 0]",
    ),
    "mesh-all-degenerate": (
        set_(f"{M}.vertices", [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]]),
        "x.toml: shapes[4]: all 2 triangle(s) of this shape have zero area: nothing to render",
    ),
    "mesh-all-degenerate-repeated-index": (
        set_(f"{M}.triangles", [[0, 0, 1]]),
        "x.toml: shapes[4]: all 1 triangle(s) of this shape have zero area: nothing to render",
    ),
    "mesh-no-geometry": (
        add_shape({"type": "mesh"}),
        "x.toml: shapes[5].vertices: is required (or give filename = an OBJ file)",
    ),
    "mesh-misspelt-filename": (
        add_shape({"type": "mesh", "filenam": "bunny.obj"}),
        "x.toml: shapes[5].filenam: unknown key (did you mean 'filename'?)",
    ),
    "mesh-filename-and-vertices": (
        set_(f"{M}.filename", "cube.obj"),
        "x.toml: shapes[4].vertices: cannot be combined with filename (the OBJ file gives the geometry)",
    ),
    "mesh-filename-not-string": (
        add_shape({"type": "mesh", "filename": 3}),
        "x.toml: shapes[5].filename: must be a string, got 3",
    ),
}


@pytest.mark.parametrize("name", list(CASES))
def test_bad_value_is_one_line_naming_file_field_and_value(name: str) -> None:
    mutate, expected = CASES[name]
    err = load_error(mutate)
    assert str(err) == expected


DID_YOU_MEAN = [name for name, (_, text) in CASES.items() if "did you mean" in text]


def test_did_you_mean_cases_cover_each_kind() -> None:
    kinds = {"unknown-shape-key", "unknown-material-reference", "unknown-shape-type", "unknown-transform-step"}
    assert kinds <= set(DID_YOU_MEAN)


# ---------------------------------------------------------------------------------- OBJ files


def _obj_shape(filename: str) -> dict[str, Any]:
    return {"type": "mesh", "filename": filename, "material": "white"}


def test_obj_missing_is_resolved_against_the_scene_folder(tmp_path: Path) -> None:
    err = load_error(set_(M, _obj_shape("meshes/bunny.obj")), base_dir=tmp_path)
    assert err.field == "shapes[4].filename"
    assert str(err) == f"x.toml: shapes[4].filename: {tmp_path / 'meshes' / 'bunny.obj'}: OBJ file not found"


def test_obj_is_a_directory(tmp_path: Path) -> None:
    (tmp_path / "mesh.obj").mkdir()
    err = load_error(set_(M, _obj_shape("mesh.obj")), base_dir=tmp_path)
    assert str(err) == f"x.toml: shapes[4].filename: {tmp_path / 'mesh.obj'}: is a directory, not an OBJ file"


def test_obj_relative_to_scene_file_not_cwd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder = tmp_path / "scene"
    folder.mkdir()
    shutil.copy(CUBE_OBJ, folder / "cube.obj")
    (folder / "s.toml").write_text(
        '[camera]\neye = [0, 0, 5]\nlook_at = [0, 0, 0]\n\n[[shapes]]\ntype = "mesh"\nfilename = "cube.obj"\n'
        '[[lights]]\ntype = "point"\nposition = [0, 3, 3]\nintensity = 10\n'
    )
    monkeypatch.chdir(tmp_path)  # not the scene's folder
    scene = clrender.load("scene/s.toml")
    assert scene.triangle_count == 12
    assert scene.warnings == []


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("v 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n", ":2: "),
        ("v 0 0 0\nv 1 0 0\nv 0 inf 0\nf 1 2 3\n", ":3: "),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", ":4: "),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n", ":4: "),
        ("# nothing\n", "bad.obj: "),
    ],
    ids=["nan-vertex", "inf-vertex", "index-out-of-range", "malformed-face", "no-faces"],
)
def test_bad_obj_is_one_line_naming_scene_field_obj_and_line(tmp_path: Path, text: str, fragment: str) -> None:
    (tmp_path / "bad.obj").write_text(text)
    err = load_error(set_(M, _obj_shape("bad.obj")), base_dir=tmp_path)
    assert str(err).startswith(f"x.toml: shapes[4].filename: {tmp_path / 'bad.obj'}")
    assert fragment in str(err)


def test_obj_with_some_degenerate_triangles_warns(tmp_path: Path) -> None:
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\nf 2 2 3\n")
    d = base()
    set_(M, _obj_shape("m.obj"))(d)
    scene = clrender.load_dict(d, source="x.toml", base_dir=tmp_path)
    assert scene.warnings == ["x.toml: skipped 2 zero-area triangle(s) (shapes[4]: 2)"]
    assert scene.triangle_count == 2 + 12 + 1


def test_obj_all_degenerate_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "flat.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    err = load_error(set_(M, _obj_shape("flat.obj")), base_dir=tmp_path)
    assert str(err) == "x.toml: shapes[4]: all 1 triangle(s) of this shape have zero area: nothing to render"


# ------------------------------------------------------------------------ degenerate triangles


def test_some_degenerate_triangles_are_skipped_with_a_warning_count() -> None:
    d = base()
    d["shapes"][4]["vertices"].append([2, 0, 0])
    d["shapes"][4]["normals"].append([0, 0, 1])
    d["shapes"][4]["uvs"].append([1, 0])
    d["shapes"][4]["triangles"] += [[0, 1, 4], [3, 3, 2]]  # collinear, repeated index
    scene = clrender.load_dict(d, source="x.toml")
    assert scene.warnings == ["x.toml: skipped 2 zero-area triangle(s) (shapes[4]: 2)"]
    mesh = next(m for m in scene.meshes if m.field == "shapes[4]")
    assert len(mesh.positions) == 2
    assert mesh.normals is not None and len(mesh.normals) == 2
    assert mesh.uvs is not None and len(mesh.uvs) == 2


# --------------------------------------------------------------------------- robustness sweep


def _leaves(node: Any, path: str = "") -> Iterator[str]:
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _leaves(value, f"{path}.{key}" if path else key)
    elif isinstance(node, list):
        yield path
        for i, value in enumerate(node):
            yield from _leaves(value, f"{path}[{i}]")
    else:
        yield path


JUNK = ["x", True, None, [], {}, [1, 2], [1, 2, 3, 4], NAN, -INF, 10**400, -1e30, 0, -1, 1e-30, [[0]], {"a": 1}]


@pytest.mark.parametrize("path", list(_leaves(BASE)))
def test_any_junk_value_gives_a_scene_error_or_loads(path: str) -> None:
    """Whatever value lands anywhere, the result is a valid scene or one SceneError line."""
    for junk in JUNK:
        d = base()
        set_(path, junk)(d)
        try:
            clrender.load_dict(d, source="x.toml")
        except SceneError as err:
            text = str(err)
            assert "\n" not in text and text.startswith("x.toml: "), (path, junk, text)


# ------------------------------------------------------------------------------ scene files


def _load_file_error(path: Path) -> str:
    with pytest.raises(SceneError) as info:
        clrender.load(path)
    text = str(info.value)
    assert "\n" not in text
    return text


def test_invalid_toml_syntax(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[camera]\neye = [0, 0, 5\nlook_at = [0, 0, 0]\n")
    text = _load_file_error(path)
    assert text.startswith(f"{path}: invalid TOML: ")
    assert "line" in text


def test_duplicate_toml_key(tmp_path: Path) -> None:
    path = tmp_path / "dup.toml"
    path.write_text("[camera]\neye = [0, 0, 5]\neye = [0, 0, 4]\n")
    assert _load_file_error(path).startswith(f"{path}: invalid TOML: ")


def test_missing_scene_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.toml"
    assert _load_file_error(path) == f"{path}: no such scene file"


def test_scene_file_is_a_directory(tmp_path: Path) -> None:
    path = tmp_path / "dir.toml"
    path.mkdir()
    assert _load_file_error(path) == f"{path}: is a directory, not a scene file"


def test_scene_file_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes(b"# caf\xe9\n[camera]\neye = [0, 0, 5]\nlook_at = [0, 0, 0]\n")
    assert _load_file_error(path).startswith(f"{path}: not UTF-8 text")


def test_scene_file_errors_name_the_file_path(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text("[camera]\neye = [0, 0, 5]\nlook_at = [0, 0, 0]\n\n[[shapes]]\ntype = 'sphere'\nradius = -1\n")
    assert _load_file_error(path) == f"{path}: shapes[0].radius: must be > 0, got -1"


@pytest.mark.parametrize("path", SCENES, ids=[p.name for p in SCENES])
def test_example_scene_loads(path: Path) -> None:
    scene = clrender.load(path)
    assert scene.warnings == []
    assert scene.spheres or scene.planes or scene.meshes
    assert scene.lights or any(m.is_emitter for m in scene.materials)


def test_example_scenes_exist() -> None:
    assert len(SCENES) >= 4


def test_an_up_vector_too_small_to_normalise_is_one_line():
    # Hypothesis found it: a subnormal up passes the nonzero check, but its norm underflows to 0.
    d = {
        "camera": {"eye": [0, 0, 5], "look_at": [0, 0, 0], "up": [0, 1e-320, 0]},
        "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1}],
        "lights": [{"type": "point", "position": [0, 3, 3], "intensity": 5}],
    }
    with pytest.raises(SceneError, match=r"camera\.up: is too small or too large to give a direction"):
        clrender.load_dict(d)
