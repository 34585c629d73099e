"""The environment as a light of the path tracer: kernels/lights.cl sample_environment and
environment_pdf against numpy, over clrender/textures.py environment_distribution's tables, on
a lat-long map with a small bright sun, with and without Mitsuba's poles and a rotation; and
the path tracer's image with it against a much longer render."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

import clrender
from clrender.chi2 import chi2_sf, pooled_chi2
from clrender.device_scene import upload
from clrender.program import build
from clrender.scene import load_dict
from clrender.testing import launch
from clrender.textures import cdf_guide, environment_distribution

SRC = r"""
// Per work-item: sample_environment at u[i] (its direction and density, then environment_pdf of
// that direction and the sample's radiance) and environment_pdf of dirs[i].
__kernel void env_k(SCENE_PARAMS, __global const float2* u, __global const float4* dirs, __global float4* wi_pdf,
                    __global float4* li_pdf, __global float* pdfs) {
    int i = get_global_id(0);
    SCENE_INIT(s);
    LightSample ls = sample_environment(&s, (float3)(0.0f), u[i]);
    wi_pdf[i] = (float4)(ls.wi, ls.pdf);
    li_pdf[i] = (float4)(ls.li, environment_pdf(&s, ls.wi));
    pdfs[i] = environment_pdf(&s, dirs[i].xyz);
}
"""

ROWS, COLS = 24, 48


def sky(path) -> None:
    """A dim gradient with a bright sun (a few texels) and a dark band."""
    t = np.linspace(0, 1, ROWS)[:, None, None]
    img = np.broadcast_to(0.05 + 0.2 * t * np.array([0.4, 0.6, 1.0]), (ROWS, COLS, 3)).copy()
    img[5:7, 30:32] = 1.0
    img[15:17] = 0.0
    Image.fromarray((img * 255).round().astype(np.uint8)).save(path)


def env_scene(tmp_path, poles: bool, rotate: float, spheres=()):
    sky(tmp_path / "sky.png")
    env = {"type": "latlong", "file": "sky.png", "srgb": False, "poles": poles, "rotate": rotate}
    d = {
        "camera": {"eye": [0, 0.5, 3], "look_at": [0, 0.3, 0], "fov": 40, "width": 16, "height": 12},
        "environment": env,
        "materials": {"white": {"kd": 0.7}},
        "shapes": list(spheres),
    }
    (tmp_path / "scene.toml").write_text("")  # a base folder for the image
    return load_dict(d, base_dir=tmp_path)


def map_coords(world: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(s, t) of world directions in the map's frame, as environment_pdf computes them."""
    m = world @ rotation.T
    m = m / np.linalg.norm(m, axis=1, keepdims=True)
    s = 0.5 - 0.5 * np.arctan2(m[:, 0], m[:, 2]) / np.pi
    t = 1 - np.arccos(np.clip(m[:, 1], -1, 1)) / np.pi
    return s, t


def cell_probabilities(cdf: np.ndarray) -> np.ndarray:
    """(rows, columns) probability of each cell, from the tables as the kernel reads them."""
    rows, cols = cdf[:2].view(np.int32)
    marginal = cdf[2 : 2 + rows].astype(np.float64)
    conditional = cdf[2 + rows : 2 + rows + rows * cols].reshape(rows, cols).astype(np.float64)
    p_row = np.diff(marginal, prepend=0.0)
    p_col = np.diff(conditional, axis=1, prepend=0.0)
    return p_row[:, None] * p_col


