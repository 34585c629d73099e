"""Texture maps, uv mappings and environment maps: their scene schema, image loading and the
device records of ``kernels/texture.cl``, ``kernels/envmap.cl`` and ``kernels/maps.cl``.

A material channel (kd, ks, kr, emission; reflectance and specular_reflectance of the Mitsuba
types) is a colour or a texture table::

    kd = { texture = "bricks.png", scale = [4, 4], wrap = "repeat", filter = "bilinear" }
    kd = { procedural = "checker", checks = 8, colors = [0.1, 0.9] }

Bitmaps are read with Pillow (8- and 16-bit sRGB decoded to linear) or as OpenEXR / PFM
(linear), and packed bottom row first into one float4 texel buffer shared with the environment
map. See docs/scene-format.md, "Textures", for every field.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ClrenderError, SceneError
from .imageio import load_image
from .paths import resolve_input
from .validate import Fields, check_number, check_vector, show, suggest

PROCEDURALS = ("checker", "fakesphere", "bricks", "noise", "marble")
TEX_KIND = {"image": 0, "checker": 1, "fakesphere": 2, "bricks": 3, "noise": 4, "marble": 5}
WRAPS = ("repeat", "clamp", "mirror")
FILTERS = ("nearest", "bilinear")
UV_MAPPINGS = ("uv", "planar", "box", "cylindrical", "spherical")
UVMAP_KIND = {name: i for i, name in enumerate(UV_MAPPINGS)}
AXES = ("x", "y", "z")
ENV_TYPES = ("cube", "mirror_ball", "latlong")
CUBE_FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
SLOTS = ("kd", "ks", "kr", "emission")  # the order of a material's int4 in mat_tex
MAX_TEXTURE_SIZE = 16384
MAX_TEXELS = 1 << 28  # all images together: int32 offsets and a sane amount of memory
# The largest texel value: a sun in an HDR sky is ~1e5-1e9; 3e38 turns into Inf once multiplied
# by a throughput or added to a pixel (float32's maximum is 3.4e38).
MAX_TEXEL = 1e18

# Device records (kernels/texture.cl Texture, UvMap; kernels/envmap.cl Environment).
TEXTURE_DTYPE = np.dtype(
    [
        ("image", "<i4", 4),
        ("mode", "<i4", 4),
        ("xform", "<f4", 4),
        ("offset", "<f4", 4),
        ("color0", "<f4", 4),
        ("color1", "<f4", 4),
        ("factor", "<f4", 4),
    ]
)
UVMAP_DTYPE = np.dtype([("q", "<f4", (3, 4)), ("normal", "<f4", (3, 4)), ("info", "<i4", 4)])
ENV_DTYPE = np.dtype([("info", "<i4", 4), ("face", "<i4", (6, 4)), ("rot", "<f4", (3, 4)), ("scale", "<f4", 4)])

# Default colours of the procedures: value 0 -> colors[0], value 1 -> colors[1].
_DEFAULT_COLORS = {
    "checker": ([0.1, 0.1, 0.1], [0.9, 0.9, 0.9]),
    "fakesphere": ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]),
    "bricks": ([0.56, 0.22, 0.12], [0.78, 0.76, 0.7]),  # brick, mortar
    "noise": ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]),
    "marble": ([0.25, 0.25, 0.3], [0.92, 0.9, 0.86]),
}


# --------------------------------------------------------------------------- images


@lru_cache(maxsize=64)
def _load_cached(path: str, mtime_ns: int, size: int, srgb: bool | None) -> np.ndarray:
    pixels = load_image(path, srgb=srgb, max_side=MAX_TEXTURE_SIZE)
    pixels.setflags(write=False)
    return pixels


def load_texture_image(path: Path, srgb: bool | None = None) -> np.ndarray:
    """H x W x 3 float32 linear values, top row first (cached by path, time and size)."""
    st = os.stat(path)
    return _load_cached(str(path), st.st_mtime_ns, st.st_size, srgb)


def read_image(source: str, where: str, name: Any, base_dir: Path, srgb: bool | None) -> tuple[Path, np.ndarray]:
    """Reads the image named ``name`` (relative to the scene's folder) for field ``where``,
    with one-line errors."""
    if not isinstance(name, str):
        raise SceneError(source, where, f"must be a string (an image file name), got {show(name)}")
    path = resolve_input(source, where, name, base_dir)
    if not path.is_file():
        what = "is a folder, not an image file" if path.is_dir() else "no such file"
        raise SceneError(source, where, f"{what} {name!r}")
    try:
        pixels = load_texture_image(path, srgb)
    except ClrenderError as err:
        reason = str(err)
        prefix = f"{path}: "
        raise SceneError(
            source, where, f"{name!r}: {reason[len(prefix) :] if reason.startswith(prefix) else reason}"
        ) from None
    h, w = pixels.shape[:2]
    if max(h, w) > MAX_TEXTURE_SIZE:
        raise SceneError(
            source, where, f"{name!r} is {w}x{h}; textures may be at most {MAX_TEXTURE_SIZE} texels on a side"
        )
    if not np.isfinite(pixels).all():
        raise SceneError(source, where, f"{name!r} holds non-finite values (NaN or Inf)")
    if np.abs(pixels).max(initial=0.0) > MAX_TEXEL:
        raise SceneError(
            source, where, f"{name!r} holds values above {MAX_TEXEL:g}, which overflow float32 once scaled and summed"
        )
    return path, pixels


# --------------------------------------------------------------------------- textures


@dataclass
class TextureRef:
    """One texture a material channel uses (kernels/texture.cl Texture)."""

    kind: str  # "image" or one of PROCEDURALS
    field: str  # where it was declared, for messages
    path: Path | None = None
    pixels: np.ndarray | None = None  # images: H x W x 3 linear, top row first
    srgb: bool | None = None
    wrap: str = "repeat"
    filter: str = "bilinear"
    xform: np.ndarray = field(default_factory=lambda: np.eye(2))  # (u, v) -> (s, t) linear part
    offset: np.ndarray = field(default_factory=lambda: np.zeros(2))
    colors: np.ndarray = field(default_factory=lambda: np.array([[0.0] * 3, [1.0] * 3]))
    factor: np.ndarray = field(default_factory=lambda: np.ones(3))
    params: dict[str, float] = field(default_factory=dict)

    def upper_bound(self) -> np.ndarray:
        """The largest value the texture can take, per channel (for scene-wide decisions such
        as whether a material reflects or emits at all)."""
        if self.kind == "image":
            top = self.pixels.reshape(-1, 3).max(axis=0) if self.pixels.size else np.zeros(3)
        else:
            top = self.colors.max(axis=0)
        return np.asarray(top, np.float64) * self.factor


def _color_value(value: Any, source: str, where: str, hi: float | None) -> np.ndarray:
    """A colour given as [r, g, b] or one number, every channel >= 0 (and <= hi)."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        value = [value] * 3
    rgb = check_vector(value, source, where, size=3)
    if (rgb < 0).any():
        raise SceneError(source, where, f"channels must be >= 0, got {show(value)}")
    if hi is not None and (rgb > hi).any():
        raise SceneError(source, where, f"channels must be <= {hi}, got {show(value)}")
    return rgb


def _pair(f: Fields, key: str, default: float, *, nonzero: bool = False) -> np.ndarray:
    """One number for both axes or [u, v]."""
    value = f.raw(key, default)
    if isinstance(value, int | float) and not isinstance(value, bool):
        out = np.full(2, check_number(value, f.source, f.field(key)))
    else:
        out = check_vector(value, f.source, f.field(key), size=2)
    if nonzero and not out.all():
        raise f.error(key, f"must not be 0 (it would squeeze the texture to a line), got {show(value)}")
    return out


def parse_texture(t: Fields, base_dir: Path, hi: float | None) -> TextureRef:
    """A texture table: ``texture = "file"`` or ``procedural = "name"`` plus options."""
    if t.has("texture") and t.has("procedural"):
        raise t.error("procedural", "cannot be combined with texture (a channel takes one texture)")
    if not t.has("texture") and not t.has("procedural"):
        for key in t.data:  # a misspelt texture or procedural reads better as a did-you-mean
            hint = suggest(key, ("texture", "procedural"))
            if hint:
                raise t.error(key, f"unknown key{hint}")
        raise SceneError(
            t.source, t.path, f'needs texture = "file.png" or procedural = one of {", ".join(PROCEDURALS)}'
        )
    ref = TextureRef(kind="image", field=t.path)
    if t.has("texture"):
        srgb = t.raw("srgb", None)
        if srgb is not None:
            srgb = t.boolean("srgb")
        ref.srgb = srgb
        ref.path, ref.pixels = read_image(t.source, t.field("texture"), t.raw("texture"), base_dir, srgb)
        ref.filter = t.string("filter", "bilinear", choices=FILTERS)
    else:
        ref.kind = t.string("procedural", choices=PROCEDURALS)
        default = _DEFAULT_COLORS[ref.kind]
        colors = t.items("colors", [list(default[0]), list(default[1])])
        if len(colors) != 2:
            raise t.error("colors", f"must hold two colours, got {show(colors)}")
        ref.colors = np.stack(
            [_color_value(c, t.source, f"{t.field('colors')}[{i}]", hi) for i, c in enumerate(colors)]
        )
        ref.params = _procedural_params(t, ref.kind)
    ref.wrap = t.string("wrap", "repeat", choices=WRAPS)
    scale = _pair(t, "scale", 1.0, nonzero=True)
    offset = _pair(t, "offset", 0.0)
    angle = math.radians(t.number("rotate", 0.0))
    c, s = math.cos(angle), math.sin(angle)
    ref.xform = np.array([[c, -s], [s, c]]) @ np.diag(scale)  # scale, then rotate, then offset
    ref.offset = offset
    ref.factor = t.color("factor", 1.0, hi=hi)
    t.done()
    return ref


def _procedural_params(t: Fields, kind: str) -> dict[str, float]:
    p: dict[str, float] = {}
    if kind == "checker":
        p["checks"] = t.integer("checks", 8, lo=1, hi=4096)
    elif kind == "bricks":
        p["rows"] = t.integer("rows", 4, lo=1, hi=1024)
        p["columns"] = t.integer("columns", 2, lo=1, hi=1024)
        mortar = t.number("mortar", 0.02, lo=0.0)
        widest = max(p["rows"], p["columns"])
        if mortar * widest >= 1.0:
            raise t.error("mortar", f"must be thinner than a brick (< 1/{widest} = {1 / widest:g}), got {mortar:g}")
        p["mortar"] = mortar
    elif kind in ("noise", "marble"):
        p["frequency"] = t.integer("frequency", 8 if kind == "noise" else 4, lo=1, hi=1024)
        p["octaves"] = t.integer("octaves", 4, lo=1, hi=8)
        p["seed"] = t.integer("seed", 0, lo=0, hi=(1 << 31) - 1)
        if kind == "marble":
            p["stripes"] = t.number("stripes", 4.0, lo=0.0, lo_open=True, hi=1e4)
            p["turbulence"] = t.number("turbulence", 1.5, lo=0.0, hi=1e4)
    return p


def channel(
    f: Fields,
    key: str,
    default: Any,
    *,
    hi: float | None,
    base_dir: Path,
    into: dict[str, TextureRef],
    slot: str,
) -> np.ndarray:
    """A material colour that may be textured: returns the colour (for a texture its upper
    bound) and records the texture under ``into[slot]``."""
    value = f.raw(key, default)
    if isinstance(value, dict):
        ref = parse_texture(f.sub(key), base_dir, hi)
        into[slot] = ref
        return ref.upper_bound()
    return f.color(key, default, hi=hi)


# --------------------------------------------------------------------------- uv mappings


@dataclass
class UvMapping:
    """A shape's projection of points to (s, t) (kernels/texture.cl UvMap)."""

    kind: str  # one of UV_MAPPINGS other than "uv"
    to_map: np.ndarray  # (3, 4) world -> mapping space
    normal: np.ndarray  # (3, 3) world -> object space normals (up to scale)


def uv_mapping_spec(f: Fields) -> tuple[str, str] | None:
    """The shape's ``uv_mapping`` (a name or a table with type and axis), or None for "uv"."""
    if not f.has("uv_mapping"):
        return None
    value = f.raw("uv_mapping")
    if isinstance(value, str):
        kind = f.string("uv_mapping", choices=UV_MAPPINGS)
        axis = "z" if kind == "planar" else "y"
    else:
        m = f.sub("uv_mapping")
        kind = m.string("type", choices=UV_MAPPINGS)
        axis = m.string("axis", "z" if kind == "planar" else "y", choices=AXES)
        if kind in ("uv", "box") and "axis" in m.data:
            raise m.error("axis", f"only planar, cylindrical and spherical mappings take an axis, not {kind}")
        m.done()
    return None if kind == "uv" else (kind, axis)


# Mapping space permutations (affine, in [0,1]^3) that bring the chosen axis to the canonical one
# of the kernel: planar projects along z, cylindrical and spherical turn about y.
_PLANAR_AXIS = {  # seen upright from the positive axis
    "x": ([[0, 0, -1, 1], [0, 1, 0, 0], [1, 0, 0, 0]]),  # (1 - z, y, x)
    "y": ([[1, 0, 0, 0], [0, 0, -1, 1], [0, 1, 0, 0]]),  # (x, 1 - z, y)
    "z": ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]),
}
_ROUND_AXIS = {
    "x": ([[0, -1, 0, 1], [1, 0, 0, 0], [0, 0, 1, 0]]),  # (1 - y, x, z)
    "y": ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]),
    "z": ([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 1]]),  # (x, z, 1 - y)
}


