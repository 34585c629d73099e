"""Error against time for every method on several scenes: ``clrender compare`` in a loop.

    python benchmarks/compare_scenes.py [--scenes scenes/cornell.toml,scenes/spheres.toml]
        [--methods raycast,whitted,path] [--budgets 0.5s,2s,8s] [--reference-spp 1024]
        [--reference-method M] [--size 128] [--repeats 3] [--out bench_compare]

Each scene gets a reference (the path tracer where there is one) rendered once and kept in
OUT/<scene>/reference.exr (reused on the next run when the scene, size and spp are unchanged),
then the table, JSON/CSV, difference images and (with matplotlib) the plot of
``clrender compare``. A summary of every scene's rows goes to OUT/summary.csv.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import clrender  # noqa: E402
from clrender import compare  # noqa: E402
from clrender.scene import METHODS  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def reference_for(scene: clrender.Scene, path: Path, spp: int, device, method: str | None) -> compare.Reference:
    ref_path = path / "reference.exr"
    if ref_path.is_file():
        ref = compare.load_reference(ref_path)
        same = ref.meta.get("scene_hash") == compare.scene_hash(scene) and ref.meta.get("spp") == spp
        if same and method in (None, ref.meta.get("method")):
            print(f"  reference: reusing {ref_path}")
            return ref
    method, note = (method, None) if method else compare.reference_method()
    if note:
        print(f"  {note}")
    ref = compare.render_reference(scene, spp, method=method, device=device)
    path.mkdir(parents=True, exist_ok=True)
    compare.save_reference(ref, ref_path)
    print(f"  reference: {method}, {spp} spp, {ref.meta['render_seconds']:.1f} s, noise {ref.noise:.2e}")
    return ref


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="scenes/cornell.toml,scenes/cornell_whitted.toml")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--budgets", default="0.5s,2s,8s")
    ap.add_argument("--reference-spp", type=int, default=1024)
    ap.add_argument("--reference-method", choices=METHODS, help="default: path if available, else whitted")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device")
    ap.add_argument("--out", type=Path, default=Path("bench_compare"))
    args = ap.parse_args()
    methods = compare.parse_methods(args.methods)
    budgets = compare.parse_budgets(args.budgets)
    device = clrender.get_device(args.device)
    print(f"device: {device.describe()}")
    summary = []
    for name in args.scenes.split(","):
        scene_path = Path(name) if Path(name).is_absolute() else REPO / name
        scene = compare.resized(clrender.load(scene_path), args.size, None)
        out = args.out / scene_path.stem
        print(f"{scene_path.name} ({scene.camera.width}x{scene.camera.height})")
        ref = reference_for(scene, out, args.reference_spp, device, args.reference_method)
        print(compare.TABLE_HEADER)
        result = compare.compare_methods(
            scene, methods, budgets, ref, repeats=args.repeats, device=device, progress=print
        )
        result.scene = str(scene_path)
        info = compare.write_outputs(result, out)
        for note in result.notes:
            print(f"  note: {note}")
        if info["plot"]:
            print(f"  note: {info['plot']}")
        summary += [{"scene": scene_path.stem, **dataclasses.asdict(r)} for r in result.rows]
    if summary:
        args.out.mkdir(parents=True, exist_ok=True)
        with open(args.out / "summary.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(summary[0]))
            writer.writeheader()
            writer.writerows(summary)
        print(f"wrote {args.out / 'summary.csv'}")


if __name__ == "__main__":
    main()
