"""Photon methods on the caustic Cornell box (scenes/cornell_caustic.toml): time to reach RMSE
0.05, 0.02 and 0.01 against a converged reference for `path`, `photon`, `photon` + final
gathering and `sppm`; photon-pass throughput; bytes per photon of a 10M-photon map.

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 python benchmarks/bench_photon.py

The reference is Mitsuba 3's path tracer on the same scene (``--reference FILE.npy`` loads a saved
one; without Mitsuba it is a long SPPM run of clrender itself, said so in the output). RMSE is
over linear radiance, reported twice: over all pixels, and "masked", without the pixels whose
reference exceeds 1 (the light and its images in the two spheres, about 1 % of the image):
their error is the pixel-coverage noise of a radiance-18 edge, the same for every method per
camera sample, and it dominates the full-image RMSE of all of them.

Progressive methods (path, sppm) are timed along one run, image read-backs excluded; the photon
methods are one render per configuration (photon pass included), and their time to a threshold is
that of the fastest configuration reaching it. The last lines compare SPPM's time to RMSE 0.02
with the path tracer's (the photon-mapping issue's target: at most 0.3x), for both metrics.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

import clrender
from clrender.methods import make_renderer
from clrender.methods.illumination_map import IlluminationMapRenderer
from clrender.methods.photon import PhotonRenderer
from clrender.methods.sppm import SPPMRenderer
from clrender.photon_map import MASK_CAUSTIC, MASK_DIRECT, MASK_INDIRECT

REPO = Path(__file__).resolve().parent.parent
PEER = REPO.parent / "shared" / "peers" / "mitsuba_cornell.json"
SCENE = REPO / "scenes" / "cornell_caustic.toml"
THRESHOLDS = (0.05, 0.02, 0.01)


def mitsuba_reference(res: int, spp: int, runs: int) -> np.ndarray:
    """Mitsuba 3 (llvm_ad_rgb) path tracing of the caustic box: the peer Cornell box with the two
    boxes replaced by the scene file's spheres, max_depth 64; the mean of `runs` seeds."""
    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    scene = clrender.load(SCENE)
    d = {k: v for k, v in json.loads(PEER.read_text()).items() if k not in ("large-box", "small-box")}
    d["integrator"]["max_depth"] = scene.settings.max_depth
    mirror, glass = scene.spheres
    d["mirror-sphere"] = {
        "type": "sphere",
        "center": mirror.center.tolist(),
        "radius": mirror.radius,
        "bsdf": {
            "type": "conductor",
            "material": "none",
            "specular_reflectance": {"type": "rgb", "value": scene.materials[mirror.material].kr.tolist()},
        },
    }
    d["glass-sphere"] = {
        "type": "sphere",
        "center": glass.center.tolist(),
        "radius": glass.radius,
        "bsdf": {"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0},
    }
    d["sensor"]["film"]["width"] = d["sensor"]["film"]["height"] = res

    def convert(v):
        if isinstance(v, dict):
            if "matrix4x4" in v:
                return mi.ScalarTransform4f(v["matrix4x4"])
            return {k: convert(x) for k, x in v.items() if not k.startswith("_")}
        return v

    ms = mi.load_dict(convert(d))
    images = np.array([np.array(mi.render(ms, spp=spp, seed=1000 + k))[..., :3] for k in range(runs)], np.float64)
    if runs > 1:  # the reference's own noise: RMS standard error of the mean over the runs
        noise = float(np.sqrt(images.var(axis=0, ddof=1).mean() / runs))
        print(f"reference noise (RMS standard error of the {runs}-run mean): {noise:.5f}", flush=True)
    return images.mean(axis=0)


class Metric:
    def __init__(self, ref: np.ndarray) -> None:
        self.ref = ref.astype(np.float64)
        self.mask = self.ref.max(axis=2) <= 1.0

    def __call__(self, img: np.ndarray) -> tuple[float, float]:
        e = (np.asarray(img, np.float64) - self.ref) ** 2
        return float(np.sqrt(e[self.mask].mean())), float(np.sqrt(e.mean()))


def times_to(curve: list[tuple[float, float, float]], full: bool = False) -> dict[float, float | None]:
    """First time at which the masked (or full) RMSE is at or under each threshold (curve: t,
    masked, full)."""
    out = {}
    for th in THRESHOLDS:
        hit = [c[0] for c in curve if c[2 if full else 1] <= th]
        out[th] = min(hit) if hit else None
    return out


def run_path(scene, metric: Metric, budget: float, label: str) -> dict:
    r = make_renderer(scene, "path")
    r.warm_up()
    curve: list[tuple[float, float, float]] = []
    last = [0.0]
    paused = [0.0]
    t0 = time.perf_counter()

    def cb(p) -> None:
        now = time.perf_counter() - t0 - paused[0]
        if now < 1.15 * last[0] and p.spp > 4:
            return
        c0 = time.perf_counter()
        sums, comps = r._read_film()
        img = ((sums[..., :3].astype(np.float64) - comps[..., :3]).sum(axis=0) / p.spp).reshape(metric.ref.shape)
        m, f = metric(img)
        curve.append((now, m, f))
        last[0] = now
        paused[0] += time.perf_counter() - c0

    def stop() -> bool:  # both RMSEs at the last threshold, or the budget spent
        return bool(curve and (max(curve[-1][1:]) <= THRESHOLDS[-1] or curve[-1][0] > budget))

    r.render_progressive(spp=1 << 20, seed=1, callback=cb, stop=stop)
    return {
        "label": label,
        "curve": curve,
        "spp": r.stats.spp,
        "times": times_to(curve),
        "times_full": times_to(curve, True),
    }


def run_sppm(scene, metric: Metric, budget: float, photons: int) -> dict:
    s = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, photons=photons))
    r = SPPMRenderer(s)
    r.warm_up()
    curve: list[tuple[float, float, float]] = []
    next_at = [1]
    paused = [0.0]  # seconds spent measuring, left out of the curve's times
    done = [False]

    def cb(p) -> None:  # after each iteration (one a pass)
        if r.iterations >= next_at[0]:
            c0 = time.perf_counter()
            m, f = metric(r.image())
            elapsed = p.elapsed - paused[0]
            curve.append((elapsed, m, f))
            next_at[0] = max(r.iterations + 1, int(r.iterations * 1.15))
            done[0] = max(m, f) <= THRESHOLDS[-1] or elapsed > budget
            paused[0] += time.perf_counter() - c0

    r.render_progressive(spp=1 << 20, seed=1, callback=cb, stop=lambda: done[0])
    st = r.stats
    return {
        "label": f"sppm ({photons // 1000}k photons/iteration)",
        "curve": curve,
        "iterations": st.iterations,
        "times": times_to(curve),
        "times_full": times_to(curve, True),
        "photons_per_second": st.photons_per_second,
        "radius0": st.radius,
    }


