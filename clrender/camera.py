"""Pinhole, thin-lens and orthographic cameras: the image-plane vectors the camera kernel needs."""

from __future__ import annotations

import math

import numpy as np

from .scene import Camera

CAMERA_DTYPE = np.dtype([(name, "4f4") for name in ("eye", "corner", "du", "dv", "eye1", "corner1", "du1", "dv1")])


def _frame(cam: Camera, eye: np.ndarray, look_at: np.ndarray) -> tuple[np.ndarray, ...]:
    """eye, corner, du, dv of ``kernels/camera.cl`` for one pose: image plane at distance 1."""
    forward = look_at - eye
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, cam.up)
    right /= np.linalg.norm(right)
    down = -np.cross(right, forward)
    if cam.ortho_size is not None:  # the image plane through the eye, in world units
        half_w, half_h = 0.5 * cam.ortho_size[0], 0.5 * cam.ortho_size[1]
        forward = np.zeros(3)
    else:  # the image plane at distance 1 along the view
        half_h = math.tan(math.radians(cam.fov) / 2)
        half_w = half_h * cam.frame_width / cam.frame_height
    du = right * (2 * half_w / cam.frame_width)
    dv = down * (2 * half_h / cam.frame_height)
    corner = forward - right * half_w - down * half_h
    if cam.window is not None:  # a crop: the image starts at its window's corner
        corner = corner + cam.window[0] * du + cam.window[1] * dv
    return eye, corner, du, dv


def camera_record(cam: Camera) -> np.ndarray:
    """The ``Camera`` struct of ``kernels/camera.cl``, lens in the w components."""
    start = _frame(cam, cam.eye, cam.look_at)
    end_eye = cam.eye if cam.end_eye is None else cam.end_eye
    end_look = cam.look_at if cam.end_look_at is None else cam.end_look_at
    end = _frame(cam, end_eye, end_look)
    rec = np.zeros(1, CAMERA_DTYPE)
    for name, value in zip(CAMERA_DTYPE.names, (*start, *end), strict=True):
        rec[name][0, :3] = value
    rec["eye"][0, 3] = cam.aperture
    rec["corner"][0, 3] = cam.focus_distance
    return rec


def is_moving(cam: Camera) -> bool:
    return cam.end_eye is not None or cam.end_look_at is not None


def camera_defines(cam: Camera) -> dict[str, bool]:
    """Compile-time facts kernels/film.cl and camera.cl use to skip unused work."""
    return {
        "PINHOLE_CAMERA": cam.aperture <= 0.0,
        "STATIC_CAMERA": not is_moving(cam),
        "ORTHOGRAPHIC_CAMERA": cam.ortho_size is not None,
    }
