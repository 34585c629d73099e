"""Binned-SAH bounding volume hierarchy, built with vectorised numpy.

The builder is level-synchronous: all nodes of one depth are split together, so the Python
loop runs once per tree level (about 20 for a million primitives), never once per node.
Primitives of the live nodes sit in flat column arrays, each node owning a contiguous run;
binning is a handful of whole-array operations (``bincount`` and ``minimum.at`` on keys made
from node and bin), and partitioning is one stable gather.

Layout (what ``kernels/bvh.cl`` expects): root is node 0, the two children of an inner node
are adjacent (``first`` and ``first + 1``), leaves own ``prim_order[first:first + count]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BVH", "MAX_DEPTH", "build_bvh", "pack_nodes", "refit", "sah_cost", "tree_depth"]

# Device traversal keeps a 64-entry stack; a few slots of headroom cost nothing.
MAX_DEPTH = 60

# Coordinates beyond this would overflow float32 when two are added for a centroid.
_EXP: dict = {}
_HALVE_ABOVE = np.float32(2.0**125)

# Bin widths shrink by this factor so that the top bin index stays below ``nb`` after
# float32 rounding, which removes a clip per primitive.
_BIN_SHRINK = 1.0 - 2.0**-20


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
    y = x.astype(np.float32)
    if x.dtype != np.float32:
        bad = y.astype(x.dtype) > x
        if bad.any():
            y[bad] = np.nextafter(y[bad], np.float32(-np.inf))
    return y


def _round_up_f32(x: np.ndarray) -> np.ndarray:
    y = x.astype(np.float32)
    if x.dtype != np.float32:
        bad = y.astype(x.dtype) < x
        if bad.any():
            y[bad] = np.nextafter(y[bad], np.float32(np.inf))
    return y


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
    if lo.dtype == np.float16:
        lo = lo.astype(np.float32)
    if hi.dtype == np.float16:
        hi = hi.astype(np.float32)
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
# builder


def _bin_classes(bins: int) -> np.ndarray:
    """Bin counts used per node: powers of two up to ``bins``, so small nodes stay cheap."""
    out = []
    b = 2
    while b < bins:
        out.append(b)
        b *= 2
    out.append(bins)
    return np.array(out, dtype=np.int64)


def _area(dx: np.ndarray, dy: np.ndarray, dz: np.ndarray) -> np.ndarray:
    # Half the surface area: SAH only ever compares ratios.
    return dx * dy + dy * dz + dz * dx


def _spread_bits(v: np.ndarray) -> np.ndarray:
    v = v.astype(np.uint32)
    v = (v | (v << 16)) & np.uint32(0x030000FF)
    v = (v | (v << 8)) & np.uint32(0x0300F00F)
    v = (v | (v << 4)) & np.uint32(0x030C30C3)
    v = (v | (v << 2)) & np.uint32(0x09249249)
    return v


def _morton_sorted(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Primitive ids sorted along a 30-bit Morton curve of their centroids, the sorted codes,
    and the side of one grid cell in centroid units."""
    c = lo.astype(np.float64) + hi
    cmin = c.min(axis=0)
    ext = float((c.max(axis=0) - cmin).max())
    # one scale for all axes: cubic cells, so a cell's primitives are compact in space
    scale = 1023.0 / ext if ext > 0 else 0.0
    q = ((c - cmin) * scale).astype(np.uint32)
    code = (_spread_bits(q[:, 0]) << 2) | (_spread_bits(q[:, 1]) << 1) | _spread_bits(q[:, 2])
    order = np.argsort(code)
    return order, code[order], ext * 0.5 / 1023.0


