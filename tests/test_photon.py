"""Photon maps: grid lookups against brute force, photon flux bookkeeping, stop criteria, and the
photon methods (photon, photon + final gathering, sppm) against the path tracer."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pyopencl as cl
import pytest

import clrender
from clrender.errors import SceneError
from clrender.methods import make_renderer
from clrender.methods.photon import PhotonRenderer
from clrender.methods.sppm import SPPMRenderer
from clrender.photon_map import (
    MASK_CAUSTIC,
    MASK_DIRECT,
    MASK_INDIRECT,
    PHOTON_CAUSTIC,
    PHOTON_DIRECT,
    PHOTON_INDIRECT,
    GridBuilder,
    oct_decode,
)

REPO = Path(__file__).resolve().parents[1]

MF = cl.mem_flags


@pytest.fixture(scope="module")
def grid(device):
    return GridBuilder(device)


def _dev(device, a):
    return cl.Buffer(device.context, MF.READ_WRITE | MF.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))


def _query(grid, m, pos_sorted, queries, cap=4096):
    """Neighbour lists (sets of sorted-array indices) from the grid and from brute force."""
    dev, q = grid.device, grid.queue
    nq = len(queries)
    qb = _dev(dev, queries.astype(np.float32))
    results = []
    for name in ("grid_query_list", "brute_query_list"):
        out = cl.Buffer(dev.context, MF.READ_WRITE, 4 * nq * cap)
        cnt = cl.Buffer(dev.context, MF.READ_WRITE, 4 * nq)
        k = grid.program.kernel(name)
        if name == "grid_query_list":
            k.set_args(*m.args(), qb, np.uint32(nq), np.uint32(cap), out, cnt)
        else:
            k.set_args(m.pos, np.uint32(m.count), qb, np.uint32(nq), np.uint32(cap), out, cnt)
        cl.enqueue_nd_range_kernel(q, k, (nq,), None)
        lists = np.empty((nq, cap), np.uint32)
        counts = np.empty(nq, np.uint32)
        cl.enqueue_copy(q, lists, out)
        cl.enqueue_copy(q, counts, cnt)
        q.finish()
        assert counts.max() <= cap
        results.append([set(lists[i, : counts[i]].tolist()) for i in range(nq)])
    return results


def test_scan_and_radix_sort_match_numpy(grid, device):
    rng = np.random.default_rng(0)
    for n in (1, 7, 256, 257, 70_001):
        a = rng.integers(0, 1000, n).astype(np.uint32)
        b = _dev(device, a)
        total = grid.scan(b, n)
        out = np.empty_like(a)
        cl.enqueue_copy(device.queue, out, b)
        np.testing.assert_array_equal(out, np.concatenate([[0], np.cumsum(a)[:-1]]).astype(np.uint32))
        assert total == int(a.sum())
    n = 100_000
    keys = rng.integers(0, 1 << 18, n).astype(np.uint32)
    keys[::7] = keys[0]  # many equal keys: the sort must be stable
    kb, vb = grid.sort_pairs(_dev(device, keys), _dev(device, np.arange(n, dtype=np.uint32)), n, 18)
    sk, sv = np.empty_like(keys), np.empty(n, np.uint32)
    cl.enqueue_copy(device.queue, sk, kb)
    cl.enqueue_copy(device.queue, sv, vb)
    order = np.argsort(keys, kind="stable")
    np.testing.assert_array_equal(sv, order)
    np.testing.assert_array_equal(sk, keys[order])


@pytest.mark.parametrize("bits", [None, 10])  # 10: a tiny table, so many cells share a bucket
def test_grid_lookup_is_exactly_the_brute_force_neighbour_set(grid, device, bits):
    rng = np.random.default_rng(1)
    r = 0.05
    cell = 2 * r
    # A cloud with clusters, plus photons exactly on cell borders (the grid counts cells from the
    # cloud's minimum corner, which is the origin point added first).
    pts = [np.zeros((1, 3)), rng.random((6000, 3)), 0.3 + 0.02 * rng.standard_normal((3000, 3))]
    k = rng.integers(0, 10, (2000, 3)).astype(np.float64)
    border = k * cell
    border[:, 1] += rng.random(2000) * 0.9  # on x and z borders, anywhere in y
    pts.append(border)
    pts = np.concatenate(pts).astype(np.float32)
    m = grid.build_from_host(pts, np.ones((len(pts), 4)), np.zeros(len(pts), np.uint32), cell, bits=bits)
    data = m.read(device.queue)
    # Queries: random points, photons themselves, cell corners; radii up to the cell size (3 x 3 x 3).
    qp = np.concatenate([rng.random((300, 3)), data["pos"][rng.integers(0, m.count, 200)], border[:100]])
    radius = np.concatenate([np.full(400, r), rng.uniform(0.0, cell, 200)])
    queries = np.concatenate([qp, radius[:, None]], axis=1).astype(np.float32)
    # Some queries whose radius is exactly the distance to a photon (the boundary case d == r).
    d = np.sqrt(((data["pos"][:50].astype(np.float32) - queries[:50, :3]) ** 2).sum(axis=1, dtype=np.float32))
    queries[:50, 3] = np.minimum(d, np.float32(cell))
    by_grid, by_brute = _query(grid, m, data["pos"], queries)
    assert sum(len(s) for s in by_brute) > 10_000
    for i, (a, b) in enumerate(zip(by_grid, by_brute, strict=True)):
        assert a == b, f"query {i}: grid-only {sorted(a - b)[:5]}, brute-only {sorted(b - a)[:5]}"
    # And the brute-force sets are the float64 truth away from the rounding boundary.
    p64 = data["pos"].astype(np.float64)
    for i in range(0, len(queries), 37):
        d2 = ((p64 - queries[i, :3].astype(np.float64)) ** 2).sum(axis=1)
        r2 = float(queries[i, 3]) ** 2
        sure_in = set(np.flatnonzero(d2 < r2 * (1 - 1e-5)).tolist())
        sure_out = set(np.flatnonzero(d2 > r2 * (1 + 1e-5)).tolist())
        assert sure_in <= by_brute[i] and not (sure_out & by_brute[i])


def test_grid_of_no_photons_returns_nothing(grid):
    m = grid.build_from_host(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0, np.uint32), 0.1)
    by_grid, _ = _query(grid, m, np.zeros((0, 3)), np.array([[0, 0, 0, 0.05]], np.float32))
    assert by_grid == [set()]


def test_octahedral_directions_round_trip(device):
    from clrender.testing import run_kernel

    rng = np.random.default_rng(2)
    v = rng.standard_normal((5000, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:6] = np.vstack([np.eye(3), -np.eye(3)])
    src = """
    __kernel void enc(__global const float4* v, __global uint* out) {
        int i = get_global_id(0);
        out[i] = oct_encode(v[i].xyz);
    }"""
    vin = np.zeros((len(v), 4), np.float32)
    vin[:, :3] = v
    _, bits = run_kernel(src, ["photon_grid.cl"], "enc", [vin, np.zeros(len(v), np.uint32)], len(v))
    back = oct_decode(bits)
    assert np.degrees(np.arccos(np.clip((back * v).sum(axis=1), -1, 1))).max() < 0.01


# ---------------------------------------------------------------------------------------------
# Photon tracing


def sphere_furnace(albedo, *, intensity=1.0, max_depth=8, photons=100_000, res=8):
    """A point light at the centre of a closed diffuse unit sphere, seen from inside."""
    return clrender.load_dict(
        {
            "camera": {"eye": [0, 0, 0], "look_at": [0, 0, -1], "fov": 60, "width": res, "height": res},
            "materials": {"m": {"kd": list(albedo)}},
            "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "material": "m"}],
            "lights": [{"type": "point", "position": [0, 0, 0], "intensity": intensity}],
            "render": {"method": "photon", "max_depth": max_depth, "photons": photons},
        }
    )


def _flux_by_type(renderer, recs, name, emitted):
    m = renderer.tracer.build_map(recs[name], 0.2, emitted=emitted)
    data = m.read(renderer.device.queue)
    watts = data["flux"][:, :3].astype(np.float64) * renderer.tracer.scale / emitted
    types = data["flux"][:, 3].astype(int)
    return {t: watts[types == t].sum(axis=0) for t in (PHOTON_DIRECT, PHOTON_CAUSTIC, PHOTON_INDIRECT)}, data


def test_stored_flux_is_emitted_power_times_bounce_albedo():
    rho = np.array([0.8, 0.5, 0.2])
    depth = 6
    scene = sphere_furnace(rho, intensity=2.0, max_depth=depth)
    r = PhotonRenderer(scene)
    n = 100_000
    recs, st = r.tracer.trace(3, {"all": MASK_DIRECT | MASK_CAUSTIC | MASK_INDIRECT}, emitted=n)
    assert st.emitted == n and st.escaped == 0 and st.lost == 0
    power = 4 * np.pi * 2.0
    by_type, data = _flux_by_type(r, recs, "all", n)
    # Every photon starts with the light's power over the photon count: the first bounce is exact.
    np.testing.assert_allclose(by_type[PHOTON_DIRECT], power, rtol=2e-3)  # half-float rounding only
    # Later bounces: power * rho^k summed over k = 1 .. depth - 1, per channel, within noise.
    expected = power * sum(rho**k for k in range(1, depth))
    np.testing.assert_allclose(by_type[PHOTON_INDIRECT], expected, rtol=0.02)
    assert not by_type[PHOTON_CAUSTIC].any()
    # Russian roulette on max(rho): each surviving photon keeps the flux of its bounce, scaled by
    # rho / max(rho) per channel, so the stored red flux of an indirect photon is the light's share.
    ind = data["flux"][:, 3] == PHOTON_INDIRECT
    share = power / n
    red = data["flux"][ind, 0] * r.tracer.scale / n
    np.testing.assert_allclose(red, share, rtol=2e-3)
    # Directions point back towards where the photon came from: the centre, for direct photons.
    direct = data["flux"][:, 3] == PHOTON_DIRECT
    towards = -data["pos"][direct] / np.linalg.norm(data["pos"][direct], axis=1, keepdims=True)
    assert (oct_decode(data["dir"][direct]) * towards).sum(axis=1).min() > 0.9999


def test_caustic_photons_pass_a_glass_sphere_and_direct_ones_do_not():
    scene = clrender.load("scenes/cornell_caustic.toml")
    scene.camera.width = scene.camera.height = 8
    r = PhotonRenderer(scene)
    recs, st = r.tracer.trace(5, {"caustic": MASK_CAUSTIC, "direct": MASK_DIRECT}, emitted=50_000)
    caustic = r.tracer.build_map(recs["caustic"], 0.1, emitted=st.emitted).read(r.device.queue)
    assert recs["caustic"].count > 1000
    # The glass sphere's caustic: photons on the floor (y = -1) below it, concentrated.
    below = (np.abs(caustic["pos"][:, 1] + 1) < 1e-3) & (
        np.hypot(caustic["pos"][:, 0] - 0.42, caustic["pos"][:, 2] - 0.35) < 0.3
    )
    assert below.mean() > 0.2
    assert st.emitted == 50_000 and st.escaped + st.absorbed + st.depth_limited + st.lost == 50_000


def test_stop_criteria_emitted_stored_escaped():
    scene = clrender.load("scenes/cornell.toml")
    scene.camera.width = scene.camera.height = 8
    r = PhotonRenderer(scene)
    masks = {"all": MASK_DIRECT | MASK_CAUSTIC | MASK_INDIRECT}
    _, a = r.tracer.trace(1, masks, emitted=300_000, stored=20_000)
    assert a.halt == "stored" and 20_000 <= a.stored < 20_000 + 8 and a.emitted < 300_000
    _, b = r.tracer.trace(1, masks, emitted=300_000, escaped=5_000)
    assert b.halt == "escaped" and b.escaped == 5_000
    recs, c = r.tracer.trace(1, masks, emitted=10_000)
    assert c.halt == "emitted" and c.emitted == 10_000 and recs["all"].count == c.stored
    # A pass cut short is the start of the long one: same paths, same records.
    recs_a, a2 = r.tracer.trace(1, masks, emitted=300_000, stored=20_000)
    assert a2.emitted == a.emitted and recs_a["all"].count == a2.stored
    # 140 000 paths, more than one batch: the records are the same whatever the batch size.
    r.tracer.batch = 1 << 15
    recs_small, d = r.tracer.trace(1, masks, emitted=140_000)
    r.tracer.batch = 1 << 17
    recs_big, e = r.tracer.trace(1, masks, emitted=140_000)
    assert d.stored == e.stored
    ms = r.tracer.build_map(recs_small["all"], 0.1, emitted=d.emitted).read(r.device.queue)
    mb = r.tracer.build_map(recs_big["all"], 0.1, emitted=e.emitted).read(r.device.queue)
    np.testing.assert_array_equal(ms["pos"], mb["pos"])
    np.testing.assert_array_equal(ms["flux"], mb["flux"])


# ---------------------------------------------------------------------------------------------
# Methods against the path tracer


def _small(path: str, res: int, **render) -> clrender.Scene:
    scene = clrender.load(path)
    scene.camera.width = scene.camera.height = res
    scene.settings = dataclasses.replace(scene.settings, max_depth=64, **render)
    return scene


@pytest.fixture(scope="module")
def cornell_reference():
    """The diffuse Cornell box, 24 x 24, path traced (no truncation bias: max_depth 64)."""
    scene = _small("scenes/cornell.toml", 24)
    return scene, make_renderer(scene, "path").render(spp=8192, seed=99).astype(np.float64)


def _blur_rmse(img, ref, k=4):
    """RMSE of k x k block means: the bias, with most of the pixel noise averaged out. Blocks with
    a pixel of the light in them are left out (partly covered pixels of a radiance-18 emitter are
    all noise at a few dozen samples)."""
    h, w = ref.shape[0] // k, ref.shape[1] // k
    a = img[: h * k, : w * k].reshape(h, k, w, k, 3).mean(axis=(1, 3))
    b = ref[: h * k, : w * k].reshape(h, k, w, k, 3).mean(axis=(1, 3))
    keep = ref[: h * k, : w * k].max(axis=2).reshape(h, k, w, k).max(axis=(1, 3)) < 1.0
    return float(np.sqrt(((a - b)[keep] ** 2).mean()))


def test_photon_mapping_bias_shrinks_with_more_photons_and_smaller_radius(cornell_reference):
    scene, ref = cornell_reference
    errors = []
    for photons, radius in ((25_000, 0.2), (100_000, 0.1), (400_000, 0.05)):
        s = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, photons=photons, radius=radius))
        img = clrender.render(s, "photon", spp=64, seed=7)
        assert np.isfinite(img).all()
        errors.append(_blur_rmse(img, ref))
    assert errors[0] > errors[1] > errors[2], errors
    assert errors[2] < 0.6 * errors[0], errors
    # The mean radiance is close to the path tracer's already (energy is conserved).
    assert abs(img.mean() - ref.mean()) < 0.02 * ref.mean()


def test_photon_method_is_deterministic(cornell_reference):
    scene, _ = cornell_reference
    s = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, photons=20_000))
    a = clrender.render(s, "photon", spp=2, seed=3)
    b = clrender.render(s, "photon", spp=2, seed=3)
    c = clrender.render(s, "photon", spp=2, seed=4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize("filt,k", [("cone", 0), ("epanechnikov", 0), ("box", 32), ("cone", 32)])
def test_filters_and_k_nearest_estimates_agree_with_the_path_tracer(cornell_reference, filt, k):
    scene, ref = cornell_reference
    settings = dataclasses.replace(scene.settings, photons=100_000, radius=0.1, photon_filter=filt, photon_k=k)
    img = clrender.render(dataclasses.replace(scene, settings=settings), "photon", spp=32, seed=5)
    assert np.isfinite(img).all()
    assert _blur_rmse(img, ref) < 0.03
    assert abs(img.mean() - ref.mean()) < 0.03 * ref.mean()


def test_final_gathering_is_smoother_than_reading_the_global_map(cornell_reference):
    scene, ref = cornell_reference
    few = dataclasses.replace(scene.settings, photons=10_000, radius=0.12)
    direct = clrender.render(dataclasses.replace(scene, settings=few), "photon", spp=16, seed=2)
    fg = dataclasses.replace(few, final_gather=8)
    gathered = clrender.render(dataclasses.replace(scene, settings=fg), "photon", spp=16, seed=2)
    fgmap = dataclasses.replace(fg, fg_spacing=3)
    cached = clrender.render(dataclasses.replace(scene, settings=fgmap), "photon", spp=16, seed=2)
    e_direct, e_fg, e_map = (_blur_rmse(x, ref) for x in (direct, gathered, cached))
    assert e_fg < e_direct, (e_direct, e_fg)
    assert np.isfinite(cached).all() and e_map < 0.05, e_map


def test_sppm_error_against_the_path_tracer_falls_with_iterations(cornell_reference):
    scene, ref = cornell_reference
    s = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, photons=20_000))
    r = SPPMRenderer(s)
    errors = {}

    def note(progress):  # after each iteration (SPPM passes are one iteration)
        if r.iterations in (4, 16, 64):
            errors[r.iterations] = float(np.sqrt(((r.image() - ref) ** 2).mean()))

    r.render_progressive(spp=64, seed=1, callback=note)
    assert errors[4] > errors[16] > errors[64], errors
    assert errors[64] < 0.5 * errors[4], errors
    assert r.stats.photons_emitted == 64 * 20_000


def test_sppm_agrees_with_path_tracing_through_a_mirror():
    # A mirror sphere in the Cornell box: light reflected by it reaches the walls as caustic
    # photons; the path tracer finds the same light by BSDF sampling.
    scene = _small("scenes/cornell_caustic.toml", 24, photons=20_000)
    glass = scene.spheres[1]
    scene.spheres = [scene.spheres[0]]  # the mirror only (path.cl's shadow rays pass through glass)
    assert scene.materials[glass.material].fresnel
    ref = make_renderer(scene, "path").render(spp=4096, seed=3)
    img = clrender.render(scene, "sppm", spp=64, seed=3)
    lit = ref.max(axis=2) < 1.0  # not the light's pixels (their edges are noise at 64 samples)
    print(img[lit].mean(), ref[lit].mean(), _blur_rmse(img, ref))
    assert abs(img[lit].mean() - ref[lit].mean()) < 0.02 * ref[lit].mean()
    assert _blur_rmse(img, ref) < 0.02


def test_illumination_map_conserves_energy_and_trades_blur_for_grain():
    # pbrt's analytic sphere (L = 1 with global illumination): every resolution gets the energy
    # right; finer texels hold fewer photons each, so the image grows grainier.
    scene = sphere_furnace([0.5] * 3, intensity=np.pi, max_depth=64, photons=200_000, res=16)
    spread = []
    for res in (2, 8, 32):
        s = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, illum_res=res))
        img = clrender.render(s, "illumination-map", spp=8, seed=1)
        assert abs(img.mean() - 1.0) < 0.01, (res, img.mean())
        spread.append(img.std())
    assert spread[0] < spread[1] < spread[2], spread


def test_illumination_map_agrees_with_the_path_tracer(cornell_reference):
    scene, ref = cornell_reference
    settings = dataclasses.replace(scene.settings, photons=400_000, illum_res=8)
    img = clrender.render(dataclasses.replace(scene, settings=settings), "illumination-map", spp=32, seed=2)
    lit = ref.max(axis=2) < 1.0
    assert abs(img[lit].mean() - ref[lit].mean()) < 0.02 * ref[lit].mean()
    assert _blur_rmse(img, ref) < 0.03


# ---------------------------------------------------------------------------------------------
# Robustness


_NAN_BASE = {
    "camera": {"eye": [0, 0, 4], "look_at": [0, 0, 0], "fov": 40, "width": 12, "height": 12},
    "materials": {"w": {"kd": 0.7}, "glass": {"type": "dielectric"}},
    "render": {"photons": 2000, "max_depth": 16, "radius": 0.05},
}
_FLOOR = {"type": "quad", "material": "w", "corner": [-3, -1, 3], "edge_u": [6, 0, 0], "edge_v": [0, 0, -6]}
_BOX = {"type": "box", "material": "w", "min": [-0.5, -0.5, -0.5], "max": [0.5, 0.5, 0.5]}
_NAN_CASES = {
    # a point light shut inside an opaque box: every photon stays in it
    "light in a box": {"shapes": [_FLOOR, _BOX], "lights": [{"type": "point", "position": [0, 0.2, 0]}]},
    # an area light inside a glass sphere, photons few enough to leave most cells empty
    "emitter in glass": {
        "shapes": [
            _FLOOR,
            {"type": "sphere", "center": [0, 0.5, 0], "radius": 0.5, "material": "glass"},
            {"type": "sphere", "center": [0, 0.5, 0], "radius": 0.1, "material": {"kd": 0.5, "emission": 5}},
        ]
    },
    "no lights": {"shapes": [_FLOOR, _BOX]},
    "directional": {"shapes": [_FLOOR, _BOX], "lights": [{"type": "directional", "direction": [0.3, -1, 0.2]}]},
}


# One case per test, so the two workers split the four cases' kernel builds (it ran 37-50 s as one test).
@pytest.mark.parametrize("name", list(_NAN_CASES))
def test_no_nan_with_empty_cells_no_lights_and_lights_inside_geometry(name: str):
    scene = clrender.load_dict({**_NAN_BASE, **_NAN_CASES[name]})
    # k-nearest estimates (PHOTON_K: a kernel of their own) where most cells are empty.
    k_nearest = [("photon", {"photon_k": 8})] if name == "emitter in glass" else []
    for method, settings in (
        ("photon", {}),
        *k_nearest,
        ("photon", {"final_gather": 2}),
        ("photon", {"final_gather": 2, "fg_spacing": 2}),
        ("sppm", {}),
        ("illumination-map", {}),
    ):
        s = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, **settings))
        img = clrender.render(s, method, spp=3, seed=1)
        assert np.isfinite(img).all() and (img >= 0).all(), (name, method, settings)
    if name == "light in a box":
        r = PhotonRenderer(scene)
        img = r.render(spp=2, seed=0)
        assert r.stats.photons_escaped == 0 and np.all(img == 0), "light leaked out of the box"
    if name == "no lights":
        assert np.all(clrender.render(scene, "sppm", spp=2) == 0)


def test_photon_settings_are_validated():
    base = {"camera": {"eye": [0, 0, 4], "look_at": [0, 0, 0]}, "shapes": []}
    for bad, text in (
        ({"photon_filter": "gauss"}, "photon_filter"),
        ({"alpha": 0.0}, "alpha"),
        ({"alpha": 1.5}, "alpha"),
        ({"photons": 0}, "photons"),
        ({"photon_k": 65}, "photon_k"),
        ({"radius": -1.0}, "radius"),
        ({"final_gather": -1}, "final_gather"),
    ):
        with pytest.raises(SceneError, match=text):
            clrender.load_dict({**base, "render": bad})
    s = clrender.load_dict({**base, "render": {"method": "sppm", "alpha": 0.7, "photons": 5000, "final_gather": 4}})
    assert s.settings.alpha == 0.7 and s.settings.photons == 5000 and s.settings.final_gather == 4


def test_automatic_radius_follows_where_the_photons_are():
    """smallpt's walls are spheres of radius 1e5: spread over their whole area the photons'
    automatic radius came out 40 times the room and lost half the indirect light. From the
    photons' own spacing, photon mapping and SPPM agree with the path tracer on that room."""
    scene = clrender.load(REPO / "scenes/hard/smallpt_walls.toml")
    scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=32, height=32))
    path = float(clrender.render(scene, method="path", spp=256, seed=1).mean())
    for method in ("photon", "sppm"):
        renderer = make_renderer(scene, method)
        mean = float(renderer.render(spp=8, seed=1).mean())
        assert renderer.stats.radius < 5.0  # the room is 100 units wide
        assert abs(mean / path - 1) < 0.03, (method, mean, path)


