"""The path tracer over a lane width (kernels/lanes.cl, kernels/path.cl): every lane function
gives its scalar namesake's bits at 8 and 16 lanes, and every width (1, 8, 16; vector or
lane-by-lane vertices) renders the same image bit for bit."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import clrender
from clrender import device as device_module
from clrender.device import cpu_lanes, get_device
from clrender.device_scene import is_glossy, is_lambert, is_specular, upload
from clrender.methods import make_renderer
from clrender.methods import path as path_method
from clrender.pocl_target import stored_cpu
from clrender.render import LANE_GROUP
from clrender.testing import run_kernel, unoptimised_device

REPO = Path(__file__).resolve().parents[1]
REQUIRES = ["lanes.cl"]

# Each work-item i takes elements L i .. L i + L - 1 (L = LANES): lane j of the lane form and the
# scalar form of element L i + j write K floats each, to `lanes` and `scalar`.
SRC = r"""
#define OUT(buf, K, e, c) buf[(e) * (K) + (c)]
#define LOADL(i, p) LCAT(vload, LANES)(i, p)

__kernel void rand_k(__global const uint* pixel, __global const uint* sample, __global const uint* dim,
                     __global const uint* seeds, __global float* lanes, __global float* scalar) {
    int i = get_global_id(0);
    uint seed = seeds[0];
    floatL r = rand_unit_l(LOADL(i, pixel), LOADL(i, sample), LOADL(i, dim), seed), su, sv;
    sobol_2d_l(LOADL(i, pixel), LOADL(i, sample), LOADL(i, dim), seed, &su, &sv);
    for (int j = 0; j < LANES; ++j) {
        int e = LANES * i + j;
        float2 sob = sobol_2d(pixel[e], sample[e], dim[e], seed);
        OUT(lanes, 3, e, 0) = lane_f(r, j);
        OUT(lanes, 3, e, 1) = lane_f(su, j);
        OUT(lanes, 3, e, 2) = lane_f(sv, j);
        OUT(scalar, 3, e, 0) = rand_unit(pixel[e], sample[e], dim[e], seed);
        OUT(scalar, 3, e, 1) = sob.x;
        OUT(scalar, 3, e, 2) = sob.y;
    }
}

__kernel void sincos_k(__global const float* x, __global float* lanes, __global float* scalar) {
    int i = get_global_id(0);
    floatL c, s = sin_cos_small_l(LOADL(i, x), &c);
    for (int j = 0; j < LANES; ++j) {
        int e = LANES * i + j;
        float cj, sj = sin_cos_small(x[e], &cj);
        OUT(lanes, 2, e, 0) = lane_f(s, j);
        OUT(lanes, 2, e, 1) = lane_f(c, j);
        OUT(scalar, 2, e, 0) = sj;
        OUT(scalar, 2, e, 1) = cj;
    }
}

__kernel void atan2pi_k(__global const float* y, __global const float* x, __global float* lanes,
                        __global float* scalar) {
    int i = get_global_id(0);
    floatL a = atan2pi_poly_l(LOADL(i, y), LOADL(i, x)), c = acospi_poly_l(LOADL(i, x));
    floatL l = log1p_poly_l(-abs_l(LOADL(i, y)));
    for (int j = 0; j < LANES; ++j) {
        int e = LANES * i + j;
        OUT(lanes, 3, e, 0) = lane_f(a, j);
        OUT(lanes, 3, e, 1) = lane_f(c, j);
        OUT(lanes, 3, e, 2) = lane_f(l, j);
        OUT(scalar, 3, e, 0) = atan2pi_poly(y[e], x[e]);
        OUT(scalar, 3, e, 1) = acospi_poly(x[e]);
        OUT(scalar, 3, e, 2) = log1p_poly(-fabs(y[e]));
    }
}

__kernel void warps_k(__global const float* ux, __global const float* uy, __global const float* n,
                      __global float* lanes, __global float* scalar) {
    int i = get_global_id(0);
    floatL x = LOADL(i, ux), y = LOADL(i, uy);
    v3 nv;
    for (int j = 0; j < LANES; ++j) v3_set_lane(&nv, j, vload3(LANES * i + j, n));
    floatL dx, dy, pdf, b0, b1, b2;
    sample_concentric_disk_l(x, y, &dx, &dy);
    v3 f = frame_to_world_l(nv, v3_make(x, y, dx));
    v3 w = sample_cosine_hemisphere_l(x, y, nv, &pdf);
    sample_triangle_bary_l(x, y, &b0, &b1, &b2);
    for (int j = 0; j < LANES; ++j) {
        int e = LANES * i + j;
        float3 nj = vload3(e, n);
        float2 u = (float2)(ux[e], uy[e]);
        float2 d = sample_concentric_disk(u);
        float3 fj = frame_to_world(nj, (float3)(u, d.x));
        float pj;
        float3 wj = sample_cosine_hemisphere(u, nj, &pj);
        float2 bary;
        sample_triangle(u, (float3)(0.0f), (float3)(1.0f, 0.0f, 0.0f), (float3)(0.0f, 1.0f, 0.0f), &bary);
        float l[13] = {lane_f(dx, j), lane_f(dy, j), lane_f(f.x, j), lane_f(f.y, j), lane_f(f.z, j),
                       lane_f(w.x, j), lane_f(w.y, j), lane_f(w.z, j), lane_f(pdf, j),
                       lane_f(b1, j), lane_f(b2, j), lane_f(b0, j), 0.0f};
        float sc[13] = {d.x, d.y, fj.x, fj.y, fj.z, wj.x, wj.y, wj.z, pj, bary.x, bary.y,
                        fmax(0.0f, 1.0f - bary.x - bary.y), 0.0f};
        for (int c = 0; c < 12; ++c) {
            OUT(lanes, 12, e, c) = l[c];
            OUT(scalar, 12, e, c) = sc[c];
        }
    }
}