def uv_mapping(spec: tuple[str, str] | None, transform: np.ndarray, lo: np.ndarray | None, hi: np.ndarray | None):
    """The UvMapping of a shape with object-space bounds lo..hi (None for planes: world units
    around the object-space origin) placed by ``transform`` (4x4 object -> world)."""
    if spec is None:
        return None
    kind, axis = spec
    inv = np.linalg.inv(transform)
    norm = np.eye(4)
    if lo is not None:
        ext = np.where(hi - lo > 0, hi - lo, 1.0)
        norm[:3, :3] = np.diag(1.0 / ext)
        norm[:3, 3] = -lo / ext
    perm = np.eye(4)
    if kind == "planar":
        perm[:3] = _PLANAR_AXIS[axis]
    elif kind in ("cylindrical", "spherical"):
        perm[:3] = _ROUND_AXIS[axis]
    to_map = (perm @ norm @ inv)[:3]
    normal = transform[:3, :3].T  # inverse transpose of world -> object
    return UvMapping(kind, to_map, normal)


# --------------------------------------------------------------------------- environment


@dataclass
class Environment:
    """An environment map (kernels/envmap.cl): a cube of six images or one sphere map."""

    kind: str  # one of ENV_TYPES
    images: list[np.ndarray]  # linear, top row first: six faces (+x -x +y -y +z -z) or one
    paths: list[Path | None]
    scale: np.ndarray  # rgb multiplier
    rotation: np.ndarray  # (3, 3) world direction -> map frame
    filter: str = "bilinear"
    poles: bool = False  # lat-long: the first and last rows lie on the poles (Mitsuba's envmap)

    def key(self) -> tuple:
        return (self.kind, tuple(str(p) for p in self.paths), self.scale.tobytes(), self.rotation.tobytes(), self.poles)


