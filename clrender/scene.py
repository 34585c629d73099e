"""The scene model: ``load`` (TOML file) and ``load_dict`` read and validate a scene.

Every shape except spheres and infinite planes becomes triangles in world space here, so the
device sees only three primitive kinds. The schema is documented in ``docs/scene-format.md``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import stat
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import mitsuba
from . import textures as tx
from . import transform as tf
from .conductors import CONDUCTORS
from .errors import SceneError
from .obj import load_obj
from .paths import input_roots, resolve_input
from .validate import MAX_DEPTH_LIMIT, MAX_MAGNITUDE, MAX_SPP_REQUEST, Fields, magnitude_message, show, suggest

METHODS = ("raycast", "whitted", "distributed", "path", "scanline", "hybrid", "photon", "sppm", "illumination-map")
PHOTON_FILTERS = ("box", "cone", "epanechnikov")  # kernels/photon_estimate.cl FILTER_*
PHOTON_K_MAX = 64  # k-nearest estimates keep at most this many photons (kernels/photon_estimate.cl)
SAMPLERS = ("independent", "stratified", "sobol")  # kernels/sampling.cl SAMPLER_*
MAX_IMAGE_SIZE = 16384
# Smallest sphere radius (world units): r**2 must stay a normal float32 (> ~1.2e-38) on the device.
MIN_RADIUS = 1e-18


@dataclass
class Camera:
    eye: np.ndarray
    look_at: np.ndarray
    up: np.ndarray
    fov: float  # vertical field of view, degrees
    width: int
    height: int
    aperture: float = 0.0  # thin-lens radius; 0 is a pinhole
    focus_distance: float = 1.0  # distance of the plane in focus
    end_eye: np.ndarray | None = None  # pose at shutter close, for camera motion blur
    end_look_at: np.ndarray | None = None
    # A crop (Mitsuba's hdrfilm crop): the image is the width x height window at pixel (x, y) of a
    # frame of frame_width x frame_height pixels, which fov describes; None: the whole frame.
    window: tuple[float, float, float, float] | None = None
    # Orthographic projection (Mitsuba's orthographic): the frame's (width, height) in world units,
    # rays parallel to the view; None: perspective, through the eye.
    ortho_size: tuple[float, float] | None = None

    @property
    def frame_width(self) -> float:
        return self.window[2] if self.window else self.width

    @property
    def frame_height(self) -> float:
        return self.window[3] if self.window else self.height

    def resized(self, width: int, height: int) -> Camera:
        """The same view at another image size (a crop window scales with it)."""
        window = self.window
        if window is not None:
            sx, sy = width / self.width, height / self.height
            window = (window[0] * sx, window[1] * sy, window[2] * sx, window[3] * sy)
        return dataclasses.replace(self, width=width, height=height, window=window)


@dataclass
class Motion:
    """Rigid motion over the shutter interval [0, 1): at time t a point p moves to
    pivot + R(axis, t * angle) (p - pivot) + t * translate."""

    translate: np.ndarray
    axis: np.ndarray  # unit
    angle: float  # radians over the whole interval
    pivot: np.ndarray

    def at(self, p: np.ndarray, t: float) -> np.ndarray:
        r = tf.rotate(self.axis, np.degrees(self.angle * t))[:3, :3]
        return (p - self.pivot) @ r.T + self.pivot + t * self.translate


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
    roughness: float = 0.0  # 0: sharp mirror / refraction; > 0: GGX alpha of glossy lobes
    fresnel: bool = False  # split kr / kt by the dielectric Fresnel term instead of fixed weights
    # Mitsuba's dielectrics: the index inside; ior then holds int_ior / ext_ior, the interface's own
    # ratio. None for whitted materials, whose ior is absolute (the ray tracers track the medium).
    int_ior: float | None = None
    two_sided: bool = True  # False: the back side reflects and emits nothing (Mitsuba's diffuse)
    plastic: bool = False  # Mitsuba's smooth plastic: kd under a Fresnel coat (kernels/bsdf.cl); kr is F0
    nonlinear: bool = False  # plastic: Mitsuba's `nonlinear` flag
    eta: np.ndarray | None = None  # conductor: complex relative index eta + i k (None: kr alone)
    k: np.ndarray | None = None
    beckmann: bool = False  # rough lobes: Beckmann's distribution instead of GGX
    thin: bool = False  # a thin dielectric sheet (Mitsuba's thindielectric)
    opacity: float = 1.0  # below 1: a mask letting the rest of the light through (Mitsuba's mask)
    # (w, other): the BSDF is (1 - w) this one's + w other's (Mitsuba's blendbsdf); the other has
    # no textures and no blend of its own. Non-Monte-Carlo methods see this one's coefficients.
    blend: tuple[float, Material] | None = None
    # anisotropic microfacets: roughness is alpha along dp/du (Mitsuba's alpha_u), this along dp/dv
    alpha_v: float | None = None
    # Channels (kd, ks, kr, emission) given by a texture; the colour field then holds its upper bound.
    textures: dict[str, tx.TextureRef] = field(default_factory=dict)

    @property
    def is_emitter(self) -> bool:
        return bool(self.emission.max() > 0)


@dataclass
class Sphere:
    center: np.ndarray
    radius: float
    material: int
    motion: Motion | None = None
    uv_map: tx.UvMapping | None = None  # None: the sphere's own (s, t)


@dataclass
class Plane:
    point: np.ndarray
    normal: np.ndarray  # unit
    material: int
    uv_map: tx.UvMapping | None = None  # None: the plane's own (s, t)
    radius: float = math.inf  # finite: the disk of this radius about point (Mitsuba's disk)


@dataclass
class Mesh:
    """Triangles in world space: positions (F,3,3); per-corner normals (F,3,3) and uvs (F,3,2)."""

    positions: np.ndarray
    normals: np.ndarray | None
    uvs: np.ndarray | None
    material: int
    field: str  # where it came from, for messages
    motion: Motion | None = None
    uv_map: tx.UvMapping | None = None  # None: the per-corner uvs


@dataclass
class Light:
    kind: str  # "point", "spot" or "directional"
    vector: np.ndarray  # position (point, spot) or direction of travel (directional)
    power: np.ndarray  # intensity W/sr (point; a spot's on its axis) or irradiance W/m^2 (directional)
    # spot: (unit axis, cutoff angle, beam width) in radians: intensity falls linearly in angle from
    # the beam's edge to 0 at the cutoff (Mitsuba's spot)
    cone: tuple[np.ndarray, float, float] | None = None


@dataclass
class Settings:
    method: str = "whitted"
    spp: int = 1
    max_depth: int = 8
    seed: int = 0
    background: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ambient: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rr_depth: int = 5  # path tracing: Russian roulette from this many segments on
    hide_emitters: bool = False  # path tracing: camera rays see through area lights, not the background
    sampler: str = "independent"  # pixel, lens and light samples: independent, stratified or sobol
    # Photon methods (photon, sppm, illumination-map: clrender/photon.py).
    photons: int = 200_000  # photon paths a photon pass emits (photon: the maps; sppm: each iteration)
    photons_stored: int = 0  # a pass also stops once this many photons are stored (0: no limit)
    photons_escaped: int = 0  # ... or once this many left the scene (0: no limit)
    radius: float = 0.0  # global-map lookup radius, sppm's initial radius; 0: from the scene's size
    caustic_radius: float = 0.0  # caustic-map lookup radius; 0: half of radius
    photon_k: int = 0  # > 0: k-nearest estimates (within the radius) instead of fixed-radius ones
    photon_filter: str = "box"  # density-estimation kernel: box, cone or epanechnikov
    final_gather: int = 0  # photon: final-gather rays per camera sample (0: read the global map directly)
    fg_spacing: int = 0  # final gathering: FG-map points every this many pixels, interpolated (0: no FG map)
    alpha: float = 2.0 / 3.0  # sppm: fraction of new photons kept per iteration (pbrt-v4's 2/3)
    illum_res: int = 16  # illumination-map texels per unit length of surface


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
    environment: tx.Environment | None = None  # [environment]: background and reflection map
    scanline: ScanlineSettings | None = None  # [scanline]
    inputs: list[Path] = field(default_factory=list)  # every file it read (meshes, images): never an output

    @property
    def triangle_count(self) -> int:
        return sum(len(m.positions) for m in self.meshes)


DEFAULT_MATERIAL = {"kd": 0.5}


def _camera(f: Fields) -> Camera:
    eye = f.vector("eye")
    look_at = f.vector("look_at")
    up = f.vector("up", [0.0, 1.0, 0.0], nonzero=True)
    view = look_at - eye
    if np.array_equal(eye, look_at):
        raise f.error("look_at", f"must differ from eye, both are {look_at.tolist()}")
    if np.linalg.norm(view) <= 1e-9 * max(np.linalg.norm(eye), np.linalg.norm(look_at)):
        raise f.error("look_at", f"is too close to eye {eye.tolist()} to give a direction, got {look_at.tolist()}")
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        v, u = view / np.linalg.norm(view), up / np.linalg.norm(up)
    if not np.isfinite(u).all() or np.linalg.norm(u) < 0.5:  # its norm under- or overflowed
        raise f.error("up", f"is too small or too large to give a direction, got {up.tolist()}")
    if not np.isfinite(v).all() or np.linalg.norm(v) < 0.5:
        raise f.error("look_at", f"is too far from eye {eye.tolist()} to give a direction, got {look_at.tolist()}")
    if np.linalg.norm(np.cross(v, u)) <= 1e-9:
        raise f.error(
            "up",
            f"must not be parallel to the viewing direction {view.tolist()}, got {up.tolist()}",
        )
    cam = Camera(
        eye=eye,
        look_at=look_at,
        up=up,
        fov=f.number("fov", 40.0, lo=0.0, hi=179.0, lo_open=True),
        width=f.integer("width", 512, lo=1, hi=MAX_IMAGE_SIZE),
        height=f.integer("height", 512, lo=1, hi=MAX_IMAGE_SIZE),
        aperture=f.number("aperture", 0.0, lo=0.0),
        focus_distance=f.number("focus_distance", float(np.linalg.norm(view)), lo=0.0, lo_open=True),
    )
    if f.string("projection", "perspective", choices=("perspective", "orthographic")) == "orthographic":
        size = f.items("ortho_size")
        if not (
            len(size) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in size)
        ):
            raise f.error("ortho_size", f"must be [width, height] in world units, both > 0, got {show(size)}")
        if not all(math.isfinite(v) and v <= MAX_MAGNITUDE for v in size):
            raise f.error("ortho_size", f"must be finite and at most {MAX_MAGNITUDE:g}, got {show(size)}")
        if cam.aperture > 0:
            raise f.error("aperture", "an orthographic camera has no lens")
        cam.ortho_size = (float(size[0]), float(size[1]))
    if f.has("crop"):
        crop = f.items("crop")
        if not (
            isinstance(crop, list)
            and len(crop) == 4
            and all(isinstance(v, int) and not isinstance(v, bool) for v in crop)
        ):
            raise f.error("crop", f"must be [x, y, width, height] in whole pixels, got {show(crop)}")
        x, y, w, h = crop
        if not (x >= 0 and y >= 0 and w >= 1 and h >= 1 and x + w <= cam.width and y + h <= cam.height):
            raise f.error("crop", f"must lie inside the {cam.width}x{cam.height} frame, got {crop}")
        cam.window = (float(x), float(y), float(cam.width), float(cam.height))
        cam.width, cam.height = w, h
    if f.has("motion"):
        mf = f.sub("motion")
        cam.end_eye = mf.vector("eye", list(eye))
        cam.end_look_at = mf.vector("look_at", list(look_at))
        if np.array_equal(cam.end_eye, cam.end_look_at):
            raise mf.error("look_at", f"must differ from eye, both are {cam.end_eye.tolist()}")
        mf.done()
    f.done()
    return cam


def _motion(f: Fields, default_pivot: np.ndarray) -> Motion:
    """A shape's motion over the shutter: translate and/or rotate (about pivot, default its centre)."""
    translate = f.vector("translate", [0.0, 0.0, 0.0])
    axis, angle = np.array([0.0, 1.0, 0.0]), 0.0
    if f.has("rotate"):
        r = f.sub("rotate")
        axis = r.vector("axis", nonzero=True)
        axis = axis / np.linalg.norm(axis)
        angle = float(np.radians(r.number("angle")))
        r.done()
    pivot = f.vector("pivot", list(default_pivot))
    f.done()
    return Motion(translate, axis, angle, pivot)