__kernel void numerics_k(__global const float* v, __global const float* p, __global const float* perr,
                         __global const float* ng, __global const float* w, __global float* lanes,
                         __global float* scalar) {
    int i = get_global_id(0);
    floatL x = LOADL(i, v);
    floatL up = next_float_up_l(x), down = next_float_down_l(x);
    v3 pv, ev, nv, wv;
    for (int j = 0; j < LANES; ++j) {
        v3_set_lane(&pv, j, vload3(LANES * i + j, p));
        v3_set_lane(&ev, j, vload3(LANES * i + j, perr));
        v3_set_lane(&nv, j, vload3(LANES * i + j, ng));
        v3_set_lane(&wv, j, vload3(LANES * i + j, w));
    }
    v3 o = offset_ray_origin_l(pv, ev, nv, wv);
    v3 nn = v3_normalize(pv);
    for (int j = 0; j < LANES; ++j) {
        int e = LANES * i + j;
        float3 oj = offset_ray_origin(vload3(e, p), vload3(e, perr), vload3(e, ng), vload3(e, w));
        float3 nj = normalize(vload3(e, p));
        float l[8] = {lane_f(up, j), lane_f(down, j), lane_f(o.x, j), lane_f(o.y, j), lane_f(o.z, j),
                      lane_f(nn.x, j), lane_f(nn.y, j), lane_f(nn.z, j)};
        float sc[8] = {next_float_up(v[e]), next_float_down(v[e]), oj.x, oj.y, oj.z, nj.x, nj.y, nj.z};
        for (int c = 0; c < 8; ++c) {
            OUT(lanes, 8, e, c) = l[c];
            OUT(scalar, 8, e, c) = sc[c];
        }
    }
}
__kernel void optics_k(__global const float* d, __global const float* n, __global const float* eta,
                       __global float* lanes, __global float* scalar) {
    int i = get_global_id(0);
    v3 dv, nv;
    for (int j = 0; j < LANES; ++j) {
        v3_set_lane(&dv, j, vload3(LANES * i + j, d));
        v3_set_lane(&nv, j, vload3(LANES * i + j, n));
    }
    floatL ev = LOADL(i, eta);
    intL ok;
    v3 r = reflect_dir_l(dv, nv), t = refract_dir_l(dv, nv, ev, &ok);
    floatL f = fresnel_dielectric_l(-v3_dot(dv, nv), ev);
    for (int j = 0; j < LANES; ++j) {
        int e = LANES * i + j;
        float3 dj = vload3(e, d), nj = vload3(e, n);
        float3 rj = reflect_dir(dj, nj), tj = (float3)(0.0f);
        bool okj = refract_dir(dj, nj, eta[e], &tj);
        bool okl = lane_i(ok, j) != 0;
        float l[9] = {lane_f(r.x, j), lane_f(r.y, j), lane_f(r.z, j), okl ? lane_f(t.x, j) : 0.0f,
                      okl ? lane_f(t.y, j) : 0.0f, okl ? lane_f(t.z, j) : 0.0f, okl ? 1.0f : 0.0f,
                      lane_f(f, j), 0.0f};
        float sc[9] = {rj.x, rj.y, rj.z, tj.x, tj.y, tj.z, okj ? 1.0f : 0.0f,
                       fresnel_dielectric(-dot(dj, nj), eta[e]), 0.0f};
        for (int c = 0; c < 8; ++c) {
            OUT(lanes, 8, e, c) = l[c];
            OUT(scalar, 8, e, c) = sc[c];
        }
    }
}
__kernel void microfacet_k(__global const float* n, __global const float* h, __global const float* v,
                           __global const float* alpha, __global const float* u, __global const float* eta,
                           __global const float* k, __global float* lanes, __global float* scalar) {
    int i = get_global_id(0);
    v3 nv, hv, vv, ev, kv;
    for (int j = 0; j < LANES; ++j) {
        int e = LANES * i + j;
        v3_set_lane(&nv, j, vload3(e, n));
        v3_set_lane(&hv, j, vload3(e, h));
        v3_set_lane(&vv, j, vload3(e, v));
        v3_set_lane(&ev, j, vload3(e, eta));
        v3_set_lane(&kv, j, vload3(e, k));
    }
    floatL a = LOADL(i, alpha), uu = LOADL(i, u);
    v3 xh = v3_cross(nv, hv), xv = v3_cross(nv, vv);
    floatL d = ggx_D_of_l(v3_dot(nv, hv), v3_dot(xh, xh), a);
    floatL g = ggx_G1_of_l(v3_dot(vv, nv), v3_dot(vv, hv), v3_dot(xv, xv), a);
    floatL cos_t, sin_t, pdf;
    ggx_sample_of_l(clamp_unit_l(uu), a, &cos_t, &sin_t, &pdf);
    floatL c = v3_dot(vv, hv);
    v3 fr = v3_make(fresnel_conductor_l(c, ev.x, kv.x), fresnel_conductor_l(c, ev.y, kv.y),
                    fresnel_conductor_l(c, ev.z, kv.z));
    floatL bd = beckmann_D_of_l(v3_dot(nv, hv), v3_dot(xh, xh), a);
    floatL bg = beckmann_G1_of_l(v3_dot(vv, nv), v3_dot(vv, hv), v3_dot(xv, xv), a);
    floatL bcos, bsin, bpdf;
    beckmann_sample_of_l(clamp_unit_l(uu), a, &bcos, &bsin, &bpdf);
    for (int j = 0; j < LANES; ++j) {
        int e = LANES * i + j;
        float3 nj = vload3(e, n), hj = vload3(e, h), vj = vload3(e, v);
        float uj = clamp_unit2((float2)(u[e], 0.0f)).x;
        float cj, sj, pj, bcj, bsj, bpj;
        ggx_sample_of(uj, alpha[e], &cj, &sj, &pj);
        beckmann_sample_of(uj, alpha[e], &bcj, &bsj, &bpj);
        float3 fj = fresnel_conductor(dot(vj, hj), vload3(e, eta), vload3(e, k));
        float l[13] = {lane_f(d, j), lane_f(g, j), lane_f(cos_t, j), lane_f(sin_t, j), lane_f(pdf, j),
                       lane_f(fr.x, j), lane_f(fr.y, j), lane_f(fr.z, j), lane_f(bd, j), lane_f(bg, j),
                       lane_f(bcos, j), lane_f(bsin, j), lane_f(bpdf, j)};
        float sc[13] = {ggx_D(nj, hj, alpha[e]), ggx_G1(nj, vj, hj, alpha[e]), cj, sj, pj, fj.x, fj.y, fj.z,
                        beckmann_D(nj, hj, alpha[e]), beckmann_G1(nj, vj, hj, alpha[e]), bcj, bsj, bpj};
        for (int c = 0; c < 13; ++c) {
            OUT(lanes, 13, e, c) = l[c];
            OUT(scalar, 13, e, c) = sc[c];
        }
    }
}
"""


WIDTHS = [8, 16]


def same_bits(a: np.ndarray, b: np.ndarray) -> None:
    """Equal bit patterns (NaNs of any payload count as equal)."""
    both_nan = np.isnan(a) & np.isnan(b)
    differ = (a.view(np.uint32) != b.view(np.uint32)) & ~both_nan
    assert not differ.any(), f"{differ.sum()} values differ, first at {np.argwhere(differ)[0]}"


def run(kernel: str, inputs: list[np.ndarray], n: int, k: int, lanes: int):
    out_lanes = np.zeros(n * k, np.float32)
    scalar = np.zeros(n * k, np.float32)
    out = run_kernel(SRC, REQUIRES, kernel, [*inputs, out_lanes, scalar], n // lanes, defines={"LANES": lanes})
    return out[-2].reshape(n, k), out[-1].reshape(n, k)


def unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v.astype(np.float32)


@pytest.mark.parametrize("lanes", WIDTHS)
def test_rand_unit_and_sobol_lanes_match_scalar(lanes: int) -> None:
    rng = np.random.default_rng(1)
    n = 4096
    pixel, sample, dim = (rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32) for _ in range(3))
    pixel[:8] = 0
    sample[:8] = np.uint32(0xFFFFFFFF)
    sample[8:1032] = np.arange(1024)  # the first indices of a progressive Sobol render
    seed = np.array([12345], np.uint32)
    out_lanes, scalar = run("rand_k", [pixel, sample, dim, seed], n, 3, lanes)
    same_bits(out_lanes, scalar)
    assert (out_lanes >= 0).all() and (out_lanes < 1).all()


FILM_SRC = r"""
// Work-item i owns pixels L i .. L i + L - 1; step k adds values[k][pixel] at sample index
// start + k to the pixels whose mask bit is set: film_lanes_* into (sum, comp), film_add with
// guard_radiance pixel by pixel into (sum2, comp2).
__kernel void film_k(__global const float4* values, __global const int* masks, __global float4* sum,
                     __global float4* comp, __global float4* sum2, __global float4* comp2, __global int* bad,
                     int steps, uint start) {
    int n_pixels = get_global_size(0) * LANES;
    intL pixel = (int)get_global_id(0) * LANES + LANE_INDICES;
    intL all = pixel >= 0;
    FilmLanes film = film_lanes_load(sum, comp, pixel, all, n_pixels);
    int bad_lanes = 0, bad_scalar = 0;
    for (int k = 0; k < steps; ++k) {
        v3 value = gather_v3(values, k * n_pixels + pixel);
        intL on = (gather_i(masks, k * n_pixels + pixel) != 0) & all;
        film_lanes_add(&film, on, (uintL)(start + k), guard_radiance_l(value, on, &bad_lanes));
        FOR_EACH_LANE(j, on)
            film_add(sum2, comp2, lane_i(pixel, j), n_pixels, start + k,
                     guard_radiance(v3_lane(value, j), &bad_scalar));
    }
    film_lanes_store(sum, comp, &film, pixel, all, n_pixels);
    atomic_add(&bad[0], bad_lanes);
    atomic_add(&bad[1], bad_scalar);
}
"""


@pytest.mark.parametrize("lanes", WIDTHS)
def test_film_lanes_add_like_film_add(lanes: int) -> None:
    """kernels/lanes.cl's film in registers: the same Kahan sums and compensations as film.cl's
    film_add, bit for bit, over a resumed film (nonzero sums, odd first index), random masks,
    values spanning 1e-8..1e8, and NaN, infinities and negatives (guard_radiance's cases)."""
    rng = np.random.default_rng(7)
    n, steps = 64 * lanes, 40
    values = np.zeros((steps, n, 4), np.float32)
    values[..., :3] = 10.0 ** rng.uniform(-8, 8, (steps, n, 3)) * rng.choice([1, -1], (steps, n, 3), p=[0.9, 0.1])
    odd = rng.uniform(size=(steps, n)) < 0.02
    values[odd, rng.integers(0, 3, odd.sum())] = rng.choice([np.nan, np.inf, -np.inf], odd.sum())
    masks = (rng.uniform(size=(steps, n)) < 0.7).astype(np.int32)
    start_sum = np.zeros((2 * n, 4), np.float32)
    start_sum[:, :3] = rng.uniform(0, 1e4, (2 * n, 3))
    start_comp = np.zeros((2 * n, 4), np.float32)
    start_comp[:, :3] = rng.normal(0, 1e-4, (2 * n, 3))
    out = run_kernel(
        FILM_SRC,
        ["lanes.cl", "film.cl"],
        "film_k",
        [
            values,
            masks,
            start_sum.copy(),
            start_comp.copy(),
            start_sum.copy(),
            start_comp.copy(),
            np.zeros(2, np.int32),
        ],
        n // lanes,
        defines={"LANES": lanes},
        scalars=[np.int32(steps), np.uint32(3)],
    )
    np.testing.assert_array_equal(out[2].view(np.uint32), out[4].view(np.uint32))
    np.testing.assert_array_equal(out[3].view(np.uint32), out[5].view(np.uint32))
    assert out[6][0] == out[6][1] > 0
    assert not np.array_equal(out[2], start_sum)


@pytest.mark.parametrize("lanes", WIDTHS)
def test_sin_cos_lanes_match_scalar(lanes: int) -> None:
    rng = np.random.default_rng(2)
    x = rng.uniform(-4 * np.pi, 4 * np.pi, 4096).astype(np.float32)
    edges = np.float32([0.0, -0.0, np.pi / 4, -np.pi / 4, np.pi / 2, np.pi, 2 * np.pi, 4 * np.pi, -4 * np.pi, 1e-30])
    x[: len(edges)] = edges
    same_bits(*run("sincos_k", [x], len(x), 2, lanes))


@pytest.mark.parametrize("lanes", WIDTHS)
def test_atan2pi_and_log1p_lanes_match_scalar(lanes: int) -> None:
    """atan2pi_poly_l and acospi_poly_l: every octant, the reduction's border, axes and signed
    zeros, cosines of +-1 (acospi's inputs in [-1, 1]); log1p_poly_l on [-1, 0] (Beckmann's
    log1p(-u)), -1 included."""
    rng = np.random.default_rng(4)
    d = unit_vectors(rng, 4096)
    y, x = d[:, 0].copy(), d[:, 2].copy()
    t8 = np.float32(np.tan(np.pi / 8))
    edges = [(0, 1), (0, -1), (1, 0), (-1, 0), (-0.0, -1), (0, -0.0), (0, 0), (t8, 1), (-1, -t8), (1, 1), (1e-30, -1)]
    y[: len(edges)], x[: len(edges)] = zip(*edges, strict=True)
    same_bits(*run("atan2pi_k", [y, x], len(x), 3, lanes))


@pytest.mark.parametrize("lanes", WIDTHS)
def test_warps_lanes_match_scalar(lanes: int) -> None:
    """Concentric disk, frame, cosine hemisphere and triangle warps, with the edge inputs:
    the disk centre, u = 0 and u = 1 (clamped), NaN (clamped to 0), the poles of make_frame."""
    rng = np.random.default_rng(3)
    n = 8192
    ux, uy = rng.random(n, dtype=np.float32), rng.random(n, dtype=np.float32)
    normals = unit_vectors(rng, n)
    edge_u = [(0.5, 0.5), (0.0, 0.0), (1.0, 1.0), (1.0, 0.0), (np.nan, 0.3), (0.3, 0.3), (0.5, 0.9), (0.9, 0.5)]
    for i, (a, b) in enumerate(edge_u):
        ux[i], uy[i] = a, b
    poles = [(0, 0, 1), (0, 0, -1), (0, 0, -0.0), (1, 0, 0), (0, -1, 0), (0, 1e-8, -1), (1e-20, 0, 1), (0.6, 0.8, 0)]
    normals[8:16] = np.float32(poles)
    out_lanes, scalar = run("warps_k", [ux, uy, normals], n, 12, lanes)
    same_bits(out_lanes, scalar)
    warps = np.delete(out_lanes, [2, 3, 4], axis=1)  # columns 2-4 frame the raw u, NaN included
    assert np.isfinite(warps).all()


@pytest.mark.parametrize("lanes", WIDTHS)
def test_numerics_lanes_match_scalar(lanes: int) -> None:
    """next_float_up/down on the special values, offset_ray_origin on both sides of the surface
    at tiny and huge scales, normalize of zero, subnormal, tiny and huge vectors."""
    rng = np.random.default_rng(4)
    n = 4096
    v = (rng.normal(size=n) * 10.0 ** rng.integers(-30, 30, n)).astype(np.float32)
    specials = [0.0, -0.0, np.inf, -np.inf, np.nan, 1e-45, -1e-45, np.finfo(np.float32).max, -1.0, 1.0]
    v[: len(specials)] = specials
    scale = (10.0 ** rng.integers(-20, 20, (n, 1))).astype(np.float32)
    p = (rng.normal(size=(n, 3)) * scale).astype(np.float32)
    p[:6] = [(0, 0, 0), (1e-40, 0, 0), (1e-22, 1e-22, 0), (1e30, -1e30, 1e30), (3e38, 0, 0), (0, -0.0, 0)]
    perr = (np.abs(p) * 2**-20).astype(np.float32)
    ng = unit_vectors(rng, n)
    w = unit_vectors(rng, n)
    out_lanes, scalar = run("numerics_k", [v, p, perr, ng, w], n, 8, lanes)
    same_bits(out_lanes, scalar)


@pytest.mark.parametrize("lanes", WIDTHS)
def test_optics_lanes_match_scalar(lanes: int) -> None:
    """reflect_dir, refract_dir (total internal reflection included) and fresnel_dielectric on
    random directions and indices, from both sides, at normal and grazing incidence."""
    rng = np.random.default_rng(6)
    n = 4096
    normal = unit_vectors(rng, n)
    d = unit_vectors(rng, n)
    d[:4] = -normal[:4]  # normal incidence
    d[4:8] = np.cross(normal[4:8], unit_vectors(rng, 4))  # grazing (perpendicular to n)
    d[4:8] /= np.linalg.norm(d[4:8], axis=1, keepdims=True)
    eta = rng.choice([1.0 / 1.5, 1.5, 1.0, 1.0 / 2.4, 1.33], n).astype(np.float32)
    out_lanes, scalar = run("optics_k", [d.astype(np.float32), normal.astype(np.float32), eta], n, 8, lanes)
    same_bits(out_lanes, scalar)
    assert 0 < scalar[:, 6].mean() < 1  # some rays refract, some are totally reflected


@pytest.mark.parametrize("lanes", WIDTHS)
def test_microfacet_lanes_match_scalar(lanes: int) -> None:
    """GGX's and Beckmann's D, G1 and samplers (DEFINE_GGX, DEFINE_BECKMANN) and the conductor's
    Fresnel term (channel by channel) at the lanes' width give the scalar functions' bits: random directions on both
    sides of n and of h, h = n, roughness from 1e-9 (clamped) to 1, u = 0, 1 and NaN, cosines
    beyond [0, 1], the conductors' indices and extreme ones."""
    rng = np.random.default_rng(7)
    n = 4096
    normal, h, v = unit_vectors(rng, n), unit_vectors(rng, n), unit_vectors(rng, n)
    h[:16] = normal[:16]  # the lobe's peak
    v[16:32] = -v[16:32]
    alpha = (10.0 ** rng.uniform(-4, 0, n)).astype(np.float32)
    alpha[:8] = [1e-9, 1e-7, 1e-3, 1.0, 0.5, 1e-9, 1.0, 0.2]
    u = rng.random(n, dtype=np.float32)
    u[:6] = [0.0, 1.0, np.nan, 0.5, 1e-30, np.nextafter(np.float32(1), np.float32(0))]
    eta = rng.uniform(0.05, 3.0, (n, 3)).astype(np.float32)
    k = rng.uniform(0.0, 8.0, (n, 3)).astype(np.float32)
    eta[:4], k[:4] = [(0.14, 0.37, 1.44), (1e-3, 1e-3, 1e-3), (99, 99, 99), (1.5, 1.5, 1.5)], [(3.98, 2.39, 1.6), (0, 0, 0), (99, 0, 1e-3), (0, 0, 0)]  # fmt: skip
    out_lanes, scalar = run("microfacet_k", [normal, h, v, alpha, u, eta, k], n, 13, lanes)
    same_bits(out_lanes, scalar)
    assert np.isfinite(scalar).all()
    for d, g1 in ((0, 1), (8, 9)):  # both sides exercised (Beckmann's D underflows more often)
        assert (scalar[:, d] > 0).mean() > 0.05 and (scalar[:, g1] == 0).mean() > 0.3
    assert ((scalar[:, 9] > 0) & (scalar[:, 9] < 1)).any() and (scalar[:, 9] == 1).any()  # the fit, its exact 1


def sized(path: Path, width: int, height: int) -> clrender.Scene:
    scene = clrender.load(path)
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=width, height=height))


