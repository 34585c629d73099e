"""Scanline rasterisation on the device (slides 36-42): the host tessellates and uploads the
scene's triangles once; per view, kernels clip them against the near plane and the screen's
guard band in homogeneous coordinates, bin them into per-tile lists and rasterise each tile with
exact fixed-point edge functions (top-left fill rule) into a depth and G-buffer. Shading passes
(kernels/scanline.cl, kernels/hybrid.cl) then use the same material, light and texture code as
the ray tracers. The same rasteriser renders shadow maps from the lights.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from .camera import camera_record
from .device import Device, checked_buffer
from .device_scene import LOCAL_SIZE, PRIM_PLANE, PRIM_SPHERE, PRIM_TRIANGLE, SceneArrays, plane_rows
from .program import build
from .scene import Camera, ScanlineSettings, Scene
from .textures import cube_face_frame

# --------------------------------------------------------------------------- views and binning

TILE = 8  # kernels/raster.cl RASTER_TILE
PRIM_BYTES = 112  # sizeof(RasterPrim)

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
    return (max(1, -(-n // LOCAL_SIZE)) * LOCAL_SIZE,)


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
        planes = plane_rows(arrays)
        self.planes_buf = _buf(ctx, planes)
        digest = hashlib.sha256()
        for a in (tri, self.tri_src, self.exact_src, arrays.spheres, planes):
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
                cl.enqueue_nd_range_kernel(q, self.k_setup_exact, _padded(self.n_exact), (LOCAL_SIZE,))
            if self.n_triangles:
                args = (view_buf, self.tri_buf, self.src_buf, np.int32(self.n_triangles), prims, counter_buf)
                self.k_setup_tri.set_args(*args, np.int32(capacity))
                cl.enqueue_nd_range_kernel(q, self.k_setup_tri, _padded(self.n_triangles), (LOCAL_SIZE,))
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
            cl.enqueue_nd_range_kernel(q, self.k_bin, _padded(n), (LOCAL_SIZE,))
        cl.enqueue_copy(q, counts, counts_buf)
        first = np.zeros(tx * ty + 1, np.int32)
        np.cumsum(counts, out=first[1:])
        total = int(first[-1])
        lists = checked_buffer(ctx, cl.mem_flags.READ_WRITE, max(total, 1) * 4, what="the tile lists")
        if n and total:
            cursors = _buf(ctx, first[:-1].copy(), write=True)
            self.k_bin.set_args(view_buf, prims, np.int32(n), cursors, lists, np.int32(1))
            cl.enqueue_nd_range_kernel(q, self.k_bin, _padded(n), (LOCAL_SIZE,))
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
