"""The rasteriser (kernels/raster.cl, clrender/raster.py) and the scanline and hybrid methods:
coverage with the top-left rule, watertightness, near-plane clipping, hyperbolic versus affine
interpolation against ray tracing, shadow maps against shadow rays (IoU, acne and bias, reuse),
environment maps as reflection maps and backgrounds, and hybrid against Whitted."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import clrender
from clrender.camera import camera_record
from clrender.device_scene import PRIM_PLANE, PRIM_SPHERE, PRIM_TRIANGLE, flatten
from clrender.methods import make_renderer
from clrender.methods.scanline import ScanlineRenderer
from clrender.raster import RasterGeometry, camera_view, cube_face_view, ortho_view, tessellate_sphere
from clrender.textures import CUBE_FACES, cube_face_directions, latlong_directions, mirror_ball_directions

SCENES = Path(__file__).resolve().parent.parent / "scenes"
TEXTURES = SCENES / "textures"
CUBE = [f"sky_cube_{n}.png" for n in ("px", "nx", "py", "ny", "pz", "nz")]


def camera(eye, look_at, w=64, h=48, fov=50.0, up=(0.0, 1.0, 0.0)) -> dict:
    return {"eye": list(eye), "look_at": list(look_at), "up": list(up), "fov": fov, "width": w, "height": h}


def geometry_of(scene, exact_spheres=False, segments=32) -> RasterGeometry:
    return RasterGeometry(clrender.get_device(), scene, flatten(scene), segments=segments, exact_spheres=exact_spheres)


def pixel_centres(w: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    return np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)


def camera_rays(scene) -> tuple[np.ndarray, np.ndarray]:
    """float64 eye and unit directions through every pixel centre (kernels/camera.cl)."""
    rec = camera_record(scene.camera)
    eye = rec["eye"][0, :3].astype(np.float64)
    xs, ys = pixel_centres(scene.camera.width, scene.camera.height)
    d = rec["corner"][0, :3] + xs[..., None] * rec["du"][0, :3] + ys[..., None] * rec["dv"][0, :3]
    return eye, d / np.linalg.norm(d, axis=-1, keepdims=True)


# --------------------------------------------------------------------------- rasteriser


def test_projection_matches_the_camera_rays():
    scene = clrender.load_dict({"camera": camera([0.3, 1.2, 3.0], [0.1, 0.0, -0.4], 40, 30)})
    view = camera_view(scene.camera, 1e-3)
    eye, d = camera_rays(scene)
    p = eye + 2.7 * d
    xy = view.project(p)
    xs, ys = pixel_centres(40, 30)
    np.testing.assert_allclose(xy[..., 0], xs, atol=1e-9)
    np.testing.assert_allclose(xy[..., 1], ys, atol=1e-9)
    fwd = scene.camera.look_at - scene.camera.eye
    np.testing.assert_allclose(xy[..., 2], (p - eye) @ (fwd / np.linalg.norm(fwd)), rtol=1e-6)  # float32 record


def test_triangle_coverage_is_the_edge_test_at_pixel_centres():
    rng = np.random.default_rng(0)
    for _ in range(4):
        tri = rng.uniform([-1.5, -1.0, -1.5], [1.5, 1.0, 0.5], (3, 3))
        d = {
            "camera": camera([0, 0, 3], [0, 0, 0], 48, 40),
            "shapes": [{"type": "mesh", "vertices": tri.tolist(), "triangles": [[0, 1, 2]]}],
        }
        scene = clrender.load_dict(d)
        g, depth = geometry_of(scene).gbuffer(camera_view(scene.camera, 1e-3))
        q = camera_view(scene.camera, 1e-3).project(tri)
        xs, ys = pixel_centres(48, 40)

        e = np.stack(
            [
                (q[b, 0] - q[a, 0]) * (ys - q[a, 1]) - (q[b, 1] - q[a, 1]) * (xs - q[a, 0])
                for a, b in ((1, 2), (2, 0), (0, 1))
            ]
        )
        e *= np.sign(e.sum(axis=0, keepdims=True) + 1e-300)  # either winding
        inside = (e > 0).all(axis=0)
        clear = (np.abs(e) > 1e-3 * np.abs(e).max()).all(axis=0)  # not within rounding of an edge
        covered = g[..., 0] == PRIM_TRIANGLE
        np.testing.assert_array_equal(covered[clear], inside[clear])
        assert np.isinf(depth[~covered]).all() and np.isfinite(depth[covered]).all()


def test_fan_of_triangles_is_watertight():
    """A disc of 97 thin triangles sharing its centre: every pixel inside is covered (the
    top-left rule leaves no cracks), nothing outside is."""
    n = 97
    a = np.linspace(0, 2 * np.pi, n + 1)[:-1]
    verts = [[0.0, 0.0, 0.0]] + [[np.cos(t), np.sin(t), 0.0] for t in a]
    tris = [[0, 1 + i, 1 + (i + 1) % n] for i in range(n)]
    d = {
        "camera": camera([0.0, 0.0, 2.5], [0, 0, 0], 96, 96, fov=60),
        "shapes": [{"type": "mesh", "vertices": verts, "triangles": tris}],
    }
    scene = clrender.load_dict(d)
    g, _ = geometry_of(scene).gbuffer(camera_view(scene.camera, 1e-3))
    eye, dirs = camera_rays(scene)
    p = eye + (-eye[2] / dirs[..., 2])[..., None] * dirs
    r = np.hypot(p[..., 0], p[..., 1])
    inner = r < np.cos(np.pi / n) * 0.995  # inside the polygon, clear of its rim
    assert (g[..., 0][inner] == PRIM_TRIANGLE).all()
    assert (g[..., 0][r > 1.005] == 0).all()


def test_near_plane_clipping_of_a_floor_that_passes_under_the_camera():
    """A big floor quad reaches behind the eye: clipped in homogeneous space it must cover
    exactly the pixels whose rays go down, at the ray-traced depth."""
    d = {
        "camera": camera([0.0, 0.5, 0.0], [0.0, 0.2, -1.0], 64, 48, fov=70),
        "shapes": [{"type": "quad", "corner": [-50, 0, 50], "edge_u": [100, 0, 0], "edge_v": [0, 0, -100]}],
    }
    scene = clrender.load_dict(d)
    view = camera_view(scene.camera, 1e-3)
    g, depth = geometry_of(scene).gbuffer(view)
    eye, dirs = camera_rays(scene)
    t = -eye[1] / dirs[..., 1]
    hits = (dirs[..., 1] < 0) & (np.abs((eye + t[..., None] * dirs)[..., [0, 2]]) < 50).all(-1)
    ok = np.abs(dirs[..., 1]) > 1e-3
    np.testing.assert_array_equal((g[..., 0] == PRIM_TRIANGLE)[ok], hits[ok])
    expected = view.project(eye + t[..., None] * dirs)[..., 2]
    np.testing.assert_allclose(depth[hits], expected[hits], rtol=2e-4)


def test_hyperbolic_barycentrics_match_ray_tracing_and_affine_ones_do_not():
    tri = [[-3.0, -1.0, 1.0], [3.0, -1.0, 1.0], [0.0, -1.0, -30.0]]
    d = {
        "camera": camera([0, 0, 2], [0, -0.6, -1], 64, 48, fov=60),
        "shapes": [{"type": "mesh", "vertices": tri, "triangles": [[0, 1, 2]]}],
    }
    scene = clrender.load_dict(d)
    geo = geometry_of(scene)
    view = camera_view(scene.camera, 1e-3)
    g, _ = geo.gbuffer(view)
    ga, _ = geo.gbuffer(view, affine=True)
    eye, dirs = camera_rays(scene)
    p = eye + ((-1.0 - eye[1]) / dirs[..., 1])[..., None] * dirs
    v = np.array(tri)
    m = np.stack([v[1] - v[0], v[2] - v[0]], -1)[[0, 2]]  # (x, z) of the edges: y is constant
    bary = np.linalg.solve(m, (p - v[0])[..., [0, 2], None])[..., 0]
    covered = g[..., 0] == PRIM_TRIANGLE
    b = np.stack([g[..., 2], g[..., 3]], -1).view(np.float32)
    ba = np.stack([ga[..., 2], ga[..., 3]], -1).view(np.float32)
    assert covered.sum() > 500
    np.testing.assert_allclose(b[covered], bary[covered], atol=2e-5)
    assert np.abs(ba[covered] - bary[covered]).max() > 0.05  # the affine distortion


def test_tessellated_sphere_is_inscribed_and_closed():
    tris = tessellate_sphere(np.array([1.0, 2.0, 3.0]), 0.5, 16)
    r = np.linalg.norm(tris - [1.0, 2.0, 3.0], axis=-1)
    np.testing.assert_allclose(r, 0.5, rtol=1e-12)
    assert len(tris) == 16 * 8 * 2 - 2 * 16
    edges = {}
    for t in np.round(tris, 9):
        for a, b in ((0, 1), (1, 2), (2, 0)):
            key = tuple(sorted((tuple(t[a]), tuple(t[b]))))
            edges[key] = edges.get(key, 0) + 1
    assert set(edges.values()) == {2}  # every edge shared by exactly two triangles


def test_exact_spheres_and_planes_are_the_ray_tracers_hits():
    d = {
        "camera": camera([0, 1, 4], [0, 0.3, 0], 48, 36),
        "shapes": [
            {"type": "sphere", "center": [0.3, 0.5, 0], "radius": 0.6},
            {"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0]},
        ],
    }
    scene = clrender.load_dict(d)
    g, depth = geometry_of(scene, exact_spheres=True).gbuffer(camera_view(scene.camera, 1e-3))
    eye, dirs = camera_rays(scene)
    oc = eye - [0.3, 0.5, 0]
    bq = (dirs * oc).sum(-1)
    disc = bq * bq - (oc @ oc - 0.36)
    t_sphere = np.where(disc > 0, -bq - np.sqrt(np.maximum(disc, 0)), np.inf)
    t_plane = np.where(dirs[..., 1] < 0, -eye[1] / dirs[..., 1], np.inf)
    kind = np.where(t_sphere < t_plane, PRIM_SPHERE, np.where(np.isfinite(t_plane), PRIM_PLANE, 0))
    clear = np.abs(disc) > 1e-3
    np.testing.assert_array_equal(g[..., 0][clear], kind[clear])
    t = g[..., 2].view(np.float32)
    hit = kind > 0
    np.testing.assert_allclose(t[hit & clear], np.minimum(t_sphere, t_plane)[hit & clear], rtol=1e-5)


# --------------------------------------------------------------------------- textures, interpolation


def index_texture(path: Path, n: int = 32) -> None:
    """A texture whose texel (c, r) (r from the bottom) holds red = 4 c, green = 4 r (8-bit)."""
    c, r = np.meshgrid(np.arange(n), np.arange(n)[::-1])
    img = np.stack([4 * c, 4 * r, np.full_like(c, 128)], -1).astype(np.uint8)
    Image.fromarray(img).save(path)


def receding_plane(tmp_path: Path, w=96, h=72) -> clrender.Scene:
    index_texture(tmp_path / "index.png")
    tex = {"texture": "index.png", "filter": "nearest", "srgb": False, "scale": [1, 4]}
    d = {
        "camera": camera([0, 1.0, 1.5], [0, 0.2, -3.0], w, h, fov=55),
        "materials": {"floor": {"kd": 0.0, "emission": tex}},
        "shapes": [
            {"type": "quad", "corner": [-2, 0, 1], "edge_u": [4, 0, 0], "edge_v": [0, 0, -24], "material": "floor"}
        ],
    }
    return clrender.load_dict(d, base_dir=tmp_path)


def texel_indices(img: np.ndarray) -> np.ndarray:
    return np.rint(img[..., :2] * 255 / 4).astype(int)


def test_receding_textured_plane_matches_ray_tracing_within_one_texel(tmp_path):
    """The hyperbolic interpolation of slides 53-62: rasterised texture coordinates land on the
    texel the ray tracer sees (or its neighbour at a texel edge); affine interpolation of the
    same triangles lands many texels away."""
    scene = receding_plane(tmp_path)
    traced = clrender.render(scene, method="raycast")
    raster = make_renderer(scene, "scanline").render(1)
    affine = make_renderer(scene, "scanline", affine=True).render(1)
    on = traced.max(-1) > 0
    assert on.mean() > 0.4
    ti, ri, ai = texel_indices(traced)[on], texel_indices(raster)[on], texel_indices(affine)[on]
    # Texels wrap (32 columns, 32 rows repeated 4 times): compare on the circle.
    err = np.abs((ri - ti + 16) % 32 - 16)
    err_affine = np.abs((ai - ti + 16) % 32 - 16)
    assert err.max() <= 1
    assert (err == 0).all(-1).mean() > 0.99
    assert err_affine.max() >= 4
    assert (err_affine > 1).any(-1).mean() > 0.2


def test_scanline_shading_is_the_ray_casters_where_visibility_agrees(tmp_path):
    """One source for shading: with shadows off and no mirrors, scanline and ray casting compute
    the same radiance wherever both see the same surface (textures, point and directional light)."""
    d = {
        "camera": camera([0.5, 1.5, 3.5], [0, 0.3, 0], 64, 48),
        "materials": {
            "bricks": {"kd": {"procedural": "bricks", "scale": 2}, "ks": 0.2, "exponent": 20},
            "wood": {"kd": {"texture": "bricks.png", "scale": [2, 1]}},
            "ball": {"kd": {"procedural": "marble"}},
        },
        "shapes": [
            {"type": "quad", "corner": [-2, 0, 2], "edge_u": [4, 0, 0], "edge_v": [0, 0, -4], "material": "bricks"},
            {"type": "box", "min": [-0.9, 0, -0.5], "max": [-0.2, 0.7, 0.2], "material": "wood"},
            {"type": "sphere", "center": [0.6, 0.45, 0.2], "radius": 0.45, "material": "ball"},
        ],
        "lights": [
            {"type": "point", "position": [1, 3, 2], "intensity": 10},
            {"type": "directional", "direction": [-0.3, -1, -0.4], "irradiance": 0.5},
        ],
        "scanline": {"shadows": False, "sphere_segments": 256},
        "render": {"ambient": 0.05},
    }
    scene = clrender.load_dict(d, base_dir=TEXTURES)
    ray = clrender.render(scene, method="raycast")
    scan = make_renderer(scene, "scanline").render(1)
    r = make_renderer(scene, "scanline")
    g, _ = r.gbuffer()
    rel = np.abs(scan - ray).max(-1) / np.maximum(ray.max(-1), 1e-3)
    same = rel < 1e-3
    assert same.mean() > 0.97  # the rest: silhouette pixels of the tessellated sphere, texel edges
    away = g[..., 0] != PRIM_SPHERE
    assert same[away].mean() > 0.995


# --------------------------------------------------------------------------- shadow maps


def shadow_scene(light: dict | list, size: int, **scanline) -> clrender.Scene:
    d = {
        "camera": camera([0.0, 3.0, 3.5], [0, 0, 0], 96, 72, fov=55),
        "materials": {"floor": {"kd": 0.6}, "box": {"kd": 0.4}},
        "shapes": [
            {"type": "quad", "corner": [-3, 0, 3], "edge_u": [6, 0, 0], "edge_v": [0, 0, -6], "material": "floor"},
            {"type": "box", "min": [-0.5, 0.3, -0.4], "max": [0.3, 0.8, 0.4], "material": "box"},
            {"type": "sphere", "center": [0.9, 0.5, 0.6], "radius": 0.35, "material": "box"},
        ],
        "lights": light if isinstance(light, list) else [light],
        "scanline": {"shadow_map_size": size, "sphere_segments": 96, **scanline},
    }
    return clrender.load_dict(d)


def floor_shadow_masks(scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    traced = clrender.render(scene, method="whitted", max_depth=0)
    r = make_renderer(scene, "scanline")
    mapped = r.render(1)
    g, _ = r.gbuffer()
    floor = (g[..., 0] == PRIM_TRIANGLE) & (g[..., 1] < 2)  # the floor quad's two triangles
    return floor, traced.max(-1) <= 1e-7, mapped.max(-1) <= 1e-7


@pytest.mark.parametrize(
    "light",
    [
        {"type": "point", "position": [0.6, 2.5, 0.9], "intensity": 8.0},
        {"type": "directional", "direction": [0.4, -1.0, -0.3], "irradiance": 1.5},
    ],
)
def test_shadow_map_shadows_match_shadow_rays(light):
    scene = shadow_scene(light, 2048)
    floor, traced, mapped = floor_shadow_masks(scene)
    a, b = traced & floor, mapped & floor
    iou = (a & b).sum() / (a | b).sum()
    assert a.sum() > 60
    assert iou >= 0.97, iou


def test_pcf_softens_only_the_shadow_edge():
    light = {"type": "point", "position": [0.6, 2.5, 0.9], "intensity": 8.0}
    hard = make_renderer(shadow_scene(light, 256), "scanline").render(1)
    soft = make_renderer(shadow_scene(light, 256, shadow_pcf=2), "scanline").render(1)
    partial = (soft.max(-1) > 1e-6) & (soft.max(-1) < hard.max(-1).max() * 0.9) & (hard.max(-1) <= 1e-7)
    assert partial.sum() > 10  # penumbra pixels that the hard map had fully shadowed
    np.testing.assert_allclose(np.median(soft), np.median(hard), rtol=0.05)


def acne_fraction(bias: float, slope: float) -> float:
    """Fraction of a lit, unoccluded, tilted floor that the shadow map wrongly darkens."""
    d = {
        "camera": camera([0.0, 2.0, 3.0], [0, 0, 0], 96, 72),
        "materials": {"floor": {"kd": 0.5}},
        "shapes": [
            {"type": "quad", "corner": [-3, 0, 3], "edge_u": [6, 0, 0], "edge_v": [0, 0.6, -6], "material": "floor"},
        ],
        "lights": [{"type": "directional", "direction": [1.0, -0.6, -0.2], "irradiance": 1.0}],
        "scanline": {"shadow_map_size": 256, "shadow_bias": bias, "shadow_slope_bias": slope},
    }
    scene = clrender.load_dict(d)
    traced = clrender.render(scene, method="whitted", max_depth=0).max(-1)
    mapped = make_renderer(scene, "scanline").render(1).max(-1)
    lit = traced > 1e-6
    return float((mapped[lit] < 0.5 * traced[lit]).mean())


def test_acne_at_zero_bias_disappears_with_bias():
    acne = acne_fraction(0.0, 0.0)
    constant_only = acne_fraction(0.5, 0.0)
    default = acne_fraction(0.5, 1.0)
    assert acne > 0.2, acne  # self-shadowing stripes over much of the floor
    assert default < 0.002, default
    assert constant_only > default  # at grazing light the slope-scaled part matters


def test_shadow_maps_are_reused_until_a_light_or_an_object_moves():
    lights = [
        {"type": "point", "position": [0.6, 2.5, 0.9], "intensity": 4.0},
        {"type": "directional", "direction": [0.4, -1.0, -0.3], "irradiance": 0.5},
    ]
    scene = shadow_scene(lights, 128)
    r = ScanlineRenderer(scene)
    first = r.render(1)
    assert r.shadow_maps.rendered == 7  # a cube for the point light, one map for the directional
    again = r.render(1)
    np.testing.assert_array_equal(first, again)
    assert r.shadow_maps.rendered == 7  # the next frame reuses them
    turned = np.array([-0.4, -1.0, -0.3]) / np.linalg.norm([-0.4, -1.0, -0.3])
    moved_light = dataclasses.replace(scene.lights[1], vector=turned)
    r.update_scene(dataclasses.replace(scene, lights=[scene.lights[0], moved_light]))
    third = r.render(1)
    assert r.shadow_maps.rendered == 8  # only the directional light's map again
    assert np.abs(third - first).max() > 1e-3
    ball = dataclasses.replace(scene.spheres[0], center=scene.spheres[0].center + [0.0, 0.3, 0.0])
    r.update_scene(dataclasses.replace(scene, lights=[scene.lights[0], moved_light], spheres=[ball]))
    r.render(1)
    assert r.shadow_maps.rendered == 15  # the geometry moved: every map again


def test_area_lights_are_not_shadow_mapped_but_still_light():
    d = {
        "camera": camera([0, 1, 3], [0, 0, 0], 32, 24),
        "materials": {"lamp": {"emission": 5.0, "two_sided": False}, "floor": {"kd": 0.5}},
        "shapes": [
            {"type": "quad", "corner": [-2, 0, 2], "edge_u": [4, 0, 0], "edge_v": [0, 0, -4], "material": "floor"},
            {
                "type": "quad",
                "corner": [-0.2, 1.5, -0.2],
                "edge_u": [0.4, 0, 0],
                "edge_v": [0, 0, 0.4],
                "material": "lamp",
            },
        ],
    }
    img = make_renderer(clrender.load_dict(d), "scanline").render(1)
    assert np.isfinite(img).all() and img.max() > 0


# --------------------------------------------------------------------------- environment maps


def env_scene(env: dict, **extra) -> dict:
    return {
        "camera": camera([0, 0.3, 3], [0, 0, 0], 64, 48),
        "materials": {"mirror": {"kd": 0.0, "kr": 1.0}},
        "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 0.8, "material": "mirror"}],
        "environment": env,
        **extra,
    }


ENVS = {
    "cube": {"type": "cube", "faces": CUBE},
    "latlong": {"type": "latlong", "file": "sky_latlong.png"},
    "mirror_ball": {"type": "mirror_ball", "file": "sky_ball.png"},
}


@pytest.mark.parametrize("kind", list(ENVS))
def test_environment_map_reflection_matches_the_ray_traced_mirror(kind):
    """Where the map's assumption holds (the environment infinitely far away), the scanline
    reflection map and the ray-traced mirror reflecting the same environment agree."""
    scene = clrender.load_dict(
        env_scene({**ENVS[kind], "filter": "bilinear"}, scanline={"sphere_segments": 256}), base_dir=TEXTURES
    )
    traced = clrender.render(scene, method="whitted")
    r = make_renderer(scene, "scanline")
    mapped = r.render(1)
    g, _ = r.gbuffer()
    background = g[..., 0] == 0
    np.testing.assert_array_equal(mapped[background], traced[background])
    sphere = g[..., 0] == PRIM_SPHERE
    close = np.abs(mapped - traced).max(-1) < 2e-3
    assert close[sphere].mean() > 0.97


def test_the_three_sky_maps_show_the_same_environment():
    """The cube, lat-long and mirror-ball files (made by scenes/textures/make_textures.py from one
    analytic sky) give the same background through each map's own lookup."""
    images = {}
    for kind, env in ENVS.items():
        d = {"camera": camera([0, 0, 0], [0.3, 0.2, -1.0], 48, 36, fov=100), "environment": env}
        images[kind] = clrender.render(clrender.load_dict(d, base_dir=TEXTURES), method="raycast")
    for kind in ("latlong", "mirror_ball"):
        err = np.abs(images[kind] - images["cube"]).max(-1)
        assert np.median(err) < 0.02, (kind, np.median(err))