MATERIAL_TYPES = (
    "whitted",
    "diffuse",
    "conductor",
    "roughconductor",
    "dielectric",
    "roughdielectric",
    "thindielectric",
    "plastic",
    "roughplastic",
    "blend",
)


def _conductor_index(f: Fields) -> tuple[np.ndarray | None, np.ndarray | None]:
    """A conductor's (eta, k): a named one of Mitsuba's (`material`), or given, or none (a mirror)."""
    name = f.string("material", "none")
    if name != "none":
        if f.has("eta") or f.has("k"):
            raise f.error("material", f"give either material or eta and k, not both (material is {name!r})")
        if name not in CONDUCTORS:
            raise f.error("material", f"unknown conductor {name!r}{suggest(name, list(CONDUCTORS))}")
        eta, k = CONDUCTORS[name]
        return np.array(eta), np.array(k)
    if f.has("eta") or f.has("k"):
        return f.color("eta", 0.0, hi=100.0), f.color("k", 1.0, hi=100.0)
    return None, None


def _material(f: Fields, name: str, base_dir: Path = Path(".")) -> Material:
    """Whitted's coefficients, or a Mitsuba-style type that sets them (see docs/scene-format.md).
    kd, ks, kr and emission (reflectance, specular_reflectance) may be textures (clrender/textures.py)."""
    textures: dict[str, tx.TextureRef] = {}

    def channel(key: str, default: Any, hi: float | None, slot: str) -> np.ndarray:
        return tx.channel(f, key, default, hi=hi, base_dir=base_dir, into=textures, slot=slot)

    kind = f.string("type", "whitted", choices=MATERIAL_TYPES)
    if kind == "blend":
        return _blend(f, name, base_dir)
    emission = channel("emission", 0.0, None, "emission")
    if kind == "whitted":
        m = Material(
            name=name,
            kd=channel("kd", 0.0, 1.0, "kd"),
            ks=channel("ks", 0.0, 1.0, "ks"),
            exponent=f.number("exponent", 32.0, lo=0.0, hi=1e6),
            kr=channel("kr", 0.0, 1.0, "kr"),
            kt=f.color("kt", 0.0, hi=1.0),
            ior=f.number("ior", 1.5, lo=0.0, hi=10.0, lo_open=True),
            emission=emission,
            roughness=f.number("roughness", 0.0, lo=0.0, hi=1.0),
            fresnel=f.boolean("fresnel", False),
            two_sided=f.boolean("two_sided", True),
        )
    else:
        zero = np.zeros(3)
        m = Material(name, zero, zero, 1.0, zero, zero, 1.0, emission, two_sided=f.boolean("two_sided", False))
        if kind == "diffuse":
            m.kd = channel("reflectance", 0.5, 1.0, "kd")
        elif kind in ("plastic", "roughplastic"):
            # The path tracer and photon tracing evaluate the coat's Fresnel (kernels/bsdf.cl); the
            # other methods see kd under a mirror of the coat's normal-incidence reflectance kr.
            eta = f.number("int_ior", 1.49, lo=1.0, hi=10.0, lo_open=True) / f.number(
                "ext_ior", 1.000277, lo=0.0, hi=10.0, lo_open=True
            )
            if not eta > 1.0:
                raise f.error("int_ior", f"must exceed ext_ior for a plastic coat, got ratio {eta:g}")
            m.kd = channel("diffuse_reflectance", 0.5, 1.0, "kd")
            m.kr = ((eta - 1) / (eta + 1)) ** 2 * f.color("specular_reflectance", 1.0, hi=1.0)
            m.ior, m.plastic, m.nonlinear = eta, True, f.boolean("nonlinear", False)
        elif kind in ("conductor", "roughconductor"):
            m.kr = channel("specular_reflectance", 1.0, 1.0, "kr")
            m.eta, m.k = _conductor_index(f)
        elif kind == "thindielectric":
            int_ior = f.number("int_ior", 1.5, lo=0.0, hi=10.0, lo_open=True)
            m.ior = int_ior / f.number("ext_ior", 1.0, lo=0.0, hi=10.0, lo_open=True)
            m.kr = channel("specular_reflectance", 1.0, 1.0, "kr")
            m.kt = f.color("specular_transmittance", 1.0, hi=1.0)
            m.thin = m.two_sided = True
        else:
            int_ior = f.number("int_ior", 1.5, lo=0.0, hi=10.0, lo_open=True)
            ext_ior = f.number("ext_ior", 1.0, lo=0.0, hi=10.0, lo_open=True)
            m.ior = int_ior / ext_ior
            m.int_ior = int_ior
            m.kr = channel("specular_reflectance", 1.0, 1.0, "kr")
            m.kt = f.color("specular_transmittance", 1.0, hi=1.0)
            m.fresnel = True
            m.two_sided = True  # an interface has two sides by nature
        if kind.startswith("rough"):
            if f.has("alpha_u") or f.has("alpha_v"):
                if kind == "roughplastic":
                    raise f.error("alpha_u", "roughplastic has no anisotropic form (as in Mitsuba)")
                if f.has("alpha"):
                    raise f.error("alpha", "give either alpha or alpha_u and alpha_v")
                m.roughness = f.number("alpha_u", lo=0.0, hi=1.0, lo_open=True)
                m.alpha_v = f.number("alpha_v", lo=0.0, hi=1.0, lo_open=True)
                if m.alpha_v == m.roughness:
                    m.alpha_v = None
            else:
                m.roughness = f.number("alpha", 0.1, lo=0.0, hi=1.0, lo_open=True)
            m.beckmann = f.string("distribution", "ggx", choices=("ggx", "beckmann")) == "beckmann"
    m.opacity = f.number("opacity", 1.0, lo=0.0, hi=1.0)
    m.textures = textures
    f.done()
    return m


