"""Tests for the vectorised binned-SAH BVH builder (clrender.bvh)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

try:
    import clrender.bvh  # noqa: F401
except ImportError:  # run from a checkout without an installed package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from clrender.bvh import (
    BVH,
    MAX_DEPTH,
    build_bvh,
    pack_nodes,
    refit,
    sah_cost,
    tree_depth,
)

# ---------------------------------------------------------------------------------------------
# reference builder and helpers


def _half_area(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    d = np.maximum(hi - lo, 0.0)
    return d[..., 0] * d[..., 1] + d[..., 1] * d[..., 2] + d[..., 2] * d[..., 0]


def reference_build(lo: np.ndarray, hi: np.ndarray, max_leaf: int = 4, bins: int = 16) -> BVH:
    """Textbook recursive binned SAH (Wald 2007): per node, ``bins`` bins over the centroid
    bounds on all three axes, cheapest split by SAH, leaf when at most ``max_leaf`` primitives
    and SAH prefers it; coincident centroids are halved in index order. One Python step per
    node, so only for small inputs; it is the quality yardstick for ``build_bvh``."""
    lo = np.asarray(lo, np.float64)
    hi = np.asarray(hi, np.float64)
    cen = (lo + hi) * 0.5
    node_lo: list = []
    node_hi: list = []
    first: list[int] = []
    count: list[int] = []
    order: list[int] = []

    def new_node() -> int:
        node_lo.append(None)
        node_hi.append(None)
        first.append(0)
        count.append(0)
        return len(first) - 1

    stack = [(new_node(), np.arange(lo.shape[0]))]
    while stack:
        node, ids = stack.pop()
        box_lo, box_hi = lo[ids].min(axis=0), hi[ids].max(axis=0)
        node_lo[node], node_hi[node] = box_lo, box_hi
        m = ids.size
        best_cost, best_left = np.inf, None
        if m > 1:
            c = cen[ids]
            cmin, cmax = c.min(axis=0), c.max(axis=0)
            for a in range(3):
                ext = cmax[a] - cmin[a]
                if ext <= 0:
                    continue
                b = np.minimum(((c[:, a] - cmin[a]) * (bins / ext)).astype(np.int64), bins - 1)
                cnt = np.bincount(b, minlength=bins)
                blo = np.full((bins, 3), np.inf)
                bhi = np.full((bins, 3), -np.inf)
                np.minimum.at(blo, b, lo[ids])
                np.maximum.at(bhi, b, hi[ids])
                pl, ph = np.minimum.accumulate(blo), np.maximum.accumulate(bhi)
                sl = np.minimum.accumulate(blo[::-1])[::-1]
                sh = np.maximum.accumulate(bhi[::-1])[::-1]
                nl = np.cumsum(cnt)[:-1]
                nr = m - nl
                with np.errstate(invalid="ignore"):
                    cost = nl * _half_area(pl[:-1], ph[:-1]) + nr * _half_area(sl[1:], sh[1:])
                cost[(nl == 0) | (nr == 0)] = np.inf
                k = int(np.argmin(cost))
                if cost[k] < best_cost:
                    best_cost, best_left = cost[k], b <= k
        area = _half_area(box_lo, box_hi)
        if m <= 1 or (m <= max_leaf and (best_left is None or m * area <= area + best_cost)):
            first[node], count[node] = len(order), m
            order.extend(ids.tolist())
            continue
        if best_left is None:
            best_left = np.arange(m) < m // 2
        left, right = new_node(), new_node()
        first[node] = left
        stack.append((right, ids[~best_left]))
        stack.append((left, ids[best_left]))
    return BVH(
        np.array(node_lo, np.float32),
        np.array(node_hi, np.float32),
        np.array(first, np.int32),
        np.array(count, np.int32),
        np.array(order, np.int32),
    )


def _f32_down(x: np.ndarray) -> np.ndarray:
    y = x.astype(np.float32)
    return np.where(y > x, np.nextafter(y, np.float32(-np.inf)), y)


def _f32_up(x: np.ndarray) -> np.ndarray:
    y = x.astype(np.float32)
    return np.where(y < x, np.nextafter(y, np.float32(np.inf)), y)


def check_bvh(bvh: BVH, lo: np.ndarray, hi: np.ndarray, max_leaf: int = 4) -> None:
    """Asserts every structural and containment invariant of the layout."""
    lo = np.asarray(lo, np.float64)
    hi = np.asarray(hi, np.float64)
    n = lo.shape[0]
    m = bvh.node_first.shape[0]
    assert bvh.node_lo.dtype == bvh.node_hi.dtype == np.float32
    assert bvh.node_first.dtype == bvh.node_count.dtype == bvh.prim_order.dtype == np.int32
    assert bvh.node_lo.shape == bvh.node_hi.shape == (m, 3)
    assert bvh.node_count.shape == (m,)
    assert np.array_equal(np.sort(bvh.prim_order), np.arange(n))
    if n == 0:
        assert m == 1 and bvh.node_count[0] == 0
        return
    first = bvh.node_first.astype(np.int64)
    count = bvh.node_count.astype(np.int64)
    leaf = count > 0
    inner = np.flatnonzero(~leaf)
    assert (count >= 0).all() and (count <= max_leaf).all()
    # siblings adjacent, every node but the root has exactly one parent, children come later
    assert (first[inner] > inner).all() and (first[inner] + 1 < m).all()
    parents = np.zeros(m, np.int64)
    np.add.at(parents, first[inner], 1)
    np.add.at(parents, first[inner] + 1, 1)
    assert parents[0] == 0 and (parents[1:] == 1).all()
    # leaves tile prim_order exactly
    starts = np.sort(first[leaf])
    assert starts[0] == 0
    assert np.array_equal(np.sort(first[leaf] + count[leaf]), np.append(starts[1:], n))
    # leaf boxes contain their primitives' boxes (compared in float64: conservative)
    owner = np.repeat(np.flatnonzero(leaf), count[leaf])
    c = count[leaf]
    slot = np.repeat(first[leaf] - (np.cumsum(c) - c), c) + np.arange(c.sum())
    prim = bvh.prim_order[slot]
    assert (bvh.node_lo[owner].astype(np.float64) <= lo[prim]).all()
    assert (bvh.node_hi[owner].astype(np.float64) >= hi[prim]).all()
    # inner boxes contain their children
    for c in (first[inner], first[inner] + 1):
        assert (bvh.node_lo[inner] <= bvh.node_lo[c]).all()
        assert (bvh.node_hi[inner] >= bvh.node_hi[c]).all()
    assert tree_depth(bvh) <= MAX_DEPTH < 64


def random_scene(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Boxes of random triangles and spheres of mixed sizes, interleaved."""
    rng = np.random.default_rng(seed)
    n_tri = n - n // 3
    centre = rng.random((n_tri, 1, 3)) * 10.0
    tri = centre + rng.normal(scale=0.05, size=(n_tri, 3, 3)) * rng.lognormal(size=(n_tri, 1, 1))
    s_c = rng.random((n - n_tri, 3)) * 10.0
    s_r = rng.lognormal(mean=-3.0, size=(n - n_tri, 1))
    lo = np.concatenate([tri.min(axis=1), s_c - s_r])
    hi = np.concatenate([tri.max(axis=1), s_c + s_r])
    perm = rng.permutation(n)
    return lo[perm], hi[perm]


