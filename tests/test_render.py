"""Whole renders checked against independent expectations (closed forms, method differences)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

import clrender
from clrender.camera import camera_record
from clrender.errors import ClrenderError, KernelBuildError
from clrender.methods import make_renderer
from clrender.program import build

W, H = 48, 36


def plane_scene(**extra_shapes) -> dict:
    return {
        "camera": {"eye": [0.0, 3.0, 3.0], "look_at": [0.0, 0.0, 0.0], "fov": 50.0, "width": W, "height": H},
        "materials": {"floor": {"kd": 0.5}},
        "shapes": [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "floor"}],
        "lights": [{"type": "point", "position": [0.3, 2.0, -0.2], "intensity": 7.0}],
        "render": {"background": [0.0, 0.0, 0.0]},
    }


def plane_points(scene: clrender.Scene) -> np.ndarray:
    """Where each pixel-centre ray meets the plane y = 0 (float64, independent of the kernels)."""
    rec = camera_record(scene.camera)
    eye = rec["eye"][0, :3].astype(np.float64)
    xs, ys = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    d = rec["corner"][0, :3] + xs[..., None] * rec["du"][0, :3] + ys[..., None] * rec["dv"][0, :3]
    t = -eye[1] / d[..., 1]
    return eye + t[..., None] * d


def lambert_radiance(points: np.ndarray, light: np.ndarray, intensity: float, kd: float) -> np.ndarray:
    to = light - points
    r2 = (to**2).sum(-1)
    cos = to[..., 1] / np.sqrt(r2)
    return kd / np.pi * intensity * np.clip(cos, 0, None) / r2


@pytest.mark.parametrize("method", ["raycast", "whitted"])
def test_diffuse_plane_matches_closed_form_irradiance(method):
    scene = clrender.load_dict(plane_scene())
    img = clrender.render(scene, method=method, spp=1)
    expected = lambert_radiance(plane_points(scene), np.array([0.3, 2.0, -0.2]), 7.0, 0.5)
    for c in range(3):
        np.testing.assert_allclose(img[..., c], expected, rtol=2e-4, atol=1e-7)


def shadow_scene(kt=0.0) -> dict:
    d = plane_scene()
    d["materials"]["blocker"] = {"kd": 0.3, "kt": kt, "ior": 1.0} if kt else {"kd": 0.3}
    d["lights"] = [{"type": "point", "position": [0.0, 2.0, 0.0], "intensity": 7.0}]
    d["shapes"].append(
        {
            "type": "quad",
            "corner": [-0.3, 1.0, -0.3],
            "edge_u": [0.6, 0, 0],
            "edge_v": [0, 0, 0.6],
            "material": "blocker",
        }
    )
    return d


def shadow_mask(scene: clrender.Scene, half: float = 0.28) -> np.ndarray:
    """Plane pixels whose segment to the light crosses the blocker quad (y = 1, |x|,|z| < 0.3)."""
    p = plane_points(scene)
    light = np.array([0.0, 2.0, 0.0])
    s = (1.0 - p[..., 1]) / (light[1] - p[..., 1])
    q = p + s[..., None] * (light - p)
    return (np.abs(q[..., 0]) < half) & (np.abs(q[..., 2]) < half)


def blocker_pixels(scene: clrender.Scene) -> np.ndarray:
    """Pixels whose camera ray hits the blocker quad before the plane."""
    rec = camera_record(scene.camera)
    eye = rec["eye"][0, :3].astype(np.float64)
    xs, ys = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    d = rec["corner"][0, :3] + xs[..., None] * rec["du"][0, :3] + ys[..., None] * rec["dv"][0, :3]
    t = (1.0 - eye[1]) / d[..., 1]
    q = eye + t[..., None] * d
    return (np.abs(q[..., 0]) < 0.32) & (np.abs(q[..., 2]) < 0.32)


def test_shadows_in_whitted_not_in_raycast():
    scene = clrender.load_dict(shadow_scene())
    mask = shadow_mask(scene) & ~blocker_pixels(scene)
    assert mask.sum() > 20
    lit = lambert_radiance(plane_points(scene), np.array([0.0, 2.0, 0.0]), 7.0, 0.5)
    ray = clrender.render(scene, method="raycast")
    whit = clrender.render(scene, method="whitted")
    np.testing.assert_allclose(ray[mask][:, 0], lit[mask], rtol=2e-4)
    assert np.all(whit[mask] == 0.0)
    free = ~shadow_mask(scene, 0.32) & ~blocker_pixels(scene)
    np.testing.assert_allclose(whit[free][:, 0], lit[free], rtol=2e-4, atol=1e-7)


def test_coloured_shadow_is_attenuated_by_transmission_colour():
    kt = [0.8, 0.3, 0.1]
    scene = clrender.load_dict(shadow_scene(kt))
    mask = shadow_mask(scene) & ~blocker_pixels(scene)
    lit = lambert_radiance(plane_points(scene), np.array([0.0, 2.0, 0.0]), 7.0, 0.5)
    img = clrender.render(scene, method="whitted")
    for c in range(3):
        np.testing.assert_allclose(img[mask][:, c], kt[c] * lit[mask], rtol=3e-4)


def test_enhanced_illumination_equation_mirror_over_background():
    # A half mirror facing the camera, nothing else: I = (1 - kr) I_local + kr I_background.
    d = {
        "camera": {"eye": [0, 0, 2], "look_at": [0, 0, 0], "fov": 30.0, "width": 8, "height": 8},
        "materials": {"m": {"kd": 0.4, "kr": 0.25, "emission": 0.2}},
        "shapes": [{"type": "quad", "corner": [-2, -2, 0], "edge_u": [4, 0, 0], "edge_v": [0, 4, 0], "material": "m"}],
        "render": {"background": [0.8, 0.4, 0.2], "ambient": [0.1, 0.1, 0.1]},
    }
    scene = clrender.load_dict(d)
    img = clrender.render(scene, method="whitted", max_depth=1)
    local = 0.2 + 0.1 * 0.4
    expected = 0.75 * local + 0.25 * np.array([0.8, 0.4, 0.2])
    np.testing.assert_allclose(img.reshape(-1, 3), np.broadcast_to(expected, (64, 3)), rtol=1e-5)
    img0 = clrender.render(scene, method="whitted", max_depth=0)
    np.testing.assert_allclose(img0.reshape(-1, 3), np.full((64, 3), 0.75 * local), rtol=1e-5)


def test_ray_depth_changes_two_mirrors():
    scene = clrender.load("scenes/two_mirrors.toml")
    scene.camera.width, scene.camera.height = 96, 72
    means = []
    prev = None
    for depth in (0, 2, 4, 8):
        img = clrender.render(scene, method="whitted", spp=1, max_depth=depth)
        assert np.isfinite(img).all()
        if prev is not None:
            assert np.abs(img - prev).mean() > 1e-3, f"depth {depth} looks like the previous depth"
        means.append(img.mean())
        prev = img
    assert means == sorted(means)  # each reflection adds light, never removes it


def test_same_seed_same_image_and_seed_changes_jitter():
    scene = clrender.load("scenes/cornell_whitted.toml")
    scene.camera.width, scene.camera.height = 40, 40
    a = clrender.render(scene, spp=4, seed=7)
    b = clrender.render(scene, spp=4, seed=7)
    c = clrender.render(scene, spp=4, seed=8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_refraction_through_glass_sphere_and_tir_stay_finite():
    scene = clrender.load("scenes/cornell_whitted.toml")
    scene.camera.width, scene.camera.height = 64, 64
    r = make_renderer(scene, "whitted")
    img = r.render(spp=1)
    assert np.isfinite(img).all() and (img >= 0).all()
    assert r.stats.nonfinite == 0
    assert r.stats.stack_overflows == 0
    assert r.stats.rays > 64 * 64 * 2  # shadow and secondary rays were traced


def test_stack_overflow_drops_lowest_weight_deterministically(monkeypatch):
    from clrender.methods import whitted

    monkeypatch.setattr(whitted, "STACK_SIZE", 1)
    scene = clrender.load("scenes/cornell_whitted.toml")
    scene.camera.width, scene.camera.height = 32, 32
    r1 = make_renderer(scene, "whitted")
    a = r1.render(spp=1)
    b = make_renderer(scene, "whitted").render(spp=1)
    assert r1.stats.stack_overflows > 0
    assert np.array_equal(a, b)
    assert np.isfinite(a).all()


def test_kernel_is_specialised_and_cached():
    base = clrender.load_dict(plane_scene())
    r1 = make_renderer(base, "whitted")
    assert "-DHAS_PLANES" in r1.program.options
    assert "-DHAS_SPHERES" not in r1.program.options
    assert "-DHAS_REFRACTION" not in r1.program.options
    r2 = make_renderer(base, "whitted")
    assert r2.program is r1.program  # in-process cache: same built program, kernel fetched once
    d = copy.deepcopy(plane_scene())
    d["shapes"].append({"type": "sphere", "center": [0, 1, 0], "radius": 0.2})
    r3 = make_renderer(clrender.load_dict(d), "whitted")
    assert "-DHAS_SPHERES" in r3.program.options


def test_build_error_names_file_and_line():
    device = clrender.get_device()
    with pytest.raises(KernelBuildError) as info:
        build(device, ["intersect.cl"], {}, extra_source="\n\nvoid broken( { }\n")
    assert "<extra>:3" in str(info.value)


def test_the_registry_is_the_one_dispatcher():
    from clrender import methods
    from clrender.scene import METHODS

    assert methods.names() == METHODS
    for name in METHODS:
        cls = methods.get(name)
        assert cls.name == name and issubclass(cls, clrender.Renderer)
        assert cls.entry.endswith(".cl") and cls.kernel_name
    scene = clrender.load_dict(plane_scene())
    with pytest.raises(ClrenderError, match="unknown method 'phong'"):
        make_renderer(scene, "phong")
    with pytest.raises(ClrenderError, match="raycast: the method has no option 'affine'"):
        make_renderer(scene, "raycast", affine=True)
    with pytest.raises(ClrenderError, match=r"make one with clrender.make_renderer\(scene, method\)"):
        clrender.Renderer(scene)