class _Octree:
    """Boxes of the occupied cells of an octree over centroids, level by level.

    Level 0 holds single primitives in Morton order, level 1 the occupied cells of a 1024^3
    grid, each further level the cells twice as wide, up to one cell holding everything. The
    top of the tree is binned over cells ("items") instead of primitives: a big node needs only
    cells smaller than a bin to place its split well, which makes the upper levels nearly free.
    Cells are opened into their children as the nodes around them shrink.
    """

    LEVELS = 12

    def __init__(self, lo, hi, order: np.ndarray, code: np.ndarray, cell: float):
        n = order.size
        self.cell = cell  # centroid span of a level-1 cell; level l spans cell * 2**(l-1)
        boxes = [np.empty((6, n), np.float32)]
        for a in range(3):
            np.take(lo[:, a], order, out=boxes[0][a])
            np.negative(np.take(hi[:, a], order), out=boxes[0][3 + a])
        # child[l][g]: first level-(l-1) item inside level-l item g (with an end sentinel)
        child = [np.arange(n + 1, dtype=np.int64)]
        pstart = [np.arange(n + 1, dtype=np.int64)]
        key = code
        for lev in range(1, self.LEVELS):
            if lev > 1:
                key = key >> np.uint32(3)
            m = key.size
            head = np.empty(m, bool)
            head[0] = True
            np.not_equal(key[1:], key[:-1], out=head[1:])
            starts = np.flatnonzero(head)
            g = starts.size
            ch = np.empty(g + 1, np.int64)
            ch[:g] = starts
            ch[g] = m
            gid = np.cumsum(head) - 1
            box = np.full((6, g), np.inf, np.float32)
            prev = boxes[-1]
            for j in range(6):
                np.minimum.at(box[j], gid, prev[j])
            boxes.append(box)
            child.append(ch)
            pstart.append(pstart[-1][ch])
            key = key[starts]
        self.lens = np.array([b.shape[1] for b in boxes], np.int64)
        self.off = np.zeros(self.LEVELS, np.int64)
        np.cumsum(self.lens[:-1], out=self.off[1:])
        self.box = np.concatenate(boxes, axis=1)
        # child/pstart are stored with one sentinel per level, hence the shifted offsets
        self.soff = self.off + np.arange(self.LEVELS)
        self.child = np.concatenate(child)
        self.pstart = np.concatenate(pstart)
        self.top = self.LEVELS - 1


class _Nodes:
    """Preallocated output node arrays, filled level by level."""

    def __init__(self, capacity: int) -> None:
        self.lo = np.empty((capacity, 3), np.float32)
        self.hi = np.empty((capacity, 3), np.float32)
        self.first = np.zeros(capacity, np.int32)
        self.count = np.zeros(capacity, np.int32)
        self.size = 1


# A cell is opened while its box is wider than 1/_CELL_FRACTION of its node's widest side.
_CELL_FRACTION = 16
# Nodes with at most this many primitives are binned over single primitives.
_SMALL_NODE = 64