def mesh_boxes(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Boxes of a tessellated bumpy sphere (the benchmark's mesh, made here for independence)."""
    stacks = max(2, int(round(np.sqrt(n / 4.0))))
    slices = max(4, int(round(n / (2.0 * stacks))))
    t, p = np.meshgrid(
        np.linspace(0.0, np.pi, stacks + 1),
        np.linspace(0.0, 2 * np.pi, slices, endpoint=False),
        indexing="ij",
    )
    r = 1.0 + 0.05 * np.sin(7 * t) * np.cos(5 * p)
    v = np.stack([r * np.sin(t) * np.cos(p), r * np.sin(t) * np.sin(p), r * np.cos(t)], -1)
    v = v.reshape(-1, 3)
    i, j = np.arange(stacks)[:, None], np.arange(slices)[None, :]
    a, b = i * slices + j, i * slices + (j + 1) % slices
    faces = np.concatenate(
        [np.stack([a, a + slices, b], -1).reshape(-1, 3), np.stack([b, a + slices, b + slices], -1).reshape(-1, 3)]
    )
    tri = v[faces]
    return tri.min(axis=1), tri.max(axis=1)


# ---------------------------------------------------------------------------------------------
# structure and containment


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 7, 17, 100, 1000, 20000])
def test_random_scenes_are_valid(n: int) -> None:
    lo, hi = random_scene(n, seed=n)
    check_bvh(build_bvh(lo, hi), lo, hi)


def test_mesh_is_valid() -> None:
    lo, hi = mesh_boxes(50000)
    bvh = build_bvh(lo.astype(np.float32), hi.astype(np.float32))
    check_bvh(bvh, lo.astype(np.float32), hi.astype(np.float32))