# Every test compares the scalar form with 8 lanes; the ones that pass ALL_WIDTHS add 16 (on AVX2
# PoCL splits its float16 in two: slower to build, so only where 16 lanes change the layout).
WIDTHS_8 = (1, 8)
ALL_WIDTHS = (1, 8, 16)


def scalar_reference(scene: clrender.Scene, method: str = "path"):
    """The method's scalar kernel compiled without optimisation (clrender.testing.unoptimised_device):
    the reference these tests compare the lanes with (each of them builds one)."""
    return make_renderer(scene, method, lanes=1, device=unoptimised_device())


def renderers(scene: clrender.Scene, *, widths=ALL_WIDTHS) -> list:
    """The path tracer at each width, all on one device scene (the first renders in scalar form,
    from scalar_reference where it is width 1)."""
    first = scalar_reference(scene) if widths[0] == 1 else make_renderer(scene, "path", lanes=widths[0])
    return [first, *(make_renderer(scene, "path", lanes=w, device_scene=first.dscene) for w in widths[1:])]


@pytest.mark.parametrize("name", ["scenes/cornell_caustic.toml", "tests/data/mitsuba/conductors.xml"])
def test_unoptimised_scalar_references_give_the_optimised_bits(name: str) -> None:
    """scalar_reference's unoptimised kernel renders the optimised scalar kernel's image and ray
    count (glass, mirrors, rough and smooth conductors, plastics), and so does 16 lanes."""
    path = REPO / name
    scene = clrender.load(path, defines={"res": "24"}) if path.suffix == ".xml" else sized(path, 23, 17)
    reference = scalar_reference(scene)
    rs = [reference, *(make_renderer(scene, "path", lanes=w, device_scene=reference.dscene) for w in (1, 16))]
    assert "-cl-opt-disable" in reference.program.options and "-cl-opt-disable" not in rs[1].program.options
    images = [r.render(spp=6, seed=5) for r in rs]
    assert all(np.array_equal(images[0], img) for img in images[1:])
    assert len({r.stats.rays for r in rs}) == 1 and images[0].mean() > 0.01


