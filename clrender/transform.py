"""Affine transforms of scene shapes: translate, rotate, scale or a full 4x4 matrix."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import SceneError
from .validate import Fields, check_number, check_vector, show, suggest

STEPS = ("translate", "scale", "rotate", "matrix")


def translate(v: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = v
    return m


def scale(s: np.ndarray) -> np.ndarray:
    return np.diag([*s, 1.0])


def rotate(axis: np.ndarray, degrees: float) -> np.ndarray:
    """Rotation about a unit axis by an angle in degrees, right-handed (Rodrigues)."""
    x, y, z = axis / np.linalg.norm(axis)
    a = math.radians(degrees)
    c, s = math.cos(a), math.sin(a)
    r = np.array(
        [
            [c + x * x * (1 - c), x * y * (1 - c) - z * s, x * z * (1 - c) + y * s],
            [y * x * (1 - c) + z * s, c + y * y * (1 - c), y * z * (1 - c) - x * s],
            [z * x * (1 - c) - y * s, z * y * (1 - c) + x * s, c + z * z * (1 - c)],
        ]
    )
    m = np.eye(4)
    m[:3, :3] = r
    return m


def _one(op: Any, source: str, field: str) -> np.ndarray:
    f = Fields(op, source, field)
    keys = [k for k in STEPS if f.has(k)]
    if not keys:
        for key in f.data:
            if not str(key).startswith("_"):
                raise f.error(key, f"unknown transform step{suggest(key, STEPS)}: use one of {', '.join(STEPS)}")
        raise SceneError(source, field, f"needs one of {', '.join(STEPS)}, got an empty table")
    if len(keys) > 1:
        raise SceneError(
            source,
            field,
            f"each transform step takes exactly one of {', '.join(STEPS)}, got {' and '.join(keys)}"
            " (write a list of steps to combine them)",
        )
    kind = keys[0]
    if kind == "translate":
        m = translate(f.vector("translate"))
    elif kind == "scale":
        raw = f.raw("scale")
        if isinstance(raw, int | float) and not isinstance(raw, bool):
            s = np.full(3, check_number(raw, source, f.field("scale")))
        else:
            s = check_vector(raw, source, f.field("scale"))
        m = scale(s)
    elif kind == "rotate":
        r = f.sub("rotate")
        axis = r.vector("axis", nonzero=True)
        m = rotate(axis, r.number("angle"))
        r.done()
    else:
        rows = f.raw("matrix")
        if not isinstance(rows, list) or len(rows) != 4:
            raise SceneError(source, f.field("matrix"), f"must be 4 rows of 4 numbers (row-major), got {show(rows)}")
        m = np.stack([check_vector(row, source, f"{f.field('matrix')}[{i}]", size=4) for i, row in enumerate(rows)])
        if not np.allclose(m[3], [0, 0, 0, 1]):
            raise SceneError(
                source,
                f.field("matrix"),
                f"last row must be [0, 0, 0, 1] (affine), got {m[3].tolist()}",
            )
    f.done()
    return m


def parse_transform(value: Any, source: str, field: str) -> np.ndarray:
    """A transform step or a list of steps, applied in the order written."""
    steps = value if isinstance(value, list) else [value]
    m = np.eye(4)
    for i, step in enumerate(steps):
        m = _one(step, source, f"{field}[{i}]" if isinstance(value, list) else field) @ m
    if not np.isfinite(m).all():
        raise SceneError(source, field, "transform overflows float64 (its steps multiply to huge values)")
    sv = scale_factors(m)
    if not sv[-1] > 1e-12 * sv[0]:
        raise SceneError(
            source,
            field,
            f"transform is not invertible (zero scale or a singular matrix): scale factors {format_factors(sv)}",
        )
    return m


def format_factors(sv: np.ndarray) -> str:
    """Scale factors for a message; round-off next to the largest one is shown as 0."""
    tiny = 1e-12 * float(np.max(sv))
    return "[" + ", ".join(f"{float(v) if v > tiny else 0.0:g}" for v in sv) + "]"


def apply_points(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ m[:3, :3].T + m[:3, 3]


def apply_normals(m: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Normals transform by the inverse transpose; the result is renormalised."""
    out = n @ np.linalg.inv(m[:3, :3])
    with np.errstate(invalid="ignore", divide="ignore"):  # zero normals give NaN: callers decide
        return out / np.linalg.norm(out, axis=-1, keepdims=True)


def scale_factors(m: np.ndarray) -> np.ndarray:
    """The singular values of the linear part, largest first: how much it stretches each axis."""
    linear = m[:3, :3]
    size = np.abs(linear).max()
    if not size > 0:
        return np.zeros(3)
    return np.linalg.svd(linear / size, compute_uv=False) * size  # normalised: no overflow


def uniform_scale(m: np.ndarray) -> float | None:
    """The scale factor when the linear part is a rotation times a uniform scale, else None."""
    sv = scale_factors(m)
    return float(sv[0]) if sv[0] - sv[-1] <= 1e-6 * sv[0] else None