def test_cube_map_texel_centres_return_their_texels(tmp_path):
    rng = np.random.default_rng(5)
    names = []
    for k in range(len(CUBE_FACES)):
        Image.fromarray(rng.integers(0, 256, (4, 4, 3), dtype=np.uint8)).save(tmp_path / f"f{k}.png")
        names.append(f"f{k}.png")
    d = {
        "camera": camera([0, 0, 0], [0, 0, -1], 4, 4, fov=90),
        "environment": {"type": "cube", "faces": names, "filter": "nearest"},
    }
    scene = clrender.load_dict(d, base_dir=tmp_path)
    env = scene.environment
    for k in range(6):  # the camera's view of face k is the face image itself
        look = cube_face_directions(k, 1)[0, 0]
        up = [0, 0, -1] if k == 2 else ([0, 0, 1] if k == 3 else [0, 1, 0])
        cam = dataclasses.replace(scene.camera, look_at=look, up=np.array(up, float))
        img = clrender.render(dataclasses.replace(scene, camera=cam), method="raycast")
        np.testing.assert_allclose(img, env.images[k], atol=1e-6)
        assert not np.allclose(env.images[k], env.images[(k + 1) % 6])


def test_environment_directions_round_trip():
    """numpy mirrors of the lookup conventions: lat-long and mirror-ball texel directions are
    unit vectors covering the sphere; mirror-ball directions at the centre look back at +z."""
    d = latlong_directions(16, 8)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1, rtol=1e-12)
    np.testing.assert_allclose(
        d[:, 8, 0], np.sin(np.pi * (1 - 2 * 8.5 / 16)) * np.sin(np.pi * (np.arange(8) + 0.5) / 8), atol=1e-12
    )
    b, inside = mirror_ball_directions(64)
    np.testing.assert_allclose(b[32, 32], [0, 0, 1], atol=0.05)
    assert inside.mean() == pytest.approx(np.pi / 4, abs=0.01)