def _blend(f: Fields, name: str, base_dir: Path) -> Material:
    """{type = "blend", weight, bsdf_0, bsdf_1}: (1 - weight) bsdf_0 + weight bsdf_1."""
    weight = f.number("weight", 0.5, lo=0.0, hi=1.0)
    opacity = f.number("opacity", 1.0, lo=0.0, hi=1.0)
    parts = [_material(f.sub(key), f"{name}.{key}", base_dir) for key in ("bsdf_0", "bsdf_1")]
    f.done()
    for part in parts:
        part.opacity *= opacity
    for key, part in zip(("bsdf_0", "bsdf_1"), parts, strict=True):
        if part.blend is not None:
            raise f.error(key, "a blend inside a blend is not supported")
    if weight in (0.0, 1.0):
        return parts[int(weight)]
    first, second = parts
    if second.textures:
        if first.textures:
            raise f.error("bsdf_1", "only one part of a blend may have textures")
        first, second, weight = second, first, 1.0 - weight
    if second.opacity < 1.0 and opacity == 1.0:
        raise f.error("bsdf_1", "give the blend's opacity on the blend, not on a part")
    first.blend = (weight, second)
    first.name = name
    return first


class _Materials:
    """Named materials plus the inline ones shapes declare, in one indexable list."""

    def __init__(self, root: Fields, base_dir: Path = Path(".")) -> None:
        self.items: list[Material] = []
        self.index: dict[str, int] = {}
        self.base_dir = base_dir  # texture files are relative to the scene's folder
        table = root.sub("materials", {})
        for name in table.data:
            self.index[name] = len(self.items)
            self.items.append(_material(table.sub(name), name, base_dir))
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
        if not isinstance(value, dict):
            raise shape.error("material", f"must be a material name or an inline table, got {show(value)}")
        self.items.append(_material(shape.sub("material"), shape.field("material"), self.base_dir))
        return len(self.items) - 1