@pytest.mark.parametrize("max_leaf, bins", [(1, 16), (2, 2), (4, 3), (8, 32), (4, 12)])
def test_parameters(max_leaf: int, bins: int) -> None:
    lo, hi = random_scene(3000, seed=max_leaf * 100 + bins)
    bvh = build_bvh(lo, hi, max_leaf=max_leaf, bins=bins)
    check_bvh(bvh, lo, hi, max_leaf=max_leaf)


def test_single_primitive() -> None:
    lo = np.array([[1.0, 2.0, 3.0]])
    hi = np.array([[1.5, 2.0, 4.0]])
    bvh = build_bvh(lo, hi)
    assert bvh.node_first.tolist() == [0] and bvh.node_count.tolist() == [1]
    assert bvh.prim_order.tolist() == [0]
    assert bvh.node_lo.tolist() == [[1.0, 2.0, 3.0]] and bvh.node_hi.tolist() == [[1.5, 2.0, 4.0]]


def test_empty_input_gives_one_empty_leaf() -> None:
    bvh = build_bvh(np.zeros((0, 3)), np.zeros((0, 3)))
    assert bvh.node_count.tolist() == [0] and bvh.node_first.tolist() == [0]
    assert bvh.prim_order.shape == (0,)
    assert bvh.node_lo.tolist() == [[0.0, 0.0, 0.0]] and bvh.node_hi.tolist() == [[0.0, 0.0, 0.0]]
    assert sah_cost(bvh) == 0.0
    assert pack_nodes(bvh).shape == (1, 8)
    refit(bvh, np.zeros((0, 3)), np.zeros((0, 3)))
    check_bvh(bvh, np.zeros((0, 3)), np.zeros((0, 3)))


@pytest.mark.parametrize("n", [2, 5, 1000, 100000])
def test_identical_boxes_terminate_with_small_leaves(n: int) -> None:
    lo = np.tile([[1.0, 1.0, 1.0]], (n, 1))
    hi = np.tile([[2.0, 3.0, 1.0]], (n, 1))
    bvh = build_bvh(lo, hi)
    check_bvh(bvh, lo, hi)
    assert tree_depth(bvh) <= int(np.ceil(np.log2(n))) + 1


def test_identical_centroids_different_sizes() -> None:
    rng = np.random.default_rng(3)
    half = rng.random((5000, 3))
    lo, hi = 5.0 - half, 5.0 + half
    check_bvh(build_bvh(lo, hi), lo, hi)


def test_flat_and_point_boxes() -> None:
    rng = np.random.default_rng(4)
    p = rng.random((4000, 3))
    p[:, 2] = 0.5  # everything on a plane: zero extent on z
    lo, hi = p.copy(), p.copy()
    hi[:2000, :2] += 0.01  # half are flat squares, half are points
    check_bvh(build_bvh(lo, hi), lo, hi)
    line = np.zeros((3000, 3))
    line[:, 0] = np.linspace(0.0, 1.0, 3000)
    check_bvh(build_bvh(line, line), line, line)


@pytest.mark.parametrize("base", [2.0, 1.5])
def test_exponentially_spaced_points_stay_shallow(base: float) -> None:
    # SAH likes to peel one point off per level here; the depth guard must stop it
    x = base ** np.arange(120, dtype=np.float64)
    x = x[x < 1e37]
    pts = np.zeros((x.size, 3))
    pts[:, 0] = x
    pts[:, 1] = -x
    bvh = build_bvh(pts, pts)
    check_bvh(bvh, pts, pts)
    rng = np.random.default_rng(5)
    many = np.repeat(pts, 300, axis=0) * (1 + 1e-3 * rng.random((pts.shape[0] * 300, 1)))
    bvh = build_bvh(many, many, max_leaf=1)
    check_bvh(bvh, many, many, max_leaf=1)


def test_depth_bound_on_deep_sah_input() -> None:
    # clusters nested a thousand times smaller each step pull SAH into long chains
    rng = np.random.default_rng(6)
    parts = [rng.random((40, 3)) * 10.0 ** (-3 * k) for k in range(12)]
    pts = np.concatenate(parts)
    lo, hi = pts, pts + 1e-40
    bvh = build_bvh(lo, hi, max_leaf=1)
    check_bvh(bvh, lo, hi, max_leaf=1)