def build_bvh(lo: np.ndarray, hi: np.ndarray, *, max_leaf: int = 4, bins: int = 16) -> BVH:
    """Builds a binned-SAH BVH over per-primitive boxes ``lo``/``hi`` of shape (N, 3).

    Every level bins all live nodes along all three axes (``bins`` bins over the node box for
    large nodes, about one per two primitives for small ones) and takes the cheapest SAH split;
    a node becomes a leaf when it has at most ``max_leaf`` primitives and SAH prefers that.
    Large nodes are binned over compact runs of primitives along a Morton curve rather than
    single primitives (see ``_Octree``). Nodes that binning cannot separate (coincident
    centroids) and nodes that would get too deep are split at the object median, so leaves never
    exceed ``max_leaf`` primitives and depth stays <= ``MAX_DEPTH``.

    N = 0 yields one leaf with count 0 and a zero box at the origin.
    Raises ValueError on NaN, non-finite or inverted boxes and on bad shapes.
    """
    if max_leaf < 1:
        raise ValueError("max_leaf must be at least 1")
    if bins < 2:
        raise ValueError("bins must be at least 2")
    lo32, hi32 = _prepare_boxes(lo, hi)
    n_prims = lo32.shape[0]
    if n_prims == 0:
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
        self.small = max(_EXP.get("small", _SMALL_NODE), 2 * max_leaf)
        self.frac = _EXP.get("frac", _CELL_FRACTION)
        order, code, cell = _morton_sorted(lo, hi)
        self.morton = order.astype(np.int32)
        self.tree = _Octree(lo, hi, order, code, cell)
        biggest = max(np.abs(lo).max(), np.abs(hi).max())
        self.halve = bool(biggest >= _HALVE_ABOVE)
        self.nodes = _Nodes(2 * n - 1)
        self.nodes.lo[0] = lo.min(axis=0)
        self.nodes.hi[0] = hi.max(axis=0)
        self.prim_order = np.empty(n, np.int32)
        # Live items: octree level and index within it, plus boxes as columns (not rows:
        # minimum.at on contiguous data is twice as fast as strided). The max corner is stored
        # negated so every box reduction is a minimum.
        top = self.tree.top
        self.lev = np.full(int(self.tree.lens[top]), top, np.int64)
        self.idx = np.arange(int(self.tree.lens[top]), dtype=np.int64)
        self.loc = np.zeros(self.idx.size, np.int64)
        self._fetch()

    # -- items ------------------------------------------------------------------------------

    def _fetch(self) -> None:
        flat = self.tree.off[self.lev] + self.idx
        self.box = [np.take(self.tree.box[j], flat) for j in range(6)]

    def _expand(self, e: np.ndarray) -> None:
        """Replaces item i by its descendants e[i] levels down, keeping node runs in order."""
        tree = self.tree
        lev = self.lev.copy()
        first = self.idx.copy()
        end = self.idx + 1
        for step in range(int(e.max())):
            m = np.flatnonzero(e > step)
            so = tree.soff[lev[m]]
            first[m] = np.take(tree.child, so + first[m])
            end[m] = np.take(tree.child, so + end[m])
            lev[m] -= 1
        f = end - first
        tot = int(f.sum())
        start = np.cumsum(f) - f
        self.idx = np.arange(tot, dtype=np.int64) - np.repeat(start - first, f)
        self.lev = np.repeat(lev, f)
        self.loc = np.repeat(self.loc, f)
        self._fetch()

    def _item_counts(self) -> np.ndarray:
        so = self.tree.soff[self.lev] + self.idx
        return np.take(self.tree.pstart, so + 1) - np.take(self.tree.pstart, so)

    def _refine(self, cnt: np.ndarray, full: np.ndarray, blo, bhi) -> np.ndarray:
        """Opens cells that are coarse for their node; returns items per node."""
        k = cnt.size
        if self.lev.size == 0 or self.lev.max() == 0:
            return np.bincount(self.loc, minlength=k)
        # Items go to one side whole, by their centroid; a cell whose centroids span less than
        # a bin would mostly land in one bin anyway, so it need not be opened yet.
        limit = (bhi - blo).max(axis=1).astype(np.float64) / self.frac
        with np.errstate(divide="ignore"):
            keep = np.floor(np.log2(limit / self.tree.cell)) + 1
        keep = np.clip(np.nan_to_num(keep, nan=0.0, neginf=0.0), 0, self.tree.top).astype(np.int64)
        keep[(cnt <= self.small) | full] = 0
        e = self.lev - np.take(keep, self.loc)
        np.maximum(e, 0, out=e)
        if e.any():
            self._expand(e)
        return np.bincount(self.loc, minlength=k)

    # -- per level ------------------------------------------------------------------------------

    def run(self) -> BVH:
        nid = np.zeros(1, np.int64)  # node ids of the live level
        cnt = np.array([self.n], np.int64)  # primitives per live node
        fst = np.zeros(1, np.int64)  # where each node's primitives land in prim_order
        dep = np.zeros(1, np.int64)
        full = np.zeros(1, bool)  # node must be refined to single primitives first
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
        run = self._refine(cnt, full, blo, bhi)
        loc = self.loc
        prims_only = bool(self.lev.max() == 0) if self.lev.size else True
        icnt = None if prims_only else self._item_counts()
        seg = np.zeros(k, np.int64)
        np.cumsum(run[:-1], out=seg[1:])

        best, axis, split_bin, lbox, rbox = self._bin_and_eval(blo, bhi, cnt, loc, icnt)

        ext = bhi - blo
        area = _area(ext[:, 0], ext[:, 1], ext[:, 2]).astype(np.float64)
        # SAH with c_trav = c_isect = 1, both sides scaled by the node area.
        split_cost = area + best
        no_split = ~np.isfinite(best)
        leaf = (cnt <= self.max_leaf) & ((cnt * area <= split_cost) | no_split)
        leaf |= cnt <= 1
        # d + ceil(log2 n) grows by at most one per SAH split and is unchanged by a median
        # split, so switching to medians before it passes MAX_DEPTH bounds every leaf's depth.
        need = dep + np.ceil(np.log2(np.maximum(cnt, 1))).astype(np.int64)
        median = ~leaf & ((need + 1 > MAX_DEPTH) | no_split)
        carry = np.zeros(k, bool)
        if median.any() and not prims_only:
            # a median needs single primitives: refine those nodes first, split next round
            coarse = np.bincount(loc, weights=self.lev > 0, minlength=k) > 0
            carry = median & coarse
            median &= ~coarse
        split = ~leaf & ~carry

        lid = nid[leaf]
        nodes.first[lid] = fst[leaf]
        nodes.count[lid] = cnt[leaf]
        if lid.size:
            src = np.flatnonzero(np.take(leaf, loc))
            dst = np.take(fst - seg, loc[src]) + src
            self.prim_order[dst] = np.take(self.morton, self.idx[src])

        goes_left = self._goes_left(axis, split_bin, loc)
        if median.any():
            self._median_split(median, run, loc, goes_left, lbox, rbox)
        live = np.take(split, loc)
        left_sel = goes_left & live
        right_sel = ~goes_left & live
        s_idx = np.flatnonzero(split)
        if prims_only:
            nleft = np.bincount(loc[left_sel], minlength=k)
            rleft = nleft
        else:
            rleft = np.bincount(loc[left_sel], minlength=k)
            nleft = np.bincount(loc[left_sel], weights=icnt[left_sel], minlength=k)
            nleft = nleft.astype(np.int64)

        ns = s_idx.size
        base = nodes.size
        child_l = base + 2 * np.arange(ns, dtype=np.int64)
        nodes.first[nid[s_idx]] = child_l
        nodes.count[nid[s_idx]] = 0
        nodes.lo[child_l] = lbox[0][s_idx]
        nodes.hi[child_l] = lbox[1][s_idx]
        nodes.lo[child_l + 1] = rbox[0][s_idx]
        nodes.hi[child_l + 1] = rbox[1][s_idx]
        nodes.size = base + 2 * ns

        # Stable partition: all left children's runs, then all right children's, then carried.
        parts = [np.flatnonzero(left_sel), np.flatnonzero(right_sel)]
        c_idx = np.flatnonzero(carry)
        if c_idx.size:
            parts.append(np.flatnonzero(np.take(carry, loc)))
        perm = np.concatenate(parts)
        self.box = [np.take(c, perm) for c in self.box]
        self.idx = np.take(self.idx, perm)
        self.lev = np.take(self.lev, perm)
        rl = rleft[s_idx]
        rr = run[s_idx] - rl
        cl = np.arange(ns, dtype=np.int64)
        self.loc = np.concatenate(
            [np.repeat(cl, rl), np.repeat(cl + ns, rr), np.repeat(2 * ns + np.arange(c_idx.size), run[c_idx])]
        )

        nl = nleft[s_idx]
        nr = cnt[s_idx] - nl
        d1 = dep[s_idx] + 1
        new_nid = np.concatenate([child_l, child_l + 1, nid[c_idx]])
        new_cnt = np.concatenate([nl, nr, cnt[c_idx]])
        new_fst = np.concatenate([fst[s_idx], fst[s_idx] + nl, fst[c_idx]])
        new_dep = np.concatenate([d1, d1, dep[c_idx]])
        new_full = np.concatenate([np.zeros(2 * ns, bool), np.ones(c_idx.size, bool)])
        return new_nid, new_cnt, new_fst, new_dep, new_full

    def _centroids2(self, a: int) -> np.ndarray:
        # Twice the centroid (saves a multiply); halved inputs keep huge boxes finite.
        if self.halve:
            return self.box[a] * np.float32(0.5) - self.box[3 + a] * np.float32(0.5)
        return self.box[a] - self.box[3 + a]

    def _bin_and_eval(self, blo, bhi, cnt, loc, icnt):
        """Bins every live node on all axes and finds its cheapest SAH split.

        Returns (cost, axis, split_bin, left box, right box) per node; cost is
        n_l * A_l + n_r * A_r with half areas, inf where no split separates anything.
        """
        k = cnt.size
        classes = self.classes
        # Roughly one bin per two primitives, capped at ``bins``.
        ci = np.searchsorted(classes, (cnt + 1) // 2, side="left")
        ci = np.minimum(ci, classes.size - 1)
        nb = classes[ci]
        # Bin tables are laid out class by class, bin-major inside a class, so a class
        # reshapes to (bins, nodes) and scans over bins work on whole rows.
        order = np.argsort(ci, kind="stable")
        kc_all = np.bincount(ci, minlength=classes.size)
        cstart = np.zeros(classes.size, np.int64)
        np.cumsum((kc_all * classes)[:-1], out=cstart[1:])
        first_of_class = np.zeros(classes.size, np.int64)
        np.cumsum(kc_all[:-1], out=first_of_class[1:])
        rank = np.empty(k, np.int64)
        rank[order] = np.arange(k) - first_of_class[ci[order]]
        bbase = cstart[ci] + rank
        stride = kc_all[ci]
        total = int((kc_all * classes).sum())

        mult = 1.0 if self.halve else 2.0
        lo_m = blo.astype(np.float64) * mult
        ext_m = (bhi.astype(np.float64) - blo.astype(np.float64)) * mult
        with np.errstate(divide="ignore"):
            sc = np.where(ext_m > 0, nb[:, None] * _BIN_SHRINK / ext_m, 0.0)
        sc32 = sc.astype(np.float32)
        up = sc32.astype(np.float64) > sc
        sc32[up] = np.nextafter(sc32[up], np.float32(0))
        lo_m32 = lo_m.astype(np.float32)  # exact: blo is float32 and mult a power of two

        bb_r = np.take(bbase, loc)
        st_r = np.take(stride, loc)
        counts = np.empty((3, total), np.float64 if icnt is not None else np.int64)
        # tabs[axis, coord, bin]: coords are lo.xyz then -hi.xyz, all reduced with minimum
        tabs = np.full((3, 6, total), np.inf, np.float32)
        self._bin_of = []
        for a in range(3):
            s = self._centroids2(a)
            s -= np.take(np.ascontiguousarray(lo_m32[:, a]), loc)
            s *= np.take(np.ascontiguousarray(sc32[:, a]), loc)
            b = s.astype(np.int64)
            self._bin_of.append(b)
            key = b * st_r
            key += bb_r
            counts[a] = np.bincount(key, weights=icnt, minlength=total)
            for j in range(6):
                np.minimum.at(tabs[a, j], key, self.box[j])

        best = np.full(k, np.inf, np.float32)
        axis = np.zeros(k, np.int64)
        split_bin = np.zeros(k, np.int64)
        lbox = (np.zeros((k, 3), np.float32), np.zeros((k, 3), np.float32))
        rbox = (np.zeros((k, 3), np.float32), np.zeros((k, 3), np.float32))
        for c_i, nbc in enumerate(classes):
            kc = int(kc_all[c_i])
            if kc == 0:
                continue
            nbc = int(nbc)
            idx = order[first_of_class[c_i] : first_of_class[c_i] + kc]
            lo_, hi_ = int(cstart[c_i]), int(cstart[c_i]) + kc * nbc
            cn = counts[:, lo_:hi_].reshape(3, nbc, kc)
            tb = tabs[:, :, lo_:hi_].reshape(3, 6, nbc, kc)
            nl = np.cumsum(cn, axis=1)[:, :-1]
            nr = cnt[idx] - nl
            # Prefix/suffix boxes by explicit loops: ufunc.accumulate is ~10x slower here.
            pre = np.empty((3, 6, nbc - 1, kc), np.float32)
            suf = np.empty((3, 6, nbc - 1, kc), np.float32)
            pre[:, :, 0] = tb[:, :, 0]
            suf[:, :, -1] = tb[:, :, -1]
            for i in range(1, nbc - 1):
                np.minimum(pre[:, :, i - 1], tb[:, :, i], out=pre[:, :, i])
                j = nbc - 2 - i
                np.minimum(suf[:, :, j + 1], tb[:, :, j + 1], out=suf[:, :, j])
            with np.errstate(invalid="ignore", over="ignore"):
                dl = pre[:, 3:] + pre[:, :3]  # = -(hi - lo)
                dr = suf[:, 3:] + suf[:, :3]
                cost = nl.astype(np.float32) * _area(dl[:, 0], dl[:, 1], dl[:, 2])
                cost += nr.astype(np.float32) * _area(dr[:, 0], dr[:, 1], dr[:, 2])
            cost[(nl == 0) | (nr == 0)] = np.inf
            # (3, nbc-1, kc) -> per node, candidates ordered (axis, split)
            flat = cost.reshape(3 * (nbc - 1), kc)
            am = np.argmin(flat, axis=0)
            ar = np.arange(kc)
            best[idx] = flat[am, ar]
            a = am // (nbc - 1)
            kk = am % (nbc - 1)
            axis[idx] = a
            split_bin[idx] = kk + 1
            lbox[0][idx] = pre[a, :3, kk, ar]
            lbox[1][idx] = -pre[a, 3:, kk, ar]
            rbox[0][idx] = suf[a, :3, kk, ar]
            rbox[1][idx] = -suf[a, 3:, kk, ar]
        return best, axis, split_bin, lbox, rbox

    def _goes_left(self, axis, split_bin, loc):
        gl = None
        big = np.iinfo(np.int64).max
        for a in range(3):
            thr = np.where(axis == a, split_bin, big)
            g = self._bin_of[a] < np.take(thr, loc)
            gl = g if gl is None else (gl & g)
        return gl

    def _median_split(self, median, run, loc, goes_left, lbox, rbox):
        """Object-median split along the widest centroid axis for the flagged nodes."""
        m_idx = np.flatnonzero(median)
        nm = m_idx.size
        sub = np.flatnonzero(np.take(median, loc))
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
        lbox[0][m_idx] = box[:3, 0::2].T
        lbox[1][m_idx] = -box[3:, 0::2].T
        rbox[0][m_idx] = box[:3, 1::2].T
        rbox[1][m_idx] = -box[3:, 1::2].T


# ---------------------------------------------------------------------------------------------
# queries and maintenance


def _node_levels(bvh: BVH) -> list[np.ndarray]:
    """Inner-node ids grouped by depth, root level first."""
    levels = []
    frontier = np.zeros(1, np.int64)
    count = bvh.node_count
    first = bvh.node_first.astype(np.int64)
    while frontier.size:
        inner = frontier[count[frontier] == 0]
        if bvh.num_nodes == 1 and inner.size:  # the empty tree's lone node is a leaf
            break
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
    """Recomputes every node box in place for new primitive boxes, keeping the topology."""
    lo32, hi32 = _prepare_boxes(lo, hi)
    n = bvh.prim_order.shape[0]
    if lo32.shape[0] != n:
        raise ValueError(f"refit needs {n} primitive boxes, got {lo32.shape[0]}")
    if n == 0:
        return
    leaves = np.flatnonzero(bvh.node_count > 0)
    leaves = leaves[np.argsort(bvh.node_first[leaves], kind="stable")]
    starts = bvh.node_first[leaves]
    bvh.node_lo[leaves] = np.minimum.reduceat(lo32[bvh.prim_order], starts, axis=0)
    bvh.node_hi[leaves] = np.maximum.reduceat(hi32[bvh.prim_order], starts, axis=0)
    for inner in reversed(_node_levels(bvh)):
        f = bvh.node_first[inner]
        bvh.node_lo[inner] = np.minimum(bvh.node_lo[f], bvh.node_lo[f + 1])
        bvh.node_hi[inner] = np.maximum(bvh.node_hi[f], bvh.node_hi[f + 1])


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