def same_images(scene: clrender.Scene, spp: int, seed: int, *, widths=WIDTHS_8) -> np.ndarray:
    """Renders at every width, asserts the images and ray counts equal, returns the image."""
    rs = renderers(scene, widths=widths)
    images = [r.render(spp=spp, seed=seed) for r in rs]
    for r, img in zip(rs[1:], images[1:], strict=True):
        assert np.array_equal(images[0], img), f"lanes={r.image_kernel.pixels_per_item} differs from lanes=1"
        assert r.stats.rays == rs[0].stats.rays
    assert np.isfinite(images[0]).all()
    return images[0]


@pytest.mark.parametrize("sampler", ["independent", "stratified", "sobol"])
def test_widths_give_the_same_image(sampler: str) -> None:
    """37 x 29 pixels (not a multiple of 8 or 16) and 3 + 5 samples in two passes: every lane
    walks its pixel's samples, partial work-items included; every width gives the same bits."""
    scene = sized(REPO / "scenes/cornell.toml", 37, 29)
    scene = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, sampler=sampler))
    rs = renderers(scene)
    assert [r.image_kernel.defines.get("LANE_LAMBERT", False) for r in rs] == [False, True, True]
    assert [r.stats.kernel for r in rs] == ["render_path", "render_path, 8 lanes", "render_path, 16 lanes"]
    for r in rs:
        r.render(spp=3, seed=11)
    images = [r.render(spp=8, seed=5) for r in rs]
    assert all(np.array_equal(images[0], img) for img in images[1:])
    assert len({r.stats.rays for r in rs}) == 1
    assert np.isfinite(images[0]).all() and images[0].mean() > 0.05
    # One sample per pixel: camera rays through the pixel centres (film.cl's sampler -1).
    ones = [r.render(spp=1, seed=4) for r in rs]
    assert all(np.array_equal(ones[0], img) for img in ones[1:])


ORDER_SRC = r"""
__kernel void order_k(__global int* seen, int run) {
    int i = film_order((int)get_global_id(0), run);
    if (i >= 0 && i < (int)get_global_size(0)) atomic_inc(&seen[i]);
    else atomic_inc(&seen[get_global_size(0)]);  // out of the launch: a bug
}
"""