def test_neighbour_radius_of_a_uniform_patch(device, grid):
    """Photons uniform on a unit square: the radius holding k of them is sqrt(k / (pi n))."""
    from clrender.photon_map import neighbour_radius

    rng = np.random.default_rng(3)
    for n, k in ((50_000, 40), (300_000, 12), (2000, 40)):
        pts = np.c_[rng.uniform(size=(n, 2)), np.zeros(n)].astype(np.float32)
        expected = math.sqrt(k / (math.pi * n))
        assert abs(neighbour_radius(grid, _dev(device, pts), n, k, 1.0) / expected - 1) < 0.1
    assert neighbour_radius(grid, _dev(device, np.zeros((5, 3), np.float32)), 5, 40, 0.7) == 0.7  # the fallback


BUCKET_SRC = """
__kernel void buckets_of(__global const int4* cells, int n, uint mask, __global uint* out) {
    int i = get_global_id(0);
    if (i < n) out[i] = grid_bucket(cells[i].xyz, mask);
}
"""


@pytest.mark.parametrize("bits", [10, 16])
def test_grid_bucket_keeps_a_block_of_cells_side_by_side(device, bits):
    """kernels/photon_grid.cl grid_bucket: the 64 cells of a 4 x 4 x 4 block (negative and huge
    coordinates included) take 64 consecutive buckets from a multiple of 64, x fastest, and
    different blocks spread over the table."""
    from clrender.program import build

    rng = np.random.default_rng(bits)
    corners = np.r_[rng.integers(-(2**29), 2**29, (40, 3)), [[0, 0, 0], [-4, -4, -4], [2**30 - 4, -(2**30), 8]]]
    corners -= corners % 4  # block-aligned
    local = np.stack(np.meshgrid(np.arange(4), np.arange(4), np.arange(4), indexing="ij"), -1).reshape(-1, 3)
    cells = (corners[:, None, :] + local[None, :, :]).reshape(-1, 3)
    rows = np.zeros((len(cells), 4), np.int32)
    rows[:, :3] = cells
    kernel = build(device, ["photon_grid.cl"], {}, extra_source=BUCKET_SRC).kernel("buckets_of")
    out = np.empty(len(cells), np.uint32)
    buf = _dev(device, out)
    kernel(device.queue, (len(cells),), None, _dev(device, rows), np.int32(len(cells)), np.uint32(2**bits - 1), buf)
    cl.enqueue_copy(device.queue, out, buf)
    b = out.reshape(len(corners), 64).astype(np.int64)
    offset = local[:, 0] + 4 * local[:, 1] + 16 * local[:, 2]
    assert (b[:, :1] % 64 == 0).all() and (b - b[:, :1] == offset[None, :]).all()
    slots = 2**bits // 64  # blocks spread over the table's slots of 64 like random picks
    assert len(np.unique(b[:, 0])) >= 0.8 * min(slots, len(corners))


