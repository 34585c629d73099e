"""Distributed ray tracing: depth of field, motion blur, soft shadows, glossy reflection."""

from __future__ import annotations

import numpy as np

import clrender
from clrender.camera import camera_record

RES = 64


def point_emitter_scene(depth: float, focus: float, aperture: float) -> dict:
    return {
        "camera": {
            "eye": [0.0, 0.0, 0.0],
            "look_at": [0.0, 0.0, -1.0],
            "fov": 20.0,
            "width": RES,
            "height": RES,
            "aperture": aperture,
            "focus_distance": focus,
        },
        "materials": {"glow": {"kd": 0.0, "emission": 1.0}},
        "shapes": [{"type": "sphere", "center": [0.0, 0.0, -depth], "radius": 0.004 * depth, "material": "glow"}],
        "render": {"method": "distributed", "max_depth": 0},
    }


def blur_radius_pixels(img: np.ndarray) -> float:
    """Radius of a uniform disk with the same second moment as the image's intensity."""
    w = img[..., 0]
    ys, xs = np.mgrid[: w.shape[0], : w.shape[1]] + 0.5
    total = w.sum()
    cx, cy = (w * xs).sum() / total, (w * ys).sum() / total
    second = (w * ((xs - cx) ** 2 + (ys - cy) ** 2)).sum() / total
    return float(np.sqrt(2.0 * second))  # a disk of radius R has <r^2> = R^2 / 2


def test_depth_of_field_blur_matches_thin_lens_circle_of_confusion():
    focus, depth, aperture = 4.0, 8.0, 0.25
    scene = clrender.load_dict(point_emitter_scene(depth, focus, aperture))
    img = clrender.render(scene, spp=512, seed=1)
    pixel = np.linalg.norm(camera_record(scene.camera)["du"][0, :3])  # image plane at distance 1
    predicted = aperture * abs(focus - depth) / (depth * focus) / pixel
    assert predicted > 4  # a blur several pixels wide, so the measurement means something
    measured = blur_radius_pixels(img)
    assert abs(measured - predicted) < 0.1 * predicted, (measured, predicted)


def test_in_focus_plane_stays_sharp():
    focus = 4.0
    sharp = clrender.render(clrender.load_dict(point_emitter_scene(focus, focus, 0.05)), spp=256, seed=2)
    assert blur_radius_pixels(sharp) < 1.0  # the emitter's own image is under a pixel wide


def moving_sphere_scene(motion: bool, center_x: float = 0.0) -> dict:
    sphere = {"type": "sphere", "center": [center_x, 0.0, 0.0], "radius": 0.3, "material": "m"}
    if motion:
        sphere["motion"] = {"translate": [1.0, 0.0, 0.0]}
    return {
        "camera": {"eye": [0.5, 0.0, 4.0], "look_at": [0.5, 0.0, 0.0], "fov": 30.0, "width": 48, "height": 32},
        "materials": {"m": {"kd": 0.8}},
        "shapes": [sphere],
        "lights": [{"type": "directional", "direction": [0.0, 0.0, -1.0], "irradiance": 3.0}],
        "render": {"method": "distributed", "max_depth": 0, "background": [0.1, 0.1, 0.1]},
    }


def test_motion_blur_equals_time_average_of_static_renders():
    blurred = clrender.render(clrender.load_dict(moving_sphere_scene(True)), spp=256, seed=3)
    times = (np.arange(32) + 0.5) / 32
    average = np.mean(
        [clrender.render(clrender.load_dict(moving_sphere_scene(False, t)), spp=8, seed=4) for t in times], axis=0
    )
    static = clrender.render(clrender.load_dict(moving_sphere_scene(False, 0.0)), spp=8, seed=4)
    err = np.sqrt(np.mean((blurred - average) ** 2))
    assert err < 0.02 * average.max(), err
    assert np.sqrt(np.mean((blurred - static) ** 2)) > 10 * err  # and it really is blurred