def _quad_triangles(corner: np.ndarray, eu: np.ndarray, ev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


_INLINE_MESH_KEYS = ("vertices", "triangles", "normals", "uvs")


def smooth_vertex_normals(pos: np.ndarray, vertex: np.ndarray) -> np.ndarray:
    """Per-corner shading normals (F,3,3) of triangles `pos` (F,3,3) whose corners are one
    vertex where `vertex` (F,3) agrees: each face's unit normal added to its corners' vertices,
    weighted by the corner's interior angle (Thuermer and Wuethrich 1998, how Mitsuba gives a
    mesh without normals smooth ones; unlike area weights, independent of how a polygon is cut
    into triangles), then normalised. Zero-area faces add nothing; a vertex that got nothing
    has a zero normal, which the kernels replace by the geometric one."""
    face_n = np.cross(pos[:, 1] - pos[:, 0], pos[:, 2] - pos[:, 0])
    length = np.linalg.norm(face_n, axis=1, keepdims=True)
    valid = length[:, 0] > 0
    face_n = np.divide(face_n, length, out=np.zeros_like(face_n), where=length > 0)
    count = int(vertex.max()) + 1 if vertex.size else 0
    acc = np.zeros((count, 3))
    for k in range(3):
        a, b = pos[:, (k + 1) % 3] - pos[:, k], pos[:, (k + 2) % 3] - pos[:, k]
        with np.errstate(invalid="ignore", divide="ignore"):
            a = a / np.linalg.norm(a, axis=1, keepdims=True)
            b = b / np.linalg.norm(b, axis=1, keepdims=True)
            # The angle between unit vectors without acos's loss near 0 and pi.
            dot = np.einsum("ij,ij->i", a, b)
            angle = np.where(
                dot < 0,
                np.pi - 2 * np.arcsin(np.minimum(np.linalg.norm(a + b, axis=1) / 2, 1)),
                2 * np.arcsin(np.minimum(np.linalg.norm(a - b, axis=1) / 2, 1)),
            )
        weight = np.where(valid, np.nan_to_num(angle), 0.0)
        for axis in range(3):
            acc[:, axis] += np.bincount(vertex[:, k], weights=face_n[:, axis] * weight, minlength=count)
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    normals = np.divide(acc, length, out=np.zeros_like(acc), where=length > 0)
    return normals[vertex]


def _vertex_ids(keys: np.ndarray) -> np.ndarray:
    """Which vertex each corner is, from _mesh_arrays' keys: (F,3) vertex indices already, or
    (F,3,2) an OBJ's position and uv indices, whose distinct pairs are its vertices (as
    Mitsuba's OBJ reader keeps them), numbered."""
    if keys.ndim == 2:
        return keys
    return np.unique(keys.reshape(-1, 2), axis=0, return_inverse=True)[1].reshape(keys.shape[:2])


def _mesh_arrays(f: Fields, base_dir: Path) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray]:
    """A mesh shape's per-corner positions, normals and uvs, and the keys of its corners'
    vertices (_vertex_ids)."""
    present = [k for k in _INLINE_MESH_KEYS if f.has(k)]
    if f.has("filename"):
        if present:
            raise f.error(present[0], "cannot be combined with filename (the OBJ file gives the geometry)")
        name = f.string("filename")
        path = resolve_input(f.source, f.field("filename"), name, base_dir)
        obj = load_obj(path, source=f.source, field=f.field("filename"))
        pos = obj.positions[obj.face_pos]
        nrm = None
        if obj.normals is not None and obj.face_nrm is not None and (obj.face_nrm >= 0).all():
            nrm = obj.normals[obj.face_nrm]
        uv = None
        keys = obj.face_pos
        if obj.uvs is not None and obj.face_uv is not None and (obj.face_uv >= 0).all():
            uv = obj.uvs[obj.face_uv]
            keys = np.stack([obj.face_pos, obj.face_uv], axis=-1)
        return pos, nrm, uv, keys
    if not present:
        f.done(allowed=("filename", *_INLINE_MESH_KEYS))  # a misspelt filename or vertices key
        raise f.error("vertices", "is required (or give filename = an OBJ file)")
    vertices = _array(f, "vertices", 3)
    tris = _indices(f, "triangles", len(vertices))
    pos = vertices[tris]
    nrm = uv = None
    if f.has("normals"):
        normals = _array(f, "normals", 3)
        if len(normals) != len(vertices):
            raise f.error("normals", f"needs one normal per vertex ({len(vertices)}), got {len(normals)}")
        nrm = normals[tris]
    if f.has("uvs"):
        uvs = _array(f, "uvs", 2)
        if len(uvs) != len(vertices):
            raise f.error("uvs", f"needs one uv per vertex ({len(vertices)}), got {len(uvs)}")
        uv = uvs[tris]
    return pos, nrm, uv, tris


