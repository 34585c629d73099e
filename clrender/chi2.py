"""χ² goodness-of-fit tests for sampling routines, after Mitsuba 3's ``ChiSquareTest``.

Samples drawn by a warping routine are mapped to a rectangle of two parameters (for directions
usually (cos θ, φ), whose measure is solid angle itself, or (θ, φ)), histogrammed on a grid of
odd resolution, and compared with the expected counts: N times the integral of the claimed pdf
over each cell. Cells expecting fewer than 5 samples are pooled (the χ² approximation needs
that), a sample in a cell of zero probability is an immediate failure, and the p-value of the
statistic is compared with a significance level corrected (Šidák) for the number of tests run.

Nothing here needs scipy: the χ² tail probability is the regularised upper incomplete gamma
function, computed by its series or continued fraction (Numerical Recipes §6.2).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

Domain = tuple[tuple[float, float], tuple[float, float]]

TWO_PI = 2.0 * math.pi
#: (cos θ, φ) over the sphere / upper hemisphere; the measure d(cos θ) dφ is solid angle.
COS_THETA_PHI_SPHERE: Domain = ((-1.0, 1.0), (0.0, TWO_PI))
COS_THETA_PHI_HEMISPHERE: Domain = ((0.0, 1.0), (0.0, TWO_PI))
#: (θ, φ): the measure dθ dφ is solid angle / sin θ.
THETA_PHI_SPHERE: Domain = ((0.0, math.pi), (0.0, TWO_PI))
THETA_PHI_HEMISPHERE: Domain = ((0.0, math.pi / 2), (0.0, TWO_PI))
UNIT_SQUARE: Domain = ((0.0, 1.0), (0.0, 1.0))

DEFAULT_RES = (51, 101)
MIN_EXPECTED = 5.0


class Chi2Result(NamedTuple):
    ok: bool
    pvalue: float
    message: str


# --- χ² distribution ---------------------------------------------------------------------------

_FPMIN = 1e-300
_MAX_TERMS = 100_000


def _log_prefactor(a: float, x: float) -> float:
    return -x + a * math.log(x) - math.lgamma(a)


def _gamma_p_series(a: float, x: float) -> float:
    """P(a, x) by its power series; converges quickly for x < a + 1."""
    term = total = 1.0 / a
    ap = a
    for _ in range(_MAX_TERMS):
        ap += 1.0
        term *= x / ap
        total += term
        if abs(term) < abs(total) * 1e-16:
            break
    return total * math.exp(_log_prefactor(a, x))


def _gamma_q_fraction(a: float, x: float) -> float:
    """Q(a, x) by its continued fraction (modified Lentz); converges quickly for x >= a + 1."""
    b = x + 1.0 - a
    c = 1.0 / _FPMIN
    d = 1.0 / b
    h = d
    for i in range(1, _MAX_TERMS):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = _FPMIN if abs(d) < _FPMIN else d
        c = b + an / c
        c = _FPMIN if abs(c) < _FPMIN else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-16:
            break
    return math.exp(_log_prefactor(a, x)) * h


def gamma_q(a: float, x: float) -> float:
    """Regularised upper incomplete gamma function Q(a, x) = Γ(a, x) / Γ(a), for a > 0."""
    if a <= 0:
        raise ValueError("gamma_q needs a > 0")
    if x <= 0:
        return 1.0
    if x < a + 1.0:
        return max(0.0, 1.0 - _gamma_p_series(a, x))
    return _gamma_q_fraction(a, x)


def chi2_sf(x: float, dof: int) -> float:
    """P(X >= x) for X ~ χ² with ``dof`` degrees of freedom (the p-value of statistic x)."""
    return gamma_q(0.5 * dof, 0.5 * x)


def sidak_threshold(alpha: float, n_tests: int) -> float:
    """Per-test level so that ``n_tests`` independent tests wrongly fail with probability alpha."""
    return 1.0 - (1.0 - alpha) ** (1.0 / max(1, n_tests))


# --- expected and observed counts ------------------------------------------------------------


def _edges(domain: Domain, res: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    (x0, x1), (y0, y1) = domain
    return np.linspace(x0, x1, res[0] + 1), np.linspace(y0, y1, res[1] + 1)


def _simpson_cells(values: np.ndarray, axis: int, cells: int, ires: int, h: float) -> np.ndarray:
    """Composite Simpson over each run of ``ires`` sub-intervals along ``axis``."""
    w = np.ones(ires + 1)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    idx = np.arange(cells)[:, None] * ires + np.arange(ires + 1)[None, :]
    v = np.moveaxis(values, axis, -1)[..., idx]  # (..., cells, ires + 1)
    return np.moveaxis((v @ w) * (h / 3.0), -1, axis)


def integrate_cells(
    pdf_fn: Callable[[np.ndarray, np.ndarray], np.ndarray],
    domain: Domain,
    res: tuple[int, int] = DEFAULT_RES,
    ires: int = 8,
) -> np.ndarray:
    """Integral of ``pdf_fn(x, y)`` (a density w.r.t. dx dy, vectorised) over each cell, (rx, ry).

    Composite Simpson with ``ires`` (even) sub-intervals per cell and axis. A pdf that has a
    discontinuity inside a cell is integrated with an O(1/ires) error there: pass an exact
    ``cell_integral`` to ``chi2_test`` for such cases, or put the jump on a cell edge.
    """
    if ires < 2 or ires % 2:
        raise ValueError("ires must be even and >= 2")
    (x0, x1), (y0, y1) = domain
    rx, ry = res
    xs = np.linspace(x0, x1, rx * ires + 1)
    ys = np.linspace(y0, y1, ry * ires + 1)
    values = np.asarray(pdf_fn(*np.meshgrid(xs, ys, indexing="ij")), np.float64)
    values = np.broadcast_to(values, (len(xs), len(ys)))
    if not np.all(np.isfinite(values)) or np.any(values < 0):
        raise ValueError("pdf_fn returned a negative or non-finite density")
    by_y = _simpson_cells(values, 1, ry, ires, (y1 - y0) / (ry * ires))
    return _simpson_cells(by_y, 0, rx, ires, (x1 - x0) / (rx * ires))


def histogram(
    samples: np.ndarray, domain: Domain, res: tuple[int, int] = DEFAULT_RES, tolerance: float = 1e-6
) -> tuple[np.ndarray, int]:
    """Counts per cell (rx, ry) and the number of samples outside the domain (or non-finite).

    Samples outside by less than ``tolerance`` times the domain's extent count in the edge cells:
    a float32 direction sampled exactly on the horizon maps to θ = π/2 + 1e-9.
    """
    s = np.asarray(samples, np.float64)
    (x0, x1), (y0, y1) = domain
    tx, ty = tolerance * (x1 - x0), tolerance * (y1 - y0)
    inside = (
        np.all(np.isfinite(s), axis=1)
        & (s[:, 0] >= x0 - tx)
        & (s[:, 0] <= x1 + tx)
        & (s[:, 1] >= y0 - ty)
        & (s[:, 1] <= y1 + ty)
    )
    s = s[inside]
    ix = np.clip(((s[:, 0] - x0) * (res[0] / (x1 - x0))).astype(np.int64), 0, res[0] - 1)
    iy = np.clip(((s[:, 1] - y0) * (res[1] / (y1 - y0))).astype(np.int64), 0, res[1] - 1)
    counts = np.bincount(ix * res[1] + iy, minlength=res[0] * res[1]).reshape(res)
    return counts, int(len(inside) - inside.sum())


def _pool_groups(exp: np.ndarray, min_expected: float) -> np.ndarray:
    """Group ids for cells sorted by increasing expectation: consecutive cells are merged until
    each group expects at least ``min_expected``; a short last group joins the one before."""
    groups = np.empty(len(exp), np.int64)
    group, acc = 0, 0.0
    for i, e in enumerate(exp):
        groups[i] = group
        acc += e
        if acc >= min_expected:
            group, acc = group + 1, 0.0
    if acc > 0 and group > 0:  # the trailing group fell short
        groups[groups == group] = group - 1
    return groups


def pooled_chi2(
    observed: np.ndarray, expected: np.ndarray, min_expected: float = MIN_EXPECTED
) -> tuple[float, int, int]:
    """χ² statistic and degrees of freedom after pooling cells expecting < ``min_expected``.

    Sparse cells, in order of increasing expectation (a partition chosen without looking at the
    observations), are merged greedily into groups expecting at least ``min_expected`` each;
    several groups rather than one big pool keep the test sensitive to errors in the tails.
    Cells expecting nothing are left out (the caller has checked they observed nothing).
    Returns (statistic, dof, number of cells pooled).
    """
    obs = np.asarray(observed, np.float64).ravel()
    exp = np.asarray(expected, np.float64).ravel()
    keep = exp > 0
    obs, exp = obs[keep], exp[keep]
    order = np.argsort(exp, kind="stable")
    obs, exp = obs[order], exp[order]
    n_sparse = int(np.searchsorted(exp, min_expected, side="left"))
    bins_obs, bins_exp = obs[n_sparse:], exp[n_sparse:]
    if n_sparse > 0:
        groups = _pool_groups(exp[:n_sparse], min_expected)
        pool_obs = np.bincount(groups, weights=obs[:n_sparse])
        pool_exp = np.bincount(groups, weights=exp[:n_sparse])
        if pool_exp[-1] < min_expected and len(bins_exp):  # all sparse cells together fell short
            bins_obs = bins_obs.copy()
            bins_exp = bins_exp.copy()
            bins_obs[0] += pool_obs[-1]
            bins_exp[0] += pool_exp[-1]
            pool_obs, pool_exp = pool_obs[:-1], pool_exp[:-1]
        bins_obs = np.concatenate([bins_obs, pool_obs])
        bins_exp = np.concatenate([bins_exp, pool_exp])
    stat = float(np.sum((bins_obs - bins_exp) ** 2 / bins_exp))
    return stat, len(bins_exp) - 1, n_sparse


def chi2_test(
    samples: np.ndarray,
    pdf_fn: Callable[[np.ndarray, np.ndarray], np.ndarray] | None,
    domain: Domain,
    res: tuple[int, int] = DEFAULT_RES,
    *,
    cell_integral: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
    ires: int = 8,
    alpha: float = 0.01,
    n_tests: int = 1,
    min_expected: float = MIN_EXPECTED,
    tolerance: float = 1e-6,
) -> Chi2Result:
    """Is ``samples`` (N, 2), in the parameterisation ``domain``, distributed with density
    ``pdf_fn(x, y)`` (w.r.t. dx dy)?

    ``cell_integral(x0, x1, y0, y1)`` (arrays of cell bounds, broadcast (rx, 1) with (1, ry)) may
    replace the numerical integration of ``pdf_fn`` with exact cell probabilities. The test
    fails on samples outside the domain (beyond ``tolerance`` times its extent) or non-finite, on a sample in a zero-probability cell,
    and when the p-value is below the Šidák-corrected level for ``alpha`` over ``n_tests``.
    """
    samples = np.asarray(samples, np.float64)
    if samples.ndim != 2 or samples.shape[1] != 2:
        raise ValueError("samples must have shape (N, 2)")
    if res[0] % 2 == 0 or res[1] % 2 == 0:
        raise ValueError("use odd resolutions, so that symmetric features do not fall on cell edges")
    n = len(samples)
    if cell_integral is not None:
        ex, ey = _edges(domain, res)
        prob = np.asarray(cell_integral(ex[:-1, None], ex[1:, None], ey[None, :-1], ey[None, 1:]), np.float64)
        prob = np.broadcast_to(prob, res)
    elif pdf_fn is not None:
        prob = integrate_cells(pdf_fn, domain, res, ires)
    else:
        raise ValueError("give pdf_fn or cell_integral")
    observed, outside = histogram(samples, domain, res, tolerance)
    threshold = sidak_threshold(alpha, n_tests)
    total = float(prob.sum())
    if outside:
        return Chi2Result(False, 0.0, f"{outside} of {n} samples are outside the domain or not finite")
    zero = (prob <= 0) & (observed > 0)
    if zero.any():
        i, j = np.argwhere(zero)[0]
        return Chi2Result(
            False,
            0.0,
            f"{int(observed[zero].sum())} samples in {int(zero.sum())} cells of zero probability "
            f"(first: cell ({i}, {j}) with {int(observed[i, j])})",
        )
    stat, dof, pooled = pooled_chi2(observed, prob * n, min_expected)
    if dof < 1:
        return Chi2Result(False, 0.0, "fewer than two bins after pooling: refine the resolution")
    pvalue = chi2_sf(stat, dof)
    ok = pvalue >= threshold
    message = (
        f"chi2 = {stat:.1f}, dof = {dof}, p = {pvalue:.4g} ({'>=' if ok else '<'} {threshold:.3g}); "
        f"{pooled} cells pooled, pdf integral {total:.6f}"
    )
    return Chi2Result(bool(ok), float(pvalue), message)


# --- parameterisations of directions -----------------------------------------------------------


def frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orthonormal (t, b, n) in float64 around ``axis`` (normalised), as kernels/sampling.cl's
    make_frame builds it."""
    n = np.asarray(axis, np.float64)
    n = n / np.linalg.norm(n)
    sign = math.copysign(1.0, n[2])
    a = -1.0 / (sign + n[2])
    c = n[0] * n[1] * a
    t = np.array([1.0 + sign * n[0] * n[0] * a, sign * c, -sign * n[0]])
    b = np.array([c, sign + n[1] * n[1] * a, -n[1]])
    return t, b, n