@pytest.mark.parametrize("method", ["raycast", "whitted", "path"])
def test_environment_is_the_background_of_the_ray_tracers(method):
    d = {"camera": camera([0, 0, 0], [0.2, 0.1, -1.0], 24, 18, fov=80), "environment": ENVS["latlong"]}
    scene = clrender.load_dict(d, base_dir=TEXTURES)
    img = clrender.render(scene, method=method, spp=1)
    ref = clrender.render(scene, method="raycast", spp=1)
    assert img.max() > 0.05
    if method != "path":  # the path tracer jitters inside the pixel
        np.testing.assert_array_equal(img, ref)
    else:
        assert abs(img.mean() - ref.mean()) < 0.05 * ref.mean()


def test_rendered_cube_map_reflects_the_room_like_the_ray_tracer():
    """A cube map rendered from a mirror ball's centre (the ball left out), used as its
    reflection map, shows what the ray-traced mirror sees where the map's assumption holds:
    the surroundings far compared with the ball. The error shrinks with the ball."""
    room = clrender.load(SCENES / "cornell_whitted.toml")
    room = dataclasses.replace(room, spheres=[], camera=dataclasses.replace(room.camera, width=64, height=64))
    centre = np.array([0.0, -0.2, 0.2])
    env = clrender.render_cube_map(room, centre, 64, method="whitted", max_depth=2)
    mirror = clrender.scene.Material("mirror", np.zeros(3), np.zeros(3), 1.0, np.ones(3), np.zeros(3), 1.0, np.zeros(3))
    mats = [*room.materials, mirror]
    errors = {}
    for radius in (0.08, 0.005):
        ball = clrender.scene.Sphere(centre, radius, len(mats) - 1)
        fov = 2 * np.degrees(np.arcsin(radius / 0.72)) * 1.15  # the ball fills the frame
        cam = dataclasses.replace(room.camera, eye=np.array([0.0, -0.1, 0.9]), look_at=centre, fov=fov)
        with_ball = dataclasses.replace(room, materials=mats, spheres=[ball], camera=cam)
        traced = clrender.render(with_ball, method="whitted", max_depth=3)
        r = make_renderer(dataclasses.replace(with_ball, environment=env), "scanline")
        mapped = r.render(1)
        g, _ = r.gbuffer()
        on_ball = g[..., 0] == PRIM_SPHERE
        assert on_ball.sum() > 1500
        rel = np.abs(mapped - traced)[on_ball].max(-1) / np.maximum(traced[on_ball].max(-1), 0.02)
        errors[radius] = (np.median(rel), (rel < 0.1).mean())
    assert errors[0.005][0] < 0.02 and errors[0.005][1] > 0.85, errors
    assert errors[0.005][0] < errors[0.08][0] and errors[0.005][1] > errors[0.08][1], errors