def _rows(f: Fields, key: str, width: int, integer: bool) -> list[Any]:
    """The raw list of rows, each checked to hold ``width`` numbers (integers if asked)."""
    value = f.items(key)
    what = "integers" if integer else "numbers"
    if not value:
        raise f.error(key, f"must hold at least one row of {width} {what}, got []")
    ok = (int,) if integer else (int, float)
    # Fast path: exact built-in types (what TOML gives); anything else is checked one by one.
    if all(type(row) is list and len(row) == width and all(type(v) in ok for v in row) for row in value):
        return value
    for i, row in enumerate(value):
        where = f"{f.field(key)}[{i}]"
        if not isinstance(row, list | tuple) or len(row) != width:
            raise SceneError(f.source, where, f"must be a list of {width} {what}, got {show(row)}")
        for j, v in enumerate(row):
            if integer:
                if isinstance(v, bool | np.bool_) or not isinstance(v, int | np.integer):
                    raise SceneError(f.source, f"{where}[{j}]", f"must be an integer index, got {show(v)}")
            elif isinstance(v, bool | np.bool_) or not isinstance(v, int | float | np.integer | np.floating):
                raise SceneError(f.source, f"{where}[{j}]", f"must be a number, got {show(v)}")
    return value


def _array(f: Fields, key: str, width: int) -> np.ndarray:
    """A (N, width) float64 array of finite numbers within the float32-safe range."""
    value = _rows(f, key, width, integer=False)
    try:
        arr = np.array(value, dtype=np.float64)
    except OverflowError:  # an integer beyond float64: report it like any too-large number
        arr = np.array([[v if abs(v) <= MAX_MAGNITUDE else math.inf for v in row] for row in value])
    bad = np.argwhere(~np.isfinite(arr) | (np.abs(arr) > MAX_MAGNITUDE))
    if len(bad):
        i, j = bad[0]
        raw = value[i][j]
        if isinstance(raw, int | np.integer):  # may be beyond float64: show it as written
            msg = f"{magnitude_message()}, got {show(raw)}"
        elif not math.isfinite(float(raw)):
            msg = f"must be finite, got {float(raw)}"
        else:
            msg = f"{magnitude_message()}, got {float(raw):g}"
        raise SceneError(f.source, f"{f.field(key)}[{i}][{j}]", msg)
    return arr


def _indices(f: Fields, key: str, count: int) -> np.ndarray:
    """A (N, 3) array of vertex indices, each in 0..count-1."""
    value = _rows(f, key, 3, integer=True)
    try:
        tris = np.array(value, dtype=np.int64)
    except OverflowError:  # an index beyond int64: certainly out of range
        tris = np.array([[v if 0 <= v < count else -1 for v in row] for row in value], dtype=np.int64)
    bad = np.argwhere((tris < 0) | (tris >= count))
    if len(bad):
        i, j = bad[0]
        raise SceneError(
            f.source,
            f"{f.field(key)}[{i}][{j}]",
            f"index {show(value[i][j])} out of range (mesh has {count} vertices: 0..{count - 1})",
        )
    return tris


