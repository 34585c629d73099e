"""The scene model: ``load`` (TOML file) and ``load_dict`` read and validate a scene.

Every shape except spheres and infinite planes becomes triangles in world space here, so the
device sees only three primitive kinds. The schema is documented in ``docs/scene-format.md``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import transform as tf
from .errors import SceneError
from .validate import Fields, suggest

METHODS = ("raycast", "whitted")
MAX_DEPTH_LIMIT = 64


@dataclass
class Camera:
    eye: np.ndarray
    look_at: np.ndarray
    up: np.ndarray
    fov: float  # vertical field of view, degrees
    width: int
    height: int


@dataclass
class Material:
    name: str
    kd: np.ndarray
    ks: np.ndarray
    exponent: float
    kr: np.ndarray
    kt: np.ndarray
    ior: float
    emission: np.ndarray


@dataclass
class Sphere:
    center: np.ndarray
    radius: float
    material: int


@dataclass
class Plane:
    point: np.ndarray
    normal: np.ndarray  # unit
    material: int


@dataclass
class Mesh:
    """Triangles in world space: positions (F,3,3); per-corner normals (F,3,3) and uvs (F,3,2)."""

    positions: np.ndarray
    normals: np.ndarray | None
    uvs: np.ndarray | None
    material: int
    field: str  # where it came from, for messages


@dataclass
class Light:
    kind: str  # "point" or "directional"
    vector: np.ndarray  # position (point) or direction of travel (directional)
    power: np.ndarray  # intensity W/sr (point) or irradiance W/m^2 (directional)


@dataclass
class Settings:
    method: str = "whitted"
    spp: int = 1
    max_depth: int = 8
    seed: int = 0
    background: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ambient: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class Scene:
    source: str
    camera: Camera
    materials: list[Material]
    spheres: list[Sphere]
    planes: list[Plane]
    meshes: list[Mesh]
    lights: list[Light]
    settings: Settings
    warnings: list[str] = field(default_factory=list)

    @property
    def triangle_count(self) -> int:
        return sum(len(m.positions) for m in self.meshes)


DEFAULT_MATERIAL = {"kd": 0.5}


def _camera(f: Fields) -> Camera:
    eye = f.vector("eye")
    look_at = f.vector("look_at")
    up = f.vector("up", [0.0, 1.0, 0.0], nonzero=True)
    if np.allclose(eye, look_at):
        raise f.error("look_at", f"must differ from eye, both are {look_at.tolist()}")
    view = look_at - eye
    if np.linalg.norm(np.cross(view, up)) <= 1e-9 * np.linalg.norm(view) * np.linalg.norm(up):
        raise f.error("up", f"must not be parallel to the viewing direction, got {up.tolist()}")
    cam = Camera(
        eye=eye,
        look_at=look_at,
        up=up,
        fov=f.number("fov", 40.0, lo=0.0, hi=179.0, lo_open=True),
        width=f.integer("width", 512, lo=1, hi=16384),
        height=f.integer("height", 512, lo=1, hi=16384),
    )
    f.done()
    return cam


def _material(f: Fields, name: str) -> Material:
    m = Material(
        name=name,
        kd=f.color("kd", 0.0, hi=1.0),
        ks=f.color("ks", 0.0, hi=1.0),
        exponent=f.number("exponent", 32.0, lo=0.0, hi=1e6),
        kr=f.color("kr", 0.0, hi=1.0),
        kt=f.color("kt", 0.0, hi=1.0),
        ior=f.number("ior", 1.5, lo=0.0, hi=10.0, lo_open=True),
        emission=f.color("emission", 0.0),
    )
    f.done()
    return m


class _Materials:
    """Named materials plus the inline ones shapes declare, in one indexable list."""

    def __init__(self, root: Fields) -> None:
        self.items: list[Material] = []
        self.index: dict[str, int] = {}
        table = root.sub("materials", {})
        for name in table.data:
            self.index[name] = len(self.items)
            self.items.append(_material(table.sub(name), name))
            table.used.add(name)

    def resolve(self, shape: Fields) -> int:
        value = shape.raw("material", None)
        if value is None:
            if "<default>" not in self.index:
                self.index["<default>"] = len(self.items)
                self.items.append(_material(Fields(dict(DEFAULT_MATERIAL), "", ""), "<default>"))
            return self.index["<default>"]
        if isinstance(value, str):
            if value not in self.index:
                known = [k for k in self.index if not k.startswith("<")]
                raise shape.error("material", f"unknown material {value!r}{suggest(value, known)}")
            return self.index[value]
        self.items.append(_material(shape.sub("material"), shape.field("material")))
        return len(self.items) - 1


def _quad_triangles(
    corner: np.ndarray, eu: np.ndarray, ev: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    a, b, c, d = corner, corner + eu, corner + eu + ev, corner + ev
    pos = np.array([[a, b, c], [a, c, d]])
    uv = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], dtype=np.float64)
    return pos, uv


def _box_triangles(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ext = hi - lo
    ex, ey, ez = np.diag(ext)
    faces = [  # (corner, edge_u, edge_v) with edge_u x edge_v pointing outward
        (lo, ey, ex),
        (lo + ez, ex, ey),
        (lo, ez, ey),
        (lo + ex, ey, ez),
        (lo, ex, ez),
        (lo + ey, ez, ex),
    ]
    parts = [_quad_triangles(*face) for face in faces]
    return np.concatenate([p for p, _ in parts]), np.concatenate([u for _, u in parts])


def _mesh_arrays(
    f: Fields, base_dir: Path
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    if f.has("filename"):
        from .obj import load_obj

        name = f.string("filename")
        path = (base_dir / name) if not Path(name).is_absolute() else Path(name)
        obj = load_obj(path, source=f.source, field=f.field("filename"))
        pos = obj.positions[obj.face_pos]
        nrm = None
        if obj.normals is not None and obj.face_nrm is not None and (obj.face_nrm >= 0).all():
            nrm = obj.normals[obj.face_nrm]
        uv = None
        if obj.uvs is not None and obj.face_uv is not None and (obj.face_uv >= 0).all():
            uv = obj.uvs[obj.face_uv]
        return pos, nrm, uv
    vertices = _array(f, "vertices", 3, np.float64)
    tris = _array(f, "triangles", 3, np.int64)
    if len(tris) == 0:
        raise f.error("triangles", "must hold at least one triangle")
    bad = np.argwhere((tris < 0) | (tris >= len(vertices)))
    if len(bad):
        i, j = bad[0]
        raise SceneError(
            f.source,
            f"{f.field('triangles')}[{i}][{j}]",
            f"index {tris[i, j]} out of range (mesh has {len(vertices)} vertices)",
        )
    pos = vertices[tris]
    nrm = uv = None
    if f.has("normals"):
        normals = _array(f, "normals", 3, np.float64)
        if len(normals) != len(vertices):
            raise f.error(
                "normals", f"needs one normal per vertex ({len(vertices)}), got {len(normals)}"
            )
        nrm = normals[tris]
    if f.has("uvs"):
        uvs = _array(f, "uvs", 2, np.float64)
        if len(uvs) != len(vertices):
            raise f.error("uvs", f"needs one uv per vertex ({len(vertices)}), got {len(uvs)}")
        uv = uvs[tris]
    return pos, nrm, uv


def _array(f: Fields, key: str, width: int, dtype: type) -> np.ndarray:
    value = f.items(key)
    try:
        arr = np.array(value, dtype=np.float64)
    except (ValueError, TypeError):
        raise f.error(key, f"must be a list of [{', '.join(['n'] * width)}] rows") from None
    if arr.ndim != 2 or arr.shape[1] != width:
        raise f.error(key, f"must be a list of rows of {width} numbers, got shape {arr.shape}")
    bad = np.argwhere(~np.isfinite(arr))
    if len(bad):
        i, j = bad[0]
        raise SceneError(f.source, f"{f.field(key)}[{i}][{j}]", f"must be finite, got {arr[i, j]}")
    if dtype is np.int64:
        if not np.array_equal(arr, np.round(arr)):
            raise f.error(key, "indices must be integers")
        return arr.astype(np.int64)
    return arr


class _Builder:
    def __init__(self, source: str, base_dir: Path) -> None:
        self.source = source
        self.base_dir = base_dir
        self.spheres: list[Sphere] = []
        self.planes: list[Plane] = []
        self.meshes: list[Mesh] = []
        self.degenerate = 0

    def shape(self, f: Fields, materials: _Materials) -> None:
        kinds = ("sphere", "plane", "quad", "rectangle", "box", "mesh")
        kind = f.string("type", choices=kinds)
        material = materials.resolve(f)
        m = (
            tf.parse_transform(f.raw("transform"), f.source, f.field("transform"))
            if f.has("transform")
            else np.eye(4)
        )
        if kind == "sphere":
            center = f.vector("center", [0.0, 0.0, 0.0])
            radius = f.number("radius", 1.0, lo=0.0, lo_open=True)
            s = tf.uniform_scale(m)
            if s is None:
                raise f.error(
                    "transform", "a sphere allows only uniform scaling (use a mesh for ellipsoids)"
                )
            self.spheres.append(Sphere(tf.apply_points(m, center), radius * s, material))
        elif kind == "plane":
            point = f.vector("point", [0.0, 0.0, 0.0])
            normal = f.vector("normal", [0.0, 1.0, 0.0], nonzero=True)
            normal = tf.apply_normals(m, normal / np.linalg.norm(normal))
            self.planes.append(Plane(tf.apply_points(m, point), normal, material))
        elif kind in ("quad", "rectangle"):
            corner = f.vector("corner", [-1.0, -1.0, 0.0])
            eu = f.vector("edge_u", [2.0, 0.0, 0.0])
            ev = f.vector("edge_v", [0.0, 2.0, 0.0])
            if np.linalg.norm(np.cross(eu, ev)) <= 1e-12 * np.linalg.norm(eu) * np.linalg.norm(
                ev
            ) or not (np.any(eu) and np.any(ev)):
                raise f.error("edge_v", f"edges {eu.tolist()} and {ev.tolist()} span zero area")
            pos, uv = _quad_triangles(corner, eu, ev)
            self.add_mesh(f, m, pos, None, uv, material)
        elif kind == "box":
            lo = f.vector("min", [-1.0, -1.0, -1.0])
            hi = f.vector("max", [1.0, 1.0, 1.0])
            if (hi <= lo).any():
                raise f.error(
                    "max", f"must exceed min on every axis, got min {lo.tolist()} max {hi.tolist()}"
                )
            pos, uv = _box_triangles(lo, hi)
            self.add_mesh(f, m, pos, None, uv, material)
        else:
            pos, nrm, uv = _mesh_arrays(f, self.base_dir)
            self.add_mesh(f, m, pos, nrm, uv, material)
        f.done()

    def add_mesh(self, f: Fields, m: np.ndarray, pos, nrm, uv, material: int) -> None:
        pos = tf.apply_points(m, pos)
        if nrm is not None:
            nrm = tf.apply_normals(m, nrm)
            nrm = np.nan_to_num(
                nrm
            )  # zero-length file normals fall back to geometric in the kernel
        # Degenerate triangles can never be hit (the watertight test rejects them); dropping
        # them keeps them out of the BVH and is reported once per scene.
        area2 = np.linalg.norm(np.cross(pos[:, 1] - pos[:, 0], pos[:, 2] - pos[:, 0]), axis=1)
        keep = area2 > 0
        self.degenerate += int((~keep).sum())
        if not keep.any():
            raise SceneError(self.source, f.path, "every triangle of this shape has zero area")
        self.meshes.append(
            Mesh(
                pos[keep],
                None if nrm is None else nrm[keep],
                None if uv is None else uv[keep],
                material,
                f.path,
            )
        )


def _light(f: Fields) -> Light:
    kind = f.string("type", choices=("point", "directional"))
    if kind == "point":
        light = Light(kind, f.vector("position"), f.color("intensity", 1.0))
    else:
        d = f.vector("direction", nonzero=True)
        light = Light(kind, d / np.linalg.norm(d), f.color("irradiance", 1.0))
    f.done()
    return light


def _settings(f: Fields) -> Settings:
    s = Settings(
        method=f.string("method", "whitted", choices=METHODS),
        spp=f.integer("spp", 1, lo=1, hi=1 << 24),
        max_depth=f.integer("max_depth", 8, lo=0, hi=MAX_DEPTH_LIMIT),
        seed=f.integer("seed", 0, lo=0, hi=(1 << 32) - 1),
        background=f.color("background", 0.0),
        ambient=f.color("ambient", 0.0),
    )
    f.done()
    return s


def load_dict(data: dict[str, Any], *, source: str = "<dict>", base_dir: str | Path = ".") -> Scene:
    """Validate a scene dictionary (the same schema as the TOML files) into a Scene."""
    root = Fields(data, source, "")
    camera = _camera(root.sub("camera"))
    materials = _Materials(root)
    builder = _Builder(source, Path(base_dir))
    for i, shape in enumerate(root.items("shapes", [])):
        builder.shape(Fields(shape, source, f"shapes[{i}]"), materials)
    lights = [
        _light(Fields(item, source, f"lights[{i}]"))
        for i, item in enumerate(root.items("lights", []))
    ]
    settings = _settings(root.sub("render", {}))
    root.done()
    scene = Scene(
        source,
        camera,
        materials.items,
        builder.spheres,
        builder.planes,
        builder.meshes,
        lights,
        settings,
    )
    if builder.degenerate:
        scene.warnings.append(f"{source}: skipped {builder.degenerate} zero-area triangle(s)")
    _check_extent(scene)
    return scene


def _check_extent(scene: Scene) -> None:
    """float32 on the device: coordinates beyond ~1e30 would overflow squared distances."""
    limit = 1e18
    for i, s in enumerate(scene.spheres):
        if np.abs(s.center).max() + s.radius > limit:
            raise SceneError(
                scene.source, f"spheres[{i}]", f"extends beyond +-{limit:g}, too large for float32"
            )
    for mesh in scene.meshes:
        if np.abs(mesh.positions).max() > limit:
            raise SceneError(
                scene.source, mesh.field, f"coordinates beyond +-{limit:g}, too large for float32"
            )


def load(path: str | Path) -> Scene:
    """Read and validate a TOML scene file; paths inside it are relative to its folder."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise SceneError(str(path), "", "no such scene file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError(str(path), "", f"cannot read ({err.__class__.__name__}: {err})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(str(path), "", f"invalid TOML: {err}") from None
    return load_dict(data, source=str(path), base_dir=path.parent)


def horizontal_fov(camera: Camera) -> float:
    return math.degrees(
        2 * math.atan(math.tan(math.radians(camera.fov) / 2) * camera.width / camera.height)
    )
