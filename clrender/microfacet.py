"""Host-side microfacet integrals: what a rough plastic's coat lets through (kernels/bsdf.cl).

A rough dielectric coat over a diffuse base (Mitsuba 3's `roughplastic`) needs two numbers no
closed form gives: T(cos), the share of light from a direction that the coat transmits into the
base, and Fdr, the share of the base's diffuse light that the coat reflects back inside. Both are
integrals over the coat's visible microfacet normals, computed here once per (distribution,
alpha, eta) in float64:

    T(mu)  = integral of D_wi(m) G1(wt, m) (1 - F(wi.m, eta))  over m, wt = wi refracted at m
    R(mu)  = integral of D_wi(m) G1(wr, m) F(wi.m, 1/eta)      over m, wr = wi reflected at m
    Fdr    = 2 mean(R(mu_k) mu_k) over the table's cosines (Mitsuba's estimator)

with D_wi(m) = G1(wi, m) max(0, wi.m) D(m) / cos(wi), the density of normals seen from wi.
The table holds T at cos = k / 63, k = 0..63 (cos 0 taken as 1e-6), as Mitsuba's does, and the
kernel interpolates it linearly. Normals are integrated by Gauss-Legendre quadrature over the
(u1, u2) of sampling m with density D cos (so the peak of D needs no special grid).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

TABLE_SIZE = 64  # kernels/bsdf.cl PLASTIC_TABLE_SIZE
_NODES = 96  # per axis; measured: T changes by < 2e-5 from 96 to 192 nodes (alpha 0.05-1, eta 1.2-2)


def _fresnel(cos_i: np.ndarray, eta: float) -> tuple[np.ndarray, np.ndarray]:
    """Unpolarised dielectric reflectance and cos of the transmitted ray (eta = n_t / n_i)."""
    c = np.clip(cos_i, 0.0, 1.0)
    s2t = (1.0 - c * c) / (eta * eta)
    ct = np.sqrt(np.maximum(1.0 - s2t, 0.0))
    rp = (eta * c - ct) / (eta * c + ct)
    rs = (c - eta * ct) / (c + eta * ct)
    return np.where(s2t >= 1.0, 1.0, np.nan_to_num(0.5 * (rp * rp + rs * rs), nan=1.0)), ct


def _g1(v: np.ndarray, m: np.ndarray, alpha: float, beckmann: bool) -> np.ndarray:
    """Smith masking of direction v for microfacet normal m (v, m: (..., 3), unit)."""
    vz = v[..., 2]
    tan2 = np.maximum(1.0 - vz * vz, 0.0) / np.maximum(vz * vz, 1e-300)
    if beckmann:
        a = 1.0 / np.maximum(alpha * np.sqrt(tan2), 1e-300)
        g = np.where(a >= 1.6, 1.0, (3.535 * a + 2.181 * a * a) / (1.0 + 2.276 * a + 2.577 * a * a))
    else:
        g = 2.0 / (1.0 + np.sqrt(1.0 + alpha * alpha * tan2))
    return np.where(np.sum(v * m, axis=-1) * vz > 0.0, g, 0.0)


def _normals(alpha: float, beckmann: bool) -> tuple[np.ndarray, np.ndarray]:
    """Quadrature normals m (N, 3) drawn by inverting D cos, and their weights (summing to 1)."""
    x, w = np.polynomial.legendre.leggauss(_NODES)
    u, wu = 0.5 * (x + 1.0), 0.5 * w
    u1, u2 = np.meshgrid(u, u, indexing="ij")
    weight = np.outer(wu, wu).ravel()
    tan2 = -alpha * alpha * np.log1p(-u1) if beckmann else alpha * alpha * u1 / (1.0 - u1)
    cos_t = 1.0 / np.sqrt(1.0 + tan2)
    sin_t = np.sqrt(tan2) * cos_t
    phi = 2.0 * np.pi * u2
    m = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=-1).reshape(-1, 3)
    return m, weight


def _visible(wi: np.ndarray, m: np.ndarray, alpha: float, beckmann: bool) -> np.ndarray:
    """D_wi(m) / (D(m) cos m): the weight turning a D-cos-distributed normal into a visible one."""
    wim = m @ wi
    return _g1(wi[None, :], m, alpha, beckmann) * np.maximum(wim, 0.0) / (wi[2] * m[:, 2])


def cosines() -> np.ndarray:
    return np.maximum(np.linspace(0.0, 1.0, TABLE_SIZE), 1e-6)


@lru_cache(maxsize=64)
def plastic_tables(alpha: float, eta: float, beckmann: bool) -> tuple[np.ndarray, float]:
    """T at the table's cosines (float32, TABLE_SIZE) and the internal diffuse reflectance Fdr."""
    with np.errstate(all="ignore"):  # masked-out normals (grazing, total internal reflection)
        return _plastic_tables(alpha, eta, beckmann)


def _plastic_tables(alpha: float, eta: float, beckmann: bool) -> tuple[np.ndarray, float]:
    m, weight = _normals(alpha, beckmann)
    transmit, reflect_inside = [], []
    for mu in cosines():
        wi = np.array([np.sqrt(1.0 - mu * mu), 0.0, mu])
        vis = _visible(wi, m, alpha, beckmann) * weight
        wim = m @ wi
        # transmission into the coat (eta) at each normal
        f, ct = _fresnel(wim, eta)
        e = 1.0 / eta
        wt = -e * wi[None, :] + (e * wim - ct)[:, None] * m
        g = _g1(wt, m, alpha, beckmann) * (1.0 - f)
        g = np.where(wt[:, 2] * wi[2] < 0.0, g, 0.0)
        transmit.append(float(np.sum(vis * g)))
        # reflection from inside the coat (1 / eta) at each normal
        f_in, _ = _fresnel(wim, 1.0 / eta)
        wr = 2.0 * wim[:, None] * m - wi[None, :]
        g = _g1(wr, m, alpha, beckmann) * f_in
        reflect_inside.append(float(np.sum(vis * np.where(wr[:, 2] > 0.0, g, 0.0))))
    internal = 2.0 * float(np.mean(np.array(reflect_inside) * cosines()))
    return np.array(transmit, np.float32), internal