def parse_environment(f: Fields, base_dir: Path) -> Environment:
    kind = f.string("type", choices=ENV_TYPES)
    srgb = f.boolean("srgb") if f.has("srgb") else None
    if kind == "cube":
        if f.has("file"):
            raise f.error(
                "file", 'a cube map takes faces = ["+x.png", "-x.png", "+y.png", "-y.png", "+z.png", "-z.png"]'
            )
        names = f.items("faces")
        if len(names) != 6:
            raise f.error("faces", f"must name six images (+x, -x, +y, -y, +z, -z), got {len(names)}")
        paths, images = [], []
        for i in range(6):
            path, img = read_image(f.source, f"{f.field('faces')}[{i}]", names[i], base_dir, srgb)
            if img.shape[0] != img.shape[1]:
                raise SceneError(
                    f.source,
                    f"{f.field('faces')}[{i}]",
                    f"cube faces must be square, got {img.shape[1]}x{img.shape[0]}",
                )
            paths.append(path)
            images.append(img)
    else:
        if f.has("faces"):
            raise f.error("faces", f'only cube maps take faces; a {kind} map takes file = "image"')
        path, img = read_image(f.source, f.field("file"), f.raw("file"), base_dir, srgb)
        paths, images = [path], [img]
    if f.has("rotation"):  # the map's frame in the world: world directions turn by its transpose
        if f.has("rotate"):
            raise f.error("rotate", "give either rotate or rotation")
        rows = f.items("rotation")
        r = np.array(rows, float) if all(isinstance(row, list) and len(row) == 3 for row in rows) else None
        if r is None or r.shape != (3, 3) or not np.isfinite(r).all():
            raise f.error("rotation", f"must be 3 rows of 3 numbers, got {rows!r}"[:200])
        if not (np.allclose(r @ r.T, np.eye(3), atol=1e-5) and np.linalg.det(r) > 0):
            raise f.error("rotation", f"must be a rotation (orthonormal, no mirroring), got {r.round(4).tolist()}")
        rotation = r.T
    else:
        angle = math.radians(f.number("rotate", 0.0))
        c, s = math.cos(angle), math.sin(angle)
        # Turning the environment by +angle about +y turns directions by -angle into its frame.
        rotation = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
    env = Environment(
        kind,
        images,
        paths,
        f.color("scale", 1.0),
        rotation,
        f.string("filter", "bilinear", choices=FILTERS),
        f.boolean("poles", False),
    )
    if env.poles and kind != "latlong":
        raise f.error("poles", f"applies to latlong maps only, this one is {kind}")
    f.done()
    return env


