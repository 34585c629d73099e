"""Scanline rasterisation on the device (slides 36-42): the host tessellates and uploads the
scene's triangles once; per view, kernels clip them against the near plane and the screen's
guard band in homogeneous coordinates, bin them into per-tile lists and rasterise each tile with
exact fixed-point edge functions (top-left fill rule) into a depth and G-buffer. Shading passes
(kernels/scanline.cl, kernels/hybrid.cl) then use the same material, light and texture code as
the ray tracers. The same rasteriser renders shadow maps from the lights.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pyopencl as cl

from .device import Device, checked_buffer, get_device
from .device_scene import upload
from .errors import ClrenderError
from .program import build
from .render import LOCAL_SIZE, Renderer, film_args
from .scene import SAMPLERS
from .validate import Fields

if TYPE_CHECKING:
    from .device_scene import SceneArrays
    from .scene import Camera, Scene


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


# --------------------------------------------------------------------------- views and binning

TILE = 8  # kernels/raster.cl RASTER_TILE
PRIM_BYTES = 112  # sizeof(RasterPrim)
PRIM_TRIANGLE, PRIM_SPHERE, PRIM_PLANE = 1, 2, 3  # kernels/types.cl
LOCAL = 64

VIEW_DTYPE = np.dtype(
    [
        ("m", "<f4", (4, 4)),
        ("ray_o", "<f4", 4),
        ("ray_ox", "<f4", 4),
        ("ray_oy", "<f4", 4),
        ("ray_d", "<f4", 4),
        ("ray_dx", "<f4", 4),
        ("ray_dy", "<f4", 4),
        ("size", "<i4", 4),
        ("params", "<f4", 4),
    ]
)
SHADOW_MAP_DTYPE = np.dtype([("m", "<f4", (4, 4)), ("info", "<i4", 4), ("params", "<f4", 4)])


@dataclass
class View:
    """A projection (kernels/raster.cl View): world -> clip rows, and the ray of each pixel."""

    matrix: np.ndarray  # (4, 4) float64
    ray: tuple[np.ndarray, ...]  # origin, d origin / d px, d origin / d py, direction, d dir / d px, d dir / d py
    width: int
    height: int
    ortho: bool
    near: float
    texel_scale: float  # world size of one texel per unit of view depth (perspective) or absolute

    @property
    def tiles(self) -> tuple[int, int]:
        return -(-self.width // TILE), -(-self.height // TILE)

    def record(self) -> np.ndarray:
        rec = np.zeros(1, VIEW_DTYPE)
        rec["m"][0] = self.matrix
        for name, value in zip(("ray_o", "ray_ox", "ray_oy", "ray_d", "ray_dx", "ray_dy"), self.ray, strict=True):
            rec[name][0, :3] = value
        rec["size"][0] = (self.width, self.height, int(self.ortho), self.tiles[0])
        rec["params"][0, 0] = self.near
        return rec

    def project(self, p: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) pixel x, pixel y, view depth (float64, for tests)."""
        ph = np.concatenate([p, np.ones(p.shape[:-1] + (1,))], -1) @ self.matrix.T
        depth = ph[..., 2] if self.ortho else ph[..., 3]
        return np.stack([ph[..., 0] / ph[..., 3], ph[..., 1] / ph[..., 3], depth], -1)


def perspective_view(eye, corner, du, dv, width: int, height: int, near: float) -> View:
    """The pinhole projection whose pixel (px, py) looks along corner + px du + py dv from eye,
    with the image plane at view depth 1 (clrender/camera.py's convention)."""
    eye, corner, du, dv = (np.asarray(v, np.float64) for v in (eye, corner, du, dv))
    rows = np.linalg.inv(np.stack([corner, du, dv], axis=1))  # (w, w px, w py) of p - eye
    m = np.zeros((4, 4))
    for out, row in ((0, rows[1]), (1, rows[2]), (2, rows[0]), (3, rows[0])):
        m[out, :3] = row
        m[out, 3] = -row @ eye
    zero = np.zeros(3)
    pixel = math.sqrt(np.linalg.norm(du) * np.linalg.norm(dv))
    return View(m, (eye, zero, zero, corner, du, dv), width, height, False, near, pixel)


