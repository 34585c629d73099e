"""Path tracing on Mitsuba's Cornell box: samples/s and equal-time RMSE, with Mitsuba 3 in the
same run when it is installed (the `bench` extra).

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 python benchmarks/bench_path.py

The reference is a high-spp Mitsuba render of ../shared/peers/mitsuba_cornell.json (or, without
Mitsuba, a high-spp clrender render). Each renderer's equal-time image uses the spp it reaches in
`--budget` seconds. Rows: both renderers with independent samples (the peer scene's sampler) and
with their low-discrepancy sampler (clrender: Owen-scrambled Sobol; Mitsuba: ldsampler); where
the eight-lane CPU kernel (kernels/path_lanes.cl) renders the scene, a last row gives the general
kernel (kernels/path.cl) for comparison.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import clrender
from clrender.methods import make_renderer

REPO = Path(__file__).resolve().parent.parent
PEER = REPO.parent / "shared" / "peers" / "mitsuba_cornell.json"


def mitsuba_scene(mi, sampler: str = "independent"):
    """The peer JSON as a Mitsuba dict: drop '_' notes, build matrix transforms; `sampler`
    replaces the sensor's sampler type (the peer scene uses "independent")."""

    def convert(v):
        if isinstance(v, dict):
            if "matrix4x4" in v:
                return mi.ScalarTransform4f(v["matrix4x4"])
            return {k: convert(x) for k, x in v.items() if not k.startswith("_")}
        return v

    d = convert(json.loads(PEER.read_text()))
    d["sensor"]["sampler"]["type"] = sampler
    return mi.load_dict(d)


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


@dataclass
class Row:
    name: str
    render: Callable[[int, int], np.ndarray]  # (spp, seed) -> image
    spp_rule: Callable[[int], int] = lambda spp: spp  # sample counts the sampler accepts
    rate: float = 0.0  # samples/s
    spp: int = 0
    seconds: float = 0.0
    error: float = 0.0
    error_at_budget: float = 0.0


def square_power_of_two(spp: int) -> int:
    """The largest 4^k <= spp (at least 4)."""
    k = 1
    while 4 ** (k + 1) <= spp:
        k += 1
    return 4**k


def timed(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=float, default=4.0, help="seconds for the equal-time comparison")
    ap.add_argument("--reference-spp", type=int, default=4096)
    ap.add_argument("--repeats", type=int, default=3, help="independent equal-time renders per row (median RMSE)")
    ap.add_argument("--reference-file", type=Path, help="reference image cache (.npy), reused when present")
    ap.add_argument("--device")
    args = ap.parse_args()
    scene = clrender.load(REPO / "scenes/cornell.toml")
    w, h = scene.camera.width, scene.camera.height
    rows: list[Row] = []
    general = make_renderer(scene, "path", device=args.device, variants=False)  # kernels/path.cl everywhere
    for sampler in ("independent", "sobol"):
        sc = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, sampler=sampler))
        r = make_renderer(sc, "path", device=args.device)
        r.render(spp=4)  # warm-up
        kernel = r.image_kernel.name
        rows.append(Row(f"clrender path ({kernel}), {sampler}", lambda spp, seed, r=r: r.render(spp=spp, seed=seed)))
    print(f"device: {r.device.describe()}  compile {r.stats.compile_seconds:.2f} s")
    try:
        import mitsuba as mi

        mi.set_variant("llvm_ad_rgb")
    except (ImportError, AttributeError, ValueError) as err:
        mi = None
        print(f"Mitsuba not available ({err}); reference from clrender itself")
    if mi is not None:
        for sampler in ("independent", "ldsampler"):
            ms = mitsuba_scene(mi, sampler)
            mi.render(ms, spp=4)  # JIT warm-up
            # ldsampler rounds sample counts up to square powers of two: give it only those
            rule = square_power_of_two if sampler == "ldsampler" else (lambda spp: spp)
            render = lambda spp, seed, ms=ms: np.array(mi.render(ms, spp=spp, seed=seed))  # noqa: E731
            rows.append(Row(f"Mitsuba 3 llvm_ad_rgb, {sampler}", render, rule))
    if r.image_kernel.name != general.image_kernel.name:  # the general kernel, for comparison
        general.render(spp=4)
        rows.append(
            Row("clrender path (render_path), independent", lambda spp, seed: general.render(spp=spp, seed=seed))
        )
    reference_row = rows[2] if mi is not None else rows[0]
    if args.reference_file and args.reference_file.is_file():
        ref = np.load(args.reference_file)
    else:
        ref = reference_row.render(args.reference_spp, 12345)
        if args.reference_file:
            np.save(args.reference_file, ref)
    for row in rows:  # samples/s: median of three 64-spp renders
        row.rate = w * h * 64 / statistics.median(timed(lambda s=s, row=row: row.render(64, s)) for s in range(3))
    for row in rows:  # equal time: the spp each reaches in the budget, several independent renders
        row.spp = row.spp_rule(max(1, int(row.rate * args.budget / (w * h))))
        errs, secs = [], []
        for k in range(args.repeats):
            t0 = time.perf_counter()
            img = row.render(row.spp, 7 + k)
            secs.append(time.perf_counter() - t0)
            errs.append(rmse(img, ref))
        row.seconds, row.error = statistics.median(secs), statistics.median(errs)
        # renders overshoot or (ldsampler) undershoot the budget: RMSE ~ 1/sqrt(time) puts all at it
        row.error_at_budget = row.error * float(np.sqrt(row.seconds / args.budget))
    converged = rows[0].render(1024, 99)
    print(f"\n256x256 Cornell box (scenes/cornell.toml), max_depth 8, reference {args.reference_spp} spp")
    print(
        f"| renderer | Msamples/s | spp in budget | seconds | RMSE vs reference (median) | RMSE at {args.budget:g} s |\n"
        "|---|---|---|---|---|---|"
    )
    for row in rows:
        print(
            f"| {row.name} | {row.rate / 1e6:.3f} | {row.spp} | {row.seconds:.2f} | {row.error:.4f} "
            f"| {row.error_at_budget:.4f} |"
        )
    if mi is not None:
        ours, ours_best, theirs, theirs_best = rows[:4]
        print(
            f"\nsamples/s clrender/Mitsuba (independent): {ours.rate / theirs.rate:.2f}\n"
            f"equal-time RMSE ratio, both independent: {ours.error_at_budget / theirs.error_at_budget:.2f}\n"
            f"equal-time RMSE ratio, clrender sobol / Mitsuba independent (the peer scene's sampler): "
            f"{ours_best.error_at_budget / theirs.error_at_budget:.2f}\n"
            f"equal-time RMSE ratio, clrender sobol / Mitsuba ldsampler: "
            f"{ours_best.error_at_budget / theirs_best.error_at_budget:.2f}"
        )
    print(
        f"mean radiance: clrender 1024 spp {converged.mean():.5f}, reference {ref.mean():.5f} "
        f"(RMSE of clrender 1024 spp vs reference {rmse(converged, ref):.4f})"
    )


if __name__ == "__main__":
    main()