# --------------------------------------------------------------------------- device packing


class _Texels:
    """Images packed into one float4 buffer, bottom row first, each image once."""

    def __init__(self) -> None:
        self.parts: list[np.ndarray] = []
        self.count = 0
        self.index: dict[int, tuple[int, int, int]] = {}

    def add(self, pixels: np.ndarray) -> tuple[int, int, int]:
        key = id(pixels)
        if key not in self.index:
            h, w = pixels.shape[:2]
            if self.count + w * h > MAX_TEXELS:
                raise ClrenderError(f"textures hold more than {MAX_TEXELS} texels in all")
            rgba = np.ones((h, w, 4), np.float32)
            rgba[..., :3] = pixels[::-1]  # bottom row first: t runs upwards
            self.parts.append(rgba.reshape(-1, 4))
            self.index[key] = (self.count, w, h)
            self.count += w * h
        return self.index[key]

    def array(self) -> np.ndarray:
        return np.concatenate(self.parts) if self.parts else np.zeros((1, 4), np.float32)


def texture_record(ref: TextureRef, texels: _Texels) -> np.ndarray:
    rec = np.zeros(1, TEXTURE_DTYPE)[0]
    kind = TEX_KIND[ref.kind]
    rec["image"][0] = kind
    rec["mode"][0] = WRAPS.index(ref.wrap)
    rec["mode"][1] = FILTERS.index(ref.filter)
    if ref.kind == "image":
        first, w, h = texels.add(ref.pixels)
        rec["image"][1:] = (first, w, h)
    p = ref.params
    rec["xform"] = ref.xform.reshape(-1)
    rec["offset"][:2] = ref.offset
    rec["color0"][:3] = ref.colors[0]
    rec["color1"][:3] = ref.colors[1]
    rec["factor"][:3] = ref.factor
    if ref.kind == "checker":
        rec["mode"][2] = p["checks"]
    elif ref.kind == "bricks":
        rec["offset"][2:] = (p["rows"], p["columns"])
        rec["color0"][3] = p["mortar"]
    elif ref.kind == "noise":
        rec["offset"][2] = p["frequency"]
        rec["mode"][2:] = (p["octaves"], p["seed"])
    elif ref.kind == "marble":
        rec["offset"][2:] = (p["stripes"], p["turbulence"])
        rec["color0"][3] = p["frequency"]
        rec["mode"][2:] = (p["octaves"], p["seed"])
    return rec