# --------------------------------------------------------------------------- hybrid


def test_hybrid_equals_whitted_on_the_cornell_box():
    scene = clrender.load(SCENES / "cornell_whitted.toml")
    scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=96, height=96))
    whitted = clrender.render(scene, method="whitted", seed=2)  # the scene's 4 jittered spp
    r = make_renderer(scene, "hybrid")
    hybrid = r.render(seed=2)
    rel = np.abs(hybrid - whitted) / np.maximum(np.abs(whitted), 1e-3)
    assert r.stats.spp == 4
    assert np.median(rel) < 1e-5
    assert rel.max() < 1e-3, rel.max()


def test_hybrid_counts_only_secondary_rays():
    scene = clrender.load(SCENES / "cornell_whitted.toml")
    scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=32, height=32))
    w = clrender.make_renderer(scene, "whitted")
    w.render(1)
    h = make_renderer(scene, "hybrid")
    h.render(1)
    assert h.stats.rays == w.stats.rays - 32 * 32


# --------------------------------------------------------------------------- views and scenes


def test_cube_face_views_tile_the_sphere_of_directions():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    claimed = np.zeros(len(d), int)
    for k in range(6):
        xyz = cube_face_view(np.zeros(3), k, 64, 1e-3).project(d)
        inside = (xyz[:, 2] > 0) & (xyz[:, 0] >= 0) & (xyz[:, 0] < 64) & (xyz[:, 1] >= 0) & (xyz[:, 1] < 64)
        claimed += inside
    assert (claimed >= 1).all()