class _Builder:
    def __init__(self, source: str, base_dir: Path) -> None:
        self.source = source
        self.base_dir = base_dir
        self.spheres: list[Sphere] = []
        self.planes: list[Plane] = []
        self.meshes: list[Mesh] = []
        self.degenerate: list[tuple[str, int]] = []  # (shape path, zero-area triangles dropped)

    def shape(self, f: Fields, materials: _Materials) -> None:
        kinds = ("sphere", "plane", "quad", "rectangle", "box", "mesh")
        kind = f.string("type", choices=kinds)
        material = materials.resolve(f)
        m = tf.parse_transform(f.raw("transform"), f.source, f.field("transform")) if f.has("transform") else np.eye(4)
        uv_spec = tx.uv_mapping_spec(f)  # (kind, axis) or None for the shape's own (s, t)
        if kind == "sphere":
            center = f.vector("center", [0.0, 0.0, 0.0])
            radius = f.number("radius", 1.0, lo=0.0, lo_open=True)
            s = tf.uniform_scale(m)
            if s is None:
                factors = tf.format_factors(tf.scale_factors(m))
                raise f.error(
                    "transform",
                    f"a sphere allows only uniform scaling, got scale factors {factors} (use a mesh for ellipsoids)",
                )
            uv_map = tx.uv_mapping(uv_spec, m, center - radius, center + radius)
            center, radius = tf.apply_points(m, center), radius * s
            if radius < MIN_RADIUS:
                raise f.error(
                    "radius", f"must be >= {MIN_RADIUS:g} in world units (float32 on the device), got {radius:g}"
                )
            if not np.abs(center).max() + radius <= MAX_MAGNITUDE:
                raise SceneError(
                    self.source,
                    f.path,
                    f"sphere at {center.tolist()} with radius {radius:g} reaches beyond +-{MAX_MAGNITUDE:g}"
                    " (the device computes in float32)",
                )
            sphere = Sphere(center, radius, material, uv_map=uv_map)
            if f.has("motion"):
                sphere.motion = _motion(f.sub("motion"), center)
            self.spheres.append(sphere)
        elif kind == "plane":
            point = f.vector("point", [0.0, 0.0, 0.0])
            normal = f.vector("normal", [0.0, 1.0, 0.0], nonzero=True)
            # A radius makes it the disk of that radius about point (Mitsuba's disk).
            radius = f.number("radius", lo=0.0, lo_open=True) if f.has("radius") else math.inf
            if math.isfinite(radius):
                scale = tf.uniform_scale(m)
                if scale is None:
                    factors = tf.format_factors(tf.scale_factors(m))
                    raise f.error(
                        "transform", f"a disk (a plane with a radius) allows only uniform scaling, got {factors}"
                    )
                radius *= scale
            uv_map = tx.uv_mapping(uv_spec, m @ tf.translate(point), None, None)
            normal = tf.apply_normals(m, normal / np.linalg.norm(normal))
            point = tf.apply_points(m, point)
            if not np.abs(point).max() <= MAX_MAGNITUDE:
                raise SceneError(
                    self.source,
                    f.path,
                    f"point {point.tolist()} after the transform is beyond +-{MAX_MAGNITUDE:g}"
                    " (the device computes in float32)",
                )
            self.planes.append(Plane(point, normal, material, uv_map=uv_map, radius=radius))
        elif kind in ("quad", "rectangle"):
            corner = f.vector("corner", [-1.0, -1.0, 0.0])
            eu = f.vector("edge_u", [2.0, 0.0, 0.0])
            ev = f.vector("edge_v", [0.0, 2.0, 0.0])
            if np.linalg.norm(np.cross(eu, ev)) <= 1e-12 * np.linalg.norm(eu) * np.linalg.norm(ev) or not (
                np.any(eu) and np.any(ev)
            ):
                raise f.error("edge_v", f"edges {eu.tolist()} and {ev.tolist()} span zero area")
            pos, uv = _quad_triangles(corner, eu, ev)
            self.add_mesh(f, m, pos, None, uv, material)
        elif kind == "box":
            lo = f.vector("min", [-1.0, -1.0, -1.0])
            hi = f.vector("max", [1.0, 1.0, 1.0])
            if (hi <= lo).any():
                raise f.error("max", f"must exceed min on every axis, got min {lo.tolist()} max {hi.tolist()}")
            pos, uv = _box_triangles(lo, hi)
            self.add_mesh(f, m, pos, None, uv, material)
        else:
            pos, nrm, uv, keys = _mesh_arrays(f, self.base_dir)
            smooth = f.boolean("smooth_normals", False)
            if f.boolean("face_normals", False):  # flat shading: the file's normals are not used
                if smooth:
                    raise f.error("smooth_normals", "cannot be combined with face_normals = true (flat shading)")
                nrm = None
            # Without normals of its own, smooth_normals gives the mesh Mitsuba's vertex normals.
            vertex = _vertex_ids(keys) if smooth and nrm is None else None
            self.add_mesh(f, m, pos, nrm, uv, material, smooth_vertices=vertex)
        f.done()

    def add_mesh(
        self, f: Fields, m: np.ndarray, pos, nrm, uv, material: int, smooth_vertices: np.ndarray | None = None
    ) -> None:
        """Adds a triangle shape in world space; with smooth_vertices (which vertex each corner
        is), its shading normals are smooth_vertex_normals of the transformed triangles."""
        if f.boolean("flip_normals", False):  # the other side becomes the front (Mitsuba's flip_normals)
            corners = [0, 2, 1]
            pos = pos[:, corners]
            nrm = None if nrm is None else -nrm[:, corners]
            uv = None if uv is None else uv[:, corners]
            smooth_vertices = None if smooth_vertices is None else smooth_vertices[:, corners]
        uv_spec = tx.uv_mapping_spec(f)
        uv_map = tx.uv_mapping(uv_spec, m, pos.reshape(-1, 3).min(axis=0), pos.reshape(-1, 3).max(axis=0))
        with np.errstate(over="ignore", invalid="ignore"):
            pos = tf.apply_points(m, pos)
        if not (np.abs(pos) <= MAX_MAGNITUDE).all():  # NaN fails too
            worst = float(np.nan_to_num(np.abs(pos), nan=np.inf).max())
            raise SceneError(
                self.source,
                f.path,
                f"coordinates reach {worst:g} after the transform, beyond +-{MAX_MAGNITUDE:g}"
                " (the device computes in float32)",
            )
        if nrm is not None:
            nrm = tf.apply_normals(m, nrm)
            nrm = np.nan_to_num(nrm)  # zero-length file normals fall back to geometric in the kernel
        elif smooth_vertices is not None:  # in world space, as Mitsuba's readers compute them
            nrm = smooth_vertex_normals(pos, smooth_vertices)
        # Degenerate triangles can never be hit (the watertight test rejects them); dropping
        # them keeps them out of the BVH and is reported once per scene.
        area2 = np.linalg.norm(np.cross(pos[:, 1] - pos[:, 0], pos[:, 2] - pos[:, 0]), axis=1)
        keep = area2 > 0
        if not keep.any():
            raise SceneError(
                self.source,
                f.path,
                f"all {len(keep)} triangle(s) of this shape have zero area: nothing to render",
            )
        if not keep.all():
            self.degenerate.append((f.path, int((~keep).sum())))
        mesh = Mesh(pos[keep], None if nrm is None else nrm[keep], None if uv is None else uv[keep], material, f.path)
        if f.has("motion"):
            mesh.motion = _motion(f.sub("motion"), mesh.positions.reshape(-1, 3).mean(axis=0))
        mesh.uv_map = uv_map
        self.meshes.append(mesh)