def camera_view(cam: Camera, near: float) -> View:
    """The scene camera at shutter open, as a pinhole (kernels/camera.cl's rays through (px, py))."""
    from .camera import camera_record

    rec = camera_record(cam)
    eye, corner, du, dv = (rec[name][0, :3].astype(np.float64) for name in ("eye", "corner", "du", "dv"))
    if cam.ortho_size is not None:
        return parallel_view(eye, corner, du, dv, cam.width, cam.height)
    return perspective_view(eye, corner, du, dv, cam.width, cam.height, near)


def parallel_view(eye, corner, du, dv, width: int, height: int) -> View:
    """The orthographic projection whose pixel (px, py) is the ray from eye + corner + px du +
    py dv along du x dv (kernels/camera.cl's ORTHOGRAPHIC_CAMERA); depth is measured from the eye."""
    origin = np.asarray(eye, np.float64) + corner
    f = np.cross(du, dv)
    f /= np.linalg.norm(f)
    m = np.zeros((4, 4))
    for row, axis in enumerate((du, dv)):
        m[row, :3] = axis / np.dot(axis, axis)
        m[row, 3] = -m[row, :3] @ origin
    m[2, :3], m[2, 3] = f, -f @ eye
    m[3, 3] = 1.0
    zero = np.zeros(3)
    return View(
        m, (origin, np.asarray(du), np.asarray(dv), f, zero, zero), width, height, True, 0.0, float(np.linalg.norm(du))
    )


def cube_face_view(position, k: int, size: int, near: float) -> View:
    """Face k (+x, -x, +y, -y, +z, -z) of a cube map around position: 90 degrees, size^2 texels."""
    from .textures import cube_face_frame

    f, u, r = cube_face_frame(k)
    return perspective_view(position, f - r + u, r * (2 / size), -u * (2 / size), size, size, near)


