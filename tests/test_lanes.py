"""The eight-lane path tracer (kernels/lanes.cl, kernels/path_lanes.cl): every lane function
gives its scalar namesake's bits, and the lanes kernel renders path.cl's image bit for bit."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import clrender
from clrender.device_scene import upload
from clrender.methods import make_renderer
from clrender.methods import path as path_method
from clrender.testing import run_kernel

REPO = Path(__file__).resolve().parents[1]
REQUIRES = ["lanes.cl"]

# Each work-item i takes elements 8 i .. 8 i + 7: lane j of the x8 form and the scalar form of
# element 8 i + j write K floats each, to `lanes` and `scalar`.
SRC = r"""
#define OUT(buf, K, e, c) buf[(e) * (K) + (c)]

__kernel void rand_k(__global const uint* pixel, __global const uint* sample, __global const uint* dim,
                     __global const uint* seeds, __global float* lanes, __global float* scalar) {
    int i = get_global_id(0);
    uint seed = seeds[0];
    float8 r = rand_unit_x8(vload8(i, pixel), vload8(i, sample), vload8(i, dim), seed), su, sv;
    sobol_2d_x8(vload8(i, pixel), vload8(i, sample), vload8(i, dim), seed, &su, &sv);
    for (int j = 0; j < 8; ++j) {
        int e = 8 * i + j;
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
    float8 c, s = sin_cos_small_x8(vload8(i, x), &c);
    for (int j = 0; j < 8; ++j) {
        int e = 8 * i + j;
        float cj, sj = sin_cos_small(x[e], &cj);
        OUT(lanes, 2, e, 0) = lane_f(s, j);
        OUT(lanes, 2, e, 1) = lane_f(c, j);
        OUT(scalar, 2, e, 0) = sj;
        OUT(scalar, 2, e, 1) = cj;
    }
}

__kernel void warps_k(__global const float* ux, __global const float* uy, __global const float* n,
                      __global float* lanes, __global float* scalar) {
    int i = get_global_id(0);
    float8 x = vload8(i, ux), y = vload8(i, uy);
    v3 nv;
    for (int j = 0; j < 8; ++j) v3_set_lane(&nv, j, vload3(8 * i + j, n));
    float8 dx, dy, pdf, b0, b1, b2;
    sample_concentric_disk_x8(x, y, &dx, &dy);
    v3 f = frame_to_world_x8(nv, v3_make(x, y, dx));
    v3 w = sample_cosine_hemisphere_x8(x, y, nv, &pdf);
    sample_triangle_bary_x8(x, y, &b0, &b1, &b2);
    for (int j = 0; j < 8; ++j) {
        int e = 8 * i + j;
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
    float8 x = vload8(i, v);
    float8 up = next_float_up_x8(x), down = next_float_down_x8(x);
    v3 pv, ev, nv, wv;
    for (int j = 0; j < 8; ++j) {
        v3_set_lane(&pv, j, vload3(8 * i + j, p));
        v3_set_lane(&ev, j, vload3(8 * i + j, perr));
        v3_set_lane(&nv, j, vload3(8 * i + j, ng));
        v3_set_lane(&wv, j, vload3(8 * i + j, w));
    }
    v3 o = offset_ray_origin_x8(pv, ev, nv, wv);
    v3 nn = v3_normalize(pv);
    for (int j = 0; j < 8; ++j) {
        int e = 8 * i + j;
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
"""


def same_bits(a: np.ndarray, b: np.ndarray) -> None:
    """Equal bit patterns (NaNs of any payload count as equal)."""
    both_nan = np.isnan(a) & np.isnan(b)
    differ = (a.view(np.uint32) != b.view(np.uint32)) & ~both_nan
    assert not differ.any(), f"{differ.sum()} values differ, first at {np.argwhere(differ)[0]}"


def run(kernel: str, inputs: list[np.ndarray], n: int, k: int):
    lanes = np.zeros(n * k, np.float32)
    scalar = np.zeros(n * k, np.float32)
    out = run_kernel(SRC, REQUIRES, kernel, [*inputs, lanes, scalar], n // 8)
    return out[-2].reshape(n, k), out[-1].reshape(n, k)


def unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v.astype(np.float32)


def test_rand_unit_and_sobol_lanes_match_scalar() -> None:
    rng = np.random.default_rng(1)
    n = 4096
    pixel, sample, dim = (rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32) for _ in range(3))
    pixel[:8] = 0
    sample[:8] = np.uint32(0xFFFFFFFF)
    sample[8:1032] = np.arange(1024)  # the first indices of a progressive Sobol render
    lanes, scalar = np.zeros(3 * n, np.float32), np.zeros(3 * n, np.float32)
    seed = np.array([12345], np.uint32)
    out = run_kernel(SRC, REQUIRES, "rand_k", [pixel, sample, dim, seed, lanes, scalar], n // 8)
    same_bits(out[-2], out[-1])
    assert (out[-2] >= 0).all() and (out[-2] < 1).all()


def test_sin_cos_lanes_match_scalar() -> None:
    rng = np.random.default_rng(2)
    x = rng.uniform(-4 * np.pi, 4 * np.pi, 4096).astype(np.float32)
    edges = np.float32([0.0, -0.0, np.pi / 4, -np.pi / 4, np.pi / 2, np.pi, 2 * np.pi, 4 * np.pi, -4 * np.pi, 1e-30])
    x[: len(edges)] = edges
    same_bits(*run("sincos_k", [x], len(x), 2))


def test_warps_lanes_match_scalar() -> None:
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
    lanes, scalar = run("warps_k", [ux, uy, normals], n, 12)
    same_bits(lanes, scalar)
    warps = np.delete(lanes, [2, 3, 4], axis=1)  # columns 2-4 frame the raw u, NaN included
    assert np.isfinite(warps).all()


def test_numerics_lanes_match_scalar() -> None:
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
    lanes, scalar = run("numerics_k", [v, p, perr, ng, w], n, 8)
    same_bits(lanes, scalar)


def sized(path: Path, width: int, height: int) -> clrender.Scene:
    scene = clrender.load(path)
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=width, height=height))


@pytest.mark.parametrize("sampler", ["independent", "stratified", "sobol"])
def test_lanes_image_is_path_image(sampler: str) -> None:
    """37 x 29 pixels (not a multiple of 8) and 3 + 5 samples in two passes: every lane walks
    its pixel's samples, partial work-items included; both kernels give the same bits."""
    scene = sized(REPO / "scenes/cornell.toml", 37, 29)
    scene = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, sampler=sampler))
    general = make_renderer(scene, "path", variants=False)
    lanes = make_renderer(scene, "path", device_scene=general.dscene)
    assert general.image_kernel is path_method.GENERAL and lanes.image_kernel is path_method.LANES
    assert (general.stats.kernel, lanes.stats.kernel) == ("render_path", "render_path_lanes")
    for r in (general, lanes):
        r.render(spp=3, seed=11)
    a, b = general.render(spp=8, seed=5), lanes.render(spp=8, seed=5)
    assert np.array_equal(a, b)
    assert general.stats.rays == lanes.stats.rays
    assert np.isfinite(b).all() and b.mean() > 0.05
    # One sample per pixel: camera rays through the pixel centres (film.cl's sampler -1).
    assert np.array_equal(general.render(spp=1, seed=4), lanes.render(spp=1, seed=4))


def test_lanes_two_sided_materials() -> None:
    """Two-sided walls and a two-sided light (both sides active) go the same way in both kernels."""
    scene = sized(REPO / "scenes/cornell.toml", 24, 24)
    mats = [dataclasses.replace(m, two_sided=True) for m in scene.materials]
    scene = dataclasses.replace(scene, materials=mats)
    general = make_renderer(scene, "path", variants=False)
    lanes = make_renderer(scene, "path", device_scene=general.dscene)
    assert lanes.image_kernel is path_method.LANES
    assert np.array_equal(general.render(spp=8, seed=2), lanes.render(spp=8, seed=2))


@pytest.mark.parametrize(
    "name", ["cornell_caustic.toml", "cornell_whitted.toml", "textured_box.toml", "spheres.toml", "env_sphere.toml"]
)
def test_lanes_only_for_scenes_they_cover(device, name: str) -> None:
    """Glass, mirrors, spheres, textures, point lights, environment maps: the general kernel."""
    scene = clrender.load(REPO / "scenes" / name)
    assert not path_method.lanes_supported(upload(device, scene), True)


def test_lanes_only_on_cpu_devices(device) -> None:
    dscene = upload(device, clrender.load(REPO / "scenes/cornell.toml"))
    assert path_method.lanes_supported(dscene, True)
    assert not path_method.lanes_supported(dscene, False)


def test_lanes_kernel_builds_with_the_library_builtins(device) -> None:
    """Another CPU OpenCL implementation may get the kernel without kernels/builtins.cl's forms."""
    from clrender.program import build

    defines = {"HAS_TRIANGLES": True, "HAS_AREA_LIGHTS": True, "INLINE_BUILTINS": False, **path_method.LANES.defines}
    assert build(device, [path_method.LANES.entry], defines).program is not None


def test_lanes_with_several_lights() -> None:
    """A second, dimmer area light of another colour: lanes pick their lights one by one."""
    scene = sized(REPO / "scenes/cornell.toml", 24, 24)
    light = next(m for m in scene.meshes if scene.materials[m.material].emission.max() > 0)
    second = dataclasses.replace(scene.materials[light.material], name="second", emission=np.array([0.5, 2.0, 4.0]))
    lowered = dataclasses.replace(
        light, positions=light.positions - np.float32([0.0, 0.6, 0.0]), material=len(scene.materials)
    )
    scene = dataclasses.replace(scene, materials=[*scene.materials, second], meshes=[*scene.meshes, lowered])
    general = make_renderer(scene, "path", variants=False)
    lanes = make_renderer(scene, "path", device_scene=general.dscene)
    assert lanes.image_kernel is path_method.LANES and len(general.dscene.arrays.lights) == 2
    assert np.array_equal(general.render(spp=8, seed=4), lanes.render(spp=8, seed=4))


def test_lanes_without_lights() -> None:
    """No emitter: only the background, through the box's open front, lights the walls. The
    kernel builds without the area-light buffers and still matches path.cl."""
    scene = sized(REPO / "scenes/cornell.toml", 24, 24)
    mats = [dataclasses.replace(m, emission=np.zeros(3)) for m in scene.materials]
    settings = dataclasses.replace(scene.settings, background=np.array([0.5, 0.6, 0.7]))
    scene = dataclasses.replace(scene, materials=mats, settings=settings)
    general = make_renderer(scene, "path", variants=False)
    lanes = make_renderer(scene, "path", device_scene=general.dscene)
    assert lanes.image_kernel is path_method.LANES and not general.dscene.defines.get("HAS_AREA_LIGHTS")
    a, b = general.render(spp=8, seed=6), lanes.render(spp=8, seed=6)
    assert np.array_equal(a, b) and b.mean() > 0.01


@pytest.mark.parametrize("trial", range(6))
def test_lanes_match_path_on_random_variations(trial: int) -> None:
    """Random albedos (black ones included), sides, depths, roulette starts, samplers, a thin
    lens and a moving camera: the two kernels stay equal bit for bit."""
    rng = np.random.default_rng(300 + trial)
    scene = sized(REPO / "scenes/cornell.toml", 20, 17)
    mats = [
        dataclasses.replace(
            m, kd=rng.uniform(0, 1, 3) if rng.random() > 0.2 else np.zeros(3), two_sided=bool(rng.random() > 0.5)
        )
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
    general = make_renderer(scene, "path", variants=False)
    lanes = make_renderer(scene, "path", device_scene=general.dscene)
    assert lanes.image_kernel is path_method.LANES
    assert np.array_equal(general.render(spp=5, seed=trial), lanes.render(spp=5, seed=trial))
