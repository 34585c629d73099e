"""Shared fixtures for the kernel-level tests (tests/test_kernel_*.py)."""

from __future__ import annotations

import numpy as np
import pytest

from clrender.device import get_device


@pytest.fixture(scope="session")
def device():
    """The OpenCL device every kernel test runs on (PoCL's CPU device on CI)."""
    return get_device()


def _icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere as (vertices (V,3), faces (F,3)), outward winding, every edge shared by
    exactly two faces (20 * 4**subdivisions faces)."""
    g = (1 + 5**0.5) / 2
    # fmt: off
    v = [[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g], [0, -1, -g],
         [0, 1, -g], [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]]
    faces = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
             [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
             [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    # fmt: on
    verts = [np.array(p, float) / np.linalg.norm(p) for p in v]
    for _ in range(subdivisions):
        midpoints: dict[tuple[int, int], int] = {}

        def mid(a: int, b: int, midpoints: dict = midpoints) -> int:
            key = (min(a, b), max(a, b))
            if key not in midpoints:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                midpoints[key] = len(verts) - 1
            return midpoints[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        faces = new
    return np.array(verts), np.array(faces)


@pytest.fixture(scope="session")
def icosphere():
    """icosphere(subdivisions) -> (vertices, faces) of the unit icosphere."""
    return _icosphere
