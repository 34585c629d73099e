"""clrender.metrics (errors, noise estimates, Z-test) and clrender.compare (references, budgets,
bias/variance, outputs, the compare and reference subcommands)."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import clrender
from clrender import compare, metrics
from clrender.errors import ClrenderError
from clrender.methods import make_renderer

REPO = Path(__file__).resolve().parents[1]
CORNELL = REPO / "scenes" / "cornell_whitted.toml"

# A small scene with everything jitter can average over: a mirror sphere, a shadow-casting
# card, a lit floor and the background. Whitted with jitter (spp > 1) is a Monte Carlo estimate
# of the pixel-averaged image, so it exercises the machinery meant for unbiased methods.
ZSCENE = {
    "camera": {"eye": [0.0, 1.5, 3.0], "look_at": [0.0, 0.3, 0.0], "fov": 45.0, "width": 48, "height": 48},
    "materials": {"floor": {"kd": 0.6}, "mirror": {"kd": 0.1, "kr": 0.8}, "card": {"kd": 0.4}},
    "shapes": [
        {"type": "plane", "material": "floor"},
        {"type": "sphere", "center": [-0.4, 0.4, 0.0], "radius": 0.4, "material": "mirror"},
        {"type": "quad", "corner": [0.2, 0.8, -0.3], "edge_u": [0.5, 0, 0], "edge_v": [0, 0, 0.5], "material": "card"},
    ],
    "lights": [{"type": "point", "position": [0.5, 2.0, 0.5], "intensity": 6.0}],
    "render": {"background": [0.2, 0.3, 0.5]},
}


def tiny_cornell(size: int = 16) -> clrender.Scene:
    return compare.resized(clrender.load(CORNELL), size, size)


# --------------------------------------------------------------------------- metrics


def test_error_formulas():
    ref = np.array([[[0.0, 1.0, 2.0]]])
    img = np.array([[[0.1, 1.0, 1.0]]])
    assert metrics.mse(img, ref) == pytest.approx((0.01 + 0 + 1) / 3)
    assert metrics.rmse(img, ref) == pytest.approx(math.sqrt((0.01 + 1) / 3))
    assert metrics.relative_mse(img, ref) == pytest.approx((0.01 / 0.01 + 0 + 1 / 4.01) / 3)
    with pytest.raises(ValueError):
        metrics.mse(img, np.zeros((2, 1, 3)))


@pytest.mark.parametrize(("n_a", "n_b"), [(8, 8), (5, 11)])
def test_half_buffer_variance_is_unbiased(n_a, n_b):
    rng = np.random.default_rng(1)
    sigma2 = 0.3
    a = rng.normal(1.0, np.sqrt(sigma2 / n_a), (400, 400))
    b = rng.normal(1.0, np.sqrt(sigma2 / n_b), (400, 400))
    est = metrics.half_buffer_variance(a, b, n_a, n_b)
    assert est.mean() == pytest.approx(sigma2 / (n_a + n_b), rel=0.02)
    if n_a == n_b:
        np.testing.assert_allclose(est, (a - b) ** 2 / 4)


def test_bias_variance_recovers_synthetic_bias_and_noise():
    rng = np.random.default_rng(2)
    ref = rng.uniform(0, 1, (64, 64, 3))
    bias, sigma = 0.05, 0.1
    renders = [ref + bias + rng.normal(0, sigma, ref.shape) for _ in range(8)]
    bv = metrics.bias_variance(renders, ref)
    assert bv.variance == pytest.approx(sigma**2, rel=0.03)
    assert bv.bias2 == pytest.approx(bias**2, rel=0.05)
    assert bv.mse == pytest.approx(bias**2 + sigma**2, rel=0.03)
    assert bv.repeats == 8
    # the reference's own noise is an MSE floor that is not counted as bias
    ref_var = np.full(ref.shape, 0.02**2)
    noisy_ref = ref + rng.normal(0, 0.02, ref.shape)
    bv2 = metrics.bias_variance(renders, noisy_ref, ref_var)
    assert bv2.bias2 == pytest.approx(bias**2, rel=0.1)
    assert bv2.ref_noise == pytest.approx(0.02**2)


def test_deterministic_renders_have_zero_variance_and_all_error_is_bias():
    ref = np.zeros((4, 4, 3))
    img = np.full((4, 4, 3), 0.2)
    bv = metrics.bias_variance([img, img.copy(), img.copy()], ref)
    assert bv.variance == 0.0
    assert bv.bias2 == pytest.approx(0.04)
    one = metrics.bias_variance([img], ref, deterministic=True)
    assert one.variance == 0.0 and one.bias2 == pytest.approx(0.04)


def test_single_render_of_a_random_method_has_unknown_variance():
    # K = 1: one render cannot tell noise from bias; reported as unknown (NaN), not as 0
    bv = metrics.bias_variance([np.full((4, 4, 3), 0.2)], np.zeros((4, 4, 3)))
    assert math.isnan(bv.variance) and math.isnan(bv.bias2) and math.isnan(bv.bias)
    assert bv.mse == pytest.approx(0.04)


def test_z_test_passes_unbiased_and_fails_biased():
    rng = np.random.default_rng(3)
    ref = rng.uniform(0.1, 1, (100, 100, 3))
    var = np.full(ref.shape, 0.01**2)
    img = ref + rng.normal(0, 0.01, ref.shape)
    ok, frac, z = metrics.z_test(img, var, ref, np.zeros_like(ref))
    assert ok and frac > 0.999 and z.shape == (100, 100)
    ok, frac, _ = metrics.z_test(img + 0.05, var, ref, np.zeros_like(ref))  # a 5 sigma bias
    assert not ok and frac < 0.9
    ok, frac, _ = metrics.z_test(img, var, ref, np.zeros_like(ref), min_pass=1.0)
    assert ok == (frac == 1.0)


def test_z_threshold_normal_and_student_t():
    assert metrics.z_threshold() == pytest.approx(4.0)
    assert metrics.z_threshold(0.05) == pytest.approx(1.959964, rel=1e-6)
    # Student's t quantiles from the tables: t(0.975; 7) = 2.3646, t(0.995; 1) = 63.657
    assert metrics.z_threshold(0.05, 7) == pytest.approx(2.3646, rel=1e-4)
    assert metrics.z_threshold(0.01, 1) == pytest.approx(63.657, rel=1e-4)
    assert metrics.z_threshold(dof=7) > metrics.z_threshold(dof=31) > metrics.z_threshold() + 0.5


def test_z_test_with_estimated_variances_needs_the_dof():
    """Variances estimated from 8 batches are noisy: at a 4 sigma bar far more than 0.3 % of
    pixels of an unbiased render fail; Student's t bar for dof = 7 passes them."""
    rng = np.random.default_rng(4)
    ref = rng.uniform(0.5, 1.0, (64, 64, 3))
    batches = ref + rng.normal(0, 0.05, (8, *ref.shape))
    img, var = batches.mean(0), batches.var(0, ddof=1) / 8
    zero = np.zeros_like(ref)
    assert not metrics.z_test(img, var, ref, zero)[0]
    ok, frac, _ = metrics.z_test(img, var, ref, zero, dof=7)
    assert ok and frac > 0.999
    assert not metrics.z_test(img + 0.2, var, ref, zero, dof=7)[0]  # an 11 sigma bias still fails