def test_float64_input_is_rounded_outward() -> None:
    rng = np.random.default_rng(7)
    lo = rng.random((5000, 3)) + 1.0 / 3.0
    hi = lo + rng.random((5000, 3)) * 1e-3 + 1e-9  # nowhere near float32-representable
    bvh = build_bvh(lo, hi)
    check_bvh(bvh, lo, hi)  # compares the float32 boxes against the float64 ones
    # tight as well as conservative: the root is the rounded-out union
    assert np.array_equal(bvh.node_lo[0], _f32_down(lo.min(axis=0)))
    assert np.array_equal(bvh.node_hi[0], _f32_up(hi.max(axis=0)))


def test_huge_coordinates() -> None:
    rng = np.random.default_rng(8)
    lo = (rng.random((3000, 3)) - 0.5) * 6e38
    hi = lo + 1e30
    bvh = build_bvh(lo.astype(np.float32), hi.astype(np.float32))
    check_bvh(bvh, lo.astype(np.float32), hi.astype(np.float32))


def test_integer_input_and_lists() -> None:
    lo = [[0, 0, 0], [1, 1, 1], [5, 5, 5]]
    hi = [[1, 1, 1], [2, 2, 2], [6, 6, 6]]
    check_bvh(build_bvh(np.array(lo), np.array(hi)), np.array(lo), np.array(hi))


@pytest.mark.parametrize(
    "lo, hi",
    [
        (np.full((3, 3), np.nan), np.ones((3, 3))),
        (np.zeros((3, 3)), np.array([[1, 1, 1], [1, np.nan, 1], [1, 1, 1]], float)),
        (np.zeros((2, 3)), np.array([[1, 1, 1], [np.inf, 1, 1]])),
        (np.zeros((2, 3)), np.full((2, 3), 1e39)),  # beyond float32
        (np.ones((2, 3)), np.zeros((2, 3))),  # inverted
        (np.zeros((2, 3)), np.ones((3, 3))),
        (np.zeros((2, 2)), np.ones((2, 2))),
        (np.zeros(3), np.ones(3)),
    ],
)
def test_bad_input_raises(lo: np.ndarray, hi: np.ndarray) -> None:
    with pytest.raises(ValueError):
        build_bvh(lo, hi)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 300),
    seed=st.integers(0, 2**31),
    grid=st.sampled_from([0.0, 1.0, 4.0]),
    max_leaf=st.integers(1, 6),
)
def test_property_random_small_inputs(n: int, seed: int, grid: float, max_leaf: int) -> None:
    # snapping to a coarse grid makes many coincident centroids and flat boxes
    rng = np.random.default_rng(seed)
    lo = rng.normal(size=(n, 3)) * 10.0
    if grid:
        lo = np.round(lo / (10.0 / grid)) if grid > 1 else np.round(lo)
    hi = lo + rng.exponential(size=(n, 3)) * (rng.random((n, 1)) < 0.7)
    bvh = build_bvh(lo, hi, max_leaf=max_leaf)
    check_bvh(bvh, lo, hi, max_leaf=max_leaf)


def test_bad_parameters_raise() -> None:
    lo, hi = random_scene(10)
    with pytest.raises(ValueError):
        build_bvh(lo, hi, max_leaf=0)
    with pytest.raises(ValueError):
        build_bvh(lo, hi, bins=1)
    with pytest.raises(ValueError):
        build_bvh(lo, hi, bins=100000)


def test_inputs_are_not_modified() -> None:
    lo, hi = random_scene(2000, seed=15)
    lo32, hi32 = lo.astype(np.float32), hi.astype(np.float32)
    saved = [a.copy() for a in (lo, hi, lo32, hi32)]
    build_bvh(lo, hi)
    bvh = build_bvh(lo32, hi32)
    refit(bvh, lo32, hi32)
    for a, b in zip((lo, hi, lo32, hi32), saved, strict=True):
        assert np.array_equal(a, b)


def test_deterministic() -> None:
    lo, hi = random_scene(5000, seed=9)
    a, b = build_bvh(lo, hi), build_bvh(lo, hi)
    for f in ("node_lo", "node_hi", "node_first", "node_count", "prim_order"):
        assert np.array_equal(getattr(a, f), getattr(b, f))


# ---------------------------------------------------------------------------------------------
# refit and packing


