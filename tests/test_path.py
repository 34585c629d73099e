"""The path tracer against closed-form answers and against itself."""

from __future__ import annotations

import numpy as np
import pytest

import clrender
from clrender.methods import make_renderer


def inside_sphere_scene(material: dict, lights: list, *, res: int = 16, max_depth: int = 64) -> dict:
    return {
        "camera": {"eye": [0.0, 0.0, 0.0], "look_at": [0.0, 0.0, -1.0], "fov": 60.0, "width": res, "height": res},
        "materials": {"m": material},
        "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "material": "m"}],
        "lights": lights,
        "render": {"method": "path", "max_depth": max_depth, "rr_depth": 5},
    }


def test_white_furnace_emission_and_albedo():
    # Closed interior, albedo rho, uniform emission Le: L = Le / (1 - rho).
    rho, le = 0.6, 0.25
    scene = clrender.load_dict(inside_sphere_scene({"kd": rho, "emission": le}, []))
    img = clrender.render(scene, spp=256, seed=1)
    expected = le / (1 - rho)
    assert np.isfinite(img).all()
    # 16x16x256 paths: the mean's relative standard error is well under 1 %.
    assert abs(img.mean() - expected) < 0.01 * expected
    assert abs(np.median(img) - expected) < 0.05 * expected


def test_pbrt_analytic_point_light_in_sphere_gives_radiance_one():
    # pbrt-v4's test: unit sphere, kd = 0.5, point light of intensity pi at the centre -> L = 1.
    scene = clrender.load_dict(
        inside_sphere_scene({"kd": 0.5}, [{"type": "point", "position": [0, 0, 0], "intensity": np.pi}])
    )
    img = clrender.render(scene, spp=256, seed=2)
    assert abs(img.mean() - 1.0) < 0.01


def test_max_depth_two_is_direct_light_only():
    # max_depth counts segments: 2 = camera ray + one light connection (direct light only).
    scene = clrender.load_dict(
        inside_sphere_scene({"kd": 0.5}, [{"type": "point", "position": [0, 0, 0], "intensity": np.pi}], max_depth=2)
    )
    img = clrender.render(scene, spp=4, seed=0)
    np.testing.assert_allclose(img, 0.5, rtol=1e-5)
    one = clrender.load_dict(inside_sphere_scene({"kd": 0.5, "emission": 0.3}, [], max_depth=1))
    np.testing.assert_allclose(clrender.render(one, spp=2), 0.3, rtol=1e-6)


def small_cornell(res: int = 32) -> clrender.Scene:
    scene = clrender.load("scenes/cornell.toml")
    scene.camera.width = scene.camera.height = res
    return scene


def test_deterministic_and_seed_dependent():
    scene = small_cornell(24)
    a = clrender.render(scene, spp=8, seed=3)
    b = clrender.render(scene, spp=8, seed=3)
    c = clrender.render(scene, spp=8, seed=4)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_rmse_falls_like_inverse_sqrt_spp():
    scene = small_cornell(24)
    r = make_renderer(scene, "path")
    reference = r.render(spp=4096, seed=100)
    errors = {}
    for spp in (16, 256):
        trials = [np.sqrt(np.mean((r.render(spp=spp, seed=s) - reference) ** 2)) for s in range(3)]
        errors[spp] = float(np.mean(trials))
    ratio = errors[16] / errors[256]  # ideal 4 (reference noise makes it a little smaller)
    assert 3.0 < ratio < 4.6, errors


def test_colour_bleeding_reaches_the_white_walls():
    # Slide 26: diffuse interreflection tints the white floor near the red and green walls.
    scene = small_cornell(32)
    img = clrender.render(scene, spp=128, seed=5)
    floor = img[28:31, :, :]
    left, right = floor[:, 3:8].mean(axis=(0, 1)), floor[:, -8:-3].mean(axis=(0, 1))
    assert left[0] / left[1] > right[0] / right[1]  # more red near the red (left) wall
    assert right[1] / right[0] > left[1] / left[0]  # more green near the green (right) wall


@pytest.mark.parametrize(
    "material", [{"type": "dielectric", "int_ior": 1.5}, {"type": "roughdielectric", "alpha": 0.3}]
)
def test_glass_in_furnace_never_gains_energy(material):
    # A dielectric sphere inside a uniformly emitting enclosure neither gains nor loses energy:
    # every pixel sees radiance Le whatever the glass does.
    d = inside_sphere_scene({"kd": 0.0, "emission": 1.0}, [], max_depth=64)
    d["camera"]["eye"] = [0.0, 0.0, 0.8]
    d["camera"]["look_at"] = [0.0, 0.0, 0.0]
    d["materials"]["glass"] = material
    d["shapes"].append({"type": "sphere", "center": [0, 0, 0], "radius": 0.4, "material": "glass"})
    scene = clrender.load_dict(d)
    img = clrender.render(scene, spp=64, seed=6)
    if material["type"] == "dielectric":
        assert abs(img.mean() - 1.0) < 2e-3, img.mean()
    else:
        # Single-scattering microfacet models drop the light that bounces between facets, and a
        # path through the sphere meets several interfaces: energy may only be lost, never gained.
        seen = img[..., 0] != 1.0
        assert seen.mean() > 0.2
        assert 0.7 < img[seen].mean() < 1.0, img[seen].mean()
