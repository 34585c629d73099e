"""Pinhole camera: the image-plane vectors the camera kernel needs."""

from __future__ import annotations

import math

import numpy as np

from .scene import Camera

CAMERA_DTYPE = np.dtype([("eye", "4f4"), ("corner", "4f4"), ("du", "4f4"), ("dv", "4f4")])


def camera_record(cam: Camera) -> np.ndarray:
    """The ``Camera`` struct of ``kernels/camera.cl``: image plane at distance 1 from the eye."""
    forward = cam.look_at - cam.eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, cam.up)
    right /= np.linalg.norm(right)
    down = -np.cross(right, forward)
    half_h = math.tan(math.radians(cam.fov) / 2)
    half_w = half_h * cam.width / cam.height
    du = right * (2 * half_w / cam.width)
    dv = down * (2 * half_h / cam.height)
    corner = forward - right * half_w - down * half_h
    rec = np.zeros(1, CAMERA_DTYPE)
    rec["eye"][0, :3] = cam.eye
    rec["corner"][0, :3] = corner
    rec["du"][0, :3] = du
    rec["dv"][0, :3] = dv
    return rec
