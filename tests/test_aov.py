"""AOVs (kernels/aov.cl, clrender/aov.py): first-hit albedo, normal and depth against what the
scene says they are, the variance image against repeated renders, and OIDN denoising."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import clrender
from clrender.aov import denoise, first_hit_aovs, parse_aovs, variance_image
from clrender.errors import ClrenderError

REPO = Path(__file__).resolve().parents[1]

WALL = {
    "camera": {"eye": [0, 0, 4], "look_at": [0, 0, 0], "fov": 30, "width": 12, "height": 10},
    "materials": {"wall": {"kd": [0.2, 0.4, 0.6], "ks": 0.1}, "mirror": {"kd": 0.0, "kr": 0.8}},
    "shapes": [
        {"type": "plane", "point": [0, 0, -1], "normal": [0, 0, 1], "material": "wall"},
        {"type": "sphere", "center": [0.4, 0, 0], "radius": 0.3, "material": "mirror"},
    ],
    "lights": [{"type": "point", "position": [0, 2, 3], "intensity": 10}],
}


def test_first_hit_aovs_are_the_scene_s_values(device):
    scene = clrender.load_dict(WALL)
    renderer = clrender.make_renderer(scene, "whitted", device=device)
    a = first_hit_aovs(renderer, seed=1, spp=1)  # pixel centres: no edge mixes two surfaces
    h, w = 10, 12
    assert a["albedo"].shape == (h, w, 3) and a["normal"].shape == (h, w, 3) and a["depth"].shape == (h, w)
    wall = a["depth"] > 4.5  # the plane z = -1, 5 away along the axis
    assert wall.sum() > 80 and (~wall).sum() > 2
    np.testing.assert_allclose(
        a["albedo"][wall], np.broadcast_to([0.3, 0.5, 0.7], (wall.sum(), 3)), rtol=1e-6
    )  # kd + ks
    np.testing.assert_allclose(a["normal"][wall], np.broadcast_to([0.0, 0.0, 1.0], (wall.sum(), 3)), atol=1e-6)
    # depth along each camera ray: 5 / cos(angle off the axis), from the camera model
    ys, xs = np.nonzero(wall)
    tan = np.tan(np.radians(30) / 2)
    dx = (2 * (xs + 0.5) / w - 1) * tan * w / h
    dy = (1 - 2 * (ys + 0.5) / h) * tan
    np.testing.assert_allclose(a["depth"][wall], 5 * np.sqrt(1 + dx**2 + dy**2), rtol=1e-4)
    ball = ~wall
    np.testing.assert_allclose(a["albedo"][ball], 0.8, rtol=1e-6)  # a mirror's albedo is kr
    assert np.all(a["normal"][ball, 2] > 0)  # facing the camera


def test_variance_image_matches_repeated_renders(device):
    """The two-half estimate is unbiased for independent samples: its mean over pixels matches
    the variance of 16 independent renders (soft shadows: bounded noise, no fireflies)."""
    scene = clrender.load(REPO / "scenes/distributed.toml")
    settings = dataclasses.replace(scene.settings, sampler="independent")
    scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=16, height=16), settings=settings)
    renderer = clrender.make_renderer(scene, "distributed", device=device)
    means, estimates = [], []
    for seed in range(16):
        means.append(renderer.render(spp=16, seed=seed))
        estimates.append(variance_image(renderer, 16))
    empirical = np.var(np.stack(means), axis=0, ddof=1).mean()
    estimated = np.mean(estimates)
    assert 0.75 < estimated / empirical < 1.33, (estimated, empirical)


def test_aov_names_are_checked():
    assert parse_aovs("depth, albedo,depth") == ["depth", "albedo"]
    with pytest.raises(ClrenderError, match="unknown AOV 'beauty'"):
        parse_aovs("albedo,beauty")


def test_cli_writes_aovs_as_layers_of_one_exr(tmp_path: Path):
    import OpenEXR

    cmd = [sys.executable, "-m", "clrender.cli", "render", str(REPO / "scenes/cornell.toml"), "-o", "a.exr"]
    cmd += ["--width", "16", "--height", "16", "--spp", "4", "--aov", "albedo,normal,depth,variance"]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    with OpenEXR.File(str(tmp_path / "a.exr"), separate_channels=True) as f:
        names = set(f.channels())
    for layer in ("albedo", "normal", "variance"):
        assert {f"{layer}.R", f"{layer}.G", f"{layer}.B"} <= names
    assert {"R", "G", "B", "depth.Z"} <= names
    proc = subprocess.run(
        [*cmd[:7], "--method", "photon", "--aov", "depth"], cwd=tmp_path, capture_output=True, text=True
    )
    assert proc.returncode == 2 and "--aov: applies to the raycast" in proc.stderr


def test_denoising_brings_a_noisy_render_closer_to_the_converged_one(device):
    """Measured on the displayed image (sRGB, clamped): the emitter's edges, 17 times brighter
    than anything else, would otherwise decide a linear RMSE alone."""
    pytest.importorskip("pyoidn", reason="the denoise extra is not installed")
    from clrender.imageio import linear_to_srgb

    scene = clrender.load(REPO / "scenes/cornell.toml")
    scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=64, height=64))
    renderer = clrender.make_renderer(scene, "path", device=device)
    shown = lambda x: linear_to_srgb(np.clip(x, 0, 1))  # noqa: E731
    reference = shown(renderer.render(spp=1024, seed=9))
    noisy = renderer.render(spp=8, seed=1)
    aovs = first_hit_aovs(renderer, seed=1)
    clean = denoise(noisy, aovs["albedo"], aovs["normal"])
    rmse = lambda x: float(np.sqrt(np.mean((shown(x) - reference) ** 2)))  # noqa: E731
    assert np.isfinite(clean).all() and rmse(clean) < 0.5 * rmse(noisy), (rmse(clean), rmse(noisy))