def test_z_test_zero_variance_pixels_need_exact_agreement():
    ref = np.ones((10, 10, 3), np.float32)
    zero = np.zeros_like(ref)
    ok, frac, z = metrics.z_test(ref * (1 + 1e-7), zero, ref, zero)  # float round-off is fine
    assert ok and frac == 1.0 and (z == 0).all()
    img = ref.copy()
    img[0, 0, 1] = 1.001
    ok, frac, z = metrics.z_test(img, zero, ref, zero)
    assert frac == pytest.approx(0.99) and not ok and np.isinf(z[0, 0])
    img[0, 0, 1] = np.nan  # a NaN never passes
    ok, frac, z = metrics.z_test(img, zero + 1, ref, zero)
    assert frac == pytest.approx(0.99) and np.isinf(z[0, 0])


# --------------------------------------------------------------------------- arguments


def test_parse_budgets():
    b = compare.parse_budgets("1s, 250ms,2m,64spp,1.5,1e-1s")
    assert [(x.kind, x.value) for x in b] == [
        ("seconds", 1.0),
        ("seconds", 0.25),
        ("seconds", 120.0),
        ("spp", 64.0),
        ("seconds", 1.5),
        ("seconds", 0.1),
    ]
    assert [x.label for x in b][:4] == ["1s", "250ms", "2m", "64spp"]
    for bad in ["0s", "abc", "-1s", "1.5spp", "", "1s,,2s", "0spp", "1h"]:
        with pytest.raises(ClrenderError, match="--budgets"):
            compare.parse_budgets(bad)


