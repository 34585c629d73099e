"""Photon maps on the device (slides 29-36): photon emission and tracing, hashed uniform grids
built by sorting, and the renderers of the photon methods.

Device code: ``kernels/photon.cl`` (emission, tracing, Russian roulette), ``kernels/photon_grid.cl``
(grid build by a stable radix sort of cell keys, lookups), ``kernels/photon_gather.cl`` (radiance
estimates, final gathering, the ``photon`` method's camera pass), ``kernels/photon_camera.cl`` (the
camera paths through delta bounces that the photon methods share), ``kernels/sppm.cl``.

The renderers here have the public shape of :class:`clrender.render.Renderer` (``render(spp,
seed) -> H x W x 3 float32``, ``.stats``, ``.warm_up()``); ``clrender.render(scene,
method="photon")`` dispatches to them.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pyopencl as cl

from .device import Device, checked_buffer, get_device
from .program import Program, build
from .validate import check_request

GRID_ENTRY = "photon_grid.cl"
PHOTON_DIRECT, PHOTON_CAUSTIC, PHOTON_INDIRECT = 0, 1, 2  # kernels/photon_grid.cl
MASK_DIRECT, MASK_CAUSTIC, MASK_INDIRECT = 1 << PHOTON_DIRECT, 1 << PHOTON_CAUSTIC, 1 << PHOTON_INDIRECT
RECORD_BYTES = 28  # 3 floats position, 4 halfs flux + type, octahedral direction and normal (2 uints)
RADIX_BITS = 4
SCAN_CHUNK = 256
MAX_TABLE_BITS = 24
MIN_TABLE_BITS = 10
LOCAL_SIZE = 64  # pinned, as in render.py: PoCL recompiles a kernel for every new local size

_MF = cl.mem_flags


def _buf(ctx: cl.Context, nbytes: int, what: str = "a photon buffer") -> cl.Buffer:
    hint = "lower photons, photons_stored or the resolution"
    return checked_buffer(ctx, _MF.READ_WRITE, max(int(nbytes), 16), what=what, hint=hint)


def _launch(queue: cl.CommandQueue, kernel: cl.Kernel, n: int, *args) -> None:
    """Launch over n work-items at the pinned local size (kernels check their bounds)."""
    kernel.set_args(*args)
    size = max(-(-int(n) // LOCAL_SIZE), 1) * LOCAL_SIZE
    cl.enqueue_nd_range_kernel(queue, kernel, (size,), (LOCAL_SIZE,))


def table_bits(count: int) -> int:
    """Buckets of a map of ``count`` photons: the power of two at or above it (about one photon a
    bucket), within [2^10, 2^24]."""
    return int(min(MAX_TABLE_BITS, max(MIN_TABLE_BITS, math.ceil(math.log2(max(count, 1))))))


def oct_decode(bits: np.ndarray) -> np.ndarray:
    """Host mirror of ``oct_decode`` in kernels/photon_grid.cl: (N,) uint32 -> (N,3) unit vectors."""
    p = np.stack([(bits & 0xFFFF).astype(np.float64), (bits >> 16).astype(np.float64)], -1) * (2 / 65535) - 1
    n = np.concatenate([p, (1 - np.abs(p).sum(-1))[:, None]], -1)
    neg = n[:, 2] < 0
    xy = n[neg, :2]
    n[neg, :2] = (1 - np.abs(xy[:, ::-1])) * np.where(xy >= 0, 1.0, -1.0)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


@dataclass
class PhotonMap:
    """One photon map on the device: records in bucket order and the table of bucket starts.

    Flux is stored relative to ``scale`` (W): the flux of a photon in watts is
    ``flux * scale / emitted``, emitted being the number of photon paths traced for it."""

    pos: cl.Buffer
    flux: cl.Buffer
    dir: cl.Buffer
    nrm: cl.Buffer
    start: cl.Buffer
    count: int
    origin: np.ndarray
    cell: float
    bits: int
    scale: float = 1.0
    emitted: int = 0
    build_seconds: float = 0.0

    @property
    def mask(self) -> int:
        return (1 << self.bits) - 1

    @property
    def nbytes(self) -> int:
        return self.count * RECORD_BYTES + ((1 << self.bits) + 1) * 4

    @property
    def bytes_per_photon(self) -> float:
        return self.nbytes / max(self.count, 1)

    def args(self) -> list:
        grid = np.array([*self.origin, self.cell], np.float32)
        unit = np.float32(self.scale / max(self.emitted, 1))
        return [
            self.pos,
            self.flux,
            self.dir,
            self.nrm,
            self.start,
            grid,
            np.uint32(self.mask),
            np.uint32(self.count),
            unit,
        ]

    def read(self, queue: cl.CommandQueue) -> dict[str, np.ndarray]:
        """The records back on the host (tests, diagnostics)."""
        n = max(self.count, 1)
        pos = np.empty((n, 3), np.float32)
        flux = np.empty((n, 4), np.float16)
        dirs, nrms = np.empty(n, np.uint32), np.empty(n, np.uint32)
        start = np.empty((1 << self.bits) + 1, np.uint32)
        for host, dev in ((pos, self.pos), (flux, self.flux), (dirs, self.dir), (nrms, self.nrm), (start, self.start)):
            cl.enqueue_copy(queue, host, dev)
        queue.finish()
        n = self.count
        return {"pos": pos[:n], "flux": flux[:n].astype(np.float32), "dir": dirs[:n], "nrm": nrms[:n], "start": start}


class GridBuilder:
    """Device primitives for photon maps: exclusive scans, a stable radix sort of (key, value)
    pairs, and grid builds from unsorted records."""

    def __init__(self, device: Device | None = None, program: Program | None = None) -> None:
        self.device = device or get_device()
        self.program = program or build(self.device, [GRID_ENTRY], {})
        self.queue = self.device.queue
        k = self.program.kernel
        self.k_keys, self.k_hist, self.k_scatter = k("grid_keys"), k("radix_histogram"), k("radix_scatter")
        self.k_sums, self.k_apply = k("scan_sums"), k("scan_apply")
        self.k_starts, self.k_reorder = k("grid_starts"), k("grid_reorder")
        # Parallel blocks of the radix sort: many work-items for a GPU, a few per core on a CPU.
        cu = self.device.info.compute_units
        self.radix_items = 8 * cu if self.device.is_cpu else 16384

    def scan(self, data: cl.Buffer, n: int) -> int:
        """Exclusive prefix sum of n uints in place; returns the total (two 4-byte reads)."""
        if n == 0:
            return 0
        last, after = np.zeros(1, np.uint32), np.zeros(1, np.uint32)
        cl.enqueue_copy(self.queue, last, data, src_offset=4 * (n - 1))
        self._scan_device(data, n)
        cl.enqueue_copy(self.queue, after, data, src_offset=4 * (n - 1))
        return int(after[0]) + int(last[0])

    def _scan_device(self, data: cl.Buffer, n: int) -> None:
        """Exclusive scan in place without reading anything back."""
        chunks = -(-n // SCAN_CHUNK)
        sums = _buf(self.device.context, 4 * chunks)
        _launch(self.queue, self.k_sums, chunks, data, np.uint32(n), np.uint32(SCAN_CHUNK), sums)
        if chunks > 1:
            self._scan_device(sums, chunks)
        else:
            cl.enqueue_fill_buffer(self.queue, sums, np.zeros(1, np.uint32), 0, 4)
        _launch(self.queue, self.k_apply, chunks, data, np.uint32(n), np.uint32(SCAN_CHUNK), sums)

    def sort_pairs(self, keys: cl.Buffer, vals: cl.Buffer, n: int, bits: int) -> tuple[cl.Buffer, cl.Buffer]:
        """Stable LSD radix sort of n (key, value) uint pairs by the low ``bits`` key bits;
        returns the buffers holding the result (the inputs are reused as scratch)."""
        ctx = self.device.context
        if n <= 1:
            return keys, vals
        block = max(256, -(-n // self.radix_items))
        nblocks = -(-n // block)
        hist = _buf(ctx, 4 * nblocks * (1 << RADIX_BITS))
        keys2, vals2 = _buf(ctx, 4 * n), _buf(ctx, 4 * n)
        src, dst = (keys, vals), (keys2, vals2)
        for shift in range(0, bits, RADIX_BITS):
            u = np.uint32
            _launch(self.queue, self.k_hist, nblocks, src[0], u(n), u(shift), u(block), u(nblocks), hist)
            self._scan_device(hist, nblocks * (1 << RADIX_BITS))
            _launch(
                self.queue,
                self.k_scatter,
                nblocks,
                src[0],
                src[1],
                u(n),
                u(shift),
                u(block),
                u(nblocks),
                hist,
                dst[0],
                dst[1],
            )
            src, dst = dst, src
        return src

    def build(
        self,
        pos: cl.Buffer,
        flux: cl.Buffer,
        dirs: cl.Buffer,
        nrms: cl.Buffer,
        count: int,
        cell: float,
        lo: np.ndarray,
        *,
        bits: int | None = None,
        scale: float = 1.0,
        emitted: int = 0,
    ) -> PhotonMap:
        """A map of ``count`` unsorted records (their buffers are left as they are).

        ``cell`` is the grid spacing (lookups need radius <= cell; 2 r gives 2 x 2 x 2 cells),
        ``lo`` the corner the cells are counted from."""
        t0 = time.perf_counter()
        ctx, q = self.device.context, self.queue
        bits = table_bits(count) if bits is None else bits
        table = 1 << bits
        grid = np.array([*lo, cell], np.float32)
        keys, vals = _buf(ctx, 4 * count), _buf(ctx, 4 * count)
        start = _buf(ctx, 4 * (table + 1))
        u = np.uint32
        if count:
            _launch(q, self.k_keys, count, pos, u(count), grid, u(table - 1), keys, vals)
            keys, vals = self.sort_pairs(keys, vals, count, bits)
        _launch(q, self.k_starts, count + 1, keys, u(count), u(table - 1), start)
        spos, sflux, sdir, snrm = (
            _buf(ctx, 12 * count),
            _buf(ctx, 8 * count),
            _buf(ctx, 4 * count),
            _buf(ctx, 4 * count),
        )
        if count:
            _launch(q, self.k_reorder, count, vals, u(count), pos, flux, dirs, nrms, spos, sflux, sdir, snrm)
        q.finish()
        return PhotonMap(
            spos,
            sflux,
            sdir,
            snrm,
            start,
            count,
            np.asarray(lo, np.float32),
            float(cell),
            bits,
            scale,
            emitted,
            time.perf_counter() - t0,
        )

    def build_from_host(
        self,
        pos: np.ndarray,
        flux: np.ndarray,
        dirs: np.ndarray,
        cell: float,
        *,
        nrms: np.ndarray | None = None,
        bits: int | None = None,
    ) -> PhotonMap:
        """A map of host arrays: pos (N,3) float32, flux (N,4) (rgb, type), dirs and nrms (N,)
        uint32 octahedral (nrms defaults to dirs)."""
        ctx = self.device.context
        pos = np.ascontiguousarray(pos, np.float32)
        n = len(pos)
        fl = np.ascontiguousarray(flux, np.float16)
        dr = np.ascontiguousarray(dirs, np.uint32)
        nr = dr if nrms is None else np.ascontiguousarray(nrms, np.uint32)
        mk = lambda a: cl.Buffer(ctx, _MF.READ_ONLY | _MF.COPY_HOST_PTR, hostbuf=a) if a.nbytes else _buf(ctx, 16)  # noqa: E731
        lo = pos.min(axis=0) if n else np.zeros(3, np.float32)
        return self.build(mk(pos), mk(fl), mk(dr), mk(nr), n, cell, lo, bits=bits)


# ---------------------------------------------------------------------------------------------
# Photon tracing

PROGRAM_ENTRY = "sppm.cl"  # requires photon_gather.cl, photon.cl, photon_grid.cl and the scene's files
PASS_SECONDS = 0.2
PCOUNT_SIZE = 8  # kernels/photon.cl PCOUNT_*
PATH_ABSORBED, PATH_ESCAPED, PATH_DEPTH_LIMIT, PATH_LOST = 0, 1, 2, 3
MAT_TWO_SIDED = 2
LIGHT_POINT, LIGHT_DIRECTIONAL = 0, 1


def scene_bounds(arrays) -> tuple[np.ndarray, np.ndarray]:
    """Box of the bounded primitives (planes are unbounded and left out)."""
    if len(arrays.bvh.node_lo):
        lo = np.asarray(arrays.bvh.node_lo[0], np.float64)
        hi = np.asarray(arrays.bvh.node_hi[0], np.float64)
        if np.isfinite(lo).all() and np.isfinite(hi).all() and (hi >= lo).all():
            return lo, hi
    return -np.ones(3), np.ones(3)


def spot_solid_angle(cutoff: float, beam: float) -> float:
    """Integral of a spot's falloff over the sphere (4 pi for a point light, cutoff pi)."""
    if cutoff >= np.pi:
        return 4 * np.pi
    theta = np.linspace(0.0, cutoff, 4097)
    ramp = np.clip((cutoff - theta) / max(cutoff - beam, 1e-12), 0.0, 1.0)
    falloff = np.where(theta <= beam, 1.0, ramp)
    y = falloff * np.sin(theta)
    return float(2 * np.pi * np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(theta)))  # trapezoids


