"""Times ``build_bvh`` on a large triangle mesh and reports tree size, depth and SAH cost.

Run: ``python benchmarks/bench_bvh_build.py [--sizes 1000000 ...] [--ref-size 100000]``.
``make_mesh`` and ``triangle_boxes`` are importable for other benchmarks and tests.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from clrender.bvh import build_bvh, sah_cost, tree_depth  # noqa: E402


def make_mesh(n_triangles: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A bumpy UV sphere with about ``n_triangles`` triangles: (vertices (V,3) f32, faces (F,3) i32).

    Radial noise makes triangle sizes and orientations uneven, and the poles give slivers,
    so the tree sees the kind of irregularity a scanned model has.
    """
    n_triangles = max(int(n_triangles), 8)
    # 2 * stacks * slices triangles with slices = 2 * stacks
    stacks = max(2, int(round(np.sqrt(n_triangles / 4.0))))
    slices = max(4, int(round(n_triangles / (2.0 * stacks))))
    rng = np.random.default_rng(seed)
    theta = np.linspace(0.0, np.pi, stacks + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, slices, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    # smooth bumps plus per-vertex jitter of about a quarter of an edge
    edge = np.pi / stacks
    r = 1.0 + 0.05 * np.sin(7 * t) * np.cos(5 * p) + 0.25 * edge * rng.standard_normal(t.shape)
    verts = np.stack([r * np.sin(t) * np.cos(p), r * np.sin(t) * np.sin(p), r * np.cos(t)], -1)
    verts = verts.reshape(-1, 3).astype(np.float32)
    i = np.arange(stacks)[:, None]
    j = np.arange(slices)[None, :]
    a = i * slices + j
    b = i * slices + (j + 1) % slices
    c = a + slices
    d = b + slices
    tri1 = np.stack([a, c, b], -1).reshape(-1, 3)
    tri2 = np.stack([b, c, d], -1).reshape(-1, 3)
    faces = np.concatenate([tri1, tri2]).astype(np.int32)
    return verts, faces


def triangle_boxes(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-triangle bounding boxes (lo, hi), each (F, 3) in the vertices' dtype."""
    tri = verts[faces]
    return tri.min(axis=1), tri.max(axis=1)


def _load_reference():
    """The simple recursive full-binned-SAH builder that the tests compare against."""
    path = _ROOT / "tests" / "test_bvh_build.py"
    spec = importlib.util.spec_from_file_location("_bvh_reference_tests", path)
    if spec is None or spec.loader is None:
        return None
    mod = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(mod)
    except ImportError:  # the test module needs pytest and hypothesis
        return None
    return getattr(mod, "reference_build", None)


def _time_build(lo: np.ndarray, hi: np.ndarray, repeats: int):
    """Median wall and CPU seconds over ``repeats`` builds, and the last tree. CPU time is
    printed too because a shared machine inflates wall time."""
    walls, cpus = [], []
    bvh = None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        bvh = build_bvh(lo, hi)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), bvh


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--ref-size", type=int, default=100_000, help="size for the reference-builder SAH comparison (0 to skip)"
    )
    args = ap.parse_args(argv)

    print(f"median of {args.repeats} builds; SAH cost relative to the root box (c_trav = c_isect = 1)")
    print(f"{'N':>9} {'build s':>9} {'cpu s':>7} {'nodes':>9} {'depth':>6} {'SAH':>8}")
    for n in args.sizes:
        lo, hi = triangle_boxes(*make_mesh(n))
        secs, cpu, bvh = _time_build(lo, hi, args.repeats)
        print(
            f"{lo.shape[0]:>9} {secs:>9.3f} {cpu:>7.3f} {bvh.num_nodes:>9} {tree_depth(bvh):>6} {sah_cost(bvh):>8.3f}"
        )

    if args.ref_size:
        reference_build = _load_reference()
        if reference_build is None:
            print("reference builder not found; skipping the quality comparison")
            return
        lo, hi = triangle_boxes(*make_mesh(args.ref_size))
        ours = sah_cost(build_bvh(lo, hi))
        t0 = time.perf_counter()
        ref = sah_cost(reference_build(lo, hi))
        t_ref = time.perf_counter() - t0
        print(
            f"\nSAH at N={lo.shape[0]}: build_bvh {ours:.3f}, reference full binned SAH "
            f"{ref:.3f} ({t_ref:.1f} s), ratio {ours / ref:.3f}"
        )


if __name__ == "__main__":
    main()