def test_parse_methods_and_kinds():
    assert compare.parse_methods("whitted, raycast,whitted") == ["whitted", "raycast"]
    with pytest.raises(ClrenderError, match="unknown method 'bogus'"):
        compare.parse_methods("raycast,bogus")
    with pytest.raises(ClrenderError):
        compare.parse_methods(" , ")
    assert compare.method_kind("path") == "unbiased"
    assert compare.method_kind("whitted") == "biased"
    assert compare.method_kind("sppm") == "biased"  # consistent, but biased at any finite budget
    assert compare.method_kind("some_future_method") == "biased"


def test_reference_method_prefers_path_and_falls_back_with_a_note(monkeypatch):
    monkeypatch.setattr(compare, "METHODS", ("raycast", "whitted", "path"))
    assert compare.reference_method() == ("path", None)
    monkeypatch.setattr(compare, "METHODS", ("raycast", "whitted"))
    method, note = compare.reference_method()
    assert method == "whitted" and "path" in note and "\n" not in note


def test_scene_hash_ignores_source_and_sees_what_matters():
    scene = clrender.load(CORNELL)
    import tomllib

    same = clrender.load_dict(tomllib.loads(CORNELL.read_text()), source="other")
    assert compare.scene_hash(scene) == compare.scene_hash(same)
    assert compare.scene_hash(compare.resized(scene, 16, 16)) != compare.scene_hash(scene)
    moved = clrender.load(CORNELL)
    moved.lights[0].vector = moved.lights[0].vector + 1e-9
    assert compare.scene_hash(moved) != compare.scene_hash(scene)


# --------------------------------------------------------------------------- reference


