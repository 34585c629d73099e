"""Photon maps on the device (slides 29-36): photon emission and tracing, hashed uniform grids
built by sorting, the radius rules, and PhotonPassRenderer, the Renderer of the photon methods
(photon, sppm, illumination-map in clrender/methods/), whose prepare() runs a photon pass.

Device code: ``kernels/photon_trace.cl`` (emission, tracing, Russian roulette),
``kernels/photon_grid.cl`` (grid build by a stable radix sort of cell keys, lookups),
``kernels/photon_estimate.cl`` (radiance estimates, final gathering, the FG map),
``kernels/photon_camera.cl`` (the camera paths through delta bounces that the photon methods
share); each method's camera pass is its own ``kernels/<m>.cl``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
import pyopencl as cl

from .device import Device, checked_buffer, get_device
from .device_scene import LIGHT_KIND, MAT_TWO_SIDED, launch_items
from .program import Program, build
from .render import Renderer, RenderStats
from .scene import PHOTON_FILTERS, Settings

GRID_ENTRY = "photon_grid.cl"
SPACING_ENTRY = "photon_spacing.cl"
SPACING_KEEP_MAX = 16  # kernels/photon_spacing.cl
PHOTON_DIRECT, PHOTON_CAUSTIC, PHOTON_INDIRECT = 0, 1, 2  # kernels/photon_grid.cl
MASK_DIRECT, MASK_CAUSTIC, MASK_INDIRECT = 1 << PHOTON_DIRECT, 1 << PHOTON_CAUSTIC, 1 << PHOTON_INDIRECT
RECORD_BYTES = 28  # 3 floats position, 4 halfs flux + type, octahedral direction and normal (2 uints)
RADIX_BITS = 4
SCAN_CHUNK = 256
MAX_TABLE_BITS = 24
MIN_TABLE_BITS = 10

_MF = cl.mem_flags


def photon_buffer(ctx: cl.Context, nbytes: int, what: str = "a photon buffer") -> cl.Buffer:
    hint = "lower photons, photons_stored or the resolution"
    return checked_buffer(ctx, _MF.READ_WRITE, max(int(nbytes), 16), what=what, hint=hint)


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
    pairs, grid builds from unsorted records, and the photons' spacing (kth_nearest)."""

    def __init__(self, device: Device | None = None) -> None:
        self.device = device or get_device()
        self.program = build(self.device, [GRID_ENTRY, SPACING_ENTRY], {})
        self.queue = self.device.queue
        k = self.program.kernel
        self.k_keys, self.k_hist, self.k_scatter = k("grid_keys"), k("radix_histogram"), k("radix_scatter")
        self.k_sums, self.k_apply = k("scan_sums"), k("scan_apply")
        self.k_starts, self.k_reorder = k("grid_starts"), k("grid_reorder")
        self.k_gather, self.k_kth = k("spacing_gather"), k("spacing_kth")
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
        sums = photon_buffer(self.device.context, 4 * chunks)
        launch_items(self.queue, self.k_sums, chunks, data, np.uint32(n), np.uint32(SCAN_CHUNK), sums)
        if chunks > 1:
            self._scan_device(sums, chunks)
        else:
            cl.enqueue_fill_buffer(self.queue, sums, np.zeros(1, np.uint32), 0, 4)
        launch_items(self.queue, self.k_apply, chunks, data, np.uint32(n), np.uint32(SCAN_CHUNK), sums)

    def sort_pairs(self, keys: cl.Buffer, vals: cl.Buffer, n: int, bits: int) -> tuple[cl.Buffer, cl.Buffer]:
        """Stable LSD radix sort of n (key, value) uint pairs by the low ``bits`` key bits;
        returns the buffers holding the result (the inputs are reused as scratch)."""
        ctx = self.device.context
        if n <= 1:
            return keys, vals
        block = max(256, -(-n // self.radix_items))
        nblocks = -(-n // block)
        hist = photon_buffer(ctx, 4 * nblocks * (1 << RADIX_BITS))
        keys2, vals2 = photon_buffer(ctx, 4 * n), photon_buffer(ctx, 4 * n)
        src, dst = (keys, vals), (keys2, vals2)
        for shift in range(0, bits, RADIX_BITS):
            u = np.uint32
            launch_items(self.queue, self.k_hist, nblocks, src[0], u(n), u(shift), u(block), u(nblocks), hist)
            self._scan_device(hist, nblocks * (1 << RADIX_BITS))
            launch_items(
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

    def kth_nearest(self, pos: cl.Buffer, pick: np.ndarray, queries: np.ndarray, keep: int) -> np.ndarray:
        """Among the photons ``pick`` of the records ``pos`` (3 floats each), the keep-th smallest
        squared distance (float32, as kernels/photon_spacing.cl rounds it) from each query (an
        index into ``pick``) to them, the query itself included at distance 0."""
        n, nq = len(pick), len(queries)
        if not 1 <= keep <= min(n, SPACING_KEEP_MAX) or nq == 0:
            raise ValueError(f"kth_nearest: keep {keep} of {n} points (at most {SPACING_KEEP_MAX}), {nq} queries")
        ctx, q = self.device.context, self.queue
        flags = _MF.READ_ONLY | _MF.COPY_HOST_PTR
        pick_buf = cl.Buffer(ctx, flags, hostbuf=np.ascontiguousarray(pick, np.int32))
        query_buf = cl.Buffer(ctx, flags, hostbuf=np.ascontiguousarray(queries, np.int32))
        padded = -(-n // 4) * 4  # whole steps of four points
        coords, kth = photon_buffer(ctx, 12 * padded), photon_buffer(ctx, 4 * nq)
        launch_items(q, self.k_gather, padded, pos, pick_buf, np.int32(n), np.int32(padded), coords)
        launch_items(q, self.k_kth, nq, coords, np.int32(padded), query_buf, np.int32(nq), np.int32(keep), kth)
        out = np.empty(nq, np.float32)
        cl.enqueue_copy(q, out, kth)
        return out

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
        keys, vals = photon_buffer(ctx, 4 * count), photon_buffer(ctx, 4 * count)
        start = photon_buffer(ctx, 4 * (table + 1))
        u = np.uint32
        if count:
            launch_items(q, self.k_keys, count, pos, u(count), grid, u(table - 1), keys, vals)
            keys, vals = self.sort_pairs(keys, vals, count, bits)
        launch_items(q, self.k_starts, count + 1, keys, u(count), u(table - 1), start)
        spos, sflux, sdir, snrm = (
            photon_buffer(ctx, 12 * count),
            photon_buffer(ctx, 8 * count),
            photon_buffer(ctx, 4 * count),
            photon_buffer(ctx, 4 * count),
        )
        if count:
            launch_items(q, self.k_reorder, count, vals, u(count), pos, flux, dirs, nrms, spos, sflux, sdir, snrm)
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

        def mk(a: np.ndarray) -> cl.Buffer:
            return cl.Buffer(ctx, _MF.READ_ONLY | _MF.COPY_HOST_PTR, hostbuf=a) if a.nbytes else photon_buffer(ctx, 16)

        lo = pos.min(axis=0) if n else np.zeros(3, np.float32)
        return self.build(mk(pos), mk(fl), mk(dr), mk(nr), n, cell, lo, bits=bits)


# ---------------------------------------------------------------------------------------------
# Photon tracing

PCOUNT_SIZE = 8  # kernels/photon_trace.cl PCOUNT_*
PATH_ABSORBED, PATH_ESCAPED, PATH_DEPTH_LIMIT, PATH_LOST = 0, 1, 2, 3
LIGHT_POINT, LIGHT_DIRECTIONAL = LIGHT_KIND["point"], LIGHT_KIND["directional"]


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

    @staticmethod
    def allocate(ctx: cl.Context, count: int) -> Records:
        """Buffers for ``count`` records: position (3 floats), flux (4 halfs), direction, normal."""
        return Records(
            photon_buffer(ctx, 12 * count),
            photon_buffer(ctx, 8 * count),
            photon_buffer(ctx, 4 * count),
            photon_buffer(ctx, 4 * count),
            count,
        )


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
        self.slot_pos, self.slot_flux = photon_buffer(ctx, 12 * slots), photon_buffer(ctx, 8 * slots)
        self.slot_dir, self.slot_nrm = photon_buffer(ctx, 4 * slots), photon_buffer(ctx, 4 * slots)
        self.path_info = photon_buffer(ctx, 4 * self.batch)
        self.counts = photon_buffer(ctx, 4 * self.batch)
        self.counters = photon_buffer(ctx, 4 * PCOUNT_SIZE)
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
            launch_items(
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
                launch_items(
                    q, self.k_count, n, self.path_info, self.slot_flux, u(cut), u(n), np.int32(mask), self.counts
                )
                total = self.grid.scan(self.counts, n)
                rec = Records.allocate(ctx, total)
                if total:
                    launch_items(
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
            return Records(
                photon_buffer(ctx, 16), photon_buffer(ctx, 16), photon_buffer(ctx, 16), photon_buffer(ctx, 16), 0
            )
        if len(recs) == 1:
            return recs[0]
        total = sum(r.count for r in recs)
        ctx, q = self.device.context, self.queue
        out = Records.allocate(ctx, total)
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


def photon_defines(settings: Settings) -> dict[str, object]:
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


def neighbour_radius(
    grid: GridBuilder, pos: cl.Buffer, count: int, neighbours: int, fallback: float, queries: int = 2048
) -> float:
    """The radius holding ``neighbours`` photons around a typical photon, from the spacing of
    the ``count`` photons whose positions are ``pos`` (records of 3 floats) where they landed.

    Unlike :func:`density_radius`, which spreads them over all the scene's area, this sees
    where they are: smallpt's walls are spheres of radius 1e5 whose area (1.3e11) lies nearly
    all outside the room the photons stay in, and the even-spread radius came out 40 times the
    room (half the indirect light lost at the disk's edges, 27 s of lookups). The median over
    ``queries`` sampled photons of the distance to their NEAREST-th neighbour among a random
    subset, scaled as a surface density: r grows as sqrt(photons held / density). The distances
    are the device's (GridBuilder.kth_nearest; in numpy they had taken half of a 128 x 128
    photon render). Sampling is seeded, so the radius is repeatable."""
    if count <= neighbours:
        return fallback
    rng = np.random.default_rng(0x5EED)
    subset = min(count, 16384)
    nearest = min(8, subset - 1)
    pick = rng.choice(count, subset, replace=False)
    q = rng.choice(subset, min(queries, subset), replace=False)
    kth = grid.kth_nearest(pos, pick, q, nearest + 1)  # [0] of a query's is the query itself
    radii = np.sqrt(kth.astype(np.float64))
    return float(np.median(radii)) * math.sqrt(neighbours * subset / (nearest * count))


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


class PhotonPassRenderer(Renderer):
    """The Renderer of the photon methods: the photon tracer and grid builder next to the film;
    a subclass's prepare() runs the photon pass (maps) that its camera passes read."""

    always_jitter = True

    @classmethod
    def defines(cls, settings: Settings) -> dict[str, object]:
        return photon_defines(settings)

    def __init__(self, scene, **options) -> None:
        super().__init__(scene, **options)
        # The grid and sort kernels read no scene define: one program per device serves every
        # scene (built into each scene's program, their 7 work-group functions took 0.6 s of
        # each cold photon or SPPM renderer; 31 such builds in a cold test run).
        self.grid = GridBuilder(self.device)
        self.tracer = PhotonTracer(self.device, self.dscene, self.settings, self.program, self.grid)
        self.area = surface_area(self.dscene.arrays)
        e = photon_buffer(self.device.context, 16)
        self._empty = self.grid.build(e, e, e, e, 0, 1.0, np.zeros(3, np.float32))

    def new_stats(self) -> PhotonRenderStats:
        return PhotonRenderStats(self.method_name, self.device.describe(), kernel=self.image_kernel.label)

    def reset_stats(self) -> None:
        st = self.stats
        for name in ("photons_emitted", "photons_stored", "photons_escaped", "photon_rays", "rays", "nonfinite"):
            setattr(st, name, 0)
        st.trace_seconds = 0.0

    def extra_rays(self) -> int:
        return self.stats.photon_rays

    def warm_up(self) -> float:
        """Compile-on-first-launch costs kept out of timings: the method's launches once, on a
        photon pass of at most 1024 paths. Returns the seconds it took; starts self.stats anew."""
        if self._warm:
            return 0.0
        saved = self.settings
        self.settings = dataclasses.replace(saved, photons=min(saved.photons, 1024), photons_stored=0)
        try:
            seconds = super().warm_up()
        finally:
            self.settings = saved
        self.stats = self.new_stats()
        self.stats.compile_seconds = self.program.build_seconds
        self.stats.bvh_seconds = self.dscene.arrays.build_seconds
        return seconds

    def warm_launches(self) -> None:
        """A photon pass and a one-sample camera pass."""
        self.prepare(0)
        super().warm_launches()

    def pixel_footprint(self) -> float:
        """World size of one pixel at the look-at distance."""
        cam = self.scene.camera
        dist = float(np.linalg.norm(np.asarray(cam.look_at) - np.asarray(cam.eye)))
        return 2 * math.tan(math.radians(cam.fov) / 2) * dist / cam.frame_height

    def auto_radius(self, rec: Records, neighbours: int) -> float:
        """A lookup radius holding about ``neighbours`` of ``rec``'s photons where they lie:
        the smaller of the even-spread estimate over the scene's area and the photons' own
        spacing (neighbour_radius), which only the positions can tell."""
        fallback = 0.01 * float(np.linalg.norm(self.tracer.hi - self.tracer.lo))
        spread = density_radius(self.area, rec.count, neighbours, fallback)
        if rec.count <= neighbours:
            return spread
        return min(spread, neighbour_radius(self.grid, rec.pos, rec.count, neighbours, fallback))

    def photon_pass(self, seed: int, masks: dict[str, int], first_path: int = 0) -> tuple[dict, PhotonPassStats]:
        """A photon pass with the settings' limits (photons, photons_stored, photons_escaped),
        counted in the render's stats."""
        s = self.settings
        recs, st = self.tracer.trace(
            seed, masks, emitted=s.photons, stored=s.photons_stored, escaped=s.photons_escaped, first_path=first_path
        )
        total = self.stats
        total.photons_emitted += st.emitted
        total.photons_stored += st.stored
        total.photons_escaped += st.escaped
        total.photon_rays += st.rays
        total.trace_seconds += st.seconds
        total.photon_halt = st.halt
        return recs, st