def light_powers(arrays, bounds: np.ndarray) -> np.ndarray:
    """Emitted power (W, rgb) of every light, as ``sample_light_emission`` in lights.cl has it:
    point 4 pi I, directional E pi R^2 (R the bounding sphere's radius), area pi Le A per side."""
    powers = np.zeros((arrays.num_lights, 3))
    for i in range(arrays.num_lights):
        rec = arrays.lights[i].astype(np.float32)
        kind = int(rec[0, 3])
        if kind == LIGHT_POINT:
            powers[i] = spot_solid_angle(float(rec[2, 3]), float(rec[1, 3])) * rec[1, :3]
        elif kind == LIGHT_DIRECTIONAL:
            powers[i] = np.pi * float(bounds[3]) ** 2 * rec[1, :3]
        else:
            mat = int(rec[2, 3:4].view(np.int32)[0])
            m = arrays.materials[mat]
            flags = int(m[5, 1:2].view(np.int32)[0])
            sides = 2.0 if flags & MAT_TWO_SIDED else 1.0
            powers[i] = np.pi * float(rec[2, 2]) * sides * m[4, :3]
    return powers


@dataclass
class PhotonPassStats:
    """One photon pass: the stop criterion that ended it and what the photons did."""

    emitted: int = 0  # photon paths traced (the count every photon's share divides by)
    stored: int = 0  # records kept (all maps' types together)
    escaped: int = 0  # left the scene
    absorbed: int = 0  # ended by Russian roulette
    depth_limited: int = 0
    lost: int = 0  # never emitted or non-finite
    rays: int = 0
    seconds: float = 0.0
    halt: str = ""  # "emitted", "stored" or "escaped"
    map_counts: dict[str, int] = field(default_factory=dict)

    @property
    def photons_per_second(self) -> float:
        return self.emitted / self.seconds if self.seconds > 0 else 0.0

    def add(self, other: PhotonPassStats) -> None:
        for name in ("emitted", "stored", "escaped", "absorbed", "depth_limited", "lost", "rays"):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.seconds += other.seconds
        self.halt = other.halt
        for k, v in other.map_counts.items():
            self.map_counts[k] = self.map_counts.get(k, 0) + v