def environment_record(env: Environment, texels: _Texels) -> np.ndarray:
    rec = np.zeros(1, ENV_DTYPE)
    rec["info"][0, 0] = ENV_TYPES.index(env.kind)
    rec["info"][0, 1] = FILTERS.index(env.filter)
    rec["info"][0, 2] = int(env.poles)
    for k, img in enumerate(env.images):
        first, w, h = texels.add(img)
        rec["face"][0, k] = (TEX_KIND["image"], first, w, h)
    rec["rot"][0, :, :3] = env.rotation
    rec["scale"][0, :3] = env.scale
    return rec


def environment_distribution(env: Environment) -> np.ndarray | None:
    """The path tracer's importance sampling of a lat-long environment (kernels/lights.cl
    sample_environment), float32: [rows, columns] (int bits), the rows' cdf, then each row's
    cdf over its columns, then the guide (cdf_guide, int bits) of the rows' cdf and each row's.
    The grid is the image's, evenly spaced in (s, t) (t = 1 - theta / pi, s = (1 - phi / pi) / 2:
    envmap.cl's lat-long coordinates before the poles' half-row shift);
    a cell weighs the largest luminance of the texels around it (the bilinear lookup reaches
    them) times sin(theta) at its centre, plus 1e-4 of the mean so that every direction can be
    drawn. None for other kinds of map."""
    if env.kind != "latlong":
        return None
    img = env.images[0][::-1, :, :3].astype(np.float64)  # bottom row first: row j covers t in [j, j+1) / R
    rows, cols = img.shape[:2]
    lum = np.maximum(img @ np.array([0.2126, 0.7152, 0.0722]) * float(np.dot(env.scale, [0.2126, 0.7152, 0.0722])), 0)
    t = (np.arange(rows) + 0.5) / rows
    texel_t = (t * (rows - 1) + 0.5) / rows if env.poles else t  # the texel row the cell's centre reads
    row = np.clip((texel_t * rows).astype(np.int64), 0, rows - 1)
    lum = lum[row]
    padded = np.pad(lum, ((1, 1), (0, 0)), mode="edge")
    near = np.max([np.roll(padded, k, axis=1)[1 + j : 1 + j + rows] for j in (-1, 0, 1) for k in (-1, 0, 1)], axis=0)
    weight = near * np.sin(np.pi * (1 - t))[:, None]
    weight = weight + 1e-4 * max(float(weight.mean()), 1e-30)
    row_sum = weight.sum(axis=1)
    marginal = np.cumsum(row_sum) / row_sum.sum()
    conditional = np.cumsum(weight, axis=1) / row_sum[:, None]
    marginal[-1] = 1.0
    conditional[:, -1] = 1.0
    marginal, conditional = marginal.astype(np.float32), conditional.astype(np.float32)
    head = np.array([rows, cols], np.int32).view(np.float32)
    guides = [cdf_guide(marginal)] + [cdf_guide(row) for row in conditional]
    return np.concatenate([head, marginal, conditional.ravel(), np.concatenate(guides).view(np.float32)])


