"""Image error metrics, noise estimates and a per-pixel Z-test for Monte Carlo renders.

All functions take H x W x 3 (or any same-shaped) arrays of linear radiance and compute in
float64.

Errors against a reference ``ref``:

- ``mse``: mean((img - ref)^2); ``rmse`` its square root.
- ``relative_mse``: mean((img - ref)^2 / (ref^2 + 1e-2)), so dark pixels do not vanish and
  bright ones do not dominate.

Noise estimates:

- ``half_buffer_variance(a, b, n_a, n_b)``: the variance of the mean of two independent
  renders ``a`` (n_a samples) and ``b`` (n_b samples). With per-sample variance s^2,
  E[(a - b)^2] = s^2 (1/n_a + 1/n_b) and Var(mean) = s^2 / (n_a + n_b), so
  Var(mean) ~= (a - b)^2 n_a n_b / (n_a + n_b)^2, which is (a - b)^2 / 4 for equal halves.
  Per pixel it has one degree of freedom (very noisy); its image mean is reliable.
- ``bias_variance(renders, ref, ref_var)``: K independent renders of one method at one budget
  (same spp, different seeds). Per pixel, s^2 = the sample variance over the K renders
  (ddof = 1) estimates the variance of one render; ``variance`` = mean of s^2 over pixels.
  The mean image m of the K renders has E[(m - ref)^2] = bias^2 + s^2 / K + Var(ref), so
  ``bias2`` = MSE(m, ref) - variance / K - mean(ref_var), clamped at 0, and the expected MSE of
  one render is bias2 + variance. Deterministic estimators (ray casting and Whitted at one
  sample per pixel, no jitter) give variance 0 exactly: all their error is bias. An unbiased
  method's bias2 is 0 up to noise, which the estimate does not hide (it is clamped, not
  thresholded); K = 1 gives no variance estimate (NaN) unless the renders are deterministic.

The Z-test (``z_test``) is what Mitsuba 3's render tests do for unbiased integrators: render
and reference each come with a per-pixel variance; z = (img - ref) / sqrt(img_var + ref_var)
per channel, a pixel passes when every channel has |z| <= z_max, and the image passes when at
least ``min_pass`` (99.7 %) of its pixels pass. z_max is 4 for known variances; variances
estimated from few independent batches are noisy and give heavier tails, so pass their degrees
of freedom (``dof`` = batches - 1) and the bar becomes Student's t quantile at the same level
(8.5 for dof 7, 4.6 for dof 31). Pixels where both variances are zero (black background,
deterministic regions) must agree exactly up to float round-off. What the test cannot see:
biases small against the per-pixel noise (average them with ``bias_variance`` instead), and
rare features the render never sampled (its variance estimate is then 0) - the 0.3 % allowance
is for those.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from statistics import NormalDist

import numpy as np

__all__ = [
    "BiasVariance",
    "bias_variance",
    "half_buffer_variance",
    "mse",
    "relative_mse",
    "rmse",
    "sample_variance",
    "z_test",
]

REL_MSE_EPS = 1e-2


def _pair(img: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(img, dtype=np.float64)
    b = np.asarray(ref, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"image shape {a.shape} differs from reference shape {b.shape}")
    return a, b


def mse(img: np.ndarray, ref: np.ndarray) -> float:
    """Mean squared error over every pixel and channel."""
    a, b = _pair(img, ref)
    return float(np.mean((a - b) ** 2))


def rmse(img: np.ndarray, ref: np.ndarray) -> float:
    return math.sqrt(mse(img, ref))


def relative_mse(img: np.ndarray, ref: np.ndarray, eps: float = REL_MSE_EPS) -> float:
    """mean((img - ref)^2 / (ref^2 + eps))."""
    a, b = _pair(img, ref)
    return float(np.mean((a - b) ** 2 / (b * b + eps)))


def half_buffer_variance(a: np.ndarray, b: np.ndarray, n_a: int = 1, n_b: int | None = None) -> np.ndarray:
    """Per-pixel variance of the (sample-weighted) mean of two independent renders.

    ``a`` and ``b`` are means of ``n_a`` and ``n_b`` samples (equal when ``n_b`` is omitted);
    the result is (a - b)^2 n_a n_b / (n_a + n_b)^2, i.e. (a - b)^2 / 4 for equal halves.
    """
    x, y = _pair(a, b)
    n_b = n_a if n_b is None else n_b
    if n_a < 1 or n_b < 1:
        raise ValueError(f"sample counts must be >= 1, got {n_a} and {n_b}")
    return (x - y) ** 2 * (n_a * n_b / (n_a + n_b) ** 2)


def sample_variance(renders: list[np.ndarray] | np.ndarray) -> np.ndarray:
    """Per-pixel sample variance (ddof = 1) over K >= 2 independent renders: the variance of
    one render. Divide by K for the variance of their mean."""
    stack = np.asarray(renders, dtype=np.float64)
    if stack.shape[0] < 2:
        raise ValueError("need at least two renders to estimate a variance")
    return stack.var(axis=0, ddof=1)


@dataclass
class BiasVariance:
    """Error decomposition of K renders of one method at one budget (see the module text)."""

    mse: float  # mean over the K renders of MSE(render, ref)
    rmse: float
    relative_mse: float  # mean over the K renders
    variance: float  # mean per-pixel variance of one render (NaN when unknown)
    bias2: float  # squared bias per pixel, averaged (NaN when unknown)
    mean_mse: float  # MSE(mean of the K renders, ref)
    repeats: int
    ref_noise: float  # mean per-pixel variance of the reference: an error floor

    @property
    def bias(self) -> float:
        return math.sqrt(self.bias2) if self.bias2 == self.bias2 else math.nan


def bias_variance(
    renders: list[np.ndarray],
    ref: np.ndarray,
    ref_var: np.ndarray | None = None,
    *,
    deterministic: bool = False,
) -> BiasVariance:
    """Estimate bias^2 and variance of a method from K independent renders at one budget.

    ``deterministic`` says the estimator uses no random numbers (variance 0 even for K = 1);
    with K >= 2, renders that are all identical count as deterministic anyway."""
    if not renders:
        raise ValueError("need at least one render")
    stack = np.asarray(renders, dtype=np.float64)
    ref64 = np.asarray(ref, dtype=np.float64)
    if stack.shape[1:] != ref64.shape:
        raise ValueError(f"render shape {stack.shape[1:]} differs from reference shape {ref64.shape}")
    k = stack.shape[0]
    ref_noise = float(np.mean(ref_var)) if ref_var is not None else 0.0
    per = [mse(r, ref64) for r in stack]
    rel = [relative_mse(r, ref64) for r in stack]
    mean_img = stack.mean(axis=0)
    mean_mse = mse(mean_img, ref64)
    if k >= 2 and not deterministic:
        identical = bool(np.all(stack == stack[0]))  # exactly 0 then, not round-off
        variance = 0.0 if identical else float(np.mean(stack.var(axis=0, ddof=1)))
    else:
        variance = 0.0 if deterministic else math.nan
    bias2 = max(0.0, mean_mse - variance / k - ref_noise) if variance == variance else math.nan
    avg = float(np.mean(per))
    return BiasVariance(
        mse=avg,
        rmse=math.sqrt(avg),
        relative_mse=float(np.mean(rel)),
        variance=variance,
        bias2=bias2,
        mean_mse=mean_mse,
        repeats=k,
        ref_noise=ref_noise,
    )


# The default per-channel level: a 4 sigma two-sided normal test (6.3e-5 false alarms).
DEFAULT_ALPHA = 2.0 * (1.0 - NormalDist().cdf(4.0))


def _t_tail(t: float, dof: float) -> float:
    """P(|T| > t) for Student's t with ``dof`` degrees of freedom (Simpson's rule on the pdf,
    in the variable u = atan(x / sqrt(dof)), where the integrand is smooth and bounded)."""
    # With x = sqrt(dof) tan(u), pdf(x) dx = c cos(u)^(dof - 1) du, c = 1 / B(dof/2, 1/2).
    c = math.exp(math.lgamma((dof + 1) / 2) - math.lgamma(dof / 2) - math.lgamma(0.5))
    hi = math.atan(t / math.sqrt(dof))
    n = 2000
    h = hi / n
    total = 0.0
    for i in range(n + 1):
        w = 1 if i in (0, n) else (4 if i % 2 else 2)
        total += w * math.cos(i * h) ** (dof - 1)
    return max(0.0, 1.0 - 2.0 * c * total * h / 3.0)


@lru_cache(maxsize=256)
def z_threshold(alpha: float = DEFAULT_ALPHA, dof: float | None = None) -> float:
    """|z| above which a two-sided test at level ``alpha`` rejects: the normal quantile, or
    Student's t quantile when the variance comes from an estimate with ``dof`` degrees of
    freedom (K independent batches give dof = K - 1; heavier tails need a higher bar)."""
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be within (0, 1), got {alpha}")
    z = NormalDist().inv_cdf(1.0 - alpha / 2.0)
    if dof is None or math.isinf(dof):
        return z
    if dof < 1:
        raise ValueError(f"dof must be >= 1, got {dof}")
    lo, hi = z, z
    while _t_tail(hi, dof) > alpha:
        hi *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _t_tail(mid, dof) > alpha else (lo, mid)
    return hi


def z_test(
    img: np.ndarray,
    img_var: np.ndarray,
    ref: np.ndarray,
    ref_var: np.ndarray,
    min_pass: float = 0.997,
    *,
    z_max: float | None = None,
    dof: float | None = None,
    alpha: float = DEFAULT_ALPHA,
    rtol: float = 1e-5,
    atol: float = 1e-7,
) -> tuple[bool, float, np.ndarray]:
    """Per-pixel Z-test of a render against a reference; returns (ok, fraction passing, z).

    ``img_var`` and ``ref_var`` are per-pixel variances of ``img`` and ``ref`` (of the images
    themselves, i.e. of the means, not per sample). z = (img - ref) / sqrt(img_var + ref_var)
    per channel; the returned z image is H x W holding each pixel's largest |z| over its
    channels (inf where the pixel fails outright). A pixel passes when that is <= ``z_max``,
    by default ``z_threshold(alpha, dof)``: 4 for known variances (a per-channel false alarm
    rate of 6.3e-5), higher when the variances are estimates with ``dof`` degrees of freedom
    (pass the smaller of the two estimates' dof, e.g. batches - 1). Where both variances are
    zero a pixel passes only when img and ref agree to ``atol + rtol * |ref|``. Non-finite
    values fail their pixel. ``ok`` is fraction >= ``min_pass``.
    """
    a, b = _pair(img, ref)
    va, vb = _pair(img_var, ref_var)
    if va.shape != a.shape:
        raise ValueError(f"variance shape {va.shape} differs from image shape {a.shape}")
    if not 0.0 <= min_pass <= 1.0:
        raise ValueError(f"min_pass must be within [0, 1], got {min_pass}")
    if (va < 0).any() or (vb < 0).any():
        raise ValueError("variances must be >= 0")
    diff = a - b
    var = va + vb
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.abs(diff) / np.sqrt(var)
    exact = var == 0
    close = np.abs(diff) <= atol + rtol * np.abs(b)
    z = np.where(exact, np.where(close, 0.0, np.inf), z)
    z = np.where(np.isfinite(a) & np.isfinite(b) & np.isfinite(var), z, np.inf)
    pixel_z = z.max(axis=-1) if z.ndim == 3 else z
    passed = pixel_z <= (z_threshold(alpha, dof) if z_max is None else z_max)
    fraction = float(np.mean(passed)) if passed.size else 1.0
    return fraction >= min_pass, fraction, pixel_z