def _local(dirs: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    d = np.asarray(dirs, np.float64)[:, :3]
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    t, b, n = frame(axis)
    return d @ t, d @ b, d @ n


def _phi(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.mod(np.arctan2(y, x), TWO_PI)


def directions_to_cos_theta_phi(dirs: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(N, 3+) directions -> (N, 2) (cos θ, φ ∈ [0, 2π)) about ``axis``."""
    x, y, z = _local(dirs, axis)
    return np.stack([np.clip(z, -1.0, 1.0), _phi(x, y)], axis=1)


def directions_to_theta_phi(dirs: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(N, 3+) directions -> (N, 2) (θ ∈ [0, π], φ ∈ [0, 2π)) about ``axis``; θ from atan2, so
    it stays accurate near the axis."""
    x, y, z = _local(dirs, axis)
    return np.stack([np.arctan2(np.hypot(x, y), z), _phi(x, y)], axis=1)


def cos_theta_phi_to_directions(cos_theta: np.ndarray, phi: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Inverse of ``directions_to_cos_theta_phi``: (..., 3) unit directions in float64."""
    c = np.asarray(cos_theta, np.float64)
    s = np.sqrt(np.maximum(0.0, 1.0 - c * c))
    t, b, n = frame(axis)
    return (s * np.cos(phi))[..., None] * t + (s * np.sin(phi))[..., None] * b + c[..., None] * n


def theta_phi_to_directions(theta: np.ndarray, phi: np.ndarray, axis: np.ndarray) -> np.ndarray:
    t, b, n = frame(axis)
    s, c = np.sin(theta), np.cos(theta)
    return (s * np.cos(phi))[..., None] * t + (s * np.sin(phi))[..., None] * b + c[..., None] * n


def solid_angle_pdf_in_cos_theta_phi(pdf_dir: Callable[[np.ndarray], np.ndarray], axis: np.ndarray):
    """A pdf over directions ((..., 3) -> (...)) as a density in (cos θ, φ); the Jacobian is 1."""
    return lambda c, phi: pdf_dir(cos_theta_phi_to_directions(c, phi, axis))


def solid_angle_pdf_in_theta_phi(pdf_dir: Callable[[np.ndarray], np.ndarray], axis: np.ndarray):
    """A pdf over directions as a density in (θ, φ): times the Jacobian sin θ."""
    return lambda theta, phi: pdf_dir(theta_phi_to_directions(theta, phi, axis)) * np.sin(theta)