def cdf_guide(cdf: np.ndarray) -> np.ndarray:
    """Where kernels/lights.cl's cdf_search_guided starts and ends its search for the first
    entry >= u among the n entries of float32 `cdf`: entry k (k = 0 .. n) is the first index
    whose entry falls in bucket k or later, a bucket being the kernel's (int)(u * n) of float32
    arithmetic; the answer for u in bucket k lies in [guide[k], guide[k + 1]] (the float
    product and truncation keep the order of the entries). int32, n + 1 entries."""
    n = len(cdf)
    bucket = np.floor(cdf.astype(np.float32) * np.float32(n))  # float32 product, as the kernel's
    guide = np.searchsorted(bucket, np.arange(n + 1), side="left")
    return np.minimum(guide, n - 1).astype(np.int32)


@dataclass
class MapArrays:
    """Host arrays of kernels/maps.cl's buffers, in MAPS_PARAMS order, and their defines."""

    defines: dict[str, object]
    texels: np.ndarray | None = None
    textures: np.ndarray | None = None
    mat_tex: np.ndarray | None = None
    tri_uv: np.ndarray | None = None
    uv_maps: np.ndarray | None = None
    prim_uvmap: np.ndarray | None = None
    environment: np.ndarray | None = None
    env_cdf: np.ndarray | None = None  # environment_distribution, with HAS_ENV_SAMPLING

    def buffers(self) -> list[np.ndarray]:
        """The arrays to upload, in kernel parameter order (kernels/maps.cl MAPS_PARAMS)."""
        order = [self.texels, self.textures, self.mat_tex, self.tri_uv, self.uv_maps, self.prim_uvmap, self.environment,
                 self.env_cdf]  # fmt: skip
        return [a for a in order if a is not None]