def ortho_view(direction, lo: np.ndarray, hi: np.ndarray, size: int) -> View:
    """An orthographic view along unit direction covering the box lo..hi (a directional light)."""
    f = np.asarray(direction, np.float64)
    f = f / np.linalg.norm(f)
    helper = np.array([0.0, 1.0, 0.0]) if abs(f[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    r = np.cross(f, helper)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    pr, pu, pf = corners @ r, corners @ u, corners @ f
    half = 0.5 * max(pr.max() - pr.min(), pu.max() - pu.min(), 1e-9) * 1.02
    cr, cu = 0.5 * (pr.max() + pr.min()), 0.5 * (pu.max() + pu.min())
    margin = 0.01 * (pf.max() - pf.min()) + 1e-6
    f0 = pf.min() - margin
    scale = size / (2 * half)
    m = np.zeros((4, 4))
    m[0, :3], m[0, 3] = r * scale, -(cr - half) * scale
    m[1, :3], m[1, 3] = -u * scale, (cu + half) * scale
    m[2, :3], m[2, 3] = f, -f0
    m[3, 3] = 1.0
    origin = (cr - half) * r + (cu + half) * u + f0 * f
    texel = 2 * half / size
    zero = np.zeros(3)
    return View(m, (origin, r * texel, -u * texel, f, zero, zero), size, size, True, 0.0, texel)


def tessellate_sphere(center: np.ndarray, radius: float, segments: int) -> np.ndarray:
    """(F, 3, 3) triangles of a latitude-longitude sphere with its vertices on the surface."""
    rings = max(2, segments // 2)
    theta = np.linspace(0, np.pi, rings + 1)[:, None]
    phi = np.linspace(0, 2 * np.pi, segments + 1)[None, :]
    v = np.stack(np.broadcast_arrays(np.sin(theta) * np.sin(phi), np.cos(theta), np.sin(theta) * np.cos(phi)), -1)
    v = center + radius * v
    a, b = v[:-1, :-1], v[:-1, 1:]  # ring i
    c, d = v[1:, :-1], v[1:, 1:]  # ring i + 1
    upper = np.stack([a, c, d], -2)[:-1]  # the last ring's are degenerate (c == d at the pole)
    lower = np.stack([a, d, b], -2)[1:]  # the first ring's likewise (a == b)
    return np.concatenate([upper.reshape(-1, 3, 3), lower.reshape(-1, 3, 3)])


@dataclass
class Binned:
    """One view's clipped primitives and per-tile lists on the device."""

    view: View
    view_buf: cl.Buffer
    prims: cl.Buffer
    tile_first: cl.Buffer
    lists: cl.Buffer
    n_prims: int
    n_refs: int
    seconds: float


def _buf(ctx: cl.Context, array: np.ndarray, write: bool = False) -> cl.Buffer:
    data = np.ascontiguousarray(array)
    if data.nbytes == 0:
        data = np.zeros(4, np.int32)
    flags = (cl.mem_flags.READ_WRITE if write else cl.mem_flags.READ_ONLY) | cl.mem_flags.COPY_HOST_PTR
    return checked_buffer(ctx, flags, hostbuf=data, what="a raster buffer")


def _padded(n: int) -> tuple[int]:
    return (max(1, -(-n // LOCAL)) * LOCAL,)


class RasterGeometry:
    """The scene as the rasteriser sees it: world-space triangles (mesh triangles, and spheres
    tessellated unless exact_spheres) tagged with their source primitive, plus exact primitives
    (planes, and spheres when exact_spheres)."""

    def __init__(self, device: Device, scene: Scene, arrays: SceneArrays, *, segments: int, exact_spheres: bool):
        self.device = device
        ctx = device.context
        parts = [arrays.tri_pos.astype(np.float64)]
        src = [np.stack([np.full(len(arrays.tri_pos), PRIM_TRIANGLE), np.arange(len(arrays.tri_pos))], -1)]
        exact = [[PRIM_PLANE, i] for i in range(len(arrays.planes))]
        for i, sp in enumerate(arrays.spheres):
            if exact_spheres:
                exact.append([PRIM_SPHERE, i])
            else:
                tris = tessellate_sphere(sp[:3].astype(np.float64), float(sp[3]), segments)
                parts.append(tris)
                src.append(np.stack([np.full(len(tris), PRIM_SPHERE), np.full(len(tris), i)], -1))
        tri = np.concatenate(parts).astype(np.float32)
        self.n_triangles = len(tri)
        self.n_exact = len(exact)
        tri4 = np.zeros((len(tri) * 3, 4), np.float32)
        tri4[:, :3] = tri.reshape(-1, 3)
        self.tri_src = np.concatenate(src).astype(np.int32).reshape(-1, 2)
        self.exact_src = np.array(exact, np.int32).reshape(-1, 2)
        self.tri_buf = _buf(ctx, tri4)
        self.src_buf = _buf(ctx, self.tri_src)
        self.exact_buf = _buf(ctx, self.exact_src)
        self.spheres_buf = _buf(ctx, arrays.spheres.astype(np.float32))
        self.planes_buf = _buf(ctx, arrays.planes.astype(np.float32))
        digest = hashlib.sha256()
        for a in (tri, self.tri_src, self.exact_src, arrays.spheres, arrays.planes):
            digest.update(np.ascontiguousarray(a).tobytes())
        self.key = digest.hexdigest()  # shadow maps stay valid while this does not change
        finite = [tri.reshape(-1, 3)] if len(tri) else []
        if len(arrays.spheres):
            c, r = arrays.spheres[:, :3], arrays.spheres[:, 3:]
            finite += [c - r, c + r]
        pts = np.concatenate(finite) if finite else np.zeros((1, 3))
        self.lo, self.hi = pts.min(axis=0).astype(np.float64), pts.max(axis=0).astype(np.float64)
        if len(arrays.planes) and not finite:
            self.lo, self.hi = self.lo - 1, self.hi + 1
        self.size = float(np.linalg.norm(self.hi - self.lo)) or 1.0
        self.program = build(device, ["raster.cl"], {})
        self.k_setup_tri = self.program.kernel("raster_setup_triangles")
        self.k_setup_exact = self.program.kernel("raster_setup_exact")
        self.k_bin = self.program.kernel("raster_bin")
        self.k_tiles = self.program.kernel("raster_tiles")

    def bin(self, view: View) -> Binned:
        """Clip, set up and bin every primitive for one view."""
        start = time.perf_counter()
        ctx, q = self.device.context, self.device.queue
        view_buf = _buf(ctx, view.record())
        # Most triangles stay one piece after clipping (at most 6); retry once if more came out.
        capacity = self.n_triangles + self.n_triangles // 4 + self.n_exact + 64
        while True:
            prims = checked_buffer(ctx, cl.mem_flags.READ_WRITE, capacity * PRIM_BYTES, what="a raster buffer")
            counter = np.array([self.n_exact], np.int32)
            counter_buf = _buf(ctx, counter, write=True)
            if self.n_exact:
                self.k_setup_exact.set_args(view_buf, self.exact_buf, np.int32(self.n_exact), self.spheres_buf, prims)
                cl.enqueue_nd_range_kernel(q, self.k_setup_exact, _padded(self.n_exact), (LOCAL,))
            if self.n_triangles:
                args = (view_buf, self.tri_buf, self.src_buf, np.int32(self.n_triangles), prims, counter_buf)
                self.k_setup_tri.set_args(*args, np.int32(capacity))
                cl.enqueue_nd_range_kernel(q, self.k_setup_tri, _padded(self.n_triangles), (LOCAL,))
            cl.enqueue_copy(q, counter, counter_buf)
            if int(counter[0]) <= capacity:
                break
            capacity = int(counter[0])
        n = int(counter[0])
        tx, ty = view.tiles
        counts = np.zeros(tx * ty, np.int32)
        counts_buf = _buf(ctx, counts, write=True)
        unused = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, 4)
        if n:
            self.k_bin.set_args(view_buf, prims, np.int32(n), counts_buf, unused, np.int32(0))
            cl.enqueue_nd_range_kernel(q, self.k_bin, _padded(n), (LOCAL,))
        cl.enqueue_copy(q, counts, counts_buf)
        first = np.zeros(tx * ty + 1, np.int32)
        np.cumsum(counts, out=first[1:])
        total = int(first[-1])
        lists = checked_buffer(ctx, cl.mem_flags.READ_WRITE, max(total, 1) * 4, what="the tile lists")
        if n and total:
            cursors = _buf(ctx, first[:-1].copy(), write=True)
            self.k_bin.set_args(view_buf, prims, np.int32(n), cursors, lists, np.int32(1))
            cl.enqueue_nd_range_kernel(q, self.k_bin, _padded(n), (LOCAL,))
        tile_first = _buf(ctx, first)
        q.finish()
        return Binned(view, view_buf, prims, tile_first, lists, n, total, time.perf_counter() - start)

    def raster(
        self,
        b: Binned,
        *,
        index: int = 0,
        seed: int = 0,
        sampler: int = -1,
        spp_total: int = 1,
        affine: bool = False,
        gbuf: cl.Buffer | None = None,
        depth: cl.Buffer,
        depth_offset: int = 0,
    ) -> None:
        """Rasterise a binned view: nearest primitive and view depth per pixel (enqueued only)."""
        tx, ty = b.view.tiles
        out = gbuf if gbuf is not None else depth
        self.k_tiles.set_args(
            b.view_buf,
            b.prims,
            b.tile_first,
            b.lists,
            self.spheres_buf,
            self.planes_buf,
            np.uint32(index),
            np.uint32(seed),
            np.int32(sampler),
            np.uint32(max(spp_total, 1)),
            np.int32(affine),
            np.int32(gbuf is not None),
            out,
            depth,
            np.int32(depth_offset),
        )
        cl.enqueue_nd_range_kernel(self.device.queue, self.k_tiles, (tx * TILE, ty * TILE), (TILE, TILE))

    def gbuffer(self, view: View, **kw) -> tuple[np.ndarray, np.ndarray]:
        """The G-buffer (kind, index, b1, b2 bits) and depth of one view, read back (for tests)."""
        ctx, q = self.device.context, self.device.queue
        b = self.bin(view)
        n = view.width * view.height
        gbuf = checked_buffer(ctx, cl.mem_flags.READ_WRITE, n * 16, what="a raster buffer")
        depth = checked_buffer(ctx, cl.mem_flags.READ_WRITE, n * 4, what="a raster buffer")
        self.raster(b, gbuf=gbuf, depth=depth, **kw)
        g = np.empty((n, 4), np.int32)
        d = np.empty(n, np.float32)
        cl.enqueue_copy(q, g, gbuf)
        cl.enqueue_copy(q, d, depth)
        q.finish()
        return g.reshape(view.height, view.width, 4), d.reshape(view.height, view.width)


# --------------------------------------------------------------------------- shadow maps


@dataclass
class _LightMaps:
    key: str
    views: list[View]
    depth: cl.Buffer  # len(views) * size^2 floats


class ShadowMaps:
    """Depth maps of every point and directional light (kernels/shadowmap.cl), rendered with the
    rasteriser and kept while neither the light nor the geometry changes."""

    def __init__(self, geometry: RasterGeometry) -> None:
        self.geometry = geometry
        self.cache: dict[int, _LightMaps] = {}
        self.rendered = 0  # maps rendered so far (cube faces count one each)
        self.seconds = 0.0
        self.maps_buf = self.depth_buf = self.light_buf = None
        self._layout: tuple | None = None

    def update(self, lights: np.ndarray, num_lights: int, settings: ScanlineSettings) -> None:
        """(Re)render the maps whose light or geometry changed; rebuild the device tables."""
        g = self.geometry
        ctx, q = g.device.context, g.device.queue
        size = settings.shadow_map_size
        near = settings.near or g.size * 1e-5
        start = time.perf_counter()
        per_light: list[_LightMaps | None] = []
        for i in range(num_lights):
            kind = int(lights[i, 0, 3])
            if kind not in (0, 1):  # area lights are not shadow-mapped
                per_light.append(None)
                continue
            key = hashlib.sha256(lights[i].tobytes() + g.key.encode() + f"{size} {near}".encode()).hexdigest()
            cached = self.cache.get(i)
            if cached is None or cached.key != key:
                vec = lights[i, 0, :3].astype(np.float64)
                if kind == 0:
                    views = [cube_face_view(vec, k, size, near) for k in range(6)]
                else:
                    views = [ortho_view(vec, g.lo, g.hi, size)]
                depth = checked_buffer(
                    ctx,
                    cl.mem_flags.READ_WRITE,
                    len(views) * size * size * 4,
                    what="the shadow maps",
                    hint="lower shadow_map_size",
                )
                for k, view in enumerate(views):
                    g.raster(g.bin(view), depth=depth, depth_offset=k * size * size)
                    self.rendered += 1
                cached = _LightMaps(key, views, depth)
                self.cache[i] = cached
            per_light.append(cached)
        layout = tuple(None if lm is None else lm.key for lm in per_light) + (
            settings.shadow_bias,
            settings.shadow_slope_bias,
            settings.shadow_pcf,
        )
        if layout != self._layout:
            records, table, offset = [], np.full((max(num_lights, 1), 2), -1, np.int32), 0
            parts = []
            for i, lm in enumerate(per_light):
                if lm is None:
                    continue
                table[i] = (len(records), len(lm.views))
                for k, view in enumerate(lm.views):
                    rec = np.zeros(1, SHADOW_MAP_DTYPE)[0]
                    rec["m"] = view.matrix
                    rec["info"] = (offset + k * size * size, size, int(view.ortho), 0)
                    rec["params"] = (
                        settings.shadow_bias,
                        settings.shadow_slope_bias,
                        settings.shadow_pcf,
                        view.texel_scale,
                    )
                    records.append(rec)
                parts.append((lm.depth, offset, len(lm.views) * size * size))
                offset += len(lm.views) * size * size
            self.maps_buf = _buf(ctx, np.array(records, SHADOW_MAP_DTYPE) if records else np.zeros(1, SHADOW_MAP_DTYPE))
            self.depth_buf = checked_buffer(
                ctx, cl.mem_flags.READ_WRITE, max(offset, 1) * 4, what="the shadow maps", hint="lower shadow_map_size"
            )
            for buf, at, count in parts:
                cl.enqueue_copy(q, self.depth_buf, buf, byte_count=count * 4, dst_offset=at * 4)
            self.light_buf = _buf(ctx, table)
            self._layout = layout
        q.finish()
        self.seconds += time.perf_counter() - start

    def args(self) -> list:
        return [self.maps_buf, self.depth_buf, self.light_buf]


# --------------------------------------------------------------------------- renderers


def _has_shadow_lights(arrays: SceneArrays) -> bool:
    return any(int(arrays.lights[i, 0, 3]) in (0, 1) for i in range(arrays.num_lights))


RASTER_METHODS = ("scanline", "hybrid")


class ScanlineRenderer(Renderer):
    """The scanline ("scanline") and hybrid ("hybrid") methods: rasterised primary
    visibility, then shading from the G-buffer with shadow and environment maps (scanline) or
    Whitted's shadow, reflection and refraction rays (hybrid). Same interface as Renderer;
    the film, progress and halting logic are Renderer's. ``affine`` overrides the scene's
    ``[scanline] affine``."""

    def __init__(
        self,
        scene: Scene,
        method: str | None = None,
        *,
        max_depth: int | None = None,
        device=None,
        device_scene=None,
        affine: bool | None = None,
    ) -> None:
        method = method or (scene.settings.method if scene.settings.method in RASTER_METHODS else "scanline")
        if method not in RASTER_METHODS:
            raise ClrenderError(f"ScanlineRenderer renders {', '.join(RASTER_METHODS)}, not {method!r}")
        device = device if isinstance(device, Device) else get_device(device)
        self.options = dataclasses.replace(scene.scanline or ScanlineSettings())
        if affine is not None:
            self.options.affine = affine
        dscene = device_scene or upload(device, scene)
        self.hybrid = method == "hybrid"
        shadows = not self.hybrid and self.options.shadows and _has_shadow_lights(dscene.arrays)
        dscene = dataclasses.replace(dscene, defines={**dscene.defines, "HAS_SHADOW_MAPS": shadows})
        super().__init__(scene, method, max_depth=max_depth, device=device, device_scene=dscene)
        start = time.perf_counter()
        self.geometry = RasterGeometry(
            self.device,
            scene,
            self.dscene.arrays,
            segments=self.options.sphere_segments,
            exact_spheres=self.hybrid,
        )
        self.stats.compile_seconds += time.perf_counter() - start
        near = self.options.near or self.geometry.size * 1e-5
        self.view = camera_view(scene.camera, near)
        self.binned: Binned | None = None
        self.shadow_maps = ShadowMaps(self.geometry) if shadows else None
        ctx = self.device.context
        self.gbuf = checked_buffer(ctx, cl.mem_flags.READ_WRITE, self.n_pixels * 16, what="a raster buffer")
        self.gdepth = checked_buffer(ctx, cl.mem_flags.READ_WRITE, self.n_pixels * 4, what="a raster buffer")
        self.prepare_seconds = 0.0  # binning the camera view and rendering shadow maps, in all
        self.rasterised = 0  # primitives set up for the camera view (triangles after clipping)

    def prepare(self) -> None:
        """Bins the camera view and renders the shadow maps that are not current."""
        start = time.perf_counter()
        if self.binned is None:
            self.binned = self.geometry.bin(self.view)
            self.rasterised = self.binned.n_prims
        if self.shadow_maps is not None:
            a = self.dscene.arrays
            self.shadow_maps.update(a.lights, a.num_lights, self.options)
        self.prepare_seconds += time.perf_counter() - start

    def raster_summary(self) -> str:
        """One line for the CLI: what was rasterised, and the shadow maps."""
        b = self.binned
        text = f"raster: {self.geometry.n_triangles} triangles, {self.rasterised} primitives after clipping"
        if b is not None:
            text += f", {b.n_refs} tile references"
        if self.shadow_maps is not None:
            size = self.options.shadow_map_size
            text += f"  shadow maps: {self.shadow_maps.rendered} of {size}^2 in {self.shadow_maps.seconds:.3f} s"
        return text

    def _launch(self, start: int, count: int, seed: int, jitter: bool, spp_total: int = 1) -> None:
        self.prepare()
        sampler = SAMPLERS.index(self.settings.sampler) if jitter else -1
        q = self.device.queue
        extra = [self.geometry_view_buf(), self.gbuf, self.gdepth]
        if self.shadow_maps is not None:
            extra += self.shadow_maps.args()
        for index in range(start, start + count):
            self.geometry.raster(
                self.binned,
                index=index,
                seed=seed,
                sampler=sampler,
                spp_total=spp_total,
                affine=self.options.affine,
                gbuf=self.gbuf,
                depth=self.gdepth,
            )
            self.kernel.set_args(*self.dscene.args, *film_args(self, index, 1, seed, sampler, spp_total), *extra)
            cl.enqueue_nd_range_kernel(q, self.kernel, self.global_size, (LOCAL_SIZE,))

    def geometry_view_buf(self) -> cl.Buffer:
        return self.binned.view_buf

    def update_scene(self, scene: Scene) -> None:
        """Moves to a changed scene (a new frame): the geometry and lights are re-uploaded;
        shadow maps are re-rendered only for lights whose position or geometry changed."""
        old = self.shadow_maps
        self.__init__(
            scene, self.method_name, max_depth=self.settings.max_depth, device=self.device, affine=self.options.affine
        )
        if old is not None and self.shadow_maps is not None:
            old.geometry = self.geometry
            self.shadow_maps = old

    def gbuffer(self, index: int = 0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """The camera G-buffer (kind, index, b1, b2 bits) and view depth, for tests."""
        self.prepare()
        return self.geometry.gbuffer(self.view, index=index, seed=seed, affine=self.options.affine)


def make_renderer(scene: Scene, method: str | None = None, **kw):
    """A Renderer for any method: ScanlineRenderer for scanline and hybrid."""
    name = method or scene.settings.method
    if name in RASTER_METHODS:
        return ScanlineRenderer(scene, name, **kw)
    kw.pop("affine", None)
    return Renderer(scene, name, **kw)


def render(
    scene: Scene, method: str | None = None, spp: int | None = None, seed: int | None = None, **kw
) -> np.ndarray:
    """clrender.render for every method, the raster ones included."""
    return make_renderer(scene, method, **kw).render(spp, seed)


def render_cube_map(scene: Scene, centre, size: int, method: str = "whitted", spp: int = 1, **kw):
    """An environment cube map (textures.Environment) of the scene seen from ``centre``: six
    90 degree pinhole renders, one per face (kernels/envmap.cl's face conventions) -- the
    "rendering images that imitate the reflection seen by the surfaces" of slide 37. Leave the
    reflecting object out of ``scene``."""
    from .textures import Environment, cube_face_frame

    centre = np.asarray(centre, np.float64)
    images = []
    for k in range(6):
        f, u, _ = cube_face_frame(k)
        cam = dataclasses.replace(
            scene.camera,
            eye=centre,
            look_at=centre + f,
            up=u,
            fov=90.0,
            width=size,
            height=size,
            aperture=0.0,
            end_eye=None,
            end_look_at=None,
            window=None,
        )
        images.append(make_renderer(dataclasses.replace(scene, camera=cam), method, **kw).render(spp))
    return Environment("cube", images, [None] * 6, np.ones(3), np.eye(3), "bilinear")