def test_rotating_box_bounds_hold_the_swept_geometry():
    # A box spinning a half turn: the BVH holds its swept volume, so no sample misses it.
    d = moving_sphere_scene(False)
    d["shapes"] = [
        {
            "type": "box",
            "min": [-0.1, -0.4, -0.1],
            "max": [0.1, 0.4, 0.1],
            "material": "m",
            "motion": {"rotate": {"axis": [0, 0, 1], "angle": 180.0}},
        }
    ]
    d["camera"].update({"eye": [0.0, 0.0, 4.0], "look_at": [0.0, 0.0, 0.0]})
    img = clrender.render(clrender.load_dict(d), spp=64, seed=5)
    assert np.isfinite(img).all()
    centre = img[15:17, 23:25, 0]
    assert (centre > 0.7).all()  # the box's centre is covered at every time (kd / pi * E = 0.76)
    # Spinning a bar a half turn sweeps a disk: pixels off the bar's rest position are lit part time.
    rest = clrender.render(clrender.load_dict({**d, "shapes": [{**d["shapes"][0], "motion": {}}]}), spp=64, seed=5)
    assert (img[..., 0] > 0.15).sum() > 1.5 * (rest[..., 0] > 0.15).sum()


def soft_shadow_scene(method: str) -> dict:
    return {
        "camera": {"eye": [0.0, 4.0, 0.01], "look_at": [0.0, 0.0, 0.0], "fov": 40.0, "width": 48, "height": 48},
        "materials": {"floor": {"kd": 0.7}, "lamp": {"kd": 0.0, "emission": 20.0, "two_sided": False}},
        "shapes": [
            {"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "floor"},
            {"type": "box", "min": [-0.3, 0.5, -0.3], "max": [0.3, 0.6, 0.3], "material": "floor"},
            {
                "type": "quad",
                "corner": [-0.5, 2.0, 0.5],
                "edge_u": [1.0, 0, 0],
                "edge_v": [0, 0, -1.0],
                "material": "lamp",
            },
        ],
        "render": {"method": method, "max_depth": 0},
    }


def test_area_light_gives_penumbra_in_distributed_and_hard_shadow_in_whitted():
    def penumbra_fraction(img):
        floor = img[..., 0]
        lit = np.percentile(floor, 95)
        return float(((floor > 0.1 * lit) & (floor < 0.8 * lit)).mean())

    soft = clrender.render(clrender.load_dict(soft_shadow_scene("distributed")), spp=128, seed=6)
    hard = clrender.render(clrender.load_dict(soft_shadow_scene("whitted")), spp=1)
    assert penumbra_fraction(soft) > 3 * penumbra_fraction(hard) + 0.02


def test_glossy_reflection_blurs_with_roughness_and_sharp_at_zero():
    def scene(roughness):
        return {
            "camera": {"eye": [0.0, 1.0, 3.0], "look_at": [0.0, 0.3, 0.0], "fov": 40.0, "width": 48, "height": 48},
            "materials": {
                "mirror": {"kd": 0.0, "kr": 0.9, "roughness": roughness},
                "red": {"kd": [0.8, 0.1, 0.1], "emission": [1.0, 0.1, 0.1]},
            },
            "shapes": [
                {"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "mirror"},
                {"type": "box", "min": [-0.3, 0.2, -0.5], "max": [0.3, 0.8, -0.4], "material": "red"},
            ],
            "render": {"method": "distributed", "max_depth": 2},
        }

    sharp_d = clrender.render(clrender.load_dict(scene(0.0)), spp=32, seed=7)
    sharp_w = clrender.render(
        clrender.load_dict({**scene(0.0), "render": {"method": "whitted", "max_depth": 2}}), spp=32, seed=7
    )
    glossy = clrender.render(clrender.load_dict(scene(0.2)), spp=256, seed=7)
    np.testing.assert_allclose(sharp_d, sharp_w, atol=0.05)  # zero roughness is Whitted's mirror
    # The mirror image of the box (lower half of the frame) spreads out and dims with roughness.
    sharp_r, glossy_r = sharp_d[24:, :, 0], glossy[24:, :, 0]
    assert glossy_r.max() < 0.8 * sharp_r.max()
    assert (glossy_r > 0.02).sum() > 1.3 * (sharp_r > 0.02).sum()
