"""Scenes from Mitsuba 3's own documentation (the material previews of its plugin pages, from the
mitsuba-data repository), copied unchanged into tests/data/mitsuba/mitsuba-data/, and their
references rendered by Mitsuba itself for tests/test_mitsuba.py's per-pixel Z-test. Needs the
bench extra and a mitsuba-data checkout.

    python benchmarks/mitsuba_doc_scenes.py --copy-from PATH/TO/mitsuba-data   # the scene files
    python benchmarks/mitsuba_doc_scenes.py [--batches 16] [--spp 256]          # the references
    python benchmarks/mitsuba_doc_scenes.py --table                             # BENCHMARKS.md's rows

The scenes ask for 960x720 and a Gaussian filter; both renderers render them at WIDTH x HEIGHT
with a box filter (Mitsuba from a copy of the include edited so; clrender resizes the camera and
warns of the filter). The rest is as Mitsuba's documentation renders them.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

import clrender
from clrender import metrics

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mitsuba_references import mitsuba_scene_batches, scene_batches  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent / "tests" / "data" / "mitsuba" / "mitsuba-data"
SCENES = ROOT / "docs" / "scenes"
COMMON = ROOT / "common"
REFS = ROOT / "refs"
WIDTH, HEIGHT = 40, 30
NAMES = [
    "bsdf_conductor_gold",
    "bsdf_roughconductor_anisotropic_aluminium",
    "bsdf_roughplastic_beckmann",
    "bsdf_thindielectric_glass",
    "bsdf_roughdielectric_rough",
]
FILES = [
    "docs/scenes/include/matpreview.xml",
    "common/meshes/matpreview.serialized",
    "common/textures/museum.exr",
    *(f"docs/scenes/{n}.xml" for n in NAMES),
]


def copy_from(data: Path) -> None:
    for name in FILES:
        (ROOT / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(data / name, ROOT / name)
    print(f"copied {len(FILES)} files into {ROOT}")


def load_small(name: str) -> clrender.Scene:
    """The documentation scene as clrender reads it, at the test size."""
    import dataclasses

    scene = clrender.load(SCENES / f"{name}.xml", allow_paths=[COMMON])
    return dataclasses.replace(scene, camera=scene.camera.resized(WIDTH, HEIGHT))


def mitsuba_batches(name: str, batches: int, spp: int, variant: str) -> tuple[np.ndarray, np.ndarray, float]:
    import mitsuba as mi

    mi.set_variant(variant)
    with tempfile.TemporaryDirectory() as tmp:
        scene = mi.load_file(str(resized_copy(Path(tmp), WIDTH, HEIGHT) / f"{name}.xml"), spp=str(spp))
        return mitsuba_scene_batches(scene, batches, spp)


def resized_copy(folder: Path, width: int, height: int) -> Path:
    """The documentation scenes copied into folder with their film at width x height and a box
    filter (as clrender filters); returns the copy's docs/scenes folder."""
    shutil.copytree(ROOT, folder / "d", dirs_exist_ok=True)
    include = folder / "d" / "docs" / "scenes" / "include" / "matpreview.xml"
    text = include.read_text()
    for old, new in (('value="960"', f'value="{width}"'), ('value="720"', f'value="{height}"'),
                     ('<rfilter type="gaussian"/>', '<rfilter type="box"/>')):  # fmt: skip
        assert old in text, old
        text = text.replace(old, new)
    include.write_text(text)
    return folder / "d" / "docs" / "scenes"


def clrender_batches(name: str, batches: int, spp: int) -> tuple[np.ndarray, np.ndarray, float]:
    return scene_batches(load_small(name), batches, spp)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--copy-from", type=Path, help="a mitsuba-data checkout to copy the scene files from")
    p.add_argument("--batches", type=int, default=16)
    p.add_argument("--spp", type=int, default=256)
    p.add_argument("--variant", default="scalar_rgb")
    p.add_argument("--table", action="store_true")
    args = p.parse_args()
    if args.copy_from:
        copy_from(args.copy_from)
        return
    REFS.mkdir(exist_ok=True)
    for name in NAMES:
        if args.table:
            ref = clrender.load_image(REFS / f"{name}.ref.exr")
            ref_var = clrender.load_image(REFS / f"{name}.ref.var.exr")
            rate = json.loads((REFS / f"{name}.ref.json").read_text())["samples_per_second"]
            img, img_var, ours = clrender_batches(name, args.batches, args.spp)
            ok, frac, _ = metrics.z_test(img, img_var, ref, ref_var, dof=args.batches - 1)
            print(f"| {name} | {frac:.4f} | {img.mean():.5f} | {ref.mean():.5f} | {img.mean() / ref.mean():.4f} | "
                  f"{ours / 1e6:.3f} | {rate / 1e6:.3f} |")  # fmt: skip
            continue
        ref, ref_var, rate = mitsuba_batches(name, args.batches, args.spp, args.variant)
        clrender.save(ref.astype(np.float32), REFS / f"{name}.ref.exr")
        clrender.save(ref_var.astype(np.float32), REFS / f"{name}.ref.var.exr")
        meta = {"renderer": "mitsuba " + __import__("mitsuba").__version__, "variant": args.variant,
                "batches": args.batches, "spp_per_batch": args.spp, "size": [WIDTH, HEIGHT],
                "samples_per_second": rate}  # fmt: skip
        (REFS / f"{name}.ref.json").write_text(json.dumps(meta, indent=1) + "\n")
        print(f"{name}: mean {ref.mean():.5f}, {rate / 1e6:.3f} Msamples/s")


if __name__ == "__main__":
    main()