@pytest.mark.parametrize("items, run", [(64, 16), (960, 16), (1024, 16), (4160, 16), (14400 // 64 * 64, 64), (448, 64)])
def test_film_order_deals_every_item_once(device, items: int, run: int) -> None:
    """kernels/film.cl film_order (CPU devices: FILM_STRIPES): a permutation of the launch's
    items, so every pixel and tile is rendered by exactly one work-item."""
    seen = run_kernel(ORDER_SRC, ["film.cl"], "order_k", [np.zeros(items + 1, np.int32)], items,
                      scalars=[np.int32(run)])[0]  # fmt: skip
    assert (seen[:items] == 1).all() and seen[items] == 0
    assert device.defines.get("FILM_STRIPES") == (16 if device.is_cpu else None)


def test_striped_film_order_gives_every_width_the_same_image(monkeypatch) -> None:
    """At 120 x 96 the launch has enough runs (45 of 16 tiles, 180 of 64 pixels) that film_order
    permutes them: one pixel per work-item and 16 lanes still give the same bits, and the same
    as the film in order (FILM_STRIPES off)."""
    scene = sized(REPO / "scenes/cornell.toml", 120, 96)
    image = same_images(scene, 2, 3, widths=(1, 16))
    assert image.mean() > 0.05
    if not get_device().is_cpu:
        return
    defines = device_module.Device.defines.fget
    monkeypatch.setattr(device_module.Device, "defines", property(lambda d: {**defines(d), "FILM_STRIPES": None}))
    for lanes in (1, 16):
        in_order = make_renderer(scene, "path", lanes=lanes)
        assert not any(o.startswith("-DFILM_STRIPES") for o in in_order.program.options)
        assert np.array_equal(in_order.render(spp=2, seed=3), image)


@pytest.mark.parametrize(("lanes", "tiles"), [(16, 1), (16, 3), (16, 32), (8, 4)])
def test_pixel_queue_gives_every_pixel_its_samples(monkeypatch, lanes: int, tiles: int) -> None:
    """Work-items of `tiles` tiles (kernels/lanes.cl's pixel queue: a lane whose pixel is done
    takes the next) on 37 x 29 pixels, whose tiles run past the right and bottom edges (80
    tiles of 4 x 4, 150 of 4 x 2), so that but for one tile a work-item the last work-item is
    short. Every pixel gets its samples in index order on one lane, so the image and the ray
    count are the scalar form's, after a first pass too."""
    scene = sized(REPO / "scenes/cornell_caustic.toml", 37, 29)
    scalar = scalar_reference(scene)
    monkeypatch.setattr(path_method, "film_queue_tiles", lambda film_tiles, units: tiles)
    queued = make_renderer(scene, "path", lanes=lanes, device_scene=scalar.dscene)
    assert queued.pixel_tiles == tiles and queued.image_kernel.defines["PIXEL_QUEUE"]
    for r in (scalar, queued):
        r.render(spp=2, seed=7)
    images = [r.render(spp=5, seed=7) for r in (scalar, queued)]
    assert np.array_equal(images[0], images[1])
    assert queued.stats.rays == scalar.stats.rays
    assert images[0].mean() > 0.05


@pytest.mark.parametrize("units", [1, 2, 16, 64])
def test_small_films_keep_every_compute_unit_busy(units: int) -> None:
    """film_queue_tiles: the longest queue (up to PIXEL_TILES) whose work-groups still number
    GROUPS_PER_UNIT per compute unit, else one tile a work-item; so a 32 x 32 film at 16 lanes
    (64 tiles: at 16 a work-item, one work-group of 4) gives two cores 8 work-groups. Lane
    kernels without the queue (Whitted's) take LANE_GROUP work-items a group too."""
    per_group = LANE_GROUP
    wanted = path_method.GROUPS_PER_UNIT * units

    def groups(film_tiles: int, tiles: int) -> int:
        items = -(-film_tiles // tiles)
        return -(-items // per_group)

    for film_tiles in [1, 5, 63, 64, 80, 100, 1024, 4096, 65536]:
        tiles = path_method.film_queue_tiles(film_tiles, units)
        assert 1 <= tiles <= path_method.PIXEL_TILES
        assert tiles == 1 or groups(film_tiles, tiles) >= wanted
        assert tiles == path_method.PIXEL_TILES or groups(film_tiles, tiles + 1) < wanted
    assert path_method.film_queue_tiles(4096, 2) == 16 and path_method.film_queue_tiles(1, 2) == 1
    r = make_renderer(sized(REPO / "scenes/cornell.toml", 32, 32), "path", lanes=16)
    if r.device.info.compute_units == 2:
        assert r.pixel_tiles == 2 and r.global_size[0] // r.local_size[0] == 8
    # Whitted's camera packets, one tile a work-item: 64 work-items, 16 work-groups (not one of 64).
    w = make_renderer(sized(REPO / "scenes/cornell_whitted.toml", 32, 32), "whitted", lanes=16)
    assert w.local_size == (LANE_GROUP,) and w.global_size[0] // w.local_size[0] == 16


def test_two_sided_materials() -> None:
    """Two-sided walls and a two-sided light (both sides active) go the same way at every width."""
    scene = sized(REPO / "scenes/cornell.toml", 24, 24)
    mats = [dataclasses.replace(m, two_sided=True) for m in scene.materials]
    same_images(dataclasses.replace(scene, materials=mats), 8, 2)


# Every feature of the scalar tracer on the lane kernel: spheres (glass, mirror), planes,
# textures, point and directional lights, environment maps, motion blur, thin lenses, glossy
# and Phong lobes, sphere lights, media-free Whitted scenes, the hard numerical cases.
FEATURE_SCENES = [
    "cornell_caustic.toml",
    "cornell_whitted.toml",
    "textured_box.toml",
    "spheres.toml",
    "env_sphere.toml",
    "distributed.toml",
    "checker_floor.toml",
    "transparent_grids.toml",
    "hard/smallpt_walls.toml",
    "hard/glass_box_on_wall.toml",
    "hard/sliver_fan_grazing.toml",
]


@pytest.mark.parametrize("name", FEATURE_SCENES)
def test_every_scene_renders_the_same_at_every_width(name: str) -> None:
    scene = sized(REPO / "scenes" / name, 21, 19)
    img = same_images(scene, 3, 7)
    assert img.max() > 0


@pytest.mark.parametrize(
    "shapes",
    [[], [{"type": "plane", "point": [0, -1, 0], "normal": [0, 1, 0], "material": "grey"}]],
    ids=["nothing", "plane alone"],
)
def test_scenes_without_a_tree(shapes: list) -> None:
    """No triangle or sphere (an empty BVH): the packets skip the tree at every width."""
    d = {
        "camera": {"eye": [0, 0, 3], "look_at": [0, -0.5, 0], "up": [0, 1, 0], "fov": 60, "width": 19, "height": 13},
        "render": {"method": "path", "background": [0.4, 0.5, 0.6]},
        "materials": {"grey": {"kd": [0.5, 0.5, 0.5]}},
        "shapes": shapes,
        "lights": [{"type": "point", "position": [0, 2, 0], "intensity": [5, 5, 5]}],
    }
    img = same_images(clrender.load_dict(d), 4, 1)
    assert img.min() > 0


@pytest.mark.parametrize(
    "name, lambert, lane_lights, specular",
    [
        ("scenes/cornell.toml", True, True, False),  # Lambertian walls, a triangle light
        ("scenes/cornell_caustic.toml", True, True, True),  # and a glass and a mirror sphere
        ("scenes/cornell_whitted.toml", True, True, False),  # Whitted materials, a point light
        ("scenes/spheres.toml", True, True, False),  # Lambertian tiles, point and directional lights
        ("tests/data/mitsuba/materials.xml", True, True, True),  # glass, a mirror, a rough metal
        ("tests/data/mitsuba/conductors.xml", True, True, True),  # a smooth conductor: a specular vertex
        ("tests/data/mitsuba/sheets.xml", True, False, True),  # spot lights: light samples lane by lane; a thin pane
        ("scenes/textured_box.toml", True, True, False),  # a textured kd: its texture lane by lane in the vector vertex
        ("scenes/env_sphere.toml", True, True, False),  # spheres, and a quad of textured kd
        ("scenes/distributed.toml", False, True, False),  # moving spheres: every lane alone
        ("scenes/hard/smallpt_walls.toml", True, True, False),  # Lambertian spheres alone, a point light
    ],
)
def test_vector_vertices_where_they_apply(device, name: str, lambert: bool, lane_lights: bool, specular: bool) -> None:
    """Vector Lambertian vertices wherever a MAT_LAMBERT triangle or sphere (kd constant or
    textured) is and nothing moves; their
    light samples in vector form where every light is a point, directional or (untextured)
    triangle area light; vector specular vertices where a smooth dielectric, a thin sheet or a
    mirror (a conductor's or plain) is hit as well."""
    path = REPO / name
    dscene = upload(device, clrender.load(path, defines={"res": "8"}) if path.suffix == ".xml" else clrender.load(path))
    assert path_method.lambert_lanes(dscene) == lambert
    assert path_method.vector_lights(dscene) == lane_lights
    assert path_method.specular_lanes(dscene) == specular


SPHERE_CASES = {
    # Lambertian spheres between Lambertian walls, under the box's triangle light.
    "beside triangles": ({}, ["area"]),
    # No triangle at all: point and directional lights only.
    "no triangles": ({"walls": False}, ["point", "directional"]),
    # A checkered sphere (texture_surface's sphere uv, lane by lane) under a spot light (light
    # samples lane by lane on lane_surface_hit's record), seen from inside a two-sided one.
    "textured, spot-lit, from inside": ({"textured": True, "inside": True}, ["spot"]),
    # An emitting sphere is an area light: its hits stay path_vertex's.
    "beside a sphere light": ({"sphere_light": True}, ["point"]),
    # Planes: a checkered floor under the box (plane_uv, lane by lane) and an emitting one above
    # it, no light: its hits weigh 1, though the box's light is triangle 0.
    "on planes": ({"planes": True}, ["area"]),
}


def sphere_scene(walls: bool = True, textured: bool = False, inside: bool = False, sphere_light: bool = False,
                 planes: bool = False, *, lights: list) -> clrender.Scene:  # fmt: skip
    """The Cornell box (or nothing) with two Lambertian spheres and the lights named."""
    base = clrender.load(REPO / "scenes/cornell.toml")
    d = {
        "camera": {"eye": [0, 0, 3.9], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov": 39.3, "width": 23, "height": 17},
        "render": {"method": "path", "max_depth": 6, "background": [0.2, 0.25, 0.3]},
        "materials": {
            "white": {"kd": 0.7},
            "blue": {"kd": [0.2, 0.3, 0.8], "two_sided": True},
            "checker": {"kd": {"procedural": "checker", "checks": 4, "scale": 1, "colors": [0.1, 0.8]}},
            "lamp": {"kd": 0.0, "emission": [4, 4, 3]},
        },
        "shapes": [
            {
                "type": "sphere",
                "center": [-0.4, -0.6, -0.2],
                "radius": 0.4,
                "material": "checker" if textured else "white",
            },
            {"type": "sphere", "center": [0.45, -0.7, 0.3], "radius": 0.3, "material": "blue"},
        ],
        "lights": [],
    }
    if inside:  # the camera inside a big two-sided sphere, the other shapes with it
        d["shapes"].append({"type": "sphere", "center": [0, 0, 0.8], "radius": 3.5, "material": "blue"})
    if sphere_light:
        d["shapes"].append({"type": "sphere", "center": [0, 0.5, 0.2], "radius": 0.15, "material": "lamp"})
    if planes:
        d["materials"]["sky"] = {"kd": 0.3, "emission": [0.5, 0.6, 0.8], "two_sided": True}
        d["shapes"] += [
            {"type": "plane", "point": [0, -1.2, 0], "normal": [0, 1, 0], "material": "checker"},
            {"type": "plane", "point": [0, 1.5, 0], "normal": [0, -1, 0], "material": "sky"},
        ]
    light = {
        "point": {"type": "point", "position": [0.3, 0.8, 0.5], "intensity": [3, 3, 3]},
        "directional": {"type": "directional", "direction": [-0.3, -1, -0.4], "irradiance": [1, 1, 0.9]},
        "spot": {
            "type": "spot",
            "position": [0, 0.9, 0.5],
            "look_at": [0, -1, 0],
            "intensity": [8, 8, 8],
            "cutoff_angle": 35,
        },  # fmt: skip
    }
    d["lights"] = [light[k] for k in lights if k != "area"]
    scene = clrender.load_dict(d)
    if walls:  # the box's walls and its light (its quads; not its boxes), around the spheres
        offset = len(scene.materials)
        meshes = [dataclasses.replace(m, material=m.material + offset) for m in base.meshes if len(m.positions) == 2]
        if planes:  # the light first: triangle 0 is an area light's
            meshes.sort(key=lambda m: -scene_materials_emission(base, m.material - offset))
        scene = dataclasses.replace(scene, materials=[*scene.materials, *base.materials], meshes=meshes)
    return scene


def scene_materials_emission(scene: clrender.Scene, material: int) -> float:
    return float(np.max(scene.materials[material].emission))


@pytest.mark.parametrize("case", list(SPHERE_CASES))
def test_lambertian_spheres_in_vector_form(device, case: str) -> None:
    """Lambertian spheres (lambert_hits: any sphere that is no area light) and planes shade in
    the vector vertex: beside triangles, with no triangle at all, textured under a spot light
    and seen from inside, beside an emitting sphere, on a checkered plane under an emitting one.
    Every width renders the scalar image bit for bit."""
    options, lights = SPHERE_CASES[case]
    scene = sphere_scene(**options, lights=lights)
    dscene = upload(device, scene)
    assert path_method.lambert_lanes(dscene) and path_method.lambert_spheres(dscene)
    assert path_method.lambert_planes(dscene) == options.get("planes", False)
    assert bool(dscene.defines.get("HAS_TRIANGLES")) == options.get("walls", True)
    img = same_images(scene, 6, 5, widths=ALL_WIDTHS)
    assert img.mean() > 0.01


def test_sphere_lanes_only_where_a_sphere_is_lambertian(device) -> None:
    """The vector vertex is compiled for sphere hits only where some sphere that is no light
    is Lambertian: not for the caustic box's glass and mirror, nor for an emitting sphere."""
    caustic = upload(device, clrender.load(REPO / "scenes/cornell_caustic.toml"))
    assert path_method.lambert_lanes(caustic) and not path_method.lambert_spheres(caustic)
    lit = sphere_scene(sphere_light=True, lights=["area"])
    lamp = next(i for i, m in enumerate(lit.materials) if m.name == "lamp")
    only_lamp = dataclasses.replace(lit, spheres=[sp for sp in lit.spheres if sp.material == lamp])
    assert not path_method.lambert_spheres(upload(device, only_lamp))
    assert path_method.lambert_spheres(upload(device, lit))


def test_specular_materials() -> None:
    """MAT_SPECULAR: delta lobes only, untextured, not emitting."""
    base = clrender.scene.Material("m", np.zeros(3), np.zeros(3), 1.0, np.full(3, 0.9), np.zeros(3), 1.5, np.zeros(3))
    glass = dataclasses.replace(base, fresnel=True, kt=np.ones(3))
    conductor = dataclasses.replace(base, eta=np.ones(3), k=np.ones(3))  # a mirror times its Fresnel term
    thin = dataclasses.replace(base, thin=True, kt=np.ones(3), two_sided=True)
    for specular in [base, glass, conductor, thin, dataclasses.replace(thin, kd=np.full(3, 0.5))]:
        assert is_specular(specular) and not is_glossy(specular) and not is_lambert(specular)
    for other in [
        dataclasses.replace(glass, roughness=0.1),  # rough glass
        dataclasses.replace(base, kd=np.full(3, 0.1)),  # a mirror over a diffuse lobe
        dataclasses.replace(conductor, kd=np.full(3, 0.1)),
        dataclasses.replace(base, kt=np.full(3, 0.5)),  # Whitted's kr + kt without Fresnel
        dataclasses.replace(conductor, roughness=0.1),  # rough: MAT_GLOSSY
        dataclasses.replace(glass, emission=np.ones(3)),
        dataclasses.replace(thin, emission=np.ones(3)),
        dataclasses.replace(glass, opacity=0.5),
        dataclasses.replace(thin, opacity=0.5),
        dataclasses.replace(thin, textures={"kr": None}),
        dataclasses.replace(base, kr=np.zeros(3)),  # black: nothing to reflect
    ]:
        assert not is_specular(other)


def test_glossy_materials() -> None:
    """MAT_GLOSSY: untextured, not emitting, and one isotropic microfacet reflection lobe (GGX
    or Beckmann) of constant kr (a conductor's Fresnel term or none), or a plastic, smooth or
    rough."""
    base = clrender.scene.Material("m", np.zeros(3), np.zeros(3), 1.0, np.full(3, 0.9), np.zeros(3), 1.5, np.zeros(3))
    rough = dataclasses.replace(base, roughness=0.2)
    gold = dataclasses.replace(rough, eta=np.array([0.14, 0.37, 1.44]), k=np.array([3.98, 2.39, 1.6]))
    plastic = dataclasses.replace(rough, plastic=True, kd=np.full(3, 0.5), kr=np.full(3, 0.04))
    for glossy in [rough, gold, dataclasses.replace(rough, beckmann=True), plastic,
                   dataclasses.replace(plastic, beckmann=True, nonlinear=True),
                   dataclasses.replace(plastic, roughness=0.0)]:  # fmt: skip
        assert is_glossy(glossy) and not is_specular(glossy) and not is_lambert(glossy)
    for other in [
        base,  # smooth: a delta lobe (MAT_SPECULAR)
        dataclasses.replace(rough, alpha_v=0.05),  # anisotropic
        dataclasses.replace(rough, kd=np.full(3, 0.1)),  # over a diffuse lobe
        dataclasses.replace(rough, ks=np.full(3, 0.1)),  # beside a Phong lobe
        dataclasses.replace(rough, kt=np.full(3, 0.5)),
        dataclasses.replace(rough, fresnel=True, kt=np.ones(3)),  # rough glass
        dataclasses.replace(rough, emission=np.ones(3)),
        dataclasses.replace(plastic, emission=np.ones(3)),
        dataclasses.replace(rough, opacity=0.5),
        dataclasses.replace(rough, kr=np.zeros(3)),  # black: nothing to reflect
        dataclasses.replace(rough, textures={"kr": None}),
        dataclasses.replace(plastic, textures={"kd": None}),
    ]:
        assert not is_glossy(other)


def uv_sphere(center: list, radius: float, n: int = 8, open_rows: int = 0) -> dict:
    """A mesh shape: a latitude-longitude sphere with its radial vertex normals, its top
    `open_rows` rows of faces left out (a bowl)."""
    theta, phi = np.meshgrid(np.linspace(0, np.pi, n + 1), np.linspace(0, 2 * np.pi, 2 * n + 1), indexing="ij")
    normals = np.stack([np.sin(theta) * np.cos(phi), np.cos(theta), np.sin(theta) * np.sin(phi)], -1).reshape(-1, 3)
    cols = 2 * n + 1
    rows = range(open_rows, n)
    tris = [[r * cols + c, (r + 1) * cols + c, r * cols + c + 1] for r in rows for c in range(2 * n)]
    tris += [[r * cols + c + 1, (r + 1) * cols + c, (r + 1) * cols + c + 1] for r in rows for c in range(2 * n)]
    verts = np.asarray(center) + radius * normals
    return {"type": "mesh", "vertices": verts.tolist(), "triangles": tris, "normals": normals.tolist()}


GLOSSY_CASES = {
    # A gold sphere (GGX, the conductor's Fresnel term), a barely rough two-sided mirror
    # (Beckmann, alpha 1e-3) and a one-sided gold bowl of vertex normals (its back seen through
    # its open top) under the box's triangle light; every width.
    "GGX and Beckmann mirrors, triangle light": (
        {},
        ["area"],
        [
            {"type": "roughconductor", "material": "Au", "alpha": 0.3, "distribution": "ggx"},
            {"type": "roughconductor", "alpha": 1e-3, "distribution": "beckmann", "two_sided": True},
        ],
        ALL_WIDTHS,
    ),  # fmt: skip
    # Smooth plastics (a delta coat: light samples see the base alone), one nonlinear and
    # one-sided (the bowl too), the other two-sided and around the camera, under a spot light
    # (light samples lane by lane, on lane_surface_hit's record).
    "smooth plastics, from inside, spot light": (
        {"inside": True},
        ["spot"],
        [
            {"type": "plastic", "nonlinear": True, "diffuse_reflectance": [0.1, 0.5, 0.2]},
            {"type": "plastic", "int_ior": 1.9, "two_sided": True},
        ],
        (1, 8),
    ),  # fmt: skip
    # Rough plastics (Beckmann nonlinear, GGX at alpha 1 two-sided), planes (a checkered floor, an
    # emitting one above), a directional light.
    "rough plastics, planes": (
        {"planes": True},
        ["area", "directional"],
        [
            {
                "type": "roughplastic",
                "distribution": "beckmann",
                "alpha": 0.2,
                "nonlinear": True,
                "diffuse_reflectance": [0.6, 0.2, 0.1],
            },
            {"type": "roughplastic", "distribution": "ggx", "alpha": 1.0, "two_sided": True},
        ],
        (1, 16),
    ),  # fmt: skip
}


@pytest.mark.parametrize("case", list(GLOSSY_CASES))
def test_glossy_surfaces_in_vector_form(device, case: str) -> None:
    """Rough mirrors, conductors and plastics (MAT_GLOSSY) shade in the vector vertex beside
    Lambertian lanes: on spheres, on a one-sided bowl of vertex normals, on planes; the widths
    render the scalar image bit for bit (both lane widths on the first case alone: each width is
    a compile of seconds on a cold cache)."""
    options, lights, glossy, widths = GLOSSY_CASES[case]
    scene = with_materials(
        sphere_scene(**options, lights=lights), glossy[0], glossy[1], {**glossy[0], "two_sided": False}
    )
    dscene = upload(device, scene)
    assert path_method.glossy_lanes(dscene) and path_method.lambert_spheres(dscene)
    assert sum(is_glossy(m) for m in scene.materials) == 3
    img = same_images(scene, 6, 5, widths=widths)
    assert img.mean() > 0.01


def with_materials(
    scene: clrender.Scene, white: dict, blue: dict, bowl: dict, tilt: list | None = None
) -> clrender.Scene:
    """sphere_scene's spheres in materials `white` and `blue` (scene-file tables), and a bowl of
    vertex normals in `bowl` (open at the top, so its inside shows) in front of them, its
    normals tilted by `tilt` (added, then normalised) where given."""
    shape = uv_sphere([0.0, -0.55, -0.5], 0.3, open_rows=3)
    if tilt is not None:
        tilted = np.asarray(shape["normals"]) + np.asarray(tilt)
        shape["normals"] = (tilted / np.linalg.norm(tilted, axis=1, keepdims=True)).tolist()
    made = clrender.load_dict(
        {
            "camera": {"eye": [0, 0, 3], "look_at": [0, 0, 0], "up": [0, 1, 0], "width": 4, "height": 4},
            "materials": {"a": white, "b": blue, "bowl": bowl},
            "shapes": [{**shape, "material": "bowl"}],
            "lights": [],
        }
    )
    names = [m.name for m in scene.materials]  # (the spheres' come first, then the box's own)
    materials = [*scene.materials, made.materials[2]]
    materials[names.index("white")], materials[names.index("blue")] = made.materials[:2]
    meshes = [*scene.meshes, dataclasses.replace(made.meshes[0], material=len(materials) - 1)]
    return dataclasses.replace(scene, materials=materials, meshes=meshes)


def test_thin_sheets_and_smooth_conductors_in_vector_form(device) -> None:
    """Thin dielectric sheets (reflected or passed straight through, on either side of a
    shading normal) and smooth conductors (a mirror times the conductor's Fresnel term) shade in
    the vector specular vertex: a tinted thin sphere, a copper sphere, a one-sided gold bowl of
    vertex normals, in the Cornell box; a thin bowl instead, its normals tilted so that many
    views fall below them, with a point light. The widths render the scalar image bit for bit."""
    thin = {"type": "thindielectric", "int_ior": 1.6, "specular_transmittance": [0.9, 0.6, 0.3]}
    copper = {"type": "conductor", "material": "Cu"}
    gold_bowl = {"type": "conductor", "material": "Au", "two_sided": False}
    for bowl, lights, widths, tilt in (
        (gold_bowl, ["area"], (1, 16), None),
        (thin, ["area", "point"], (1, 8), [1.2, 0, 0.8]),
    ):
        scene = with_materials(sphere_scene(lights=lights), thin, copper, bowl, tilt)
        dscene = upload(device, scene)
        assert path_method.specular_lanes(dscene) and path_method.lambert_lanes(dscene)
        assert sum(is_specular(m) for m in scene.materials) == 3
        assert {"HAS_THIN", "HAS_CONDUCTORS"} <= {k for k, v in dscene.defines.items() if v}
        img = same_images(scene, 6, 5, widths=widths)
        assert img.mean() > 0.01


def test_vector_vertices_mix_with_lane_by_lane_ones(device) -> None:
    """The caustic box: walls (Lambertian triangles) in vector form, the glass and mirror spheres
    lane by lane, in one work-item; the image is the scalar one."""
    scene = sized(REPO / "scenes/cornell_caustic.toml", 24, 24)
    assert path_method.lambert_lanes(upload(device, scene))
    for depth in (3, 64):
        settings = dataclasses.replace(scene.settings, max_depth=depth)
        same_images(dataclasses.replace(scene, settings=settings), 4, depth, widths=ALL_WIDTHS)


def test_lane_width_by_device(device) -> None:
    """GPUs one path per work-item; CPU devices the CPU's width (16 with AVX-512, else 8)."""
    r = make_renderer(sized(REPO / "scenes/cornell.toml", 8, 8), "path")
    expected = cpu_lanes(stored_cpu(r.device.device)) if r.device.is_cpu else 1
    assert r.device.lanes == expected
    assert r.image_kernel.pixels_per_item == expected
    assert make_renderer(r.scene, "path", variants=False, device_scene=r.dscene).image_kernel.pixels_per_item == 1
    with pytest.raises(ValueError, match="lanes must be one of 1, 8, 16"):
        make_renderer(r.scene, "path", lanes=4)


def test_lanes_kernel_builds_with_the_library_builtins(device) -> None:
    """Another CPU OpenCL implementation may get the kernel without kernels/builtins.cl's forms."""
    from clrender.program import build

    kernel = path_method.path_kernel(8, True)
    defines = {"HAS_TRIANGLES": True, "HAS_AREA_LIGHTS": True, "INLINE_BUILTINS": False, **kernel.defines}
    assert build(device, [kernel.entry], defines).program is not None


def test_lanes_with_several_lights() -> None:
    """A second, dimmer area light of another colour: lanes pick their lights one by one."""
    scene = sized(REPO / "scenes/cornell.toml", 24, 24)
    light = next(m for m in scene.meshes if scene.materials[m.material].emission.max() > 0)
    second = dataclasses.replace(scene.materials[light.material], name="second", emission=np.array([0.5, 2.0, 4.0]))
    lowered = dataclasses.replace(
        light, positions=light.positions - np.float32([0.0, 0.6, 0.0]), material=len(scene.materials)
    )
    scene = dataclasses.replace(scene, materials=[*scene.materials, second], meshes=[*scene.meshes, lowered])
    assert len(upload(get_device(), scene).arrays.lights) == 2
    same_images(scene, 8, 4)


def test_lanes_without_lights() -> None:
    """No emitter: only the background, through the box's open front, lights the walls. The
    kernel builds without the area-light buffers and still matches the scalar form."""
    scene = sized(REPO / "scenes/cornell.toml", 24, 24)
    mats = [dataclasses.replace(m, emission=np.zeros(3)) for m in scene.materials]
    settings = dataclasses.replace(scene.settings, background=np.array([0.5, 0.6, 0.7]))
    scene = dataclasses.replace(scene, materials=mats, settings=settings)
    assert not upload(get_device(), scene).defines.get("HAS_AREA_LIGHTS")
    assert same_images(scene, 8, 6).mean() > 0.01


def test_hide_emitters_at_every_width() -> None:
    """Camera rays pass through the light (lane by lane at depth 0), later bounces see it."""
    scene = sized(REPO / "scenes/cornell.toml", 24, 24)
    scene = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, hide_emitters=True))
    same_images(scene, 4, 3)


@pytest.mark.parametrize("trial", range(4))
def test_lanes_match_path_on_random_variations(trial: int) -> None:
    """Random albedos (black ones included), sides, depths, roulette starts, samplers, a thin
    lens and a moving camera, and (odd trials) a glass sphere among the walls: every width
    stays equal bit for bit."""
    rng = np.random.default_rng(300 + trial)
    name = "cornell_caustic.toml" if trial % 2 else "cornell.toml"
    scene = sized(REPO / "scenes" / name, 20, 17)
    mats = [
        dataclasses.replace(
            m, kd=rng.uniform(0, 1, 3) if rng.random() > 0.2 else np.zeros(3), two_sided=bool(rng.random() > 0.5)
        )
        if is_lambert(m)
        else m
        for m in scene.materials
    ]
    settings = dataclasses.replace(
        scene.settings,
        max_depth=int(rng.integers(1, 10)),
        rr_depth=int(rng.integers(1, 6)),
        sampler=str(rng.choice(["independent", "stratified", "sobol"])),
    )
    cam = scene.camera
    if trial % 2:
        cam = dataclasses.replace(cam, aperture=0.05, focus_distance=cam.focus_distance or 3.0)
    if trial % 3 == 0:
        cam = dataclasses.replace(cam, end_eye=np.asarray(cam.eye) + np.array([0.05, 0.0, 0.0]))
    scene = dataclasses.replace(scene, materials=mats, settings=settings, camera=cam)
    same_images(scene, 5, trial, widths=ALL_WIDTHS if trial < 2 else WIDTHS_8)


@pytest.mark.parametrize("lights", ["area", "area and point", "textured area and point"])
def test_smooth_mesh_with_textures_elsewhere(icosphere, lights: str) -> None:
    """Vertex normals (a smooth ball, its normals jittered so they differ from the faces'; one
    corner's normal zero) on a Lambertian mesh, a textured wall next to it (HAS_TEXTURES: the
    vector vertex bounds kd and emission as texture_surface does), with a point light beside
    the area light (light samples of both kinds in vector form) and an area light of textured
    emission (light samples lane by lane): every width still renders the same image."""
    rng = np.random.default_rng(7)
    scene = sized(REPO / "scenes/cornell.toml", 23, 21)
    verts, faces = icosphere(2)
    positions = (0.35 * verts[faces] + np.array([0.2, -0.55, 0.1])).astype(np.float64)
    normals = verts[faces] + 0.2 * rng.normal(size=(len(faces), 3, 3))
    normals[0, 0] = 0.0
    ball = clrender.scene.Mesh(positions, normals, None, 0, "ball")
    textured = clrender.load(REPO / "scenes/textured_box.toml")
    wall = next(i for i, m in enumerate(textured.materials) if m.textures)
    mats = [*scene.materials, textured.materials[wall]]
    if lights.startswith("textured"):
        light = next(i for i, m in enumerate(mats) if m.emission.max() > 0)
        mats[light] = dataclasses.replace(mats[light], textures={"emission": textured.materials[wall].textures["kd"]})
    back = dataclasses.replace(scene.meshes[2], material=len(mats) - 1, uvs=np.zeros((2, 3, 2)))
    meshes = [*scene.meshes[:2], back, *scene.meshes[3:], ball]
    extra = []
    if lights != "area":
        extra = [clrender.scene.Light("point", np.array([0.3, 0.5, 0.4]), np.array([0.4, 0.3, 0.2]))]
    scene = dataclasses.replace(scene, materials=mats, meshes=meshes, lights=extra)
    dscene = upload(get_device(), scene)
    assert dscene.defines.get("HAS_VERTEX_NORMALS") and dscene.defines.get("HAS_TEXTURES")
    assert path_method.lambert_lanes(dscene) and path_method.vector_lights(dscene) == (
        lights != "textured area and point"
    )
    same_images(scene, 4, 5, widths=ALL_WIDTHS if lights == "area" else WIDTHS_8)


def test_big_mesh_walks_single_rays_in_packets(icosphere) -> None:
    """A mesh of 5120 triangles (PACKET_SINGLE_RAY: subtrees that one ray of a packet enters are
    walked by bvh.cl alone), diffuse and as glass: every width renders the same image."""
    from clrender.device_scene import SINGLE_RAY_PRIMITIVES

    scene = sized(REPO / "scenes/cornell_caustic.toml", 20, 18)
    verts, faces = icosphere(4)
    assert len(faces) >= SINGLE_RAY_PRIMITIVES
    glass = next(m.material for m in scene.spheres if scene.materials[m.material].fresnel)
    white = next(i for i, m in enumerate(scene.materials) if is_lambert(m) and not m.is_emitter)
    for material in (white, glass):
        ball = clrender.scene.Mesh((0.3 * verts[faces] + np.array([0.3, -0.6, 0.2])).astype(np.float64), None, None,
                                   material, "ball")  # fmt: skip
        ball_scene = dataclasses.replace(scene, meshes=[*scene.meshes, ball])
        assert upload(get_device(), ball_scene).defines["PACKET_SINGLE_RAY"]
        same_images(ball_scene, 3, material)


@pytest.mark.parametrize("name", ["orthographic", "shapes", "sheets", "anisotropic", "conductors"])
def test_imported_scenes_render_the_same_at_every_width(name: str) -> None:
    """Mitsuba's plugins through the lanes: an orthographic sensor with a cropped film and
    hide_emitters, disks, cylinders, spot lights, thin sheets, masks, rough glass, anisotropic
    metals, blends."""
    scene = clrender.load(REPO / "tests" / "data" / "mitsuba" / f"{name}.xml", defines={"res": "32"})
    assert same_images(scene, 3, 2, widths=ALL_WIDTHS if name == "orthographic" else WIDTHS_8).max() > 0


@pytest.mark.parametrize(("filter_", "poles", "hide"), [("bilinear", True, False), ("nearest", False, True)])
def test_latlong_environment_at_every_width(filter_: str, poles: bool, hide: bool) -> None:
    """Mitsuba's matpreview (a lat-long environment sampled as a light, a Lambertian triangle
    among rough plastic and a texture): escaped paths take the environment in vector form
    (path.cl environment_arrival_l), lanes on other surfaces draw its light samples together
    (env_samples_l), Lambertian ones in lambert_next_event, at either filter, with and without
    rows on the poles and hide_emitters; every width gives the scalar tracer's bits."""
    root = REPO / "tests" / "data" / "mitsuba" / "mitsuba-data"
    scene = clrender.load(root / "docs" / "scenes" / "bsdf_roughplastic_beckmann.xml", allow_paths=[root / "common"])
    env = dataclasses.replace(scene.environment, filter=filter_, poles=poles)
    settings = dataclasses.replace(scene.settings, hide_emitters=hide)
    scene = dataclasses.replace(scene, camera=scene.camera.resized(21, 15), environment=env, settings=settings)
    defines = make_renderer(scene, "path", lanes=8).image_kernel.defines
    assert defines["LANE_LAMBERT"] and defines["LANE_LIGHTS"]  # the environment in lambert_next_event too
    assert same_images(scene, 3, 5, widths=ALL_WIDTHS).max() > 0


def test_textured_lambert_seen_from_inside(tmp_path) -> None:
    """A textured kd in the vector vertex (texture_surface lane by lane): a two-sided checkered
    box mapped by its faces (uv_mapping "box", which reads the outward normal's sign) seen
    from inside, so every hit is on a back side; every width gives the scalar tracer's bits."""
    path = tmp_path / "inside.toml"
    path.write_text(
        "[camera]\neye = [0.2, 0.1, 0.3]\nlook_at = [1, -0.5, -1]\nfov = 80\nwidth = 21\nheight = 17\n"
        '[materials.checks]\nkd = { procedural = "checker", checks = 4, colors = [0.2, 0.8] }\ntwo_sided = true\n'
        '[[shapes]]\ntype = "box"\nmin = [-1, -1, -1]\nmax = [1, 1, 1]\nmaterial = "checks"\nuv_mapping = "box"\n'
        '[[lights]]\ntype = "point"\nposition = [0, 0.5, 0]\nintensity = [2, 2, 2]\n'
    )
    scene = clrender.load(path)
    assert make_renderer(scene, "path", lanes=8).image_kernel.defines["LANE_LAMBERT"]
    img = same_images(scene, 4, 3)
    assert img.std() > 0.05 * img.mean()  # the checks show


# Whitted and distributed ray tracing on the lane core (kernels/whitted.cl: camera rays as packets).
WHITTED_SCENES = ["cornell_whitted", "cornell_caustic", "two_mirrors", "transparent_grids", "env_sphere",
                  "hard/smallpt_walls"]  # fmt: skip


# Whitted on six scenes; distributed and SPPM (the same packet code) where they differ from it:
# jittered rays, a thin lens and motion, glass media, visible points.
CAMERA_LANE_CASES = (
    [("whitted", name) for name in WHITTED_SCENES]
    + [("distributed", name) for name in ("distributed", "hard/glass_box_on_wall")]
    + [("sppm", name) for name in ("cornell_caustic", "textured_box")]
)
# 16-lane packets (another packet layout and film tile) on one case of each method's families
# of features; the others compare the scalar kernel with 8 lanes (each width a build of its own).
CAMERA_LANE_WIDTHS = {
    case: ALL_WIDTHS
    for case in [("whitted", "cornell_caustic"), ("whitted", "transparent_grids"), ("whitted", "env_sphere"),
                 ("distributed", "distributed"), ("sppm", "textured_box")]
}  # fmt: skip


@pytest.mark.parametrize(("method", "name"), CAMERA_LANE_CASES)
def test_camera_packet_widths_give_the_same_image(method: str, name: str) -> None:
    """Whitted, distributed and SPPM's camera pass take each sample's camera rays as packets:
    at 23 x 19 pixels (partial work-items), in two passes, 8 lanes (and 16 in CAMERA_LANE_WIDTHS'
    cases) give the scalar kernel's bits and ray counts (mirrors, glass and its media, masks, an environment map, a thin lens
    and motion blur, smallpt's huge spheres, SPPM's visible points and photon passes)."""
    scene = sized(REPO / f"scenes/{name}.toml", 23, 19)
    widths = CAMERA_LANE_WIDTHS.get((method, name), WIDTHS_8)
    first = scalar_reference(scene, method)
    rs = [first, *(make_renderer(scene, method, lanes=w, device_scene=first.dscene) for w in widths[1:])]
    assert [r.image_kernel.pixels_per_item for r in rs] == list(widths)
    for r in rs:
        r.render(spp=2, seed=7)
    images = [r.render(spp=3, seed=9) for r in rs]
    for r, img in zip(rs[1:], images[1:], strict=True):
        assert np.array_equal(images[0], img), f"{method} lanes={r.image_kernel.pixels_per_item} differs"
        assert r.stats.rays == first.stats.rays
    assert np.isfinite(images[0]).all() and images[0].max() > 0


def test_sixteen_lanes_only_where_the_compiler_targets_avx512(monkeypatch) -> None:
    """16 lanes on AVX-512 hosts whose kernels are compiled for AVX-512; LLVM 14 compiles AMD's
    Zen 4 as znver3 (AVX2): 8 there, as on AVX2 hosts."""
    monkeypatch.setattr(device_module, "_cpu_has_avx512", lambda: True)
    assert cpu_lanes() == 16 and cpu_lanes("skylake-avx512") == 16 and cpu_lanes("x86-64-v4") == 16
    assert cpu_lanes("znver3") == 8 and cpu_lanes("haswell") == 8
    monkeypatch.setattr(device_module, "_cpu_has_avx512", lambda: False)
    assert cpu_lanes() == 8 and cpu_lanes("skylake-avx512") == 8