def run_photon_configs(scene, metric: Metric, configs: list[dict], label: str) -> dict:
    rows = []
    for cfg in configs:
        spp = cfg.pop("spp")
        s = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, **cfg))
        r = PhotonRenderer(s)
        r.warm_up()
        t0 = time.perf_counter()
        img = r.render(spp=spp, seed=1)
        dt = time.perf_counter() - t0
        m, f = metric(img)
        rows.append(
            {**cfg, "spp": spp, "seconds": dt, "masked": m, "full": f, "photon_seconds": r.stats.photon_seconds}
        )
        print(f"  {label} {cfg} spp {spp}: {dt:.2f} s, rmse masked {m:.4f} full {f:.4f}", flush=True)
    times, times_full = {}, {}
    for th in THRESHOLDS:
        hit = [row["seconds"] for row in rows if row["masked"] <= th]
        times[th] = min(hit) if hit else None
        hit = [row["seconds"] for row in rows if row["full"] <= th]
        times_full[th] = min(hit) if hit else None
    return {"label": label, "rows": rows, "times": times, "times_full": times_full}


def noise_and_bias(scene, metric: Metric, method: str, configs: list[dict], title: str) -> list[dict]:
    """Two renders per configuration (seeds 1 and 2, photon pass included): their difference
    gives the noise (graininess, per-render RMSE), the rest of the error against the reference
    is bias (blur, leaks, missed detail). Masked RMSE."""
    cls = {"photon": PhotonRenderer, "illumination-map": IlluminationMapRenderer}[method]
    rows = []
    print(f"\n{title}\n| settings | seconds | RMSE | noise | bias |\n|---|---|---|---|---|")
    for cfg in configs:
        spp = cfg.pop("spp")
        s = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, **cfg))
        r = cls(s)
        r.warm_up()
        t0 = time.perf_counter()
        a = r.render(spp=spp, seed=1)
        dt = time.perf_counter() - t0
        b = r.render(spp=spp, seed=2)
        m = metric.mask
        noise = float(np.sqrt(((a - b)[m] ** 2).mean() / 2))
        rmse = metric(a)[0]
        mean_err = float(np.sqrt((((a + b) / 2 - metric.ref)[m] ** 2).mean()))
        bias = float(np.sqrt(max(0.0, mean_err**2 - noise**2 / 2)))
        row = {**cfg, "spp": spp, "seconds": dt, "rmse": rmse, "noise": noise, "bias": bias}
        rows.append(row)
        print(f"| {cfg} spp {spp} | {dt:.2f} | {rmse:.4f} | {noise:.4f} | {bias:.4f} |", flush=True)
    return rows


