"""Binned-SAH bounding volume hierarchy, built with vectorised numpy.

The build is level-synchronous: every node of one depth is split in the same handful of
whole-array operations, so the Python loop runs once per tree level (about 30 for a million
primitives), never once per node.

* Live items sit in flat column arrays, each node owning a contiguous run. Per level and
  axis, one key per item (node, bin) feeds ``bincount`` (counts) and six ``minimum.at``
  (bin boxes); per-bin prefix/suffix scans then give every candidate split's SAH cost, and
  the partition is one stable gather of all columns.
* The upper levels bin cells of an octree over the centroids instead of single primitives
  (``_Octree``): a cell narrower than a fraction of its node lands in one bin anyway, and a
  node of 100k triangles needs a few hundred cells, not 100k items, to place its split.
  Cells are opened into their sub-cells as the nodes shrink, down to single primitives.
* Nodes of at most four primitives get their optimal SAH subtree in one step
  (``_Builder._treelets``) instead of being binned level after level.
* Nodes binning cannot split (coincident centroids) and nodes nearing ``MAX_DEPTH`` are
  split at the object median, which bounds the depth for any input.

Layout (what ``kernels/bvh.cl`` expects): root is node 0, the two children of an inner node
are adjacent (``first`` and ``first + 1``), leaves own ``prim_order[first:first + count]``.
Node boxes are exact unions of their primitives' float32 boxes (float64 input is rounded
outward first), so they are conservative.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BVH", "MAX_DEPTH", "build_bvh", "overlap_pairs", "pack_nodes", "refit", "sah_cost", "tree_depth"]

# Device traversal keeps a 64-entry stack; a few slots of headroom cost nothing.
MAX_DEPTH = 60

# Coordinates from here on would overflow float32 when two are added for a centroid.
_HALVE_ABOVE = np.float32(2.0**125)
# Bin scales shrink by this factor so that the top bin index stays below the bin count after
# float32 rounding, which saves a clamp per item.
_BIN_SHRINK = 1.0 - 2.0**-20
# Bins per node: about one per this many primitives (a power of two, at most ``bins``).
_PRIMS_PER_BIN = 4
# Bin-count classes with fewer nodes than this are merged into the next larger class: their
# per-bin work is mostly call overhead, and more bins only help.
_MIN_CLASS = 2048
# Nodes evaluated per block, so that the per-bin work arrays stay cache-sized.
_EVAL_BLOCK = 8192
# A cell is opened once its centroids may span more than 1/_CELL_FRACTION of its node.
_CELL_FRACTION = 5
# Nodes with at most this many primitives are binned over single primitives.
_SMALL_NODE = 64
# When fewer than 1/_OPEN_ALL of the items are still cells, all of them are opened at once.
_OPEN_ALL = 4
# Nodes with at most this many primitives get an optimal subtree at once (4-bit masks).
_TREELET = 4
_POPCOUNT = np.array([bin(i).count("1") for i in range(16)], np.int64)


@dataclass
class BVH:
    """Flat binary BVH; see the module docstring for the layout rules."""

    node_lo: np.ndarray  # (M,3) float32 node box min
    node_hi: np.ndarray  # (M,3) float32 node box max
    node_first: np.ndarray  # (M,) int32 leaf: first index into prim_order; inner: left child
    node_count: np.ndarray  # (M,) int32 leaf: number of primitives; inner: 0
    prim_order: np.ndarray  # (N,) int32 permutation of primitive ids

    @property
    def num_nodes(self) -> int:
        return int(self.node_first.shape[0])


# ---------------------------------------------------------------------------------------------
# input handling


def _round_down_f32(x: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):  # out-of-range values become inf and are rejected later
        y = x.astype(np.float32)
    if x.dtype == np.float32:
        return y
    return np.where(y > x, np.nextafter(y, np.float32(-np.inf)), y)  # compared exactly


def _round_up_f32(x: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        y = x.astype(np.float32)
    if x.dtype == np.float32:
        return y
    return np.where(y < x, np.nextafter(y, np.float32(np.inf)), y)


def _prepare_boxes(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validates (N,3) boxes and returns float32 copies rounded outward (never inward)."""
    lo = np.asarray(lo)
    hi = np.asarray(hi)
    if lo.ndim != 2 or lo.shape[1] != 3 or lo.shape != hi.shape:
        raise ValueError(f"lo and hi must both have shape (N, 3); got {lo.shape} and {hi.shape}")
    if lo.dtype.kind not in "fiu" or hi.dtype.kind not in "fiu":
        raise ValueError("lo and hi must be numeric arrays")
    if lo.dtype.kind != "f" or lo.dtype.itemsize > 8:
        lo = lo.astype(np.float64)
    if hi.dtype.kind != "f" or hi.dtype.itemsize > 8:
        hi = hi.astype(np.float64)
    if np.isnan(lo).any() or np.isnan(hi).any():
        raise ValueError("primitive boxes contain NaN")
    lo32 = _round_down_f32(lo)
    hi32 = _round_up_f32(hi)
    if not (np.isfinite(lo32).all() and np.isfinite(hi32).all()):
        raise ValueError("primitive boxes must be finite and within float32 range")
    if (lo32 > hi32).any():
        raise ValueError("primitive boxes must satisfy lo <= hi on every axis")
    return lo32, hi32


# ---------------------------------------------------------------------------------------------
# small helpers


def _take(a: np.ndarray, idx: np.ndarray, out: np.ndarray | None = None, axis=None):
    # Indices here are valid by construction; "clip" skips the checked, buffered path (2x).
    return np.take(a, idx, axis=axis, out=out, mode="clip")


def _area(dx: np.ndarray, dy: np.ndarray, dz: np.ndarray) -> np.ndarray:
    # Half the surface area: SAH only ever compares ratios.
    return dx * dy + dy * dz + dz * dx


def _bin_classes(bins: int) -> np.ndarray:
    """Bin counts used per node: powers of two up to ``bins``, so small nodes stay cheap."""
    out = []
    b = 2
    while b < bins:
        out.append(b)
        b *= 2
    out.append(bins)
    return np.array(out, dtype=np.int64)