def test_reference_half_buffers_and_files(tmp_path):
    scene = tiny_cornell()
    ref = compare.render_reference(scene, 9, seed=4, method="whitted")
    assert ref.image.shape == (16, 16, 3) and ref.image.dtype == np.float32
    assert (ref.var >= 0).all() and ref.var.max() > 0
    m = ref.meta
    assert m["spp"] == 9 and [h["spp"] for h in m["half_buffers"]] == [4, 5]
    assert m["half_buffers"][0]["seed"] != m["half_buffers"][1]["seed"]
    assert m["method"] == "whitted" and m["scene_hash"] == compare.scene_hash(scene)
    assert m["noise_mean_variance"] == pytest.approx(float(ref.var.mean()), rel=1e-5)
    # the image is the sample-weighted mean of the halves; rebuild it from its recorded seeds
    r = make_renderer(scene, "whitted")
    a = r.render(spp=4, seed=m["half_buffers"][0]["seed"]).astype(np.float64)
    b = r.render(spp=5, seed=m["half_buffers"][1]["seed"]).astype(np.float64)
    np.testing.assert_allclose(ref.image, (4 * a + 5 * b) / 9, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(ref.var, (a - b) ** 2 * 20 / 81, rtol=1e-5, atol=1e-9)

    written = compare.save_reference(ref, tmp_path / "ref.exr")
    assert [p.name for p in written] == ["ref.exr", "ref.var.exr", "ref.json"]
    back = compare.load_reference(tmp_path / "ref.exr")
    np.testing.assert_array_equal(back.image, ref.image)
    np.testing.assert_array_equal(back.var, ref.var)
    assert back.meta["scene_hash"] == m["scene_hash"] and back.meta["variance"] == "ref.var.exr"
    with pytest.raises(ClrenderError, match="use .exr or .pfm"):
        compare.save_reference(ref, tmp_path / "ref.png")
    with pytest.raises(ClrenderError, match="at least 4"):
        compare.render_reference(scene, 3, method="whitted")


def test_reference_without_sidecars_and_with_a_bad_variance(tmp_path):
    img = np.full((4, 4, 3), 0.5, np.float32)
    clrender.save(img, tmp_path / "plain.exr")
    ref = compare.load_reference(tmp_path / "plain.exr")
    assert ref.var is None and ref.meta == {} and ref.noise == 0.0
    clrender.save(np.zeros((2, 2, 3), np.float32), tmp_path / "plain.var.exr")
    with pytest.raises(ClrenderError, match="variance image is 2x2"):
        compare.load_reference(tmp_path / "plain.exr")
    (tmp_path / "plain.var.exr").unlink()
    (tmp_path / "plain.json").write_text("{not json")
    with pytest.raises(ClrenderError, match="plain.json: unreadable"):
        compare.load_reference(tmp_path / "plain.exr")


# --------------------------------------------------------------------------- compare


@pytest.fixture(scope="module")
def small_compare():
    scene = compare.resized(clrender.load_dict(ZSCENE), 24, 24)
    ref = compare.render_reference(scene, 256, seed=9, method="whitted")
    budgets = compare.parse_budgets("1spp,0.05s,0.4s")
    result = compare.compare_methods(scene, ["raycast", "whitted"], budgets, ref, repeats=2, seed=1)
    return scene, ref, result


def test_compare_rows(small_compare):
    scene, ref, result = small_compare
    rows = {(r.method, r.budget): r for r in result.rows}
    assert list(rows) == [(m, b) for m in ("raycast", "whitted") for b in ("1spp", "0.05s", "0.4s")]
    for (_, budget), row in rows.items():
        assert row.kind == "biased" and row.repeats == 2 and row.nonfinite == 0
        assert row.seconds > 0 and row.compile_seconds >= 0 and row.samples_per_second > 0
        assert row.rmse == pytest.approx(math.sqrt(row.mse)) and row.rel_mse > 0
        assert row.ref_noise == pytest.approx(ref.noise)
        if budget == "1spp":  # the pixel-centre render is deterministic: all of its error is bias
            assert row.spp == 1 and row.variance == 0.0
            assert row.bias2 == pytest.approx(max(0.0, row.mse - ref.noise))
        else:
            assert row.spp >= 2 and row.variance > 0
            assert row.seconds < 4 * row.budget_seconds + 0.25  # a budget is a budget (on a busy machine)
    assert rows[("whitted", "0.4s")].spp > rows[("whitted", "0.05s")].spp
    # against a Whitted reference, ray casting (no shadows) is biased and Whitted with jitter is
    # not (up to noise); Whitted's pixel-centre render is biased too (aliasing)
    assert rows[("raycast", "0.4s")].bias2 > 1e-3
    assert rows[("whitted", "0.4s")].bias2 < 1e-2 * rows[("raycast", "0.4s")].bias2
    assert rows[("whitted", "1spp")].bias2 > 10 * rows[("whitted", "0.4s")].bias2
    assert rows[("whitted", "0.4s")].mse < rows[("whitted", "1spp")].mse
    assert rows[("whitted", "0.4s")].variance < rows[("whitted", "0.05s")].variance
    assert set(result.compile_seconds) == {"raycast", "whitted"}


def test_compare_denoised_rows_and_flip(small_compare):
    """--denoise adds a "+oidn" row per budget of the same renders through OIDN, its time
    included; FLIP is the mean perceptual error of each row's first repeat."""
    pytest.importorskip("pyoidn", reason="the denoise extra is not installed")
    pytest.importorskip("flip_evaluator", reason="the denoise extra is not installed")
    scene, ref, _ = small_compare
    result = compare.compare_methods(
        scene, ["whitted"], compare.parse_budgets("4spp"), ref, repeats=2, seed=1, denoise=True
    )
    rows = {r.method: r for r in result.rows}
    assert set(rows) == {"whitted", "whitted+oidn"} and rows["whitted+oidn"].denoised
    plain, clean = rows["whitted"], rows["whitted+oidn"]
    assert clean.spp == plain.spp and clean.seconds > plain.seconds
    assert 0 < plain.flip < 1 and 0 < clean.flip < 1
    assert clean.variance < plain.variance  # what a denoiser trades: variance for bias
    assert ("whitted+oidn", "4spp") in result.images
    assert compare.flip_error(ref.image, ref.image) == pytest.approx(0.0, abs=1e-6)


def test_compare_outputs(small_compare, tmp_path):
    _, _, result = small_compare
    info = compare.write_outputs(result, tmp_path / "out")
    out = tmp_path / "out"
    for name in ["compare.json", "compare.csv", "reference.png", "whitted_0.4s.png", "diff_raycast_1spp.png"]:
        assert (out / name).is_file(), name
    text = (out / "compare.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    summary = json.loads(text)
    assert len(summary["rows"]) == 6 and summary["diff_scale"] > 0
    assert summary["rows"][0]["method"] == "raycast" and "bias2" in summary["rows"][0]
    with open(out / "compare.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6 and float(rows[-1]["rmse"]) == pytest.approx(result.rows[-1].rmse)
    from PIL import Image

    with Image.open(out / "diff_raycast_1spp.png") as im:
        assert im.size == (24, 24) and im.mode == "RGB"
    try:
        import matplotlib  # noqa: F401

        assert (out / "error_vs_time.png").is_file() and info["plot"] is None
    except ImportError:
        assert "matplotlib" in info["plot"] and not (out / "error_vs_time.png").exists()


def test_diverging_colour():
    rgb = compare.diverging_colour(np.array([[-2.0, -1.0, 0.0, 0.5, 1.0, np.nan]]), 1.0)
    assert rgb.dtype == np.uint8 and rgb.shape == (1, 6, 3)
    assert (rgb[0, 2] == 255).all()  # zero is white
    assert (rgb[0, 0] == rgb[0, 1]).all()  # saturates beyond the scale
    assert rgb[0, 4, 0] > rgb[0, 4, 2] and rgb[0, 1, 2] > rgb[0, 1, 0]  # red above, blue below
    assert tuple(rgb[0, 5]) == (255, 0, 255)


def test_compare_rejects_a_reference_of_another_size():
    scene = tiny_cornell(16)
    ref = compare.Reference(np.zeros((8, 8, 3), np.float32), None)
    with pytest.raises(ClrenderError, match="reference is 8x8 but the scene renders 16x16"):
        compare.compare_methods(scene, ["raycast"], compare.parse_budgets("1spp"), ref)


# --------------------------------------------------------------------------- Z-test on renders


@pytest.fixture(scope="module")
def z_reference():
    scene = clrender.load_dict(ZSCENE)
    return scene, compare.render_reference(scene, 2048, seed=1, method="whitted")


def test_z_test_accepts_an_unbiased_estimate_of_the_reference(z_reference):
    scene, ref = z_reference
    img, var = compare.estimate_with_variance(make_renderer(scene, "whitted"), 16, 32, seed=5)
    ok, frac, z = metrics.z_test(img, var, ref.image, ref.var, dof=31)
    assert ok, f"only {frac:.4f} of pixels pass"
    assert (var.max(-1) == 0).sum() > 10  # background-only pixels: exact agreement was required


@pytest.mark.parametrize(("method", "max_depth"), [("raycast", None), ("whitted", 0)], ids=["no-shadows", "no-mirror"])
def test_z_test_rejects_a_biased_method(z_reference, method, max_depth):
    scene, ref = z_reference
    img, var = compare.estimate_with_variance(make_renderer(scene, method, max_depth=max_depth), 16, 16, seed=6)
    ok, frac, _ = metrics.z_test(img, var, ref.image, ref.var, dof=15)
    assert not ok and frac < 0.97


@pytest.mark.skipif("path" not in clrender.scene.METHODS, reason="no path tracer in this build")
def test_z_test_path_tracer_against_whitted_without_indirect_light():
    """A diffuse floor with black occluders under a point light has no indirect light, so the
    path tracer's expectation is Whitted's pixel-averaged image: an independent reference."""
    d = {
        "camera": {"eye": [0.0, 1.5, 3.0], "look_at": [0.0, 0.3, 0.0], "fov": 45.0, "width": 32, "height": 32},
        "materials": {"floor": {"kd": 0.6}, "black": {"kd": 0.0}},
        "shapes": [
            {"type": "plane", "material": "floor"},
            {
                "type": "quad",
                "corner": [0.2, 0.8, -0.3],
                "edge_u": [0.5, 0, 0],
                "edge_v": [0, 0, 0.5],
                "material": "black",
            },
            {"type": "sphere", "center": [-0.5, 0.3, 0.2], "radius": 0.3, "material": "black"},
        ],
        "lights": [{"type": "point", "position": [0.5, 2.0, 0.5], "intensity": 6.0}],
    }
    scene = clrender.load_dict(d)
    ref = compare.render_reference(scene, 1024, seed=1, method="whitted")
    img, var = compare.estimate_with_variance(make_renderer(scene, "path"), 16, 16, seed=2)
    ok, frac, _ = metrics.z_test(img, var, ref.image, ref.var, dof=15)
    assert ok, f"only {frac:.4f} of pixels pass"


# --------------------------------------------------------------------------- command line


def cli(*args, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    return subprocess.run(
        [sys.executable, "-m", "clrender.cli", *map(str, args)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def one_error_line(proc: subprocess.CompletedProcess[str]) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    return lines[0]


SIZE = ["--width", "16", "--height", "16"]


def test_cli_reference_then_compare(tmp_path):
    proc = cli("reference", CORNELL, "-o", "ref.exr", "--spp", "16", "--method", "whitted", *SIZE, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "noise estimate (half-buffers)" in proc.stdout
    assert "wrote ref.exr, ref.var.exr, ref.json" in proc.stdout
    meta = json.loads((tmp_path / "ref.json").read_text())
    assert meta["spp"] == 16 and meta["width"] == 16 and meta["method"] == "whitted"

    proc = cli(
        "compare", CORNELL, "--reference", "ref.exr", "--methods", "raycast,whitted",
        "--budgets", "1spp,0.05s", "--repeats", "2", "--out", "cmp", cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    out = proc.stdout
    assert "reference: ref.exr (whitted, 16 spp)" in out  # the size came from the reference
    header = next(line for line in out.splitlines() if line.startswith("method"))
    for col in ["budget", "spp", "photons", "seconds", "RMSE", "relMSE", "bias^2", "variance", "Msamples/s"]:
        assert col in header
    assert sum(line.startswith(("raycast ", "whitted ")) for line in out.splitlines()) == 4
    assert "compile (excluded above): raycast" in out
    assert (tmp_path / "cmp" / "compare.json").is_file() and (tmp_path / "cmp" / "diff_whitted_0.05s.png").is_file()

    # a reference of another scene warns (scene hash); one of another size fails before rendering
    other = REPO / "scenes" / "two_mirrors.toml"
    proc = cli("compare", other, "--reference", "ref.exr", "--methods", "raycast", "--budgets", "1spp",
               "--out", "cmp2", cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "warning: ref.exr: made from a different scene or size" in proc.stderr
    proc = cli("compare", CORNELL, "--reference", "ref.exr", "--methods", "raycast", "--budgets", "1spp",
               "--width", "8", cwd=tmp_path)  # fmt: skip
    line = one_error_line(proc)
    assert line == "error: reference is 16x16 but the scene renders 8x8 (match it with --width/--height)"
    assert proc.stdout == ""


def test_cli_compare_renders_its_own_reference(tmp_path):
    proc = cli(
        "compare", CORNELL, "--reference-spp", "8", "--reference-method", "whitted", "--methods", "raycast",
        "--budgets", "1spp", "--repeats", "1", "--out", "o", *SIZE, cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "reference: whitted, 8 spp" in proc.stdout
    for name in ["reference.exr", "reference.var.exr", "reference.json", "compare.csv"]:
        assert (tmp_path / "o" / name).is_file(), name


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--methods", "raycast"], "give exactly one of --reference REF.exr or --reference-spp N"),
        (["--reference-spp", "8", "--methods", "raycast,bogus"], "--methods: unknown method 'bogus'"),
        (["--reference-spp", "8", "--budgets", "fast"], "--budgets: 'fast' is not a budget"),
        (["--reference-spp", "2"], "--reference-spp: needs at least 4"),
        (["--reference", "missing.exr"], "missing.exr: no such file"),
        (["--reference-method", "whitted"], "--reference-method needs --reference-spp"),
    ],
)
def test_cli_compare_errors_are_one_line(tmp_path, args, words):
    line = one_error_line(cli("compare", CORNELL, *args, cwd=tmp_path))
    assert words in line, line


def test_cli_reference_errors_are_one_line(tmp_path):
    assert "use .exr or .pfm" in one_error_line(cli("reference", CORNELL, "-o", "ref.png", cwd=tmp_path))
    assert "at least 4" in one_error_line(cli("reference", CORNELL, "--spp", "2", cwd=tmp_path))
    assert "no such scene file" in one_error_line(cli("reference", "nope.toml", cwd=tmp_path))
