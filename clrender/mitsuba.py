"""Mitsuba 3 scenes in: XML files and ``load_dict``-style dictionaries, read into clrender's one
scene model (the same dictionary the TOML reader gives clrender.scene.load_dict).

Two readers, one converter. ``parse_xml`` turns a Mitsuba XML file into a Mitsuba dictionary
(``{"type": "scene", ...}``, what ``mi.load_dict`` takes), with ``<include>``, ``<default>``,
``$name`` substitution, ``id``/``<ref>``, ``<path>`` and ``<transform>`` handled; ``convert``
turns a Mitsuba dictionary into clrender's. Every plugin or parameter clrender cannot render
exactly is reported in one line per occurrence (``scene.xml:41: bsdf 'plastic': ...``): either
a warning naming what is rendered instead, or, where nothing sensible can stand in, an error.

Conventions followed (verified on Mitsuba 3.9.1 for ../shared/peers/mitsuba_cornell.json):
the perspective sensor looks down its local +z with +y up and +x to the LEFT of the image;
``rectangle`` is [-1,1]^2 at z = 0 (normal +z), ``cube`` is [-1,1]^3, ``disk`` the unit disk at
z = 0, ``cylinder`` of radius 1 from z = 0 to 1; transforms compose left to right as written
(each element applied after the ones before it). ``diffuse`` and ``area`` emitters are
one-sided; ``conductor`` without a named material is a perfect mirror.
"""

from __future__ import annotations

import math
import os
import re
import stat
import struct
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any
from xml.parsers import expat

import numpy as np

from . import transform as tf
from .conductors import CONDUCTORS
from .errors import SceneError
from .paths import resolve_input

MAX_INCLUDE_DEPTH = 16
MAX_XML_BYTES = 64 << 20

# Named indices of refraction (Mitsuba's table, at 589 nm).
IOR = {
    "vacuum": 1.0, "helium": 1.000036, "hydrogen": 1.000132, "air": 1.000277, "carbon dioxide": 1.00045,
    "water": 1.3330, "acetone": 1.36, "ethanol": 1.361, "carbon tetrachloride": 1.461, "glycerol": 1.4729,
    "benzene": 1.501, "silicone oil": 1.52045, "bromine": 1.661, "water ice": 1.31, "fused quartz": 1.458,
    "pyrex": 1.470, "acrylic glass": 1.49, "polypropylene": 1.49, "bk7": 1.5046, "sodium chloride": 1.544,
    "amber": 1.55, "pet": 1.5750, "diamond": 2.419,
}  # fmt: skip


class _Node:
    """An XML element with the line it started on."""

    __slots__ = ("tag", "attrs", "children", "line", "file")

    def __init__(self, tag: str, attrs: dict[str, str], line: int, file: str) -> None:
        self.tag, self.attrs, self.children, self.line, self.file = tag, attrs, [], line, file

    def where(self) -> str:
        return f"{self.file}:{self.line}"


def _parse_file(path: Path, source: str) -> _Node:
    """The element tree of one XML file, with line numbers; DTDs (entity bombs) refused."""
    try:
        st = os.stat(path)
    except OSError as err:
        raise SceneError(source, "", f"cannot read scene file ({err.strerror or err})") from None
    if not stat.S_ISREG(st.st_mode):
        raise SceneError(source, "", "not a regular file (a folder, device, FIFO or socket)")
    if st.st_size > MAX_XML_BYTES:
        raise SceneError(source, "", f"scene file is {st.st_size >> 20} MiB; at most {MAX_XML_BYTES >> 20} MiB")
    data = path.read_bytes()
    parser = expat.ParserCreate()
    root: list[_Node] = []
    stack: list[_Node] = []

    def start(tag: str, attrs: dict[str, str]) -> None:
        node = _Node(tag, attrs, parser.CurrentLineNumber, source)
        (stack[-1].children if stack else root).append(node)
        stack.append(node)

    def end(tag: str) -> None:
        stack.pop()

    def doctype(*_: Any) -> None:
        raise SceneError(source, f"line {parser.CurrentLineNumber}", "DOCTYPE declarations are not accepted")

    parser.StartElementHandler, parser.EndElementHandler = start, end
    parser.StartDoctypeDeclHandler = doctype
    parser.EntityDeclHandler = doctype
    try:
        parser.Parse(data, True)
    except expat.ExpatError as err:
        raise SceneError(source, f"line {err.lineno}", f"invalid XML: {expat.ErrorString(err.code)}") from None
    except RecursionError:
        raise SceneError(source, "", "invalid XML: nested too deeply") from None
    if len(root) != 1 or root[0].tag != "scene":
        raise SceneError(source, "", "a Mitsuba scene file has one <scene> element at its root")
    return root[0]


# --------------------------------------------------------------------------- XML -> Mitsuba dict


def _floats(text: str, node: _Node, n: int | None = None) -> list[float]:
    parts = [p for p in re.split(r"[,\s]+", text.strip()) if p]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise SceneError(node.file, f"line {node.line}", f"<{node.tag}>: expected numbers, got {text!r}") from None
    if n is not None and len(values) != n:
        raise SceneError(node.file, f"line {node.line}", f"<{node.tag}>: expected {n} numbers, got {text!r}")
    if not all(math.isfinite(v) for v in values):
        raise SceneError(node.file, f"line {node.line}", f"<{node.tag}>: numbers must be finite, got {text!r}")
    return values


def _xyz(node: _Node, attr: Callable[[str, str | None], str | None], default: float) -> list[float]:
    value = attr("value", None)
    if value is not None:
        v = _floats(value, node)
        return v * 3 if len(v) == 1 else v
    return [float(_floats(attr(k, str(default)) or str(default), node, 1)[0]) for k in "xyz"]