def _light(f: Fields) -> Light:
    kind = f.string("type", choices=("point", "spot", "directional"))
    if kind == "point":
        light = Light(kind, f.vector("position"), f.color("intensity", 1.0))
    elif kind == "spot":
        position = f.vector("position")
        target = f.vector("look_at")
        axis = target - position
        if not np.linalg.norm(axis) > 0:
            raise f.error("look_at", f"must differ from position, both are {position.tolist()}")
        cutoff = f.number("cutoff_angle", 20.0, lo=0.0, hi=180.0, lo_open=True)
        beam = f.number("beam_width", 0.75 * cutoff, lo=0.0, hi=cutoff)
        cone = (axis / np.linalg.norm(axis), math.radians(cutoff), math.radians(beam))
        light = Light(kind, position, f.color("intensity", 1.0), cone)
    else:
        d = f.vector("direction", nonzero=True)
        light = Light(kind, d / np.linalg.norm(d), f.color("irradiance", 1.0))
    f.done()
    return light


def _settings(f: Fields) -> Settings:
    s = Settings(
        method=f.string("method", "whitted", choices=METHODS),
        spp=f.integer("spp", 1, lo=1, hi=MAX_SPP_REQUEST),
        max_depth=f.integer("max_depth", 8, lo=0, hi=MAX_DEPTH_LIMIT),
        seed=f.integer("seed", 0, lo=0, hi=(1 << 32) - 1),
        background=f.color("background", 0.0),
        ambient=f.color("ambient", 0.0),
        rr_depth=f.integer("rr_depth", 5, lo=1, hi=MAX_DEPTH_LIMIT),
        hide_emitters=f.boolean("hide_emitters", False),
        sampler=f.string("sampler", "independent", choices=SAMPLERS),
        photons=f.integer("photons", 200_000, lo=1, hi=1 << 30),
        photons_stored=f.integer("photons_stored", 0, lo=0, hi=1 << 30),
        photons_escaped=f.integer("photons_escaped", 0, lo=0, hi=1 << 30),
        radius=f.number("radius", 0.0, lo=0.0),
        caustic_radius=f.number("caustic_radius", 0.0, lo=0.0),
        photon_k=f.integer("photon_k", 0, lo=0, hi=PHOTON_K_MAX),
        photon_filter=f.string("photon_filter", "box", choices=PHOTON_FILTERS),
        final_gather=f.integer("final_gather", 0, lo=0, hi=4096),
        fg_spacing=f.integer("fg_spacing", 0, lo=0, hi=256),
        alpha=f.number("alpha", 2.0 / 3.0, lo=0.0, hi=1.0, lo_open=True),
        illum_res=f.integer("illum_res", 16, lo=1, hi=4096),
    )
    f.done()
    return s


def load_dict(
    data: dict[str, Any], *, source: str = "<dict>", base_dir: str | Path = ".", allow_paths: Sequence[str | Path] = ()
) -> Scene:
    """Validate a scene dictionary (the same schema as the TOML files, or a Mitsuba 3 dictionary
    ``{"type": "scene", ...}`` as ``mi.load_dict`` takes) into a Scene.

    Files it names are read from ``base_dir`` (and the folders in ``allow_paths``) only."""
    warnings: list[str] = []
    with input_roots(base_dir, allow_paths) as inputs:
        if isinstance(data, dict) and data.get("type") == "scene":
            data, warnings = mitsuba.convert(data, source, base_dir)
        scene = _load_dict(data, source, base_dir)
    scene.inputs = inputs
    scene.warnings[:0] = warnings
    return scene