def test_ortho_view_covers_the_box():
    lo, hi = np.array([-1.0, 0.0, -2.0]), np.array([2.0, 1.0, 1.0])
    view = ortho_view(np.array([0.3, -1.0, 0.2]), lo, hi, 128)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    xyz = view.project(corners)
    assert (xyz[:, :2] >= 0).all() and (xyz[:, :2] <= 128).all() and (xyz[:, 2] > 0).all()


@pytest.mark.parametrize("name", ["textured_box", "checker_floor", "shadow_map", "env_sphere"])
def test_example_scenes_render_with_their_methods(name):
    scene = clrender.load(SCENES / f"{name}.toml")
    scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=48, height=36))
    for method in ("scanline", "whitted"):
        img = make_renderer(scene, method).render(1)
        assert np.isfinite(img).all() and img.max() > 0


def test_scanline_settings_are_validated():
    with pytest.raises(clrender.SceneError, match=r"scanline.shadow_map_size: must be >= 8, got 4"):
        clrender.load_dict({"camera": camera([0, 0, 1], [0, 0, 0]), "scanline": {"shadow_map_size": 4}})
    with pytest.raises(
        clrender.SceneError, match=r"scanline.sphere_segmets: unknown key \(did you mean 'sphere_segments'\?\)"
    ):
        clrender.load_dict({"camera": camera([0, 0, 1], [0, 0, 0]), "scanline": {"sphere_segmets": 8}})
    with pytest.raises(clrender.SceneError, match=r"environment.faces: must name six images"):
        clrender.load_dict({"camera": camera([0, 0, 1], [0, 0, 0]), "environment": {"type": "cube", "faces": CUBE[:5]}})
    with pytest.raises(clrender.SceneError, match=r"environment.faces\[2\]: no such file 'nope.png'"):
        faces = [*CUBE[:2], "nope.png", *CUBE[3:]]
        clrender.load_dict(
            {"camera": camera([0, 0, 1], [0, 0, 0]), "environment": {"type": "cube", "faces": faces}}, base_dir=TEXTURES
        )