def _rotation(axis: np.ndarray, degrees: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    x, y, z = a
    m = np.eye(4)
    m[:3, :3] = [
        [c + x * x * (1 - c), x * y * (1 - c) - z * s, x * z * (1 - c) + y * s],
        [y * x * (1 - c) + z * s, c + y * y * (1 - c), y * z * (1 - c) - x * s],
        [z * x * (1 - c) - y * s, z * y * (1 - c) + x * s, c + z * z * (1 - c)],
    ]
    return m


def look_at(origin: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Mitsuba's look_at: columns left, up, dir, origin."""
    d = target - origin
    d = d / np.linalg.norm(d)
    left = np.cross(up, d)
    if np.linalg.norm(left) < 1e-12:
        raise ValueError("up is parallel to the viewing direction")
    left /= np.linalg.norm(left)
    new_up = np.cross(d, left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, new_up, d, origin
    return m


def find(name: str, folders: list[Path]) -> Path:
    """The first folder holding file ``name`` (relative), else the first folder (whose error the
    reader then reports)."""
    if not Path(name).is_absolute():
        for folder in folders:
            if (folder / name).exists():
                return folder
    return folders[0]


class _XmlReader:
    def __init__(self, source: str, defines: dict[str, str], allow_paths: list[Path]) -> None:
        self.source = source
        self.defines = dict(defines)  # -D name=value beats <default>
        self.allow_paths = allow_paths
        self.ids: dict[str, dict] = {}
        self.counter = 0
        self.search: list[Path] = []  # <path> folders, the latest first (Mitsuba's file resolver)

    def error(self, node: _Node, message: str) -> SceneError:
        return SceneError(node.file, f"line {node.line}", message)

    def attr(self, node: _Node, name: str, default: str | None = None, required: bool = False) -> str | None:
        if name not in node.attrs:
            if required:
                raise self.error(node, f"<{node.tag}> needs a '{name}' attribute")
            return default
        return re.sub(r"\$(\w+)", lambda m: self._define(node, m.group(1)), node.attrs[name])

    def _define(self, node: _Node, name: str) -> str:
        if name not in self.defines:
            raise self.error(node, f'${name} is not defined (give <default name="{name}" .../> or -D {name}=...)')
        return self.defines[name]

    def scene(self, node: _Node, base: Path, depth: int = 0) -> dict:
        out: dict[str, Any] = {"type": "scene", "__line__": node.where()}
        self._children(node, out, base, depth)
        return out

    def _children(self, node: _Node, out: dict, base: Path, depth: int) -> None:
        for child in node.children:
            if child.tag == "default":
                name = self.attr(child, "name", required=True)
                self.defines.setdefault(name, self.attr(child, "value", required=True))
            elif child.tag == "include":
                if depth >= MAX_INCLUDE_DEPTH:
                    raise self.error(child, f"<include> nested more than {MAX_INCLUDE_DEPTH} deep")
                name = self.attr(child, "filename", required=True)
                path = resolve_input(self.source, f"{child.where()} include", name, find(name, [base, *self.search]))
                sub = _parse_file(path, str(path))
                self._children(sub, out, path.parent, depth + 1)
            elif child.tag == "path":
                # A search folder, relative to the file that names it: files not found beside the
                # file naming them are looked up there (the latest <path> first), as Mitsuba does.
                value = Path(self.attr(child, "value", required=True))
                self.search.insert(0, value if value.is_absolute() else base / value)
            else:
                key, value = self._entry(child, base, depth)
                if key in out and child.tag not in ("shape", "emitter", "bsdf", "texture"):
                    raise self.error(child, f"'{key}' given twice")
                while key in out:
                    self.counter += 1
                    key = f"{key}_{self.counter}"
                out[key] = value

    def _object(self, node: _Node, base: Path, depth: int) -> dict:
        kind = self.attr(node, "type", required=True)
        obj: dict[str, Any] = {"type": kind, "__line__": node.where(), "__kind__": node.tag, "__base__": str(base)}
        if self.search:
            obj["__search__"] = [str(p) for p in self.search]
        self._children(node, obj, base, depth)
        ident = self.attr(node, "id")
        if ident is not None:
            if ident in self.ids:
                raise self.error(node, f"id '{ident}' is used twice")
            self.ids[ident] = obj
            obj["__id__"] = ident
        return obj

    def _entry(self, node: _Node, base: Path, depth: int) -> tuple[str, Any]:
        tag = node.tag
        if tag in (
            "shape",
            "bsdf",
            "emitter",
            "sensor",
            "film",
            "sampler",
            "integrator",
            "rfilter",
            "texture",
            "medium",
            "phase",
            "shapegroup",
        ):
            obj = (
                self._object(node, base, depth)
                if tag != "shapegroup"
                else {"type": "shapegroup", "__line__": node.where(), "__kind__": tag}
            )
            if tag == "shapegroup":
                self._children(node, obj, base, depth)
                ident = self.attr(node, "id", required=True)
                self.ids[ident] = obj
            name = self.attr(node, "name") or obj.get("__id__") or f"{tag}_{len(self.ids)}_{node.line}"
            return name if tag not in ("film", "sampler", "rfilter") else tag, obj
        if tag == "ref":
            ident = self.attr(node, "id", required=True)
            if ident not in self.ids:
                raise self.error(node, f'<ref id="{ident}"> names no object declared before it')
            return self.attr(node, "name") or f"ref_{ident}_{node.line}", self.ids[ident]
        if tag not in ("float", "integer", "boolean", "string", "point", "vector", "rgb", "spectrum", "transform"):
            raise self.error(node, f"unknown element <{tag}>")
        name = self.attr(node, "name", required=True)
        if tag in ("float", "integer"):
            value = self.attr(node, "value", required=True)
            try:
                number = int(value) if tag == "integer" else float(value)
            except ValueError:
                raise self.error(node, f'<{tag} name="{name}">: not a number: {value!r}') from None
            if isinstance(number, float) and not math.isfinite(number):
                raise self.error(node, f'<{tag} name="{name}">: must be finite, got {value!r}')
            return name, number
        if tag == "boolean":
            value = (self.attr(node, "value", required=True) or "").strip().lower()
            if value not in ("true", "false"):
                raise self.error(node, f'<boolean name="{name}">: true or false, got {value!r}')
            return name, value == "true"
        if tag == "string":
            return name, self.attr(node, "value", required=True)
        if tag in ("point", "vector"):
            return name, _xyz(node, lambda k, d: self.attr(node, k, d), 0.0)
        if tag == "rgb":
            v = _floats(self.attr(node, "value", required=True), node)
            if len(v) not in (1, 3):
                raise self.error(node, f'<rgb name="{name}">: 1 or 3 numbers, got {len(v)}')
            return name, {"type": "rgb", "value": v * 3 if len(v) == 1 else v}
        if tag == "spectrum":
            value = self.attr(node, "value")
            if value is None:
                raise self.error(
                    node, f'<spectrum name="{name}">: only value="..." spectra are supported (no filename)'
                )
            return name, {"type": "spectrum", "value": _spectrum_value(value, node)}
        if tag == "transform":
            return name, {"matrix4x4": self._transform(node).tolist()}
        raise self.error(node, f"unknown element <{tag}>")

    def _transform(self, node: _Node) -> np.ndarray:
        m = np.eye(4)
        for t in node.children:
            attr = lambda k, d=None, t=t: self.attr(t, k, d)  # noqa: E731
            if t.tag == "translate":
                step = np.eye(4)
                step[:3, 3] = _xyz(t, attr, 0.0)
            elif t.tag == "scale":
                step = np.diag([*_xyz(t, attr, 1.0), 1.0])
            elif t.tag == "rotate":
                axis = np.array(_xyz(t, attr, 0.0))
                if not axis.any():
                    raise self.error(t, "<rotate> needs a non-zero axis (x, y, z or value)")
                step = _rotation(axis, _floats(attr("angle", "0"), t, 1)[0])
            elif t.tag == "matrix":
                step = np.array(_floats(attr("value", ""), t, 16)).reshape(4, 4)
            elif t.tag == "lookat":
                vec = lambda k, d, t=t, attr=attr: np.array(_floats(attr(k, d), t, 3))  # noqa: E731
                try:
                    step = look_at(vec("origin", "0,0,0"), vec("target", "0,0,1"), vec("up", "0,1,0"))
                except ValueError as err:
                    raise self.error(t, f"<lookat>: {err}") from None
            else:
                raise self.error(t, f"unknown transform element <{t.tag}>")
            m = step @ m
        return m


def _spectrum_value(text: str, node: _Node) -> float | list[float]:
    """A constant, or wavelength:value pairs turned into linear sRGB as Mitsuba's RGB modes do."""
    if ":" not in text:
        values = _floats(text, node)
        if len(values) != 1:
            raise SceneError(node.file, f"line {node.line}", "<spectrum>: one value, or wavelength:value pairs")
        return values[0]
    pairs = []
    for item in [p for p in re.split(r"[,\s]+", text.strip()) if p]:
        wl, _, val = item.partition(":")
        pairs.append(_floats(f"{wl} {val}", node, 2))
    return spectrum_to_rgb(np.array(pairs)).tolist()


def _cie_xyz(wl: np.ndarray) -> np.ndarray:
    """CIE 1931 colour matching functions, the multi-lobe Gaussian fit of Wyman, Sloan and
    Shirley (JCGT 2013), accurate to about 1 % of the tabulated curves."""

    def g(x, mu, s1, s2):
        return np.exp(-0.5 * ((x - mu) / np.where(x < mu, s1, s2)) ** 2)

    x = 1.056 * g(wl, 599.8, 37.9, 31.0) + 0.362 * g(wl, 442.0, 16.0, 26.7) - 0.065 * g(wl, 501.1, 20.4, 26.2)
    y = 0.821 * g(wl, 568.8, 46.9, 40.5) + 0.286 * g(wl, 530.9, 16.3, 31.1)
    z = 1.217 * g(wl, 437.0, 11.8, 36.0) + 0.681 * g(wl, 459.0, 26.0, 13.8)
    return np.stack([x, y, z], -1)


_XYZ_TO_SRGB = np.array(
    [[3.240479, -1.537150, -0.498535], [-0.969256, 1.875991, 0.041556], [0.055648, -0.204043, 1.057311]]
)


def spectrum_to_rgb(pairs: np.ndarray) -> np.ndarray:
    """Linear sRGB of a piecewise-linear spectrum (wavelength nm, value), held constant beyond its
    ends over 360-830 nm, normalised so that a constant spectrum of value v gives (v, v, v)."""
    order = np.argsort(pairs[:, 0])
    wl = np.linspace(360.0, 830.0, 941)
    values = np.interp(wl, pairs[order, 0], pairs[order, 1])
    cmf = _cie_xyz(wl)
    rgb = _XYZ_TO_SRGB @ (values[:, None] * cmf).sum(0)
    white = _XYZ_TO_SRGB @ cmf.sum(0)
    return np.maximum(rgb / white, 0.0)  # out-of-gamut spectra: negative channels clamped


def parse_xml(path: str | Path, defines: dict[str, str] | None = None, allow_paths: list[Path] | None = None) -> dict:
    """A Mitsuba XML scene file as a Mitsuba dictionary (``{"type": "scene", ...}``)."""
    path = Path(path)
    reader = _XmlReader(str(path), defines or {}, list(allow_paths or []))
    root = _parse_file(path, str(path))
    version = root.attrs.get("version", "3.0.0")
    if not re.fullmatch(r"[0-9]+(\.[0-9]+){0,2}", version):
        raise SceneError(str(path), f"line {root.line}", f'<scene version="{version}">: not a version number')
    return reader.scene(root, path.parent)


# --------------------------------------------------------------------------- Mitsuba dict -> clrender dict

SHAPES = ("obj", "ply", "serialized", "sphere", "rectangle", "cube", "disk", "cylinder", "instance", "shapegroup")
BSDFS = ("diffuse", "conductor", "roughconductor", "dielectric", "roughdielectric", "thindielectric", "plastic",
         "roughplastic", "twosided", "mask", "blendbsdf", "bumpmap", "normalmap", "principled", "hair", "measured",
         "null", "pplastic", "polarizer", "retarder", "circular", "principledthin")  # fmt: skip
EMITTERS = ("area", "point", "spot", "directional", "constant", "envmap", "projector", "sunsky", "directionalarea")
SENSORS = ("perspective", "thinlens", "orthographic", "radiancemeter", "irradiancemeter", "batch")
INTEGRATORS = ("path", "direct", "moment", "volpath", "volpathmis", "aov", "depth", "stokes", "prb", "ptracer")
DISK_SEGMENTS = 128  # disks and cylinders become 128-gons and strips: area within 0.04 %
# A disk's 128-gon is cut into this many concentric rings of triangles about as wide as long,
# not a fan: a fan's slivers all meet at the centre, where every one of their boxes overlaps,
# so a ray there tests most of them. The floor disk of tests/data/mitsuba/shapes.xml, path
# tracer, 8 lanes, AMD EPYC AVX2, time against the fan (ab_commits --pairs 9, runs of 5 %
# noise): 2 rings 1.02, 3 0.93, 4 0.91 and 0.98, 8 0.95, 16 1.00.
DISK_RINGS = 4


def disk_rings(segments: int, rings: int) -> dict:
    """The unit disk's regular `segments`-gon (at z = 0, normal +z) triangulated in `rings`
    concentric rings: ring k (radius 1 - k / rings) has about segments * radius vertices, and
    each annulus between two rings is zipped by angle; the centre closes the last one. The
    outline, so the surface, is the fan's."""
    radii = 1.0 - np.arange(rings) / rings
    counts = [segments] + [max(6, round(segments * r)) for r in radii[1:]]
    verts, starts, angles = [], [], []
    for r, m in zip(radii, counts, strict=True):
        a = 2 * np.pi * np.arange(m) / m
        starts.append(len(verts))
        angles.append(a)
        verts.extend(np.c_[r * np.cos(a), r * np.sin(a), np.zeros(m)].tolist())
    centre = len(verts)
    verts.append([0.0, 0.0, 0.0])
    tris = []
    for k in range(rings - 1):
        # Walk the outer ring (o) and the inner one (i) together, always advancing the one
        # whose next vertex comes first by angle (a full turn each), counter-clockwise from +z.
        (so, ao), (si, ai) = (starts[k], angles[k]), (starts[k + 1], angles[k + 1])
        mo, mi = len(ao), len(ai)
        io = ii = 0
        while io < mo or ii < mi:
            next_o = ao[io + 1] if io + 1 < mo else 2 * np.pi
            next_i = ai[ii + 1] if ii + 1 < mi else 2 * np.pi
            if ii >= mi or (io < mo and next_o <= next_i):
                tris.append([so + io, so + (io + 1) % mo, si + ii % mi])
                io += 1
            else:
                tris.append([so + io % mo, si + (ii + 1) % mi, si + ii])
                ii += 1
    last, m = starts[-1], counts[-1]
    tris.extend([centre, last + j, last + (j + 1) % m] for j in range(m))
    return {"vertices": verts, "triangles": tris}


def _disk_as_plane(m: np.ndarray, material: dict) -> bool:
    """A disk goes to the device as a bounded plane where that is exact: scaled uniformly (a
    circle), not emitting (planes are no lights) and untextured (a plane's uv is not the disk's
    polar one); else it is tessellated."""
    textured = _has_key(material, "texture") or _has_key(material, "procedural")
    return tf.uniform_scale(m) is not None and not _has_key(material, "emission") and not textured


def _has_key(table: dict, key: str) -> bool:
    """Whether a material table, or a part of a blend, sets key."""
    return key in table or any(isinstance(v, dict) and _has_key(v, key) for v in table.values())


def _kind(value: dict) -> str:
    if "__kind__" in value:
        return value["__kind__"]
    t = value.get("type")
    for kind, names in (
        ("shape", SHAPES),
        ("bsdf", BSDFS),
        ("emitter", EMITTERS),
        ("sensor", SENSORS),
        ("integrator", INTEGRATORS),
    ):
        if t in names:
            return kind
    if t in ("bitmap", "checkerboard", "mesh_attribute", "volume"):
        return "texture"
    if t in ("hdrfilm", "specfilm"):
        return "film"
    if t in ("independent", "stratified", "multijitter", "ldsampler", "orthogonal"):
        return "sampler"
    return "unknown"


def _matrix(value: Any) -> np.ndarray:
    if isinstance(value, dict) and "matrix4x4" in value:
        value = value["matrix4x4"]
    elif hasattr(value, "matrix"):  # mi.ScalarTransform4f
        value = np.array(value.matrix)
    m = np.asarray(value, np.float64)
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise ValueError(f"a 4x4 matrix, got shape {m.shape}")
    return m


class _Converter:
    def __init__(self, source: str, base_dir: Path) -> None:
        self.source, self.base_dir = source, Path(base_dir)
        self.warnings: list[str] = []
        self.materials: dict[str, dict] = {}
        self.shapes: list[dict] = []
        self.lights: list[dict] = []
        self.render: dict[str, Any] = {"method": "path"}
        self.camera: dict[str, Any] | None = None
        self.environment: dict[str, Any] | None = None

    # -- messages
    def where(self, obj: dict) -> str:
        return obj.get("__line__", self.source)

    def warn(self, obj: dict, text: str) -> None:
        self.warnings.append(f"{self.where(obj)}: {text}")

    def error(self, obj: dict, text: str) -> SceneError:
        where = obj.get("__line__", "")
        return SceneError(self.source, where.split(":", 1)[-1] if where else "", text)

    # -- values
    def number(self, obj: dict, key: str, default: float) -> float:
        v = obj.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.error(obj, f"{obj.get('type')} '{key}': must be a number, got {v!r}")
        return float(v)

    def color(self, obj: dict, key: str, default: Any) -> Any:
        """A colour as clrender takes it: a number, [r, g, b] or a texture table."""
        v = obj.get(key, default)
        if isinstance(v, bool):
            raise self.error(obj, f"{obj.get('type')} '{key}': must be a colour, got {v!r}")
        if isinstance(v, int | float):
            return float(v)
        if isinstance(v, list | tuple) and len(v) == 3:
            return [float(x) for x in v]
        if isinstance(v, dict):
            t = v.get("type")
            if t in ("rgb", "spectrum"):
                value = v.get("value")
                return [float(x) for x in value] if isinstance(value, list | tuple) else float(value)
            if t == "bitmap":
                return self.bitmap(v)
            if t == "checkerboard":
                c0, c1 = self.color(v, "color0", 0.4), self.color(v, "color1", 0.2)
                if isinstance(c0, dict) or isinstance(c1, dict):
                    raise self.error(v, "checkerboard: nested textures are not supported")
                return {"procedural": "checker", "checks": 2, "colors": [c0, c1], **self.to_uv(v)}
            self.warn(v, f"texture type '{t}' is not supported (rendered as 0.5)")
            return 0.5
        raise self.error(obj, f"{obj.get('type')} '{key}': not a colour: {v!r}")

    def bitmap(self, v: dict) -> dict:
        name = v.get("filename")
        if not isinstance(name, str):
            raise self.error(v, "bitmap needs a 'filename'")
        base = self.folder_of(v, name)
        path = (base / name) if not Path(name).is_absolute() else Path(name)
        out: dict[str, Any] = {
            "texture": os.path.relpath(path, self.base_dir) if not Path(name).is_absolute() else name
        }
        filt = v.get("filter_type", "bilinear")
        out["filter"] = {"bilinear": "bilinear", "nearest": "nearest"}.get(filt, "bilinear")
        wrap = v.get("wrap_mode", "repeat")
        out["wrap"] = {"repeat": "repeat", "clamp": "clamp", "mirror": "mirror"}.get(wrap, "repeat")
        if v.get("raw", False):
            out["srgb"] = False
        return {**out, **self.to_uv(v)}

    def to_uv(self, v: dict) -> dict:
        """A texture's to_uv as clrender's uv scale and offset (a rotation or shear: warning)."""
        if "to_uv" not in v:
            return {}
        m = _matrix(v["to_uv"])
        if abs(m[0, 1]) > 1e-9 or abs(m[1, 0]) > 1e-9:
            self.warn(v, f"texture '{v.get('type')}': a rotated or sheared to_uv is rendered with its scale only")
        return {"scale": [float(m[0, 0]), float(m[1, 1])], "offset": [float(m[0, 3]), float(m[1, 3])]}

    def ior(self, obj: dict, key: str, default: float) -> float:
        v = obj.get(key, default)
        if isinstance(v, str):
            if v.lower() not in IOR:
                raise self.error(
                    obj, f"{obj.get('type')} '{key}': unknown material '{v}' (known: {', '.join(sorted(IOR))})"
                )
            return IOR[v.lower()]
        return self.number(obj, key, default)

    # -- plugins
    def material(self, bsdf: dict | None, name_hint: str) -> dict:
        """A clrender material table for a Mitsuba bsdf (None: Mitsuba's default, diffuse 0.5)."""
        if bsdf is None:
            return {"type": "diffuse", "reflectance": 0.5}
        t = bsdf.get("type")
        two_sided, opacity = False, 1.0
        while t in ("twosided", "mask", "bumpmap", "normalmap", "blendbsdf"):
            inner = [v for k, v in bsdf.items() if isinstance(v, dict) and _kind(v) == "bsdf"]
            if t == "twosided":
                two_sided = True
            elif t == "mask":
                value = self.color(bsdf, "opacity", 0.5)
                if isinstance(value, dict):
                    self.warn(bsdf, "bsdf 'mask': a textured opacity is rendered as its mean 0.5")
                    value = 0.5
                opacity *= float(np.mean(value))
            elif t == "blendbsdf":
                if len(inner) != 2:
                    raise self.error(bsdf, f"bsdf 'blendbsdf' needs two nested bsdfs, got {len(inner)}")
                weight = self.color(bsdf, "weight", 0.5)
                if isinstance(weight, dict):
                    self.warn(bsdf, "bsdf 'blendbsdf': a textured weight is rendered as 0.5")
                    weight = 0.5
                parts = [self.material(b, name_hint) for b in inner]
                if any(p.get("type") == "blend" for p in parts):
                    self.warn(bsdf, "bsdf 'blendbsdf': a blend inside a blend is rendered as its first bsdf")
                    parts = [p["bsdf_0"] if p.get("type") == "blend" else p for p in parts]
                if sum(any(isinstance(v, dict) for v in p.values()) for p in parts) > 1:
                    self.warn(bsdf, "bsdf 'blendbsdf': both parts are textured; rendered as its first bsdf")
                    bsdf, t = inner[0], inner[0].get("type")
                    continue
                for p in parts:
                    p["two_sided"] = p.get("two_sided", False) or two_sided
                m = {"type": "blend", "weight": float(np.mean(weight)), "bsdf_0": parts[0], "bsdf_1": parts[1]}
                if opacity < 1.0:
                    m["opacity"] = opacity
                return m
            else:
                self.warn(bsdf, f"bsdf '{t}': the map is not supported (rendered without it)")
            if not inner:
                raise self.error(bsdf, f"bsdf '{t}' needs a nested bsdf")
            bsdf, t = inner[0], inner[0].get("type")
        if t == "diffuse":
            m = {"type": "diffuse", "reflectance": self.color(bsdf, "reflectance", 0.5)}
        elif t in ("conductor", "roughconductor"):
            m = {"type": t, "specular_reflectance": self.color(bsdf, "specular_reflectance", 1.0)}
            material = bsdf.get("material", "none")
            if "eta" in bsdf or "k" in bsdf:
                if material != "none":
                    raise self.error(bsdf, f"bsdf '{t}': give either material or eta and k, not both")
                m["eta"], m["k"] = self.color(bsdf, "eta", 0.0), self.color(bsdf, "k", 1.0)
                if isinstance(m["eta"], dict) or isinstance(m["k"], dict):
                    raise self.error(bsdf, f"bsdf '{t}': textured eta or k are not supported")
            elif material != "none":
                if material not in CONDUCTORS:
                    raise self.error(bsdf, f"bsdf '{t}': unknown conductor '{material}'")
                m["material"] = material
            if t == "roughconductor":
                m.update(self.microfacet(bsdf))
        elif t in ("dielectric", "roughdielectric", "thindielectric"):
            m = {
                "type": t,
                "int_ior": self.ior(bsdf, "int_ior", IOR["bk7"]),
                "ext_ior": self.ior(bsdf, "ext_ior", IOR["air"]),
                "specular_reflectance": self.color(bsdf, "specular_reflectance", 1.0),
                "specular_transmittance": self.color(bsdf, "specular_transmittance", 1.0),
            }
            if t == "roughdielectric":
                m.update(self.microfacet(bsdf))
        elif t in ("plastic", "roughplastic"):
            m = {
                "type": t,
                "diffuse_reflectance": self.color(bsdf, "diffuse_reflectance", 0.5),
                "specular_reflectance": self.color(bsdf, "specular_reflectance", 1.0),
                "int_ior": self.ior(bsdf, "int_ior", IOR["polypropylene"]),
                "ext_ior": self.ior(bsdf, "ext_ior", IOR["air"]),
                "nonlinear": bool(bsdf.get("nonlinear", False)),
            }
            if isinstance(m["specular_reflectance"], dict):
                self.warn(bsdf, f"bsdf '{t}': a textured specular_reflectance is rendered as 1")
                m["specular_reflectance"] = 1.0
            if t == "roughplastic":
                m.update(self.microfacet(bsdf, anisotropic=False))
        else:
            self.warn(bsdf, f"bsdf type '{t}' is not supported (rendered as diffuse 0.5)")
            m = {"type": "diffuse", "reflectance": 0.5}
        if two_sided:
            m["two_sided"] = True
        if opacity < 1.0:
            m["opacity"] = opacity
        return m

    def microfacet(self, bsdf: dict, anisotropic: bool = True) -> dict:
        """alpha and distribution of a rough plugin (Mitsuba's defaults: beckmann, 0.1)."""
        distribution = bsdf.get("distribution", "beckmann")
        if distribution not in ("beckmann", "ggx"):
            raise self.error(bsdf, f"bsdf '{bsdf.get('type')}': distribution '{distribution}' is not beckmann or ggx")
        if "alpha_u" in bsdf or "alpha_v" in bsdf:
            if not anisotropic:
                raise self.error(bsdf, f"bsdf '{bsdf.get('type')}' has no anisotropic form (as in Mitsuba)")
            if "alpha" in bsdf or "alpha_u" not in bsdf or "alpha_v" not in bsdf:
                raise self.error(bsdf, f"bsdf '{bsdf.get('type')}': give either alpha or both alpha_u and alpha_v")
            au, av = (max(min(self.number(bsdf, k, 0.1), 1.0), 1e-4) for k in ("alpha_u", "alpha_v"))
            return {"alpha_u": au, "alpha_v": av, "distribution": distribution}
        else:
            alpha = self.number(bsdf, "alpha", 0.1)
        return {"alpha": max(min(alpha, 1.0), 1e-4), "distribution": distribution}

    def children(self, obj: dict, kind: str) -> list[dict]:
        return [v for k, v in obj.items() if not k.startswith("_") and isinstance(v, dict) and _kind(v) == kind]

    def shape(self, obj: dict, to_world: np.ndarray | None = None) -> None:
        t = obj.get("type")
        m = _matrix(obj["to_world"]) if "to_world" in obj else np.eye(4)
        if to_world is not None:
            m = to_world @ m
        bsdfs = self.children(obj, "bsdf")
        emitters = self.children(obj, "emitter")
        if t == "shapegroup":
            return  # declared for instances only
        if t == "instance":
            groups = [v for v in obj.values() if isinstance(v, dict) and v.get("type") == "shapegroup"]
            if not groups:
                raise self.error(obj, "instance needs a <ref> to a shapegroup")
            for s in self.children(groups[0], "shape"):
                self.shape(s, m)
            return
        key = bsdfs[0].get("__id__") if bsdfs else None
        if not bsdfs and emitters:  # Mitsuba gives an emitter without a bsdf a black diffuse one
            material = {"type": "diffuse", "reflectance": 0.0}
        else:
            material = self.material(bsdfs[0] if bsdfs else None, key or "")
        for e in emitters:
            if e.get("type") != "area":
                raise self.error(e, f"a shape's emitter must be 'area', got '{e.get('type')}'")
            material = {**material, "emission": self.color(e, "radiance", 1.0)}
            if material.get("type") not in (None, "whitted", "diffuse", "conductor", "roughconductor"):
                self.warn(e, "an area emitter on a dielectric: the emitter is rendered, the dielectric not")
                material = {"type": "diffuse", "reflectance": 0.0, "emission": material["emission"]}
        flip = bool(obj.get("flip_normals", False))
        if flip and t == "sphere":
            self.warn(obj, "sphere: flip_normals is not supported (ignored)")
        shape: dict[str, Any]
        if t == "sphere":
            c = np.array(obj.get("center", [0.0, 0.0, 0.0]), float)
            r = self.number(obj, "radius", 1.0)
            scales = np.linalg.norm(m[:3, :3], axis=0)
            if not np.allclose(scales, scales[0], rtol=1e-6):
                self.warn(obj, f"sphere: non-uniform scale {scales.round(4).tolist()} rendered as their mean")
            rotated = not np.allclose(m[:3, :3] / scales.mean(), np.eye(3), atol=1e-6)
            if rotated and _has_key(material, "alpha_u"):
                self.warn(obj, "sphere: the tangents of an anisotropic bsdf are rendered unrotated (about z)")
            shape = {
                "type": "sphere",
                "center": (m[:3, :3] @ c + m[:3, 3]).tolist(),
                "radius": float(r * scales.mean()),
            }
        elif t == "rectangle":
            p = lambda x, y: m[:3, :3] @ [x, y, 0.0] + m[:3, 3]  # noqa: E731
            corner = p(-1, -1)
            shape = {"type": "quad", "corner": corner.tolist(), "edge_u": (p(1, -1) - corner).tolist(),
                     "edge_v": (p(-1, 1) - corner).tolist()}  # fmt: skip
        elif t == "cube":
            shape = {"type": "box", "min": [-1, -1, -1], "max": [1, 1, 1], "transform": [{"matrix": m.tolist()}]}
        elif t == "disk" and _disk_as_plane(m, material):
            # Exact: a plane bounded by the disk's circle (its normal local +z, flipped by
            # flip_normals), not a 128-gon of triangles (shapes.xml's floor: 512 triangles).
            normal = tf.apply_normals(m, np.array([0.0, 0.0, 1.0]))
            shape = {"type": "plane", "point": m[:3, 3].tolist(), "normal": (-normal if flip else normal).tolist(),
                     "radius": float(tf.uniform_scale(m))}  # fmt: skip
        elif t in ("disk", "cylinder"):
            shape = {"type": "mesh", **self.tessellate(obj, t), "transform": [{"matrix": m.tolist()}]}
        elif t == "obj":
            name = self.filename(obj)
            shape = {"type": "mesh", "filename": name, "transform": [{"matrix": m.tolist()}]}
            # Mitsuba's meshes without normals get angle-weighted vertex normals, unless flat.
            shape["face_normals" if obj.get("face_normals", False) else "smooth_normals"] = True
        elif t in ("ply", "serialized"):
            path = resolve_input(self.source, f"{self.where(obj)} filename", self.filename(obj), self.base_dir)
            reader = read_ply if t == "ply" else lambda p: read_serialized(p, int(obj.get("shape_index", 0)))
            try:
                verts, faces, normals, uvs = reader(path)
            except (ValueError, struct.error, zlib.error, OSError) as err:
                raise self.error(obj, f"{t} '{path.name}': {err}") from None
            shape = {"type": "mesh", "vertices": verts.tolist(), "triangles": faces.tolist(),
                     "transform": [{"matrix": m.tolist()}]}  # fmt: skip
            if not obj.get("face_normals", False):
                shape.update({"normals": normals.tolist()} if normals is not None else {"smooth_normals": True})
            if uvs is not None:
                shape["uvs"] = uvs.tolist()
        else:
            self.warn(obj, f"shape type '{t}' is not supported (skipped)")
            return
        shape["material"] = material
        if flip and shape["type"] not in ("sphere", "plane"):
            shape["flip_normals"] = True
        self.shapes.append(shape)

    def filename(self, obj: dict) -> str:
        name = obj.get("filename")
        if not isinstance(name, str):
            raise self.error(obj, f"{obj.get('type')} needs a 'filename'")
        base = self.folder_of(obj, name)
        return os.path.relpath(base / name, self.base_dir) if not Path(name).is_absolute() else name

    def folder_of(self, obj: dict, name: str) -> Path:
        """Where the file an object names is: beside its XML file, else in a <path> folder."""
        base = Path(obj.get("__base__", self.base_dir))
        return find(name, [base, *(Path(p) for p in obj.get("__search__", []))])

    def tessellate(self, obj: dict, t: str) -> dict:
        n = DISK_SEGMENTS
        if t == "disk":
            return disk_rings(n, DISK_RINGS)
        else:
            a = 2 * np.pi * np.arange(n) / n
            r = self.number(obj, "radius", 1.0)
            p0, p1 = np.array(obj.get("p0", [0, 0, 0]), float), np.array(obj.get("p1", [0, 0, 1]), float)
            axis = p1 - p0
            u = np.cross(axis, [1, 0, 0] if abs(axis[0]) < 0.9 * np.linalg.norm(axis) else [0, 1, 0])
            u = u / np.linalg.norm(u)
            v = np.cross(axis / np.linalg.norm(axis), u)
            radial = np.cos(a)[:, None] * u + np.sin(a)[:, None] * v
            verts = np.vstack([p0 + r * radial, p1 + r * radial])
            tris = [t for i in range(n) for t in ([i, (i + 1) % n, n + i], [(i + 1) % n, n + (i + 1) % n, n + i])]
            # The analytic cylinder's shading normal is its radial one: the strip interpolates it.
            return {"vertices": verts.tolist(), "triangles": tris, "normals": np.vstack([radial, radial]).tolist()}

    def emitter(self, obj: dict) -> None:
        t = obj.get("type")
        m = _matrix(obj["to_world"]) if "to_world" in obj else np.eye(4)
        if t == "point":
            pos = obj.get("position", (m[:3, 3]).tolist())
            self.lights.append(
                {"type": "point", "position": [float(x) for x in pos], "intensity": self.color(obj, "intensity", 1.0)}
            )
        elif t == "spot":  # it shines along its local +z
            pos, axis = m[:3, 3], m[:3, 2]
            cutoff = self.number(obj, "cutoff_angle", 20.0)
            self.lights.append(
                {
                    "type": "spot",
                    "position": pos.tolist(),
                    "look_at": (pos + axis).tolist(),
                    "intensity": self.color(obj, "intensity", 1.0),
                    "cutoff_angle": cutoff,
                    "beam_width": self.number(obj, "beam_width", 0.75 * cutoff),
                }
            )
        elif t == "directional":
            d = obj.get("direction", (m[:3, 2]).tolist())
            self.lights.append(
                {
                    "type": "directional",
                    "direction": [float(x) for x in d],
                    "irradiance": self.color(obj, "irradiance", 1.0),
                }
            )
        elif t == "constant":
            radiance = self.color(obj, "radiance", 1.0)
            if isinstance(radiance, dict):
                raise self.error(obj, "emitter 'constant': a textured radiance is not supported")
            self.render["background"] = radiance
        elif t == "envmap":
            name = self.filename(obj)
            env = {"type": "latlong", "file": name, "scale": self.number(obj, "scale", 1.0), "poles": True}
            r = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0)  # a scale does not change directions
            if np.allclose(r @ r.T, np.eye(3), atol=1e-5) and np.linalg.det(r) > 0:
                if not np.allclose(r, np.eye(3), atol=1e-9):
                    env["rotation"] = r.tolist()
            else:
                self.warn(obj, "emitter 'envmap': a to_world that shears or mirrors is rendered unrotated")
            self.environment = env
        elif t == "area":
            raise self.error(obj, "an 'area' emitter belongs inside a <shape>")
        else:
            self.warn(obj, f"emitter type '{t}' is not supported (skipped)")

    def sensor(self, obj: dict) -> None:
        t = obj.get("type")
        if t not in ("perspective", "thinlens", "orthographic"):
            raise self.error(obj, f"sensor type '{t}' is not supported (perspective, thinlens and orthographic are)")
        films = self.children(obj, "film")
        film = films[0] if films else {}
        width, height = int(film.get("width", 768)), int(film.get("height", 576))
        crop = None
        if any(k in film for k in ("crop_offset_x", "crop_offset_y", "crop_width", "crop_height")):
            ox, oy = int(film.get("crop_offset_x", 0)), int(film.get("crop_offset_y", 0))
            crop = [ox, oy, int(film.get("crop_width", width - ox)), int(film.get("crop_height", height - oy))]
        filters = [v for v in film.values() if isinstance(v, dict) and v.get("type") not in (None,)]
        rfilter = next((f for f in filters if _kind(f) in ("rfilter", "unknown")), None)
        if rfilter is not None and rfilter.get("type") != "box":
            self.warn(rfilter, f"rfilter '{rfilter.get('type')}' is rendered with a box filter")
        elif rfilter is None and films:
            self.warn(film, "the film's default gaussian filter is rendered with a box filter")
        m = _matrix(obj["to_world"]) if "to_world" in obj else np.eye(4)
        eye, forward, up, left = m[:3, 3], m[:3, 2], m[:3, 1], m[:3, 0]
        if np.dot(np.cross(up, forward), left) < 0:
            self.warn(obj, "sensor to_world mirrors the image (a negative scale): rendered unmirrored")
        if t == "orthographic":
            # Mitsuba's view: x in [-1, 1], y in [-1/aspect, 1/aspect] of the camera's frame, scaled
            # by to_world; its columns then carry that scale, their direction the frame's axes.
            size = [2 * float(np.linalg.norm(left)), 2 * float(np.linalg.norm(up)) * height / width]
            self.camera = {
                "eye": eye.tolist(),
                "look_at": (eye + forward / np.linalg.norm(forward)).tolist(),
                "up": (up / np.linalg.norm(up)).tolist(),
                "projection": "orthographic",
                "ortho_size": size,
                "width": width,
                "height": height,
            }
            if crop is not None:
                self.camera["crop"] = crop
            self.sampling(obj)
            return
        fov = self.number(obj, "fov", 0.0) if "fov" in obj else None
        if fov is None:
            focal = str(obj.get("focal_length", "50mm")).removesuffix("mm")
            fov = math.degrees(2 * math.atan(36.0 / (2 * float(focal))))
            axis = "x"
        else:
            axis = obj.get("fov_axis", "x")
        t_half = math.tan(math.radians(fov) / 2)
        if axis == "smaller":
            axis = "x" if width <= height else "y"
        elif axis == "larger":
            axis = "x" if width >= height else "y"
        if axis == "x":
            t_half *= height / width
        elif axis == "diagonal":
            t_half *= height / math.hypot(width, height)
        elif axis != "y":
            raise self.error(obj, f"sensor fov_axis must be x, y, smaller, larger or diagonal, got {axis!r}")
        cam = {
            "eye": eye.tolist(),
            "look_at": (eye + forward / np.linalg.norm(forward)).tolist(),
            "up": up.tolist(),
            "fov": math.degrees(2 * math.atan(t_half)),
            "width": width,
            "height": height,
        }
        if crop is not None:
            cam["crop"] = crop
        if t == "thinlens":
            cam["aperture"] = self.number(obj, "aperture_radius", 0.0)
            cam["focus_distance"] = self.number(obj, "focus_distance", 1.0)
        self.camera = cam
        self.sampling(obj)

    def sampling(self, obj: dict) -> None:
        """The sensor's sampler: clrender's nearest, and the spp."""
        samplers = self.children(obj, "sampler")
        if samplers:
            s = samplers[0]
            kind = {"independent": "independent", "stratified": "stratified", "multijitter": "stratified",
                    "ldsampler": "sobol", "orthogonal": "stratified"}.get(s.get("type"))  # fmt: skip
            if kind is None:
                self.warn(s, f"sampler '{s.get('type')}' is rendered with the independent sampler")
                kind = "independent"
            self.render["sampler"] = kind
            self.render["spp"] = int(s.get("sample_count", 4))
        else:
            self.render["spp"] = 4

    def integrator(self, obj: dict) -> None:
        t = obj.get("type")
        if t == "moment":
            inner = self.children(obj, "integrator")
            if inner:
                self.integrator(inner[0])
            return
        if t == "direct":
            self.render["max_depth"] = 2
            return
        if t not in ("path", "volpath", "volpathmis"):
            self.warn(obj, f"integrator '{t}' is rendered with clrender's path tracer")
        elif t != "path":
            self.warn(obj, f"integrator '{t}': participating media are not supported (rendered as 'path')")
        depth = int(obj.get("max_depth", -1))
        if depth < 0 or depth > 64:
            if depth < 0:
                self.warn(obj, "integrator max_depth -1 (unlimited) is rendered with max_depth 64")
            depth = 64
        self.render["max_depth"] = max(depth, 1)
        self.render["rr_depth"] = max(1, min(int(obj.get("rr_depth", 5)), 64))
        if obj.get("hide_emitters", False):
            self.render["hide_emitters"] = True

    def resolve_refs(self, d: dict) -> dict:
        """``{"type": "ref", "id": name}`` (load_dict's references) replaced by the named
        top-level object (XML <ref>s are resolved while parsing)."""
        named = {k: v for k, v in d.items() if isinstance(v, dict) and v.get("type") != "ref"}
        named.update({v["__id__"]: v for v in d.values() if isinstance(v, dict) and "__id__" in v})

        def walk(value: Any, depth: int = 0) -> Any:
            if depth > 64:
                raise SceneError(self.source, "", "objects nested more than 64 deep")
            if isinstance(value, dict):
                if value.get("type") == "ref":
                    ident = value.get("id")
                    if not isinstance(ident, str) or ident not in named:
                        raise self.error(value, f"reference to '{ident}', which the scene does not define")
                    return named[ident]
                return {k: walk(v, depth + 1) for k, v in value.items()}
            return value

        return walk(d)

    def scene(self, d: dict) -> dict:
        d = self.resolve_refs(d)
        for key, value in d.items():
            if key.startswith("_") or key == "type":
                continue  # _notes (../shared/peers' convention), __line__ and the like
            if not isinstance(value, dict):
                self.warnings.append(f"{self.where(d)}: scene property '{key}' ignored")
                continue
            kind = _kind(value)
            handler = {
                "shape": self.shape,
                "emitter": self.emitter,
                "sensor": self.sensor,
                "integrator": self.integrator,
            }.get(kind)
            if handler is not None:
                try:
                    handler(value)
                except (TypeError, ValueError, KeyError, IndexError, AttributeError, OverflowError) as err:
                    # A value of the wrong type or shape somewhere inside the plugin: its line.
                    raise self.error(
                        value, f"{kind} '{value.get('type')}' ('{key}'): bad value ({' '.join(str(err).split())[:100]})"
                    ) from None
            elif kind in ("bsdf", "texture"):
                continue  # named for <ref>s: used where referenced
            else:
                self.warn(value, f"{kind} '{value.get('type')}' is not supported (skipped)")
        if self.camera is None:
            raise SceneError(self.source, "", "the scene has no sensor (a perspective camera is needed)")
        out = {"camera": self.camera, "render": self.render, "shapes": self.shapes, "lights": self.lights}
        if self.environment is not None:
            out["environment"] = self.environment
            self.render.pop("background", None)
        return out


def convert(d: dict, source: str = "<dict>", base_dir: str | Path = ".") -> tuple[dict, list[str]]:
    """A Mitsuba scene dictionary as clrender's, and one warning line per substitution made."""
    if not isinstance(d, dict) or d.get("type") != "scene":
        raise SceneError(source, "", "a Mitsuba scene dictionary has type 'scene'")
    try:
        c = _Converter(source, Path(base_dir))
        return c.scene(d), c.warnings
    except ValueError as err:
        raise SceneError(source, "", f"bad value: {err}") from None


# --------------------------------------------------------------------------- mesh files


def read_ply(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Vertices, triangles (polygons fanned), normals and uvs of a PLY file (ASCII or binary)."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise ValueError("not a PLY file (no 'ply' ... 'end_header')")
    header = data[:end].decode("ascii", "replace").splitlines()
    body = data[data.index(b"\n", end) + 1 :]
    fmt = next((ln.split()[1] for ln in header if ln.startswith("format")), None)
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ValueError(f"unknown PLY format {fmt!r}")
    types = {"char": "i1", "uchar": "u1", "short": "i2", "ushort": "u2", "int": "i4", "uint": "u4", "float": "f4",
             "double": "f8", "int8": "i1", "uint8": "u1", "int16": "i2", "uint16": "u2", "int32": "i4",
             "uint32": "u4", "float32": "f4", "float64": "f8"}  # fmt: skip
    elements: list[tuple[str, int, list]] = []
    for ln in header:
        parts = ln.split()
        if parts[:1] == ["element"]:
            elements.append((parts[1], int(parts[2]), []))
        elif parts[:1] == ["property"] and elements:
            if parts[1] == "list":
                elements[-1][2].append((parts[4], "list", types[parts[2]], types[parts[3]]))
            else:
                elements[-1][2].append((parts[2], types[parts[1]]))
    order = "<" if fmt == "binary_little_endian" else ">"
    tokens = body.split() if fmt == "ascii" else None
    pos = 0
    verts = faces = normals = uvs = None
    for name, count, props in elements:
        if any(len(p) == 4 for p in props):  # a list property: faces
            polys = []
            for _ in range(count):
                row = []
                for p in props:
                    if len(p) == 4:
                        if tokens is not None:
                            n = int(tokens[pos])
                            pos += 1  # noqa: E702
                            row = [int(t) for t in tokens[pos : pos + n]]
                            pos += n  # noqa: E702
                        else:
                            cnt_t, idx_t = np.dtype(order + p[2]), np.dtype(order + p[3])
                            n = int(np.frombuffer(body, cnt_t, 1, pos)[0])
                            pos += cnt_t.itemsize  # noqa: E702
                            row = np.frombuffer(body, idx_t, n, pos).tolist()
                            pos += n * idx_t.itemsize  # noqa: E702
                    else:
                        if tokens is not None:
                            pos += 1
                        else:
                            pos += np.dtype(p[1]).itemsize
                polys.append(row)
            if name == "face":
                faces = np.array(
                    [[poly[0], poly[i], poly[i + 1]] for poly in polys for i in range(1, len(poly) - 1)], np.int64
                )
            continue
        dtype = np.dtype([(p[0], order + p[1]) for p in props])
        if tokens is not None:
            table = np.array([float(t) for t in tokens[pos : pos + count * len(props)]]).reshape(count, len(props))
            pos += count * len(props)
            cols = {p[0]: table[:, i] for i, p in enumerate(props)}
        else:
            arr = np.frombuffer(body, dtype, count, pos)
            pos += count * dtype.itemsize
            cols = {p[0]: arr[p[0]].astype(np.float64) for p in props}
        if name == "vertex":
            verts = np.c_[cols["x"], cols["y"], cols["z"]]
            if {"nx", "ny", "nz"} <= set(cols):
                normals = np.c_[cols["nx"], cols["ny"], cols["nz"]]
            for u, v in (("u", "v"), ("s", "t"), ("texture_u", "texture_v")):
                if u in cols and v in cols:
                    uvs = np.c_[cols[u], cols[v]]
    if verts is None or faces is None or not len(faces):
        raise ValueError("no vertices or no faces")
    return verts, faces, normals, uvs


def read_serialized(path: Path, index: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Mesh ``index`` of a Mitsuba .serialized file (format 0x041C, versions 3 and 4)."""
    with open(path, "rb") as f:
        data = f.read()
    count = struct.unpack_from("<I", data, len(data) - 4)[0]
    if not 0 <= index < count or count > 1 << 20:
        raise ValueError(f"shape_index {index} out of range (the file holds {count} meshes)")
    # The table of mesh offsets before the count: 64-bit in version 4 files, 32-bit in version 3.
    _, first_version = struct.unpack_from("<HH", data, 0)
    wide = first_version >= 4
    offsets = struct.unpack_from(f"<{count}{'Q' if wide else 'I'}", data, len(data) - 4 - (8 if wide else 4) * count)
    start = offsets[index]
    ident, version = struct.unpack_from("<HH", data, start)
    if ident != 0x041C or version not in (3, 4):
        raise ValueError(f"not a Mitsuba serialized mesh (header {ident:#06x}, version {version})")
    raw = zlib.decompressobj().decompress(data[start + 4 :], 1 << 31)
    flags = struct.unpack_from("<I", raw, 0)[0]
    at = 4
    if version == 4:
        at = raw.index(b"\x00", at) + 1  # the mesh's name
    nv, nt = struct.unpack_from("<QQ", raw, at)
    at += 16
    real = np.float64 if flags & 0x2000 else np.float32

    def take(n: int, width: int, dtype) -> np.ndarray:
        nonlocal at
        a = np.frombuffer(raw, dtype, n * width, at).reshape(n, width)
        at += a.nbytes
        return a.astype(np.float64) if dtype != np.uint32 and dtype != np.uint64 else a

    verts = take(nv, 3, real)
    normals = take(nv, 3, real) if flags & 0x0001 else None
    uvs = take(nv, 2, real) if flags & 0x0002 else None
    if flags & 0x0008:
        take(nv, 3, real)  # vertex colours: not used
    faces = take(nt, 3, np.uint64 if nv > 0xFFFFFFFF else np.uint32).astype(np.int64)
    return verts, faces, normals, uvs