@dataclass
class ScanlineSettings:
    """The ``[scanline]`` table (docs/scene-format.md, "Scanline and hybrid")."""

    sphere_segments: int = 48  # longitude segments of tessellated spheres (latitude: half)
    affine: bool = False  # interpolate attributes linearly in screen space (shows the distortion)
    shadows: bool = True  # shadow maps (False: every light facing a surface is visible)
    shadow_map_size: int = 1024  # texels on a side, per map (cube maps: per face)
    shadow_bias: float = 0.5  # constant bias, in texels (world size of one texel at the point)
    shadow_slope_bias: float = 1.0  # slope-scaled bias: texels per unit tan(angle of incidence)
    shadow_pcf: int = 0  # percentage-closer filtering radius in texels (0: one comparison)
    near: float | None = None  # near clipping distance (world units); default: scene size * 1e-5


def parse_scanline_settings(f: Fields) -> ScanlineSettings:
    s = ScanlineSettings(
        sphere_segments=f.integer("sphere_segments", 48, lo=4, hi=4096),
        affine=f.boolean("affine", False),
        shadows=f.boolean("shadows", True),
        shadow_map_size=f.integer("shadow_map_size", 1024, lo=8, hi=16384),
        shadow_bias=f.number("shadow_bias", 0.5, lo=0.0, hi=1e6),
        shadow_slope_bias=f.number("shadow_slope_bias", 1.0, lo=0.0, hi=1e6),
        shadow_pcf=f.integer("shadow_pcf", 0, lo=0, hi=8),
        near=f.number("near", 0.0, lo=0.0, lo_open=True) if f.has("near") else None,
    )
    f.done()
    return s


def _load_dict(data: dict[str, Any], source: str, base_dir: str | Path) -> Scene:
    root = Fields(data, source, "")
    camera = _camera(root.sub("camera"))
    materials = _Materials(root, Path(base_dir))
    builder = _Builder(source, Path(base_dir))
    for i, shape in enumerate(root.items("shapes", [])):
        builder.shape(Fields(shape, source, f"shapes[{i}]"), materials)
    lights = [_light(Fields(item, source, f"lights[{i}]")) for i, item in enumerate(root.items("lights", []))]
    settings = _settings(root.sub("render", {}))
    environment = tx.parse_environment(root.sub("environment"), Path(base_dir)) if root.has("environment") else None
    scanline = parse_scanline_settings(root.sub("scanline", {}))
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
        environment=environment,
        scanline=scanline,
    )
    emitters = any(m.is_emitter for m in materials.items)
    if not (lights or emitters or environment or settings.background.any() or settings.ambient.any()):
        scene.warnings.append(
            f"{source}: nothing emits light (no lights, emitting materials, environment, background or ambient): "
            "the image will be black"
        )
    if builder.degenerate:
        total = sum(n for _, n in builder.degenerate)
        where = ", ".join(f"{path}: {n}" for path, n in builder.degenerate)
        scene.warnings.append(f"{source}: skipped {total} zero-area triangle(s) ({where})")
    return scene


# A scene file is text that describes a scene; its meshes and images live in files of their own.
MAX_SCENE_BYTES = 64 << 20


def load(path: str | Path, *, allow_paths: Sequence[str | Path] = (), defines: dict[str, str] | None = None) -> Scene:
    """Read and validate a TOML scene file, or a Mitsuba 3 XML file (``.xml``; ``defines``
    set its ``$name`` parameters as Mitsuba's ``-D``); paths inside it are relative to its
    folder and must lie in it (or in one of ``allow_paths``)."""
    path = Path(path)
    if path.suffix.lower() == ".xml":
        with input_roots(path.parent, allow_paths) as inputs:
            data = mitsuba.parse_xml(path, defines)
        scene = load_dict(data, source=str(path), base_dir=path.parent, allow_paths=allow_paths)
        scene.inputs += [*inputs, path]
        return scene
    if defines:
        raise SceneError(str(path), "", "-D defines apply to Mitsuba XML scenes only")
    try:
        st = os.stat(path)
        if stat.S_ISREG(st.st_mode) and st.st_size > MAX_SCENE_BYTES:
            raise SceneError(
                str(path), "", f"scene file is {st.st_size >> 20} MiB; at most {MAX_SCENE_BYTES >> 20} MiB"
            )
        if not stat.S_ISREG(st.st_mode) and not stat.S_ISDIR(st.st_mode):
            raise SceneError(str(path), "", "not a regular file (a device, FIFO or socket)")
        text = path.read_bytes().decode("utf-8")  # TOML is UTF-8 whatever the locale says
    except FileNotFoundError:
        raise SceneError(str(path), "", "no such scene file") from None
    except IsADirectoryError:
        raise SceneError(str(path), "", "is a directory, not a scene file") from None
    except OSError as err:
        raise SceneError(str(path), "", f"cannot read scene file ({err.strerror or err})") from None
    except UnicodeDecodeError as err:
        raise SceneError(
            str(path), "", f"not UTF-8 text (byte {err.start}: {err.reason}); TOML files are UTF-8"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        reason = " ".join(str(err).split())  # one line whatever the parser says
        raise SceneError(str(path), "", f"invalid TOML: {reason}") from None
    except RecursionError:
        raise SceneError(str(path), "", "invalid TOML: nested too deeply") from None
    scene = load_dict(data, source=str(path), base_dir=path.parent, allow_paths=allow_paths)
    scene.inputs.append(path)
    return scene


def horizontal_fov(camera: Camera) -> float:
    aspect = camera.frame_width / camera.frame_height
    return math.degrees(2 * math.atan(math.tan(math.radians(camera.fov) / 2) * aspect))