def test_refit_matches_new_boxes() -> None:
    lo, hi = random_scene(8000, seed=10)
    bvh = build_bvh(lo, hi)
    rng = np.random.default_rng(11)
    shift = rng.normal(scale=0.3, size=lo.shape)
    lo2, hi2 = lo + shift, hi + shift + rng.random(lo.shape) * 0.1
    topo = (bvh.node_first.copy(), bvh.node_count.copy(), bvh.prim_order.copy())
    refit(bvh, lo2, hi2)
    assert np.array_equal(bvh.node_first, topo[0]) and np.array_equal(bvh.node_count, topo[1])
    assert np.array_equal(bvh.prim_order, topo[2])
    check_bvh(bvh, lo2, hi2)
    # every box is tight: its primitives' union rounded outward to float32, no looser
    leaf = np.flatnonzero(bvh.node_count > 0)
    for i in leaf[:300]:
        ids = bvh.prim_order[bvh.node_first[i] : bvh.node_first[i] + bvh.node_count[i]]
        assert np.array_equal(bvh.node_lo[i], _f32_down(lo2[ids].min(axis=0)))
        assert np.array_equal(bvh.node_hi[i], _f32_up(hi2[ids].max(axis=0)))
    assert np.array_equal(bvh.node_lo[0], _f32_down(lo2.min(axis=0)))
    assert np.array_equal(bvh.node_hi[0], _f32_up(hi2.max(axis=0)))


def test_refit_with_same_boxes_reproduces_build() -> None:
    lo, hi = random_scene(3000, seed=12)
    lo, hi = lo.astype(np.float32), hi.astype(np.float32)
    bvh = build_bvh(lo, hi)
    node_lo, node_hi = bvh.node_lo.copy(), bvh.node_hi.copy()
    refit(bvh, lo, hi)
    assert np.array_equal(bvh.node_lo, node_lo) and np.array_equal(bvh.node_hi, node_hi)


def test_refit_rejects_wrong_size_and_nan() -> None:
    lo, hi = random_scene(100)
    bvh = build_bvh(lo, hi)
    with pytest.raises(ValueError):
        refit(bvh, lo[:50], hi[:50])
    bad = hi.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError):
        refit(bvh, lo, bad)


def test_pack_nodes_layout() -> None:
    lo, hi = random_scene(500, seed=13)
    bvh = build_bvh(lo, hi)
    packed = pack_nodes(bvh)
    assert packed.shape == (bvh.node_first.size, 8) and packed.dtype == np.float32
    assert np.array_equal(packed[:, 0:3], bvh.node_lo)
    assert np.array_equal(packed[:, 4:7], bvh.node_hi)
    bits = np.ascontiguousarray(packed).view(np.int32)
    assert np.array_equal(bits[:, 3], bvh.node_first)
    assert np.array_equal(bits[:, 7], bvh.node_count)


# ---------------------------------------------------------------------------------------------
# quality


def test_sah_cost_definition() -> None:
    # root with two unit-cube leaves side by side: 1 (root) + 2 * (A_leaf / A_root) * 1 prim
    lo = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    hi = np.array([[1.0, 1, 1], [2.0, 1, 1]])
    bvh = BVH(
        np.array([[0.0, 0, 0], [0, 0, 0], [1, 0, 0]], np.float32),
        np.array([[2.0, 1, 1], [1, 1, 1], [2, 1, 1]], np.float32),
        np.array([1, 0, 1], np.int32),
        np.array([0, 1, 1], np.int32),
        np.array([0, 1], np.int32),
    )
    check_bvh(bvh, lo, hi)
    assert sah_cost(bvh) == pytest.approx(1.0 + 2 * 6.0 / 10.0)
    assert sah_cost(bvh, c_trav=2.0, c_isect=0.5) == pytest.approx(2.0 + 0.5 * 2 * 6.0 / 10.0)


@pytest.mark.parametrize("scene", ["soup", "mesh"])
def test_sah_close_to_reference_builder(scene: str) -> None:
    if scene == "soup":
        lo, hi = random_scene(2000, seed=14)
    else:
        lo, hi = mesh_boxes(2000)
    ours = sah_cost(build_bvh(lo, hi))
    ref = sah_cost(reference_build(lo, hi))
    assert ours <= 1.3 * ref, (ours, ref)
    # and far better than no hierarchy at all (one leaf per four primitives in input order)
    assert ours < 0.5 * lo.shape[0]


def test_sah_close_to_reference_on_larger_mesh() -> None:
    # large enough that the top levels are binned over octree cells, not single primitives
    lo, hi = mesh_boxes(20000)
    ours = sah_cost(build_bvh(lo, hi))
    ref = sah_cost(reference_build(lo, hi))
    assert ours <= 1.1 * ref, (ours, ref)