def pack_maps(scene: Any, n_triangles: int) -> MapArrays:
    """Textures, uvs, uv mappings and the environment map of a scene, packed for the device."""
    texels = _Texels()
    records: list[np.ndarray] = []
    mat_tex = np.full((max(len(scene.materials), 1), 4), -1, np.int32)
    for i, m in enumerate(scene.materials):
        for slot, ref in getattr(m, "textures", {}).items():
            mat_tex[i, SLOTS.index(slot)] = len(records)
            records.append(texture_record(ref, texels))
    has_textures = bool(records)
    env = getattr(scene, "environment", None)
    out = MapArrays(defines={"HAS_TEXTURES": has_textures, "HAS_ENVMAP": env is not None})
    if has_textures:
        out.textures = np.array(records, TEXTURE_DTYPE)
        out.mat_tex = mat_tex
        if n_triangles and any(mesh.uvs is not None for mesh in scene.meshes):
            bary = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], np.float32)
            parts = [
                (mesh.uvs if mesh.uvs is not None else np.broadcast_to(bary, (len(mesh.positions), 3, 2)))
                for mesh in scene.meshes
            ]
            out.tri_uv = np.concatenate(parts).astype(np.float32).reshape(-1, 2)
            out.defines["HAS_UVS"] = True
        shapes = [*scene.meshes, *scene.spheres, *scene.planes]
        if any(getattr(s, "uv_map", None) is not None for s in shapes):
            maps = [np.zeros(1, UVMAP_DTYPE)[0]]
            per_prim = []
            for s in shapes:
                um = getattr(s, "uv_map", None)
                idx = 0
                if um is not None:
                    rec = np.zeros(1, UVMAP_DTYPE)[0]
                    rec["q"] = um.to_map
                    rec["normal"][:, :3] = um.normal
                    rec["info"][0] = UVMAP_KIND[um.kind]
                    idx = len(maps)
                    maps.append(rec)
                per_prim.append(np.full(len(s.positions) if hasattr(s, "positions") else 1, idx, np.int32))
            maps[0]["info"][1] = n_triangles
            maps[0]["info"][2] = n_triangles + len(scene.spheres)
            out.uv_maps = np.array(maps, UVMAP_DTYPE)
            out.prim_uvmap = np.concatenate(per_prim) if per_prim else np.zeros(1, np.int32)
            out.defines["HAS_UV_MAPPINGS"] = True
    if env is not None:
        out.environment = environment_record(env, texels)
        out.env_cdf = environment_distribution(env)
        out.defines["HAS_ENV_SAMPLING"] = out.env_cdf is not None
    if has_textures or env is not None:
        out.texels = texels.array()
    return out


# --------------------------------------------------------------------------- map conventions
# numpy mirrors of kernels/envmap.cl: the direction each texel of a map looks along (row 0 at the
# top of the image), used to make environment maps and in tests.


def cube_face_frame(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward, up and right (forward x up) of cube face k (+x, -x, +y, -y, +z, -z)."""
    axis, sign = k >> 1, -1.0 if k & 1 else 1.0
    forward = np.zeros(3)
    forward[axis] = sign
    up = np.array([0.0, 0.0, -sign]) if axis == 1 else np.array([0.0, 1.0, 0.0])
    return forward, up, np.cross(forward, up)


def cube_face_directions(k: int, n: int) -> np.ndarray:
    """(n, n, 3) unnormalised directions through the texel centres of cube face k."""
    f, u, r = cube_face_frame(k)
    c = (np.arange(n) + 0.5) / n * 2 - 1
    x = c[None, :, None]  # columns left to right
    y = -c[:, None, None]  # rows top to bottom
    return f + x * r + y * u


def latlong_directions(width: int, height: int) -> np.ndarray:
    """(height, width, 3) unit directions of a latitude-longitude map's texel centres."""
    s = (np.arange(width) + 0.5) / width
    t = 1 - (np.arange(height) + 0.5) / height
    phi = np.pi * (1 - 2 * s)[None, :]
    theta = np.pi * (1 - t)[:, None]
    return np.stack(np.broadcast_arrays(np.sin(theta) * np.sin(phi), np.cos(theta), np.sin(theta) * np.cos(phi)), -1)


def mirror_ball_directions(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, n, 3) unit directions a mirror ball seen from +z reflects at each texel centre (texels
    outside the ball: the direction of the nearest rim point), and the mask of texels inside."""
    c = (np.arange(n) + 0.5) / n * 2 - 1
    x, y = np.meshgrid(c, -c)
    r2 = x * x + y * y
    inside = r2 < 1
    shrink = np.where(inside, 1.0, 1 / np.sqrt(np.maximum(r2, 1e-300)))  # outside: the rim's direction
    x, y = x * shrink, y * shrink
    nz = np.sqrt(np.clip(1 - x * x - y * y, 0, None))
    normal = np.stack([x, y, nz], -1)
    d = np.array([0.0, 0.0, -1.0]) + 2 * nz[..., None] * normal
    return d, inside