def kth_nearest_reference(pts: np.ndarray, pick: np.ndarray, queries: np.ndarray, keep: int) -> np.ndarray:
    """numpy's float32 ((dx^2 + dy^2) + dz^2) from each query to every picked point, keep-th smallest."""
    rows = pts[pick]
    diff = rows[queries][:, None, :] - rows[None, :, :]
    with np.errstate(over="ignore"):
        sq = diff * diff
        d2 = (sq[..., 0] + sq[..., 1]) + sq[..., 2]
    return np.sort(d2, axis=1)[:, keep - 1]


@pytest.mark.parametrize("keep", [1, 2, 9, 16])
def test_kth_nearest_matches_numpy(device, grid, keep):
    """kernels/photon_spacing.cl against numpy, bit for bit: random photons, a random subset,
    queries among it (the query itself at distance 0), and the hard cases: coincident photons
    (ties at distance 0 and beyond), a subset of exactly `keep` points, one query, points far
    from the origin (the differences cancel digits) and overflowing squares (infinite distances)."""
    rng = np.random.default_rng(100 + keep)
    pts = rng.normal(size=(3000, 3)).astype(np.float32)
    pts[100:140] = pts[7]  # 41 photons in one place
    pts[200:260] = (pts[200:260] * 1e-3 + 1e4).astype(np.float32)  # far out, close together
    pts[300:303] = np.float32(3e19)  # squares overflow float32
    cases = [
        (rng.choice(3000, 1200, replace=False), None),
        (np.r_[np.arange(100, 140), 7, rng.choice(np.arange(200, 3000), 400, replace=False)], None),
        (np.arange(200, 260), None),
        (np.r_[300, 301, 302, rng.choice(3000, keep + 20, replace=False)], None),
        (rng.choice(3000, keep, replace=False), 1),
    ]
    buf = _dev(device, pts)
    for pick, nq in cases:
        queries = rng.choice(len(pick), nq or min(len(pick), 300), replace=False)
        got = grid.kth_nearest(buf, pick, queries, keep)
        want = kth_nearest_reference(pts, pick, queries, keep)
        assert got.view(np.uint32).tolist() == want.view(np.uint32).tolist()
    with pytest.raises(ValueError, match="keep"):
        grid.kth_nearest(buf, np.arange(5), np.arange(2), 6)
    with pytest.raises(ValueError, match="keep"):
        grid.kth_nearest(buf, np.arange(40), np.arange(2), 17)