@dataclass
class Records:
    """Unsorted photon records on the device."""

    pos: cl.Buffer
    flux: cl.Buffer
    dir: cl.Buffer
    nrm: cl.Buffer
    count: int


class PhotonTracer:
    """Photon passes on one device scene: batches of paths, each path writing its records into
    its own slots, then packed per map by a prefix sum (deterministic order: path, bounce)."""

    def __init__(self, device: Device, dscene, settings, program: Program, grid: GridBuilder) -> None:
        self.device, self.dscene, self.settings, self.program, self.grid = device, dscene, settings, program, grid
        self.queue = device.queue
        lo, hi = scene_bounds(dscene.arrays)
        self.lo, self.hi = lo, hi
        centre = 0.5 * (lo + hi)
        radius = 0.5 * float(np.linalg.norm(hi - lo)) * 1.01 + 1e-6
        self.bounds = np.array([*centre, radius], np.float32)
        self.powers = light_powers(dscene.arrays, self.bounds)
        scalar = self.powers.mean(axis=1) if len(self.powers) else np.zeros(0)
        total = float(scalar.sum())
        self.scale = total  # W: a photon's relative flux 1 is this power over the paths emitted
        cdf = np.cumsum(scalar) / total if total > 0 else np.zeros(max(len(scalar), 1))
        if total > 0:
            cdf[-1] = 1.0
        ctx = device.context
        self.cdf = cl.Buffer(ctx, _MF.READ_ONLY | _MF.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(cdf, np.float32))
        self.depth = int(self.program_defines().get("PHOTON_MAX_DEPTH", 8))
        # Paths per batch: their slots (PHOTON_MAX_DEPTH records each, 28 bytes a record) stay
        # within 2^22 records (117 MB) on a CPU, 2^24 on a GPU, and the largest (12 bytes a
        # record) within the device's per-buffer limit.
        slot_cap = min((1 << 22) if device.is_cpu else (1 << 24), device.device.max_mem_alloc_size // 12)
        self.batch = max(1024, min((1 << 17) if device.is_cpu else (1 << 20), slot_cap // self.depth))
        slots = self.batch * self.depth
        self.slot_pos, self.slot_flux = _buf(ctx, 12 * slots), _buf(ctx, 8 * slots)
        self.slot_dir, self.slot_nrm = _buf(ctx, 4 * slots), _buf(ctx, 4 * slots)
        self.path_info = _buf(ctx, 4 * self.batch)
        self.counts = _buf(ctx, 4 * self.batch)
        self.counters = _buf(ctx, 4 * PCOUNT_SIZE)
        self.extra_args: list = []  # after the counters: the illumination map's texel layout (ILLUM_MAP)
        self.k_trace = program.kernel("trace_photons")
        self.k_count = program.kernel("photon_count")
        self.k_compact = program.kernel("photon_compact")

    def program_defines(self) -> dict[str, object]:
        return photon_defines(self.settings)

    @property
    def can_emit(self) -> bool:
        return self.scale > 0 and self.dscene.arrays.num_lights > 0

    def trace(
        self,
        seed: int,
        masks: dict[str, int],
        *,
        emitted: int,
        stored: int = 0,
        escaped: int = 0,
        first_path: int = 0,
    ) -> tuple[dict[str, Records], PhotonPassStats]:
        """Trace until ``emitted`` paths, or ``stored`` records (of the masks' types), or
        ``escaped`` photons out of the scene (0: no such limit), whichever comes first. Returns the
        records of each named map (its mask of PHOTON_* types) and the pass statistics."""
        t0 = time.perf_counter()
        q, ctx, u = self.queue, self.device.context, np.uint32
        store_mask = 0
        for m in masks.values():
            store_mask |= m
        st = PhotonPassStats(halt="emitted")
        parts: dict[str, list[Records]] = {name: [] for name in masks}
        done = 0
        if not self.can_emit:
            emitted = 0
        counters = np.zeros(PCOUNT_SIZE, np.int32)
        while done < emitted:
            n = min(self.batch, emitted - done)
            cl.enqueue_fill_buffer(q, self.counters, np.zeros(1, np.int32), 0, 4 * PCOUNT_SIZE)
            _launch(
                q,
                self.k_trace,
                n,
                *self.dscene.args,
                self.cdf,
                self.bounds,
                np.float32(1.0 / self.scale),
                u(first_path + done),
                u(n),
                u(seed),
                np.int32(store_mask),
                self.slot_pos,
                self.slot_flux,
                self.slot_dir,
                self.slot_nrm,
                self.path_info,
                self.counters,
                *self.extra_args,
            )
            cl.enqueue_copy(q, counters, self.counters)
            c = counters.astype(np.int64)
            cut = n
            batch = PhotonPassStats(
                emitted=n,
                stored=int(c[3]),
                escaped=int(c[1]),
                absorbed=int(c[2]),
                depth_limited=int(c[5]),
                rays=int(c[4]),
            )
            batch.lost = n - batch.escaped - batch.absorbed - batch.depth_limited
            over_stored = stored > 0 and st.stored + batch.stored >= stored
            over_escaped = escaped > 0 and st.escaped + batch.escaped >= escaped
            if over_stored or over_escaped:
                # Cut the batch at the path that reaches the limit (inclusive): its statistics
                # come from the per-path records.
                info = np.empty(n, np.uint32)
                cl.enqueue_copy(q, info, self.path_info)
                cum_stored = np.cumsum(info & 0xFFFF)
                reason = info >> 30
                cum_escaped = np.cumsum(reason == PATH_ESCAPED)
                cuts = []
                if over_stored:
                    cuts.append((int(np.searchsorted(cum_stored, stored - st.stored)) + 1, "stored"))
                if over_escaped:
                    cuts.append((int(np.searchsorted(cum_escaped, escaped - st.escaped)) + 1, "escaped"))
                cut, halt = min(cuts)
                cut = min(cut, n)
                r = reason[:cut]
                batch = PhotonPassStats(
                    emitted=cut,
                    stored=int(cum_stored[cut - 1]),
                    escaped=int((r == PATH_ESCAPED).sum()),
                    absorbed=int((r == PATH_ABSORBED).sum()),
                    depth_limited=int((r == PATH_DEPTH_LIMIT).sum()),
                    lost=int((r == PATH_LOST).sum()),
                    rays=int(c[4] * cut // n),  # rays are counted per batch: prorated
                    halt=halt,
                )
            for name, mask in masks.items():
                _launch(q, self.k_count, n, self.path_info, self.slot_flux, u(cut), u(n), np.int32(mask), self.counts)
                total = self.grid.scan(self.counts, n)
                rec = Records(
                    _buf(ctx, 12 * total), _buf(ctx, 8 * total), _buf(ctx, 4 * total), _buf(ctx, 4 * total), total
                )
                if total:
                    _launch(
                        q,
                        self.k_compact,
                        cut,
                        self.path_info,
                        self.slot_pos,
                        self.slot_flux,
                        self.slot_dir,
                        self.slot_nrm,
                        u(cut),
                        np.int32(mask),
                        self.counts,
                        u(0),
                        rec.pos,
                        rec.flux,
                        rec.dir,
                        rec.nrm,
                    )
                parts[name].append(rec)
                batch.map_counts[name] = total
            st.add(batch)
            if not batch.halt:
                st.halt = "emitted"
            done += cut
            if cut < n:
                break
        q.finish()
        out = {name: self._concat(recs) for name, recs in parts.items()}
        st.seconds = time.perf_counter() - t0
        return out, st

    def _concat(self, recs: list[Records]) -> Records:
        recs = [r for r in recs if r.count]
        if not recs:
            ctx = self.device.context
            return Records(_buf(ctx, 16), _buf(ctx, 16), _buf(ctx, 16), _buf(ctx, 16), 0)
        if len(recs) == 1:
            return recs[0]
        total = sum(r.count for r in recs)
        ctx, q = self.device.context, self.queue
        out = Records(_buf(ctx, 12 * total), _buf(ctx, 8 * total), _buf(ctx, 4 * total), _buf(ctx, 4 * total), total)
        at = 0
        for r in recs:
            for dst, src, size in (
                (out.pos, r.pos, 12),
                (out.flux, r.flux, 8),
                (out.dir, r.dir, 4),
                (out.nrm, r.nrm, 4),
            ):
                cl.enqueue_copy(q, dst, src, byte_count=size * r.count, dst_offset=size * at)
            at += r.count
        return out

    def build_map(self, rec: Records, cell: float, *, emitted: int) -> PhotonMap:
        """A grid over the records; flux in W is flux * scale / emitted."""
        lo = (self.lo - 1e-3 * max(float(np.abs(self.hi - self.lo).max()), 1e-6)).astype(np.float32)
        m = self.grid.build(rec.pos, rec.flux, rec.dir, rec.nrm, rec.count, cell, lo, scale=self.scale, emitted=emitted)
        return m


def photon_defines(settings) -> dict[str, object]:
    from .scene import PHOTON_FILTERS

    return {
        "MAX_DEPTH": settings.max_depth,
        "RR_DEPTH": settings.rr_depth,
        "PHOTON_MAX_DEPTH": max(settings.max_depth, 1),
        "PHOTON_K": settings.photon_k,
        "PHOTON_FILTER": PHOTON_FILTERS.index(settings.photon_filter),
    }


# ---------------------------------------------------------------------------------------------
# Renderers

AUTO_NEIGHBOURS = 40  # automatic radius: about this many photons expected within it on a surface
SPPM_AUTO_NEIGHBOURS = 12  # sppm's initial radius, from the first pass's photon density
CAMERA_SAMPLE_PHOTONS = 0.2  # sppm: a camera sample per pixel and iteration per 0.2 photons a pixel (cap 32)
FG_MAP_RADIUS_PIXELS = 1.5  # automatic FG-map interpolation radius, in units of the point spacing


def surface_area(arrays) -> float:
    """Total area of the bounded surfaces (triangles and spheres; planes are unbounded)."""
    area = 0.0
    if len(arrays.tri_pos):
        p = arrays.tri_pos.astype(np.float64)
        area += 0.5 * float(np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())
    if len(arrays.spheres):
        area += float((4 * np.pi * arrays.spheres[:, 3].astype(np.float64) ** 2).sum())
    return area


def density_radius(area: float, count: int, neighbours: int, fallback: float) -> float:
    """Radius holding ``neighbours`` photons on average when ``count`` cover ``area`` evenly."""
    if count <= 0 or area <= 0:
        return fallback
    return math.sqrt(neighbours * area / (math.pi * count))


def neighbour_radius(positions: np.ndarray, neighbours: int, fallback: float, queries: int = 2048) -> float:
    """The radius holding ``neighbours`` photons around a typical photon, from the photons' own
    spacing where they landed.

    Unlike :func:`density_radius`, which spreads them over all the scene's area, this sees
    where they are: smallpt's walls are spheres of radius 1e5 whose area (1.3e11) lies nearly
    all outside the room the photons stay in, and the even-spread radius came out 40 times the
    room (half the indirect light lost at the disk's edges, 27 s of lookups). The median over
    ``queries`` sampled photons of the distance to their NEAREST-th neighbour among a random
    subset, scaled as a surface density: r grows as sqrt(photons held / density).
    Sampling is seeded, so the radius is repeatable."""
    count = len(positions)
    if count <= neighbours:
        return fallback
    rng = np.random.default_rng(0x5EED)
    subset = min(count, 16384)
    nearest = min(8, subset - 1)
    pts = positions[rng.choice(count, subset, replace=False)].astype(np.float64)
    q = pts[rng.choice(subset, min(queries, subset), replace=False)]
    radii = []
    for chunk in np.array_split(q, max(1, len(q) // 256)):
        d2 = ((chunk[:, None, :] - pts[None, :, :]) ** 2).sum(-1)
        radii.append(np.sqrt(np.partition(d2, nearest, axis=1)[:, nearest]))  # [:, 0] is the query itself
    return float(np.median(np.concatenate(radii))) * math.sqrt(neighbours * subset / (nearest * count))


def _render_stats_type():
    from .render import RenderStats

    @dataclass
    class PhotonRenderStats(RenderStats):
        """RenderStats plus the photon passes'."""

        photon_seconds: float = 0.0  # tracing and map builds
        photons_emitted: int = 0
        photons_stored: int = 0
        photons_escaped: int = 0
        photon_rays: int = 0
        trace_seconds: float = 0.0
        map_bytes: int = 0
        map_photons: int = 0
        radius: float = 0.0
        caustic_radius: float = 0.0
        iterations: int = 0
        photon_halt: str = ""
        fg_points: int = 0

        @property
        def photons_per_second(self) -> float:
            return self.photons_emitted / self.trace_seconds if self.trace_seconds > 0 else 0.0

        @property
        def photons(self) -> int:  # what clrender.compare reports
            return self.photons_emitted

        @property
        def bytes_per_photon(self) -> float:
            return self.map_bytes / self.map_photons if self.map_photons else 0.0

    return PhotonRenderStats


class _PhotonRendererBase:
    """Scene, device, program, film buffers and photon tracer shared by the photon methods."""

    EXTRA_DEFINES: dict[str, object] = {}
    CHECKPOINTS = False  # photon maps are rebuilt per pass: nothing to resume from

    def __init__(
        self,
        scene,
        method: str | None = None,
        *,
        max_depth: int | None = None,
        device: Device | str | None = None,
        device_scene=None,
    ) -> None:
        import dataclasses

        from .device_scene import upload

        self.device = device if isinstance(device, Device) else get_device(device)
        check_request(max_depth=max_depth)
        settings = scene.settings
        if max_depth is not None:
            settings = dataclasses.replace(settings, max_depth=max_depth)
        self.method_name = method or settings.method
        self.scene, self.settings = scene, settings
        self.dscene = device_scene or upload(self.device, scene)
        camera = {"ORTHOGRAPHIC_CAMERA": scene.camera.ortho_size is not None}  # kernels/camera.cl
        defines = {**self.dscene.defines, **camera, **photon_defines(settings), **self.EXTRA_DEFINES}
        self.program = build(self.device, [PROGRAM_ENTRY], defines)
        self.grid = GridBuilder(self.device, self.program)
        self.tracer = PhotonTracer(self.device, self.dscene, settings, self.program, self.grid)
        ctx = self.device.context
        cam = scene.camera
        self.width, self.height = cam.width, cam.height
        self.n_pixels = cam.width * cam.height
        from .render import film_buffers

        self.camera_buf, self.world_buf, self.accum, self.accum_comp, self.counters = film_buffers(ctx, cam, settings)
        self.area = surface_area(self.dscene.arrays)
        self.stats = _render_stats_type()(self.method_name, self.device.describe())
        self.stats.compile_seconds = self.program.build_seconds
        self.stats.bvh_seconds = self.dscene.arrays.build_seconds
        e = _buf(ctx, 16)
        self._empty = self.grid.build(e, e, e, e, 0, 1.0, np.zeros(3, np.float32))

    # film -------------------------------------------------------------------------------
    def _reset_film(self) -> None:
        q = self.device.queue
        cl.enqueue_fill_buffer(q, self.accum, np.zeros(1, np.float32), 0, 2 * self.n_pixels * 16)
        cl.enqueue_fill_buffer(q, self.accum_comp, np.zeros(1, np.float32), 0, 2 * self.n_pixels * 16)
        cl.enqueue_fill_buffer(q, self.counters, np.zeros(1, np.int32), 0, 16)

    def _film_args(self, start: int, count: int, seed: int, spp_total: int) -> list:
        from .render import film_args
        from .scene import SAMPLERS

        return film_args(self, start, count, seed, SAMPLERS.index(self.settings.sampler), spp_total)

    def _film_mean(self, spp: int) -> np.ndarray:
        q = self.device.queue
        sums = np.empty((2, self.n_pixels, 4), np.float32)
        comps = np.empty_like(sums)
        cl.enqueue_copy(q, sums, self.accum)
        cl.enqueue_copy(q, comps, self.accum_comp)
        q.finish()
        total = (sums[..., :3].astype(np.float64) - comps[..., :3]).sum(axis=0)
        return (total / max(spp, 1)).reshape(self.height, self.width, 3)

    def _read_counters(self) -> np.ndarray:
        c = np.zeros(4, np.int32)
        cl.enqueue_copy(self.device.queue, c, self.counters)
        cl.enqueue_fill_buffer(self.device.queue, self.counters, np.zeros(1, np.int32), 0, 16)
        return c

    def pixel_footprint(self) -> float:
        """World size of one pixel at the look-at distance."""
        cam = self.scene.camera
        dist = float(np.linalg.norm(np.asarray(cam.look_at) - np.asarray(cam.eye)))
        return 2 * math.tan(math.radians(cam.fov) / 2) * dist / cam.frame_height

    def _reset_stats(self) -> None:
        st = self.stats
        for name in ("photons_emitted", "photons_stored", "photons_escaped", "photon_rays", "rays", "nonfinite"):
            setattr(st, name, 0)
        st.trace_seconds = 0.0

    def _prepare(self, seed: int) -> None:
        """The photon pass of a render (maps): the subclass's."""

    def warm_up(self) -> float:
        """Compile-on-first-launch costs kept out of timings: the method's launches once, on a
        photon pass of at most 1024 paths. Returns the seconds it took; replaces self.stats."""
        import dataclasses

        t0 = time.perf_counter()
        saved = self.settings
        self.settings = dataclasses.replace(saved, photons=min(saved.photons, 1024), photons_stored=0)
        try:
            self._warm_launches()
        finally:
            self.settings = saved
        self.stats = _render_stats_type()(self.method_name, self.device.describe())
        self.stats.compile_seconds = self.program.build_seconds
        self._warm = True
        return time.perf_counter() - t0

    def _warm_launches(self) -> None:
        """What warm_up runs: a photon pass and a one-sample camera pass (SPPM: one iteration)."""
        self._prepare(0)
        self._reset_film()
        self._launch(0, 1, 0, 1)
        self.device.queue.finish()

    def _ensure_warm(self) -> None:
        """Warms up once (PoCL compiles at first launches), adding that time to compile_seconds."""
        if not getattr(self, "_warm", False):
            seconds = self.warm_up()
            self.stats.compile_seconds += seconds

    def _progressive_target(self, spp, time_limit, noise, resume, checkpoint) -> int:
        """render_progressive's start for every photon method: refuses what they do not support
        (checkpoints, the noise halt), warms up, and returns the spp target (the scene's, or
        unlimited under a time limit)."""
        from .errors import ClrenderError

        if resume is not None or checkpoint is not None:
            raise ClrenderError(f"{self.method_name}: checkpoints are not supported by the photon methods")
        if noise is not None:
            raise ClrenderError(f"{self.method_name}: the noise halt is not supported by the photon methods")
        self._ensure_warm()
        return spp or (self.settings.spp if time_limit is None else 1 << 24)

    def _launch(self, start: int, count: int, seed: int, spp_total: int) -> None:
        raise NotImplementedError

    def _camera_passes(self, spp: int, seed: int, time_limit, stop, callback, t0: float) -> np.ndarray:
        """Camera passes of about PASS_SECONDS into the film until spp samples, the time limit
        (counted from t0, the photon pass included) or stop(); returns the mean image."""
        from .progressive import HALT_INTERRUPTED, HALT_SPP, HALT_TIME, Progress

        st = self.stats
        self._reset_film()
        done, per_pass, passes, halt = 0, 1, 0, HALT_SPP
        while done < spp:
            elapsed = time.perf_counter() - t0
            if time_limit is not None and elapsed >= time_limit and done > 0:
                halt = HALT_TIME
                break
            if stop is not None and done > 0 and stop():
                halt = HALT_INTERRUPTED
                break
            count = min(per_pass, spp - done)
            t1 = time.perf_counter()
            self._launch(done, count, seed, spp)
            c = self._read_counters()
            self.device.queue.finish()
            dt = time.perf_counter() - t1
            st.rays += int(c[0])
            st.nonfinite += int(c[1])
            done += count
            passes += 1
            per_pass = max(1, min(4 * count, int(PASS_SECONDS * count / max(dt, 1e-6))))
            if callback is not None:
                el = time.perf_counter() - t0
                rate = done * self.n_pixels / el if el > 0 else 0.0
                callback(Progress(done, spp, el, rate, None, passes, self.n_pixels, time_limit, None))
        image = self._film_mean(done).astype(np.float32)
        st.spp, st.passes, st.halt = done, passes, halt
        st.render_seconds = time.perf_counter() - t0
        return image

    def render(self, spp: int | None = None, seed: int | None = None, progress=None) -> np.ndarray:
        """The photon pass, then spp camera samples per pixel; H x W x 3 float32 radiance."""
        check_request(spp=spp, seed=seed)
        callback = None
        if progress is not None:
            callback = lambda p: progress(p.spp, p.target)  # noqa: E731
        return self.render_progressive(spp, seed, callback=callback)

    def render_progressive(
        self,
        spp: int | None = None,
        seed: int | None = None,
        *,
        time_limit: float | None = None,
        noise: float | None = None,
        callback=None,
        resume=None,
        checkpoint=None,
        checkpoint_every: float = 10.0,
        stop=None,
    ) -> np.ndarray:
        """Renderer.render_progressive's interface (what the CLI calls): spp, time_limit and
        stop halts; checkpoints and the noise halt are not supported by the photon methods."""
        check_request(spp=spp, seed=seed, time_limit=time_limit, noise=noise)
        spp = self._progressive_target(spp, time_limit, noise, resume, checkpoint)
        seed = self.settings.seed if seed is None else seed
        self._reset_stats()
        t0 = time.perf_counter()
        self._prepare(seed)
        image = self._camera_passes(spp, seed, time_limit, stop, callback, t0)
        self.stats.rays += self.stats.photon_rays  # camera, shadow and photon rays together
        return image

    def _auto_radius(self, rec: Records, neighbours: int) -> float:
        """A lookup radius holding about ``neighbours`` of ``rec``'s photons where they lie:
        the smaller of the even-spread estimate over the scene's area and the photons' own
        spacing (neighbour_radius), which only the positions read back can tell."""
        fallback = 0.01 * float(np.linalg.norm(self.tracer.hi - self.tracer.lo))
        spread = density_radius(self.area, rec.count, neighbours, fallback)
        if rec.count <= neighbours:
            return spread
        pos = np.empty((rec.count, 3), np.float32)
        cl.enqueue_copy(self.device.queue, pos, rec.pos)
        return min(spread, neighbour_radius(pos, neighbours, fallback))

    def _photon_pass(self, seed: int, masks: dict[str, int], first_path: int = 0) -> tuple[dict, PhotonPassStats]:
        """A photon pass with the settings' limits (photons, photons_stored, photons_escaped),
        counted in the render's stats."""
        s = self.settings
        recs, st = self.tracer.trace(
            seed,
            masks,
            emitted=s.photons,
            stored=s.photons_stored,
            escaped=s.photons_escaped,
            first_path=first_path,
        )
        self._note_pass(st)
        return recs, st

    def _note_pass(self, st: PhotonPassStats) -> None:
        s = self.stats
        s.photons_emitted += st.emitted
        s.photons_stored += st.stored
        s.photons_escaped += st.escaped
        s.photon_rays += st.rays
        s.trace_seconds += st.seconds
        s.photon_halt = st.halt


class PhotonRenderer(_PhotonRendererBase):
    """``method="photon"``: global and caustic photon maps, camera rays through specular bounces
    to the first non-specular hit, direct light by shadow rays, caustics from the caustic map,
    indirect light from the global map or by final gathering (optionally through an FG map)."""

    def __init__(self, scene, method: str | None = "photon", **kw) -> None:
        super().__init__(scene, method or "photon", **kw)
        self.kernel = self.program.kernel("render_photon")
        self.k_fg_points = self.program.kernel("fg_map_points")
        self.maps: dict[str, PhotonMap] = {}

    def build_maps(self, seed: int) -> dict[str, PhotonMap]:
        """The photon pass: global map (photons after the first bounce) and caustic map
        (light, specular+, non-specular), then the FG map if final gathering uses one."""
        t0 = time.perf_counter()
        s = self.settings
        gmask = MASK_CAUSTIC | MASK_INDIRECT if s.final_gather > 0 else MASK_INDIRECT
        recs, st = self._photon_pass(seed, {"global": gmask, "caustic": MASK_CAUSTIC})
        gr = s.radius or self._auto_radius(recs["global"], AUTO_NEIGHBOURS)
        cr = s.caustic_radius or 0.5 * gr
        self.radius, self.caustic_radius = gr, cr
        maps = {
            "global": self.tracer.build_map(recs["global"], 2 * gr, emitted=st.emitted),
            "caustic": self.tracer.build_map(recs["caustic"], 2 * cr, emitted=st.emitted),
        }
        maps["fg"] = self._empty
        self.fg_radius = 1.0
        if s.final_gather > 0 and s.fg_spacing > 0:
            maps["fg"] = self._build_fg_map(maps["global"], gr, seed)
        self.maps = maps
        self.stats.photon_seconds = time.perf_counter() - t0
        self.stats.map_bytes = maps["global"].nbytes + maps["caustic"].nbytes
        self.stats.map_photons = maps["global"].count + maps["caustic"].count
        self.stats.radius, self.stats.caustic_radius = gr, cr
        return maps

    def _build_fg_map(self, gmap: PhotonMap, gr: float, seed: int) -> PhotonMap:
        s = self.settings
        spacing = s.fg_spacing
        bw, bh = -(-self.width // spacing), -(-self.height // spacing)
        n = bw * bh
        ctx, q = self.device.context, self.device.queue
        pos, flux, dirs, nrms = _buf(ctx, 12 * n), _buf(ctx, 8 * n), _buf(ctx, 4 * n), _buf(ctx, 4 * n)
        counters = _buf(ctx, 16)
        cl.enqueue_fill_buffer(q, counters, np.zeros(1, np.int32), 0, 16)
        _launch(
            q,
            self.k_fg_points,
            n,
            *self.dscene.args,
            self.camera_buf,
            np.int32(self.width),
            np.int32(self.height),
            np.int32(spacing),
            *gmap.args(),
            np.float32(gr),
            np.int32(s.final_gather),
            np.uint32(seed),
            pos,
            flux,
            dirs,
            nrms,
            counters,
        )
        hp, hf, hd = np.empty((n, 3), np.float32), np.empty((n, 4), np.float16), np.empty(n, np.uint32)
        for host, dev in ((hp, pos), (hf, flux), (hd, dirs)):
            cl.enqueue_copy(q, host, dev)
        q.finish()
        keep = hf[:, 3] == 0
        self.fg_radius = FG_MAP_RADIUS_PIXELS * spacing * self.pixel_footprint()
        self.stats.fg_points = int(keep.sum())
        return self.grid.build_from_host(hp[keep], hf[keep], hd[keep], 2 * self.fg_radius)

    def _launch(self, start: int, count: int, seed: int, spp_total: int) -> None:
        m = self.maps
        _launch(
            self.device.queue,
            self.kernel,
            self.n_pixels,
            *self.dscene.args,
            *self._film_args(start, count, seed, spp_total),
            *m["global"].args(),
            *m["caustic"].args(),
            *m["fg"].args(),
            np.float32(self.radius),
            np.float32(self.caustic_radius),
            np.float32(self.fg_radius),
            np.int32(self.settings.final_gather),
        )

    def _prepare(self, seed: int) -> None:
        self.build_maps(seed)


class SPPMRenderer(_PhotonRendererBase):
    """``method="sppm"``: stochastic progressive photon mapping; ``render(spp)`` runs spp
    iterations (one camera sample per pixel and one photon pass of ``photons`` paths each)."""

    def __init__(self, scene, method: str | None = "sppm", *, camera_samples: int | None = None, **kw) -> None:
        super().__init__(scene, method or "sppm", **kw)
        # Camera samples per pixel and iteration (all add direct light, the first leaves the
        # visible point): by default about as many camera rays as photon rays per iteration.
        auto = round(self.settings.photons / (CAMERA_SAMPLE_PHOTONS * self.n_pixels))
        self.camera_samples = int(camera_samples or min(max(1, auto), 32))
        self.k_camera = self.program.kernel("sppm_camera")
        self.k_update = self.program.kernel("sppm_update")
        ctx = self.device.context
        n = self.n_pixels
        self.vp = [_buf(ctx, 16 * n) for _ in range(5)]  # p, ns, ng, wo, beta
        self.vp_mat = _buf(ctx, 4 * n)
        self.vp_tex = _buf(ctx, 48 * n)  # textured kd, ks, kr (HAS_TEXTURES only)
        self.tau = _buf(ctx, 16 * n)
        self.rad = _buf(ctx, 4 * n)
        self.found = _buf(ctx, 4)
        self.iterations = 0
        self.emitted = 0
        self.radius0 = 0.0

    def reset(self) -> None:
        q = self.device.queue
        self._reset_film()
        cl.enqueue_fill_buffer(q, self.tau, np.zeros(1, np.float32), 0, 16 * self.n_pixels)
        self.iterations = 0
        self.emitted = 0
        self.radius0 = 0.0

    def _warm_launches(self) -> None:
        self.reset()
        self.iterate(0)
        self.device.queue.finish()
        self.reset()

    def iterate(self, seed: int) -> None:
        """One SPPM iteration: visible points, a photon pass, the per-pixel update."""
        q, s = self.device.queue, self.settings
        it = self.iterations
        _launch(
            q,
            self.k_camera,
            self.n_pixels,
            *self.dscene.args,
            *self._film_args(it * self.camera_samples, self.camera_samples, seed, 1 << 20),
            *self.vp,
            self.vp_mat,
            self.vp_tex,
        )
        recs, st = self._photon_pass(seed, {"global": MASK_CAUSTIC | MASK_INDIRECT}, first_path=self.emitted)
        rec = recs["global"]
        if it == 0:
            self.radius0 = s.radius or self._auto_radius(rec, SPPM_AUTO_NEIGHBOURS)
            cl.enqueue_fill_buffer(q, self.rad, np.float32(self.radius0), 0, 4 * self.n_pixels)
            self.stats.radius = self.radius0
            cell = 2 * self.radius0
        else:
            # Cells of twice the typical radius, never under the largest (lookups need r <= cell).
            radii = np.empty(self.n_pixels, np.float32)
            cl.enqueue_copy(q, radii, self.rad)
            cell = max(float(radii.max()) * 1.001, 2 * float(np.median(radii)))
        pmap = self.tracer.build_map(rec, cell, emitted=1)  # flux in W of path power: scale
        self.emitted += st.emitted
        cl.enqueue_fill_buffer(q, self.found, np.zeros(1, np.int32), 0, 4)
        _launch(
            q,
            self.k_update,
            self.n_pixels,
            self.dscene.args[2],
            *pmap.args(),
            np.int32(self.n_pixels),
            np.float32(s.alpha),
            *self.vp,
            self.vp_mat,
            self.vp_tex,
            self.tau,
            self.rad,
            self.found,
        )
        self.iterations += 1
        self.stats.map_bytes = max(self.stats.map_bytes, pmap.nbytes)
        self.stats.map_photons = max(self.stats.map_photons, pmap.count)

    def image(self) -> np.ndarray:
        """The current estimate: Ld / camera samples + tau / (pi R^2 N_emitted)."""
        q = self.device.queue
        tau = np.empty((self.n_pixels, 4), np.float32)
        rad = np.empty(self.n_pixels, np.float32)
        cl.enqueue_copy(q, tau, self.tau)
        cl.enqueue_copy(q, rad, self.rad)
        q.finish()
        direct = self._film_mean(self.iterations * self.camera_samples).reshape(-1, 3)
        denom = np.pi * rad.astype(np.float64) ** 2 * max(self.emitted, 1)
        indirect = tau[:, :3].astype(np.float64) / denom[:, None]
        return (direct + indirect).reshape(self.height, self.width, 3).astype(np.float32)

    def render(self, spp: int | None = None, seed: int | None = None, progress=None, *, callback=None) -> np.ndarray:
        """spp iterations from scratch; ``callback(renderer, elapsed)`` after each (its own time
        is not counted; a true result stops the render there)."""
        check_request(spp=spp, seed=seed)
        self._ensure_warm()
        return self._iterations(spp, seed, None, None, progress, callback)

    def render_progressive(
        self,
        spp: int | None = None,
        seed: int | None = None,
        *,
        time_limit: float | None = None,
        noise: float | None = None,
        callback=None,
        resume=None,
        checkpoint=None,
        checkpoint_every: float = 10.0,
        stop=None,
    ) -> np.ndarray:
        """Renderer.render_progressive's interface: iterations until spp, time_limit or stop()."""
        check_request(spp=spp, seed=seed, time_limit=time_limit, noise=noise)
        from .progressive import Progress

        spp = self._progressive_target(spp, time_limit, noise, resume, checkpoint)
        progress = None
        if callback is not None:

            def progress(done: int, target: int) -> None:
                el = time.perf_counter() - self._t0
                rate = done * self.n_pixels / el if el > 0 else 0.0
                callback(Progress(done, target, el, rate, None, done, self.n_pixels, time_limit, None))

        return self._iterations(spp, seed, time_limit, stop, progress, None)

    def _iterations(self, spp, seed, time_limit, stop, progress, callback) -> np.ndarray:
        from .progressive import HALT_INTERRUPTED, HALT_SPP, HALT_TIME

        spp = spp or self.settings.spp
        seed = self.settings.seed if seed is None else seed
        st = self.stats
        self._reset_stats()
        self.reset()
        t0 = self._t0 = time.perf_counter()
        paused = 0.0
        halt = HALT_SPP
        for k in range(spp):
            if k > 0 and time_limit is not None and time.perf_counter() - t0 - paused >= time_limit:
                halt = HALT_TIME
                break
            if k > 0 and stop is not None and stop():
                halt = HALT_INTERRUPTED
                break
            self.iterate(seed)
            if callback is not None or progress is not None:
                self.device.queue.finish()
                c0 = time.perf_counter()
                done = callback is not None and callback(self, c0 - t0 - paused)
                if progress is not None:
                    progress(k + 1, spp)
                paused += time.perf_counter() - c0
                if done:
                    break
        image = self.image()
        c = self._read_counters()
        st.rays, st.nonfinite = int(c[0]) + st.photon_rays, int(c[1])
        st.spp = st.iterations = self.iterations
        st.passes, st.halt = self.iterations, halt
        st.render_seconds = time.perf_counter() - t0 - paused
        st.photon_seconds = st.trace_seconds
        return image


def make_renderer(scene, method: str | None = None, **kw):
    """The renderer of a photon method (``photon``, ``sppm``; ``illumination-map``)."""
    name = method or scene.settings.method
    if name == "sppm":
        return SPPMRenderer(scene, name, **kw)
    if name == "illumination-map":
        from .methods.illumination_map import IlluminationMapRenderer

        return IlluminationMapRenderer(scene, name, **kw)
    return PhotonRenderer(scene, name, **kw)