def test_environment_maps_load_from_exr(tmp_path):
    clrender.save(clrender.load_image(TEXTURES / "sky_latlong.png"), tmp_path / "sky.exr")
    d = {"camera": camera([0, 0, 0], [0.2, 0.1, -1.0], 24, 18, fov=80), "environment": ENVS["latlong"]}
    png = clrender.render(clrender.load_dict(d, base_dir=TEXTURES), method="raycast")
    d["environment"] = {"type": "latlong", "file": "sky.exr"}
    exr = clrender.render(clrender.load_dict(d, base_dir=tmp_path), method="raycast")
    np.testing.assert_allclose(exr, png, rtol=1e-6, atol=1e-7)


def test_render_and_cli_dispatch_the_raster_methods(tmp_path, capsys):
    from clrender.cli import main

    scene = clrender.load(SCENES / "checker_floor.toml")
    small = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=32, height=24))
    np.testing.assert_array_equal(clrender.render(small, method="scanline"), make_renderer(small, "scanline").render())
    out = tmp_path / "a.png"
    assert main(["render", str(SCENES / "checker_floor.toml"), "-o", str(out), "--width", "32", "--affine"]) == 0
    assert out.exists() and "method: scanline" in capsys.readouterr().out
    args = ["render", str(SCENES / "checker_floor.toml"), "-o", str(out), "--width", "32", "--affine"]
    assert main([*args, "--method", "whitted"]) == 2
    assert "--affine applies to the scanline and hybrid methods only" in capsys.readouterr().err