class _Scratch:
    """Reusable work arrays: fresh multi-megabyte arrays every level cost more in page faults
    than the arithmetic done on them."""

    def __init__(self) -> None:
        self._bufs: dict[str, np.ndarray] = {}

    def get(self, name: str, n: int, dtype) -> np.ndarray:
        buf = self._bufs.get(name)
        if buf is None or buf.size < n or buf.dtype != dtype:
            buf = np.empty(max(int(n * 1.25), 16), dtype)  # headroom: sizes creep up per level
            self._bufs[name] = buf
        return buf[:n]


def _spread10() -> np.ndarray:
    """Table of 10-bit integers with two zero bits inserted after every bit."""
    v = np.arange(1024, dtype=np.uint32)
    v = (v | (v << 16)) & np.uint32(0x030000FF)
    v = (v | (v << 8)) & np.uint32(0x0300F00F)
    v = (v | (v << 4)) & np.uint32(0x030C30C3)
    v = (v | (v << 2)) & np.uint32(0x09249249)
    return v


_SPREAD10 = _spread10()


def _morton_sorted(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Primitive ids sorted along a 30-bit Morton curve of their centroids, the sorted codes,
    and the side of one grid cell in centroid units."""
    half = np.float32(0.5)
    c = [lo[:, a] * half + hi[:, a] * half for a in range(3)]
    cmin = [float(x.min()) for x in c]
    ext = max(float(x.max()) - m for x, m in zip(c, cmin, strict=True))
    # one scale for all axes: cubic cells, so a cell's primitives are compact in space
    scale = 1023.0 / ext if ext > 0 else 0.0
    scale = np.float32(scale if scale < 1e30 else 0.0)  # subnormally thin: one cell for all
    code = np.zeros(lo.shape[0], np.uint32)
    wide = ext > 1e38  # differences would overflow float32
    for a in range(3):
        q = (c[a].astype(np.float64) if wide else c[a]) - cmin[a]
        q *= scale
        np.clip(q, 0, 1023, out=q)
        code |= np.take(_SPREAD10, q.astype(np.int32), mode="clip") << np.uint32(2 - a)
    order = np.argsort(code)
    return order, code[order], ext / 1023.0


class _Octree:
    """Boxes of the occupied cells of an octree over centroids, level by level.

    Level 0 holds single primitives in Morton order; the levels above hold the occupied cells
    of ever coarser grids (1024^3 cells, 512^3, ...) up to one cell holding everything,
    leaving out fine grids that would hardly merge anything. Each level's items are runs of
    the previous level's, so a cell opens into a contiguous range of sub-cells and a
    contiguous range of primitives.
    """

    def __init__(self, lo, hi, order: np.ndarray, code: np.ndarray, cell: float):
        n = order.size
        # child[l][g]: first level-(l-1) item inside level-l item g (with an end sentinel)
        child = [np.arange(n + 1, dtype=np.int64)]
        heads: list = [None]
        sizes = [0.0]  # centroid span of a cell per level
        key = code
        first_prim = child[0][:-1]  # first primitive of each item of the last stored level
        for shift in range(11):  # grid of 1024 >> shift cells per side
            head = np.empty(n, bool)
            head[0] = True
            np.not_equal(key[1:], key[:-1], out=head[1:])
            key = key >> np.uint32(3)
            if np.count_nonzero(head) > n // 2 and shift < 10:
                continue  # barely coarser than single primitives: not worth a level
            # this grid's run heads, read at the last level's first primitives, group them
            h = head[first_prim]
            starts = np.flatnonzero(h)
            child.append(np.append(starts, first_prim.size))
            heads.append(h)
            sizes.append(cell * 2.0**shift)
            first_prim = first_prim[starts]
        levels = len(child)
        self.lens = np.array([c.size - 1 for c in child], np.int64)
        self.off = np.zeros(levels, np.int64)
        np.cumsum(self.lens[:-1], out=self.off[1:])
        # rows lo.xyz, -hi.xyz: every box reduction is then a minimum
        box = np.empty((6, int(self.lens.sum())), np.float32)
        for a in range(3):
            np.take(lo[:, a], order, out=box[a, :n], mode="clip")
            np.take(hi[:, a], order, out=box[3 + a, :n], mode="clip")
            np.negative(box[3 + a, :n], out=box[3 + a, :n])
        pstart = [child[0]]
        for lev in range(1, levels):
            o_prev, o = int(self.off[lev - 1]), int(self.off[lev])
            prev = box[:, o_prev : o_prev + int(self.lens[lev - 1])]
            cur = box[:, o : o + int(self.lens[lev])]
            # a cell's box is its first child's, grown by the others
            rest = np.flatnonzero(~heads[lev])
            gid = np.cumsum(heads[lev])[rest] - 1
            for j in range(6):
                np.take(prev[j], child[lev][:-1], out=cur[j], mode="clip")
                np.minimum.at(cur[j], gid, np.take(prev[j], rest, mode="clip"))
            pstart.append(pstart[-1][child[lev]])
        self.box = box
        self.sizes = np.array(sizes)
        # child/pstart keep one sentinel per level, hence the shifted offsets
        self.soff = self.off + np.arange(levels)
        self.child = np.concatenate(child)
        self.pstart = np.concatenate(pstart)  # first primitive (Morton position) of each item
        self.top = levels - 1


class _Nodes:
    """Preallocated output node arrays, filled level by level."""

    def __init__(self, capacity: int) -> None:
        self.lo = np.empty((capacity, 3), np.float32)
        self.hi = np.empty((capacity, 3), np.float32)
        self.first = np.zeros(capacity, np.int32)
        self.count = np.zeros(capacity, np.int32)
        self.size = 1


def _eval_axis(tb, cn, ntot, sc: _Scratch, best, split, lbox, rbox) -> None:
    """Best split along one axis for nodes sharing one bin count.

    tb (6 coords, nb bins, k nodes) holds bin boxes (rows lo.xyz, -hi.xyz), cn (nb, k) bin
    counts, ntot (k,) the nodes' counts. Writes per node the cost n_l A_l + n_r A_r (inf where
    nothing separates) to best (k,), the first right-hand bin to split (k,) and the child
    boxes to lbox/rbox (6, k).
    """
    nb, k = tb.shape[1], tb.shape[2]
    for c0 in range(0, k, _EVAL_BLOCK):
        c1 = min(k, c0 + _EVAL_BLOCK)
        w = c1 - c0
        t = tb[:, :, c0:c1]
        n = cn[:, c0:c1]
        if nb == 2:
            pre, suf = t[None, :, 0], t[None, :, 1]
            nl = n[:1].copy()
        else:
            pre = sc.get("pre", (nb - 1) * 6 * w, np.float32).reshape(nb - 1, 6, w)
            suf = sc.get("suf", (nb - 1) * 6 * w, np.float32).reshape(nb - 1, 6, w)
            nl = sc.get("nl", (nb - 1) * w, np.float32).reshape(nb - 1, w)
            # Scans go bin by bin over whole (coords, nodes) slabs: ufunc.accumulate along a
            # short axis is about ten times slower.
            pre[0] = t[:, 0]
            suf[nb - 2] = t[:, nb - 1]
            nl[0] = n[0]
            for i in range(1, nb - 1):
                np.minimum(pre[i - 1], t[:, i], out=pre[i])
                np.minimum(suf[nb - 1 - i], t[:, nb - 1 - i], out=suf[nb - 2 - i])
                np.add(nl[i - 1], n[i], out=nl[i])
        with np.errstate(invalid="ignore", over="ignore"):
            el = pre[:, 3:] + pre[:, :3]  # negated extents; the products do not care
            er = suf[:, 3:] + suf[:, :3]
            nr = ntot[c0:c1].astype(np.float32) - nl
            # An empty side has an infinite box; a count of 1/2 instead of 0 keeps its term
            # infinite (0 * inf would be nan) and leaves every real count alone.
            np.maximum(nl, np.float32(0.5), out=nl)
            np.maximum(nr, np.float32(0.5), out=nr)
            cost = el[:, 0] * el[:, 1]
            cost += el[:, 1] * el[:, 2]
            cost += el[:, 2] * el[:, 0]
            cost *= nl
            right = er[:, 0] * er[:, 1]
            right += er[:, 1] * er[:, 2]
            right += er[:, 2] * er[:, 0]
            right *= nr
            cost += right
        if nb == 2:
            best[c0:c1] = cost[0]
            split[c0:c1] = 1
            lbox[:, c0:c1] = pre[0]
            rbox[:, c0:c1] = suf[0]
            continue
        am = np.argmin(cost, axis=0)
        ar = np.arange(w)
        best[c0:c1] = cost[am, ar]
        split[c0:c1] = am + 1
        lbox[:, c0:c1] = pre[am, :, ar].T
        rbox[:, c0:c1] = suf[am, :, ar].T


# ---------------------------------------------------------------------------------------------
# builder


def build_bvh(lo: np.ndarray, hi: np.ndarray, *, max_leaf: int = 4, bins: int = 16) -> BVH:
    """Builds a binned-SAH BVH over per-primitive boxes ``lo``/``hi`` of shape (N, 3).

    Every node is binned along all three axes (up to ``bins`` bins over the node box, about
    one per four primitives for small nodes) and split where SAH (traversal and intersection
    cost 1) is cheapest; it becomes a leaf when it holds at most ``max_leaf`` primitives and
    SAH prefers that. See the module docstring for what makes it fast. Leaves never exceed
    ``max_leaf`` primitives and the depth never exceeds ``MAX_DEPTH``, for any input.

    Input may be float32 or float64 (or integers); N = 0 yields one leaf with count 0 and a
    zero box at the origin. Raises ValueError on NaN, infinite or inverted boxes, on values
    beyond float32 range and on bad shapes or parameters.
    """
    if max_leaf < 1:
        raise ValueError("max_leaf must be at least 1")
    if not 2 <= bins <= 4096:
        raise ValueError("bins must be between 2 and 4096")
    lo32, hi32 = _prepare_boxes(lo, hi)
    if lo32.shape[0] == 0:
        z = np.zeros((1, 3), np.float32)
        return BVH(z, z.copy(), np.zeros(1, np.int32), np.zeros(1, np.int32), np.zeros(0, np.int32))
    return _Builder(lo32, hi32, max_leaf, bins).run()


class _Builder:
    """State of one build: the live items as columns, grouped in runs per live node."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, max_leaf: int, bins: int) -> None:
        n = lo.shape[0]
        self.n = n
        self.max_leaf = max_leaf
        self.classes = _bin_classes(bins)
        self.small = max(_SMALL_NODE, 2 * max_leaf)
        self.scratch = _Scratch()
        order, code, cell = _morton_sorted(lo, hi)
        self.morton = order.astype(np.int32)
        self.tree = _Octree(lo, hi, order, code, cell)
        self.halve = bool(max(np.abs(lo).max(), np.abs(hi).max()) >= _HALVE_ABOVE)
        self.nodes = _Nodes(2 * n - 1)  # a binary tree with n non-empty leaves, at most
        self.nodes.lo[0] = lo.min(axis=0)
        self.nodes.hi[0] = hi.max(axis=0)
        self.prim_order = np.empty(n, np.int32)
        # Live items: octree level and index there, primitive count and box, as columns
        # (minimum.at on contiguous data is twice as fast as on strided). The max corner is
        # stored negated so every box reduction is a minimum. Once every item is a single
        # primitive, lev and icnt are dropped.
        top = self.tree.top
        m = int(self.tree.lens[top])
        self.lev: np.ndarray | None = np.full(m, top, np.int8)
        self.idx = np.arange(m, dtype=np.int64)
        so = self.tree.soff[top] + self.idx
        self.icnt: np.ndarray | None = self.tree.pstart[so + 1] - self.tree.pstart[so]
        off = int(self.tree.off[top])
        self.box = [self.tree.box[j, off : off + m].copy() for j in range(6)]
        self.loc = np.zeros(m, np.int64)  # live node (index into the level) of each item
        self.run_len = np.array([m])  # items per live node
        self.coarse = True  # some items are still cells
        self._bin_of: list[np.ndarray] = []
        root_keep = self._keep(self.nodes.lo[:1], self.nodes.hi[:1], np.array([n]))
        self._gather(np.arange(m), self.loc, np.array([m]), root_keep)

    # -- items ----------------------------------------------------------------------------------

    def _keep(self, blo, bhi, cnt) -> np.ndarray:
        """Per node, the coarsest octree level its items may stay at."""
        # Items go to one side whole, by their centroid; a cell whose centroids span less than
        # 1/_CELL_FRACTION of the node would mostly land in one bin anyway.
        limit = (bhi.astype(np.float64) - blo).max(axis=1) / _CELL_FRACTION
        keep = np.searchsorted(self.tree.sizes[1:], limit, side="right").astype(np.int8)
        keep[cnt <= self.small] = 0
        return keep

    def _gather(self, perm: np.ndarray, loc: np.ndarray, run: np.ndarray, keep: np.ndarray | None) -> None:
        """Makes items ``perm`` (in that order, owned by nodes ``loc``, ``run`` per node) the
        live items, first opening every cell coarser than its node's ``keep`` level.

        Cells holding a single primitive become that primitive (same box) straight away.
        """
        tree = self.tree
        ex = np.zeros(0, np.int64)
        if self.coarse and keep is not None:
            lev_p = _take(self.lev, perm)
            e = lev_p - _take(keep, loc)
            np.maximum(e, 0, out=e)
            if np.count_nonzero(lev_p) * _OPEN_ALL < lev_p.size:
                self._open_all(perm, loc, lev_p)  # few cells left: all at once, not per level
                self.run_len = np.bincount(self.loc, minlength=run.size)
                return
            ex = np.flatnonzero(e)
        self.run_len = run
        if ex.size == 0:
            self.box = [_take(c, perm) for c in self.box]
            self.idx = _take(self.idx, perm)
            if self.coarse:
                self.lev = _take(self.lev, perm)
                self.icnt = _take(self.icnt, perm)
            self.loc = loc
            return
        lev = lev_p[ex].astype(np.int64)
        first = _take(self.idx, perm[ex])
        ee = e[ex]
        # straight to primitives: their range is known; otherwise walk down level by level
        to_prims = ee == lev
        so = tree.soff[lev] + first
        end = np.where(to_prims, _take(tree.pstart, so + 1), first + 1)
        first = np.where(to_prims, _take(tree.pstart, so), first)
        ee = np.where(to_prims, 0, ee)
        lev[to_prims] = 0
        for step in range(int(ee.max())):
            m = np.flatnonzero(ee > step)
            so = tree.soff[lev[m]]
            first[m] = _take(tree.child, so + first[m])
            end[m] = _take(tree.child, so + end[m])
            lev[m] -= 1
        fe = end - first
        nsub = int(fe.sum())
        sub_k = np.arange(nsub, dtype=np.int64) - np.repeat(np.cumsum(fe) - fe, fe)
        sub_idx = np.repeat(first, fe) + sub_k
        sub_lev = np.repeat(lev, fe)
        sub_cnt = np.ones(nsub, np.int64)
        cells = np.flatnonzero(sub_lev)
        if cells.size:
            so = tree.soff[sub_lev[cells]] + sub_idx[cells]
            p0 = _take(tree.pstart, so)
            cc = _take(tree.pstart, so + 1) - p0
            sub_cnt[cells] = cc
            one = cells[cc == 1]
            sub_lev[one] = 0
            sub_idx[one] = p0[cc == 1]
        # every item is repeated once per sub-item, then the sub-items are written over
        f = np.ones(perm.size, np.int64)
        f[ex] = fe
        start = np.cumsum(f) - f
        sub_pos = np.repeat(start[ex], fe) + sub_k
        perm2 = np.repeat(perm, f)
        self.box = [_take(c, perm2) for c in self.box]
        self.idx = _take(self.idx, perm2)
        self.lev = _take(self.lev, perm2)
        self.icnt = _take(self.icnt, perm2)
        self.loc = np.repeat(loc, f)
        self.run_len = np.bincount(self.loc, minlength=run.size)
        self.lev[sub_pos] = sub_lev
        self.idx[sub_pos] = sub_idx
        self.icnt[sub_pos] = sub_cnt
        flat = tree.off[sub_lev] + sub_idx
        for j in range(6):
            self.box[j][sub_pos] = _take(tree.box[j], flat)
        self.coarse = bool(self.lev.any())
        if not self.coarse:
            self.lev = self.icnt = None

    def _open_all(self, perm: np.ndarray, loc: np.ndarray, lev_p: np.ndarray) -> None:
        """Like ``_gather`` with every cell opened down to its primitives."""
        tree = self.tree
        first = _take(self.idx, perm)
        cells = np.flatnonzero(lev_p)
        so = _take(tree.soff, lev_p[cells]) + first[cells]
        first[cells] = _take(tree.pstart, so)
        f = _take(self.icnt, perm)
        n = int(f.sum())
        # consecutive primitives of each item: the item's first plus a running offset
        self.idx = np.arange(n, dtype=np.int64) - np.repeat(np.cumsum(f) - f - first, f)
        self.loc = np.repeat(loc, f)
        self.box = [_take(tree.box[j], self.idx) for j in range(6)]  # level 0 comes first
        self.lev = self.icnt = None
        self.coarse = False

    # -- per level ------------------------------------------------------------------------------

    def run(self) -> BVH:
        nid = np.zeros(1, np.int64)  # node ids of the live level
        cnt = np.array([self.n], np.int64)  # primitives per live node
        fst = np.zeros(1, np.int64)  # where each node's primitives land in prim_order
        dep = np.zeros(1, np.int64)
        full = np.zeros(1, bool)  # node must be opened to single primitives first
        while nid.size:
            nid, cnt, fst, dep, full = self._level(nid, cnt, fst, dep, full)
        nd = self.nodes
        m = nd.size
        return BVH(
            nd.lo[:m].copy(),
            nd.hi[:m].copy(),
            nd.first[:m].copy(),
            nd.count[:m].copy(),
            self.prim_order,
        )

    def _level(self, nid, cnt, fst, dep, full):
        """Splits or finalises every live node; returns the next level's node arrays."""
        k = nid.size
        nodes = self.nodes
        blo = nodes.lo[nid]
        bhi = nodes.hi[nid]
        loc = self.loc
        run = self.run_len  # items per node
        icnt = self.icnt if self.coarse else None

        best, axis, split_bin, lbox, rbox = self._bin_and_eval(blo, bhi, cnt, loc, icnt)

        ext = bhi.astype(np.float64) - blo
        area = _area(ext[:, 0], ext[:, 1], ext[:, 2])
        # SAH with c_trav = c_isect = 1, both sides scaled by the node area.
        no_split = ~np.isfinite(best)
        leaf = (cnt <= self.max_leaf) & ((cnt * area <= area + best) | no_split)
        leaf |= cnt <= 1
        # d + ceil(log2 n) grows by at most one per SAH split and is unchanged by a median
        # split, so switching to medians before it passes MAX_DEPTH bounds every leaf's depth.
        need = dep + np.ceil(np.log2(np.maximum(cnt, 1))).astype(np.int64)
        median = ~leaf & ((need + 1 > MAX_DEPTH) | no_split)
        carry = np.zeros(k, bool)
        if median.any() and self.coarse:
            # a median needs single primitives: open those nodes' cells, split next round
            coarse = np.bincount(loc, weights=self.lev > 0, minlength=k) > 0
            carry = median & coarse
            median &= ~coarse
        split = ~leaf & ~carry

        if leaf.any():  # (their items are single primitives: see _keep)
            items = np.flatnonzero(_take(leaf, loc))
            rank = np.cumsum(leaf) - 1
            self._finish_leaves(nid[leaf], cnt[leaf], fst[leaf], items, rank[loc[items]])

        goes_left = self._goes_left(axis, split_bin, loc)
        if median.any():
            self._median_split(median, run, loc, goes_left, lbox, rbox)
        live = _take(split, loc)
        sel = self.scratch.get("sel", loc.size, bool)
        np.logical_and(goes_left, live, out=sel)
        lp = np.flatnonzero(sel)
        np.logical_not(goes_left, out=goes_left)
        np.logical_and(goes_left, live, out=sel)
        rp = np.flatnonzero(sel)
        s_idx = np.flatnonzero(split)
        loc_l = _take(loc, lp)
        rleft = np.bincount(loc_l, minlength=k)  # items; primitives below
        nleft = rleft
        if icnt is not None:
            nleft = np.bincount(loc_l, weights=_take(icnt, lp), minlength=k).astype(np.int64)

        ns = s_idx.size
        child_l = nodes.size + 2 * np.arange(ns, dtype=np.int64)
        nodes.size += 2 * ns
        nodes.first[nid[s_idx]] = child_l
        nodes.count[nid[s_idx]] = 0
        lb = _take(lbox, s_idx, axis=1)
        rb = _take(rbox, s_idx, axis=1)
        nodes.lo[child_l] = lb[:3].T
        nodes.hi[child_l] = -lb[3:].T
        nodes.lo[child_l + 1] = rb[:3].T
        nodes.hi[child_l + 1] = -rb[3:].T

        # Next level, in item order: all left children's runs, then right children's, then
        # carried nodes. Children of at most _TREELET primitives are finished here instead.
        nl = nleft[s_idx]
        d_c = dep[s_idx] + 1
        sides = []
        for items, parent, n_c, r_c, f_c, c_id in (
            (lp, loc_l, nl, rleft[s_idx], fst[s_idx], child_l),
            (rp, None, cnt[s_idx] - nl, run[s_idx] - rleft[s_idx], fst[s_idx] + nl, child_l + 1),
        ):
            done = (n_c <= _TREELET) & (d_c + _TREELET - 1 <= MAX_DEPTH)  # may be a chain
            if icnt is not None:
                done &= r_c == n_c  # only nodes already down to single primitives
            d = d_c
            if done.any():
                if parent is None:
                    parent = _take(loc, items)
                done_p = np.zeros(k, bool)  # by parent node
                done_p[s_idx] = done
                t_item = _take(done_p, parent)
                self._treelets(c_id[done], n_c[done], f_c[done], items[t_item])
                items = _take(items, np.flatnonzero(~t_item))
                rest = np.flatnonzero(~done)
                n_c, r_c, f_c = _take(n_c, rest), _take(r_c, rest), _take(f_c, rest)
                c_id, d = _take(c_id, rest), _take(d_c, rest)
            sides.append((items, n_c, r_c, f_c, c_id, d))
        c_idx = np.flatnonzero(carry)
        parts = [sides[0][0], sides[1][0]]
        if c_idx.size:
            parts.append(np.flatnonzero(_take(carry, loc)))
        perm = np.concatenate(parts)
        (_, n0, r0, f0, i0, d0), (_, n1, r1, f1, i1, d1) = sides
        new_nid = np.concatenate([i0, i1, nid[c_idx]])
        new_cnt = np.concatenate([n0, n1, cnt[c_idx]])
        new_fst = np.concatenate([f0, f1, fst[c_idx]])
        new_run = np.concatenate([r0, r1, run[c_idx]])
        new_dep = np.concatenate([d0, d1, dep[c_idx]])
        new_full = np.concatenate([np.zeros(i0.size + i1.size, bool), np.ones(c_idx.size, bool)])
        new_loc = np.repeat(np.arange(new_run.size), new_run)
        keep = None
        if self.coarse:
            keep = self._keep(nodes.lo[new_nid], nodes.hi[new_nid], new_cnt)
            keep[new_full] = 0
        self._gather(perm, new_loc, new_run, keep)
        return new_nid, new_cnt, new_fst, new_dep, new_full

    def _finish_leaves(self, nid, cnt, fst, items, item_node) -> None:
        """Makes nodes ``nid`` leaves; ``items`` (single primitives, grouped by node in order)
        are theirs, ``item_node`` giving the owner's index into ``nid``."""
        self.nodes.first[nid] = fst
        self.nodes.count[nid] = cnt
        seg = np.cumsum(cnt) - cnt
        dst = _take(fst - seg, item_node) + np.arange(items.size)
        self.prim_order[dst] = _take(self.morton, _take(self.idx, items))

    def _treelets(self, nid, n, fst, items) -> None:
        """Builds the optimal SAH subtree of each node ``nid`` of 1 to 4 primitives.

        ``items`` (single primitives) are grouped by node in order, ``n`` per node. Every
        subset of a node's primitives gets its cheapest cost, leaf or best two-way split, from
        its sub-subsets (dynamic programming over 4-bit masks); the winners are then emitted
        top-down. Nodes this small are the majority near the bottom of a big tree, and this
        is both cheaper and better than binning them level after level.
        """
        nodes = self.nodes
        t = nid.size
        # biggest first, so the subsets holding element j concern a prefix only
        start = np.cumsum(n) - n  # runs in ``items``
        order = np.argsort(-n, kind="stable")
        nid, n, fst, start = nid[order], n[order], fst[order], start[order]
        upto = [int(np.count_nonzero(n > j)) for j in range(4)]  # nodes having element j
        slot = np.concatenate([_take(items, start + np.minimum(j, n - 1)) for j in range(4)])
        box = np.stack([_take(c, slot).reshape(4, t) for c in self.box], axis=1)  # (4, 6, t)
        prim = _take(self.morton, _take(self.idx, slot)).reshape(4, t)
        sub_box = np.empty((16, 6, t), np.float32)
        cost = np.empty((16, t), np.float32)
        choice = np.zeros((16, t), np.int8)  # 0: leaf, else the left part's mask
        ext = np.empty((3, t), np.float32)
        tmp = np.empty(t, np.float32)
        area = np.empty(t, np.float32)
        cand = np.empty(t, np.float32)
        better = np.empty(t, bool)
        with np.errstate(over="ignore", invalid="ignore"):
            for m in range(1, 16):
                w = upto[m.bit_length() - 1]  # only nodes that have the mask's top element
                if w == 0:
                    continue
                low = m & -m
                j = low.bit_length() - 1
                if m == low:
                    sub_box[m, :, :w] = box[j, :, :w]
                else:
                    np.minimum(sub_box[m ^ low, :, :w], box[j, :, :w], out=sub_box[m, :, :w])
                e, tm, ar = ext[:, :w], tmp[:w], area[:w]
                np.add(sub_box[m, 3:, :w], sub_box[m, :3, :w], out=e)  # negated extents
                np.multiply(e[0], e[1], out=ar)
                np.multiply(e[1], e[2], out=tm)
                ar += tm
                np.multiply(e[2], e[0], out=tm)
                ar += tm
                pc = int(_POPCOUNT[m])
                best, ch = cost[m, :w], choice[m, :w]
                if pc <= self.max_leaf:
                    np.multiply(ar, np.float32(pc), out=best)
                    ch[:] = 0
                else:  # must split; peeling one off stands in should every cost overflow
                    best[:] = np.inf
                    ch[:] = low
                cd, bt = cand[:w], better[:w]
                sub = (m - 1) & m
                while sub:
                    if sub & low:  # each split once: by the part holding the lowest element
                        np.add(ar, cost[sub, :w], out=cd)
                        cd += cost[m ^ sub, :w]
                        np.less(cd, best, out=bt)
                        np.fmin(best, cd, out=best)
                        ch[bt] = sub
                    sub = (sub - 1) & m
        node, mask, first, tt = nid, (1 << n) - 1, fst, np.arange(t)
        while node.size:
            ch = choice[mask, tt].astype(np.int64)
            leaf = np.flatnonzero(ch == 0)
            if leaf.size:
                lm, lf, lt = mask[leaf], first[leaf], tt[leaf]
                nodes.first[node[leaf]] = lf
                nodes.count[node[leaf]] = _POPCOUNT[lm]
                for j in range(4):
                    has = np.flatnonzero((lm >> j) & 1)
                    rank = _POPCOUNT[lm[has] & ((1 << j) - 1)]
                    self.prim_order[lf[has] + rank] = prim[j, lt[has]]
            sp = np.flatnonzero(ch)
            if not sp.size:
                break
            lm = ch[sp]
            rm = mask[sp] ^ lm
            st = tt[sp]
            child = nodes.size + 2 * np.arange(sp.size, dtype=np.int64)
            nodes.size += 2 * sp.size
            nodes.first[node[sp]] = child
            nodes.count[node[sp]] = 0
            for side, sm in ((0, lm), (1, rm)):
                b = sub_box[sm, :, st]  # (k, 6)
                nodes.lo[child + side] = b[:, :3]
                nodes.hi[child + side] = -b[:, 3:]
            node = np.concatenate([child, child + 1])
            mask = np.concatenate([lm, rm])
            first = np.concatenate([first[sp], first[sp] + _POPCOUNT[lm]])
            tt = np.concatenate([st, st])

    # -- binning --------------------------------------------------------------------------------

    def _centroids2(self, a: int, out: np.ndarray | None = None) -> np.ndarray:
        # Twice the centroid (saves a multiply); for huge coordinates half of it, so that the
        # difference to half the node's lower corner still fits in float32.
        if self.halve:
            c = np.multiply(self.box[a], np.float32(0.25), out=out)
            c -= self.box[3 + a] * np.float32(0.25)
            return c
        return np.subtract(self.box[a], self.box[3 + a], out=out)

    def _bin_and_eval(self, blo, bhi, cnt, loc, icnt):
        """Bins every live node on all axes and finds its cheapest SAH split.

        Returns per node the cost n_l A_l + n_r A_r with half areas (inf where no split
        separates anything), the axis, the first bin of the right side and the two child
        boxes as (6, k) rows lo.xyz, -hi.xyz.
        """
        k = cnt.size
        classes = self.classes
        ci = np.searchsorted(classes, (cnt + _PRIMS_PER_BIN - 1) // _PRIMS_PER_BIN)
        ci = np.minimum(ci, classes.size - 1).astype(np.int8)
        kc_all = np.bincount(ci, minlength=classes.size)
        merge = np.arange(classes.size)
        for c_i in range(classes.size - 1):
            if 0 < kc_all[c_i] < _MIN_CLASS:
                merge[merge == c_i] = c_i + 1
                kc_all[c_i + 1] += kc_all[c_i]
                kc_all[c_i] = 0
        if (merge != np.arange(classes.size)).any():
            ci = merge.astype(np.int8)[ci]
        nb = classes[ci]
        # Bin tables are laid out class by class, bin-major inside a class, so a class
        # reshapes to (bins, nodes) and scans over bins work on whole rows.
        order = np.argsort(ci, kind="stable")  # radix sort on small keys
        cstart = np.zeros(classes.size, np.int64)
        np.cumsum((kc_all * classes)[:-1], out=cstart[1:])
        first_of_class = np.zeros(classes.size, np.int64)
        np.cumsum(kc_all[:-1], out=first_of_class[1:])
        rank = np.empty(k, np.int64)
        rank[order] = np.arange(k) - first_of_class[ci[order]]
        total = int((kc_all * classes).sum())

        # bin = floor((s - lo_m) * scale), s the scaled centroid: s - lo_m <= ext_m after
        # rounding, and the shrunk scale keeps ext_m * scale below nb despite rounding, so the
        # top bin needs no clamp
        mult = np.float32(0.5 if self.halve else 2.0)
        lo_m = blo * mult  # exact: mult is a power of two
        ext_m = bhi * mult - lo_m
        with np.errstate(divide="ignore", over="ignore"):
            scale = (nb[:, None] * _BIN_SHRINK).astype(np.float32) / ext_m
        # a zero or subnormally thin side cannot be binned: its nodes fall back to the median
        scale[~(scale < 1e30)] = 0.0

        sc = self.scratch
        n_items = loc.size
        geo = (
            _take(cstart[ci] + rank, loc, out=sc.get("bb", n_items, np.int64)),
            _take(kc_all[ci], loc, out=sc.get("st", n_items, np.int64)),
            _take(nb - 1, loc) if self.halve else None,
        )
        per_axis = []
        for a in range(3):
            keys = self._bin_keys(a, loc, lo_m[:, a], scale[:, a], geo)
            best = np.full(k, np.inf, np.float32)
            split = np.zeros(k, np.int64)
            lb = np.zeros((6, k), np.float32)
            rb = np.zeros((6, k), np.float32)
            counts = np.bincount(keys, weights=icnt, minlength=total).astype(np.float32)
            tabs = sc.get("tabs", 6 * total, np.float32).reshape(6, total)
            tabs.fill(np.inf)
            for j in range(6):
                np.minimum.at(tabs[j], keys, self.box[j])
            cnt_s = cnt[order]
            for c_i, nbc in enumerate(classes.tolist()):
                kc = int(kc_all[c_i])
                if kc == 0:
                    continue
                sl = slice(int(first_of_class[c_i]), int(first_of_class[c_i]) + kc)
                t0 = int(cstart[c_i])
                _eval_axis(
                    tabs[:, t0 : t0 + kc * nbc].reshape(6, nbc, kc),
                    counts[t0 : t0 + kc * nbc].reshape(nbc, kc),
                    cnt_s[sl],
                    sc,
                    best[sl],
                    split[sl],
                    lb[:, sl],
                    rb[:, sl],
                )
            per_axis.append((best, split, lb, rb))
        best, split, lb, rb = per_axis[0]
        axis = np.zeros(k, np.int64)
        for a in (1, 2):
            c, sp, l_, r_ = per_axis[a]
            better = c < best  # ties go to the lower axis; np.where beats masked copyto 5x
            best = np.where(better, c, best)
            split = np.where(better, sp, split)
            lb = np.where(better, l_, lb)
            rb = np.where(better, r_, rb)
            axis[better] = a
        # results were kept in class order; back to node order
        inv = np.empty(k, np.int64)
        inv[order] = np.arange(k)
        lb = _take(lb, inv, axis=1)
        rb = _take(rb, inv, axis=1)
        return _take(best, inv), _take(axis, inv), _take(split, inv), lb, rb

    def _bin_keys(self, a, loc, lo_m, scale, geo) -> np.ndarray:
        """Table key (class block + bin * class size + rank) of every item along axis ``a``;
        also keeps the bare bin indices for the partition."""
        base_r, stride_r, top_r = geo
        sc = self.scratch
        n_items = loc.size
        s = self._centroids2(a, out=sc.get("s", n_items, np.float32))
        t = sc.get("t", n_items, np.float32)
        s -= _take(np.ascontiguousarray(lo_m), loc, out=t)
        s *= _take(np.ascontiguousarray(scale), loc, out=t)
        key = sc.get("key", n_items, np.int64)
        np.copyto(key, s, casting="unsafe")  # truncation: s >= 0
        if top_r is not None:  # huge or subnormal inputs: keep rounding from leaving the node
            np.clip(key, 0, top_r, out=key)
        b16 = sc.get(f"bin{a}", n_items, np.uint16)
        np.copyto(b16, key, casting="unsafe")
        if a == 0:
            self._bin_of = []
        self._bin_of.append(b16)
        key *= stride_r
        key += base_r
        return key

    def _goes_left(self, axis, split_bin, loc) -> np.ndarray:
        sc = self.scratch
        n_items = loc.size
        gl = sc.get("gl", n_items, bool)
        g = sc.get("g", n_items, bool)
        thr_r = sc.get("thr", n_items, np.uint16)
        for a in range(3):
            # the other axes get a threshold no bin reaches
            thr = np.where(axis == a, split_bin, np.iinfo(np.uint16).max).astype(np.uint16)
            _take(thr, loc, out=thr_r)
            if a == 0:
                np.less(self._bin_of[a], thr_r, out=gl)
            else:
                np.less(self._bin_of[a], thr_r, out=g)
                gl &= g
        return gl

    def _median_split(self, median, run, loc, goes_left, lbox, rbox) -> None:
        """Object-median split along the widest centroid axis for the flagged nodes (whose
        items are single primitives); overwrites their goes_left and child boxes."""
        m_idx = np.flatnonzero(median)
        nm = m_idx.size
        sub = np.flatnonzero(_take(median, loc))
        rank_of = np.full(median.size, -1, np.int64)
        rank_of[m_idx] = np.arange(nm)
        r = rank_of[loc[sub]]
        cs = [self._centroids2(a)[sub] for a in range(3)]
        cmin = np.full((3, nm), np.inf, np.float32)
        cmax = np.full((3, nm), -np.inf, np.float32)
        for a in range(3):
            np.minimum.at(cmin[a], r, cs[a])
            np.maximum.at(cmax[a], r, cs[a])
        ax = np.argmax(cmax - cmin, axis=0)
        val = np.choose(ax[r], cs)
        order = np.lexsort((val, r))  # stable: coincident centroids split in index order
        mstart = np.zeros(nm, np.int64)
        np.cumsum(run[m_idx][:-1], out=mstart[1:])
        ro = r[order]
        gl = np.empty(sub.size, bool)
        gl[order] = (np.arange(sub.size) - mstart[ro]) < (run[m_idx] // 2)[ro]
        goes_left[sub] = gl
        child = 2 * r + (~gl)
        box = np.full((6, 2 * nm), np.inf, np.float32)
        for j in range(6):
            np.minimum.at(box[j], child, self.box[j][sub])
        lbox[:, m_idx] = box[:, 0::2]
        rbox[:, m_idx] = box[:, 1::2]


# ---------------------------------------------------------------------------------------------
# queries and maintenance


def _node_levels(bvh: BVH) -> list[np.ndarray]:
    """Inner-node ids grouped by depth, root level first."""
    levels: list[np.ndarray] = []
    if bvh.prim_order.size == 0:  # the empty tree's lone node is a leaf despite count 0
        return levels
    frontier = np.zeros(1, np.int64)
    count = bvh.node_count
    first = bvh.node_first.astype(np.int64)
    while frontier.size:
        inner = frontier[count[frontier] == 0]
        if not inner.size:
            break
        levels.append(inner)
        ch = first[inner]
        frontier = np.concatenate([ch, ch + 1])
    return levels


def tree_depth(bvh: BVH) -> int:
    """Depth of the deepest leaf (root alone = 0)."""
    return len(_node_levels(bvh))


def refit(bvh: BVH, lo: np.ndarray, hi: np.ndarray) -> None:
    """Recomputes every node box in place for new primitive boxes, keeping the topology.

    Same rules as ``build_bvh``: float64 input is rounded outward, NaN raises ValueError.
    """
    lo32, hi32 = _prepare_boxes(lo, hi)
    n = bvh.prim_order.shape[0]
    if lo32.shape[0] != n:
        raise ValueError(f"refit needs {n} primitive boxes, got {lo32.shape[0]}")
    if n == 0:
        return
    # leaves tile prim_order; each slot's owner is the leaf starting at or before it
    leaves = np.flatnonzero(bvh.node_count > 0)
    starts = bvh.node_first[leaves].astype(np.int64)
    mark = np.zeros(n, np.int64)
    mark[starts] = starts
    owner_start = np.maximum.accumulate(mark)
    rank = np.zeros(n, np.int64)
    rank[starts] = np.arange(leaves.size)
    owner = _take(rank, owner_start)
    order = bvh.prim_order.astype(np.int64)
    leaf_lo = np.full((3, leaves.size), np.inf, np.float32)
    leaf_hi = np.full((3, leaves.size), -np.inf, np.float32)
    for a in range(3):
        np.minimum.at(leaf_lo[a], owner, _take(lo32[:, a], order))
        np.maximum.at(leaf_hi[a], owner, _take(hi32[:, a], order))
    bvh.node_lo[leaves] = leaf_lo.T
    bvh.node_hi[leaves] = leaf_hi.T
    for inner in reversed(_node_levels(bvh)):
        f = bvh.node_first[inner]
        bvh.node_lo[inner] = np.minimum(bvh.node_lo[f], bvh.node_lo[f + 1])
        bvh.node_hi[inner] = np.maximum(bvh.node_hi[f], bvh.node_hi[f + 1])


def overlap_pairs(
    bvh: BVH, prim_lo: np.ndarray, prim_hi: np.ndarray, query_lo: np.ndarray, query_hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Every (query, primitive) pair whose boxes overlap or touch, primitives being those of the
    tree built over prim_lo / prim_hi: two int64 arrays. Descends the tree for all queries at
    once, one level per step, as (query, node) pairs."""
    empty = np.zeros(0, np.int64)
    if bvh.num_nodes == 0 or len(query_lo) == 0 or len(bvh.prim_order) == 0:
        return empty, empty
    order = bvh.prim_order.astype(np.int64)
    q = np.arange(len(query_lo), dtype=np.int64)
    node = np.zeros(len(q), np.int64)
    found_q, found_p = [], []
    while len(q):
        keep = np.all((query_lo[q] <= bvh.node_hi[node]) & (query_hi[q] >= bvh.node_lo[node]), axis=1)
        q, node = q[keep], node[keep]
        count = bvh.node_count[node].astype(np.int64)
        leaf = count > 0
        # Leaf pairs: each of the leaf's primitives against the query.
        first, n = bvh.node_first[node[leaf]].astype(np.int64), count[leaf]
        slot = np.repeat(first - np.cumsum(n) + n, n) + np.arange(int(n.sum()))
        pq, prim = np.repeat(q[leaf], n), order[slot]
        hit = np.all((query_lo[pq] <= prim_hi[prim]) & (query_hi[pq] >= prim_lo[prim]), axis=1)
        found_q.append(pq[hit])
        found_p.append(prim[hit])
        inner_q, inner = q[~leaf], bvh.node_first[node[~leaf]].astype(np.int64)
        q, node = np.concatenate([inner_q, inner_q]), np.concatenate([inner, inner + 1])
    return np.concatenate(found_q), np.concatenate(found_p)


def pack_nodes(bvh: BVH) -> np.ndarray:
    """(M, 8) float32 rows [lo, first, hi, count]; the two ints keep their bits (``as_int``)."""
    m = bvh.num_nodes
    out = np.empty((m, 8), np.float32)
    out[:, 0:3] = bvh.node_lo
    out[:, 3] = bvh.node_first.astype(np.int32).view(np.float32)
    out[:, 4:7] = bvh.node_hi
    out[:, 7] = bvh.node_count.astype(np.int32).view(np.float32)
    return out


def sah_cost(bvh: BVH, c_trav: float = 1.0, c_isect: float = 1.0) -> float:
    """SAH cost: sum over nodes of area/root_area times c_trav (inner) or c_isect*count (leaf).

    A tree whose root box has zero area counts every node with probability one.
    """
    ext = bvh.node_hi.astype(np.float64) - bvh.node_lo.astype(np.float64)
    area = _area(ext[:, 0], ext[:, 1], ext[:, 2])
    if area.size == 0 or bvh.prim_order.size == 0:
        return 0.0
    root = area[0]
    p = area / root if root > 0 else np.ones_like(area)
    inner = bvh.node_count == 0
    return float(c_trav * p[inner].sum() + c_isect * (p * bvh.node_count).sum())