def photon_throughput(scene, photons: int, repeats: int = 5) -> dict:
    """Photon pass of the photon method (global and caustic maps packed), median of repeats."""
    r = PhotonRenderer(scene)
    r.warm_up()
    runs = [
        r.tracer.trace(7 + k, {"global": MASK_INDIRECT, "caustic": MASK_CAUSTIC}, emitted=photons)[1]
        for k in range(repeats)
    ]
    st = sorted(runs, key=lambda x: x.seconds)[repeats // 2]
    return {
        "emitted": st.emitted,
        "stored": st.stored,
        "seconds": st.seconds,
        "per_second": st.photons_per_second,
        "all_seconds": [x.seconds for x in runs],
    }


def big_map(scene, stored: int) -> dict:
    r = PhotonRenderer(scene)
    recs, st = r.tracer.trace(3, {"all": MASK_DIRECT | MASK_CAUSTIC | MASK_INDIRECT}, emitted=1 << 30, stored=stored)
    t0 = time.perf_counter()
    m = r.tracer.build_map(recs["all"], 0.02, emitted=st.emitted)
    build = time.perf_counter() - t0
    return {
        "photons": m.count,
        "emitted": st.emitted,
        "trace_seconds": st.seconds,
        "build_seconds": build,
        "bytes": m.nbytes,
        "bytes_per_photon": m.bytes_per_photon,
        "table": 1 << m.bits,
    }


def print_target(methods: list[dict]) -> None:
    """SPPM's time to RMSE 0.02 over the path tracer's, per metric (target: <= 0.3)."""
    path = next(m for m in methods if m["label"] == "path")
    for key, title in (("times_full", "full-image RMSE"), ("times", "masked RMSE")):
        for m in methods:
            if not m["label"].startswith("sppm"):
                continue
            a, b = m[key][0.02], path[key][0.02]
            ratio = "n/a" if a is None or b is None else f"{a / b:.2f}x"
            print(f"target ({title}): {m['label']} time to 0.02 / path's = {ratio} (target <= 0.3x)")


def fmt(t: float | None) -> str:
    return "not reached" if t is None else f"{t:.1f} s"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--reference", type=Path, help="a saved reference (.npy, H x W x 3 linear)")
    ap.add_argument("--reference-spp", type=int, default=8192)
    ap.add_argument("--reference-runs", type=int, default=4)
    ap.add_argument("--save-reference", type=Path)
    ap.add_argument("--budget", type=float, default=120.0, help="seconds per progressive method")
    ap.add_argument("--big-map", type=int, default=10_000_000, help="photons of the memory test (0: skip)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    scene = clrender.load(SCENE)
    scene.camera.width = scene.camera.height = args.res
    source = "Mitsuba 3 path"
    if args.reference is not None:
        ref = np.load(args.reference)
        source = f"{args.reference}"
    else:
        try:
            ref = mitsuba_reference(args.res, args.reference_spp, args.reference_runs)
            source = f"Mitsuba 3 path, {args.reference_runs} x {args.reference_spp} spp"
        except (ImportError, AttributeError, ValueError) as err:
            print(f"Mitsuba not available ({err}); reference: 4096 SPPM iterations of clrender")
            ref = SPPMRenderer(scene).render(spp=4096, seed=12345)
            source = "clrender sppm, 4096 iterations"
    if args.save_reference is not None:
        np.save(args.save_reference, ref)
    metric = Metric(ref)
    device = PhotonRenderer(scene).device.describe()
    print(f"device: {device}\nscene: {SCENE.name} at {args.res}^2, reference: {source}")
    print(f"masked pixels: {int((~metric.mask).sum())} of {metric.mask.size}")

    results = {"device": device, "res": args.res, "reference": source}
    th = photon_throughput(scene, 1_000_000)
    print(f"photon pass: {th['emitted']} photons in {th['seconds']:.2f} s = {th['per_second'] / 1e6:.2f} M photons/s")
    results["throughput"] = th
    if args.big_map:
        bm = big_map(scene, args.big_map)
        print(
            f"{bm['photons']}-photon map: {bm['bytes'] / 2**20:.0f} MiB, {bm['bytes_per_photon']:.1f} bytes/photon, "
            f"traced in {bm['trace_seconds']:.1f} s, grid built in {bm['build_seconds']:.2f} s"
        )
        results["big_map"] = bm

    methods = [run_path(scene, metric, args.budget, "path")]
    for photons in (50_000, 200_000):
        methods.append(run_sppm(scene, metric, args.budget, photons))
    for m in methods:
        print(f"  {m['label']}: {[(round(t, 1), round(a, 4)) for t, a, _ in m['curve'][-3:]]}", flush=True)
    methods.append(
        run_photon_configs(
            scene,
            metric,
            [
                {"photons": 200_000, "spp": 16},
                {"photons": 200_000, "spp": 64},
                {"photons": 800_000, "spp": 64},
                {"photons": 800_000, "spp": 256},
                {"photons": 3_200_000, "spp": 256},
            ],
            "photon",
        )
    )
    methods.append(
        run_photon_configs(
            scene,
            metric,
            [
                {"photons": 200_000, "final_gather": 4, "spp": 16},
                {"photons": 200_000, "final_gather": 4, "spp": 64},
                {"photons": 200_000, "final_gather": 16, "spp": 16},
            ],
            "photon + FG",
        )
    )
    methods.append(
        run_photon_configs(
            scene,
            metric,
            [
                {"photons": 200_000, "final_gather": 32, "fg_spacing": 2, "spp": 16},
                {"photons": 200_000, "final_gather": 32, "fg_spacing": 4, "spp": 16},
                {"photons": 200_000, "final_gather": 64, "fg_spacing": 4, "spp": 64},
                {"photons": 800_000, "final_gather": 64, "fg_spacing": 2, "spp": 64},
            ],
            "photon + FG map",
        )
    )
    results["methods"] = methods
    results["fg_tradeoff"] = noise_and_bias(
        scene,
        metric,
        "photon",
        [
            {"photons": 200_000, "spp": 16},
            {"photons": 200_000, "final_gather": 16, "spp": 16},
            {"photons": 200_000, "final_gather": 64, "fg_spacing": 2, "spp": 16},
            {"photons": 200_000, "final_gather": 64, "fg_spacing": 4, "spp": 16},
            {"photons": 200_000, "final_gather": 64, "fg_spacing": 8, "spp": 16},
        ],
        "final gathering: photon map read directly vs FG rays vs the FG map (spacing = quality knob)",
    )
    results["illumination_map"] = noise_and_bias(
        scene,
        metric,
        "illumination-map",
        [{"photons": 1_000_000, "illum_res": res, "spp": 64} for res in (2, 4, 8, 16, 32, 64)],
        "illumination map: blur (bias) vs graininess (noise) against texel resolution, 1M photons",
    )
    for key, title in (("times", "masked RMSE"), ("times_full", "full-image RMSE")):
        print(f"\ntime to {title}\n| method | 0.05 | 0.02 | 0.01 |\n|---|---|---|---|")
        for m in methods:
            t = m[key]
            print(f"| {m['label']} | {fmt(t[0.05])} | {fmt(t[0.02])} | {fmt(t[0.01])} |")
    print_target(methods)
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1, default=float))


if __name__ == "__main__":
    main()