def test_environment_rotation_matrix_is_the_frame_of_the_map():
    """rotation = R (the map's frame in the world) turns the sky as R does: R about +y by 30
    degrees is rotate = 30, and a tilt about +x moves the horizon (the image changes)."""
    d = {"camera": camera([0, 0, 0], [0.2, 0.1, -1.0], 24, 18, fov=80), "environment": dict(ENVS["latlong"])}
    d["environment"]["rotate"] = 30
    by_angle = clrender.render(clrender.load_dict(d, base_dir=TEXTURES), method="raycast")
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    d["environment"] = {**ENVS["latlong"], "rotation": [[c, 0, s], [0, 1, 0], [-s, 0, c]]}
    by_matrix = clrender.render(clrender.load_dict(d, base_dir=TEXTURES), method="raycast")
    np.testing.assert_allclose(by_matrix, by_angle, rtol=1e-5, atol=1e-6)
    d["environment"] = {**ENVS["latlong"], "rotation": [[1, 0, 0], [0, c, -s], [0, s, c]]}
    tilted = clrender.render(clrender.load_dict(d, base_dir=TEXTURES), method="raycast")
    assert np.abs(tilted - by_angle).mean() > 1e-2
    d["environment"] = {**ENVS["latlong"], "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}
    with pytest.raises(clrender.SceneError, match="must be a rotation"):
        clrender.load_dict(d, base_dir=TEXTURES)