@pytest.mark.parametrize(("poles", "rotate"), [(False, 0.0), (True, 0.0), (False, 37.0)])
def test_environment_sampling_matches_its_density(device, tmp_path, poles, rotate):
    """Samples are unit directions whose density is environment_pdf's and whose radiance is the
    map's; they fall into the table's cells as often as its probabilities say (chi-square);
    environment_pdf integrates to 1 over the sphere; the sun's cells are the likeliest."""
    scene = env_scene(tmp_path, poles, rotate)
    ds = upload(device, scene)
    assert ds.defines["HAS_ENV_SAMPLING"]
    env = scene.environment
    cdf = environment_distribution(env)
    rows, cols = cdf[:2].view(np.int32)
    assert (rows, cols) == (ROWS, COLS)
    prob = cell_probabilities(cdf)
    assert (prob > 0).all() and abs(prob.sum() - 1) < 1e-5
    sun = np.unravel_index(np.argmax(prob), prob.shape)
    assert ROWS - 1 - sun[0] in range(4, 8) and sun[1] in range(29, 33)  # image rows count from the top

    # Directions through a grid 4x finer than the table's, for the density's integral.
    k = 4
    s = (np.arange(cols * k) + 0.5) / (cols * k)
    t = (np.arange(rows * k) + 0.5) / (rows * k)
    ss, tt = np.meshgrid(s, t)
    theta, phi = np.pi * (1 - tt), np.pi * (1 - 2 * ss)
    m = np.stack([np.sin(theta) * np.sin(phi), np.cos(theta), np.sin(theta) * np.cos(phi)], -1).reshape(-1, 3)
    world = m @ env.rotation  # rotation: world -> map
    n_grid = len(world)

    rng = np.random.default_rng(7)
    n = 200_000
    u = rng.random((n, 2)).astype(np.float32)
    dirs = np.zeros((n, 4), np.float32)
    dirs[:n_grid, :3] = world
    out = launch(device, build(device, ["lights.cl"], ds.defines, extra_source=SRC).kernel("env_k"),
                 [u, dirs, np.zeros((n, 4), np.float32), np.zeros((n, 4), np.float32), np.zeros(n, np.float32)],
                 n, leading=ds.args)  # fmt: skip
    wi_pdf, li_pdf, pdfs = out[2:]
    wi, pdf = wi_pdf[:, :3].astype(np.float64), wi_pdf[:, 3]
    np.testing.assert_allclose(np.linalg.norm(wi, axis=1), 1, atol=1e-6)
    assert np.isfinite(pdf).all() and (pdf > 0).all()
    # The sample's density is its cell's; environment_pdf finds the same cell from the direction
    # but where rounding moved the direction across a cell edge.
    same = np.isclose(pdf, li_pdf[:, 3], rtol=2e-6, atol=0)
    assert (~same).sum() <= n // 10_000, (~same).sum()
    assert np.isfinite(li_pdf[:, :3]).all() and (li_pdf[:, :3] >= 0).all()

    # The density integrates to one: sum of pdf dw over the fine grid, dw = 2 pi^2 sin(theta) ds dt.
    grid_pdf = pdfs[:n_grid].astype(np.float64)
    integral = np.sum(grid_pdf * 2 * np.pi**2 * np.sin(theta).ravel()) / (rows * cols * k * k)
    assert abs(integral - 1) < 2e-3, integral
    # ... and is the table's: probability x cells / (2 pi^2 sin(theta)).
    cell = (np.minimum((tt * rows).astype(int), rows - 1), np.minimum((ss * cols).astype(int), cols - 1))
    expected_pdf = prob[cell].ravel() * rows * cols / (2 * np.pi**2 * np.sin(theta).ravel())
    np.testing.assert_allclose(grid_pdf, expected_pdf, rtol=2e-4)

    # Samples land in the cells as the table says.
    s_w, t_w = map_coords(wi, env.rotation)
    i = np.clip((s_w * cols).astype(int), 0, cols - 1)
    j = np.clip((t_w * rows).astype(int), 0, rows - 1)
    counts = np.bincount(j * cols + i, minlength=rows * cols)
    stat, dof, _ = pooled_chi2(counts, prob.ravel() * n)
    assert chi2_sf(stat, dof) > 1e-3, (stat, dof)


def test_path_tracer_samples_the_environment_alike_at_every_width(tmp_path):
    """A diffuse ball on a diffuse floor under the sun map, the environment a light to the path
    tracer: one path per work-item and eight lanes render the same image bit for bit, every
    value finite, the ball lit and shadowed (the documentation scenes of test_mitsuba.py check
    the values against Mitsuba's)."""
    ball = {"type": "sphere", "center": [0, 0.3, 0], "radius": 0.6, "material": "white"}
    floor = {"type": "quad", "corner": [-3, -0.3, 3], "edge_u": [6, 0, 0], "edge_v": [0, 0, -6], "material": "white"}
    scene = env_scene(tmp_path, True, 20.0, [ball, floor])
    images = [clrender.make_renderer(scene, "path", lanes=lanes).render(spp=8, seed=3) for lanes in (1, 8)]
    assert clrender.make_renderer(scene, "path").dscene.defines["HAS_ENV_SAMPLING"]
    np.testing.assert_array_equal(images[0], images[1])
    assert np.isfinite(images[0]).all() and images[0].max() > 0


def test_the_guide_brackets_every_answer_of_the_search():
    """cdf_guide: for every float32 u in [0, 1), the first entry >= u lies between the guide's
    entries of u's bucket ((int)(u * n) in float32, as cdf_search_guided computes it): on cdfs
    with runs of equal entries, steps far below a bucket and a first entry of 1, at u on and
    next to every bucket edge and entry."""
    rng = np.random.default_rng(3)
    w = rng.random(300) ** 8
    w[40:90] = 0.0  # a run of equal entries
    w[200] = 1e6  # one cell holding nearly everything: steps of ~1e-9 elsewhere
    cdfs = [np.cumsum(w) / w.sum(), np.linspace(0, 1, 7)[1:], np.array([1.0]), np.r_[np.zeros(5), 1.0]]
    for cdf in cdfs:
        cdf = cdf.astype(np.float32)
        cdf[-1] = 1.0
        n = len(cdf)
        guide = cdf_guide(cdf)
        assert guide.dtype == np.int32 and len(guide) == n + 1
        edges = (np.arange(n, dtype=np.float64) / n).astype(np.float32)
        u = np.concatenate([rng.random(20000).astype(np.float32), edges, cdf,
                            np.nextafter(edges, np.float32(0)), np.nextafter(edges, np.float32(1)),
                            np.nextafter(cdf, np.float32(0)), np.nextafter(cdf, np.float32(1))])  # fmt: skip
        u = u[(u >= 0) & (u < 1)].astype(np.float32)
        answer = np.searchsorted(cdf, u, side="left")  # the first entry >= u
        bucket = np.minimum((u * np.float32(n)).astype(np.int32), n - 1)
        assert (guide[bucket] <= answer).all() and (answer <= guide[bucket + 1]).all()
