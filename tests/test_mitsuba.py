"""Mitsuba 3 scenes in (clrender/mitsuba.py): XML files and load_dict dictionaries read into the
one scene model. Mitsuba's own Cornell box, as the peer dictionary and as XML, renders bit for
bit what scenes/cornell.toml (written number for number from it) renders; the XML machinery
(defaults, -D, includes, refs, transforms, spectra) against hand-computed values; what is not
supported says so in one line naming file and line; hostile files fail in one line."""

from __future__ import annotations

import dataclasses
import json
import math
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

import clrender
from clrender import mitsuba
from clrender.errors import SceneError

REPO = Path(__file__).resolve().parents[1]
PEER = REPO.parent / "shared" / "peers" / "mitsuba_cornell.json"
CORNELL_XML = REPO / "tests" / "data" / "mitsuba" / "cornell_box.xml"


def small(scene, size=24):
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=size, height=size))


@pytest.fixture(scope="module")
def cornell_toml_image():
    return clrender.render(small(clrender.load(REPO / "scenes/cornell.toml")), "path", spp=16, seed=3)


@pytest.mark.skipif(not PEER.exists(), reason="../shared/peers is not beside the clone")
def test_the_peer_dictionary_renders_as_scenes_cornell(cornell_toml_image):
    scene = clrender.load_dict(json.loads(PEER.read_text()), source="peer.json")
    assert scene.warnings == []
    np.testing.assert_array_equal(clrender.render(small(scene), "path", spp=16, seed=3), cornell_toml_image)


def test_the_xml_cornell_box_renders_as_scenes_cornell(cornell_toml_image):
    scene = clrender.load(CORNELL_XML, defines={"res": "24"})
    assert scene.warnings == [] and (scene.camera.width, scene.settings.spp) == (24, 64)
    np.testing.assert_array_equal(clrender.render(scene, "path", spp=16, seed=3), cornell_toml_image)


def write(folder: Path, name: str, body: str, version: str = "3.0.0") -> Path:
    path = folder / name
    path.write_text(f'<scene version="{version}">\n{body}\n</scene>\n')
    return path


SENSOR = """
<sensor type="perspective">
    <float name="fov" value="$fov"/>
    <transform name="to_world"><lookat origin="1, 2, 3" target="1, 2, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="40"/><integer name="height" value="20"/><rfilter type="box"/></film>
</sensor>
"""


def test_defaults_substitution_and_command_line_defines(tmp_path):
    path = write(tmp_path, "s.xml", '<default name="fov" value="60"/>' + SENSOR)
    scene = clrender.load(path)
    # fov_axis x (Mitsuba's default): 60 degrees across 40 pixels is this much across 20
    assert scene.camera.fov == pytest.approx(math.degrees(2 * math.atan(math.tan(math.radians(30)) * 0.5)))
    assert np.allclose(scene.camera.eye, [1, 2, 3]) and np.allclose(scene.camera.look_at, [1, 2, 2])
    wide = clrender.load(path, defines={"fov": "90"})
    assert wide.camera.fov == pytest.approx(math.degrees(2 * math.atan(0.5)))
    with pytest.raises(SceneError, match=r"\$fov is not defined"):
        clrender.load(write(tmp_path, "t.xml", SENSOR))


@pytest.mark.parametrize(
    ("axis", "tan_half"),
    [("x", 0.5), ("y", 1.0), ("smaller", 1.0), ("larger", 0.5), ("diagonal", 1 / math.sqrt(5))],
)
def test_fov_axis(tmp_path, axis, tan_half):
    body = SENSOR.replace(
        '<float name="fov" value="$fov"/>', f'<float name="fov" value="90"/><string name="fov_axis" value="{axis}"/>'
    )
    scene = clrender.load(write(tmp_path, "s.xml", body))
    assert math.tan(math.radians(scene.camera.fov) / 2) == pytest.approx(tan_half)


def test_transforms_compose_in_the_order_written(tmp_path):
    shapes = """
    <shape type="sphere"><float name="radius" value="0.5"/>
        <transform name="to_world"><translate x="2"/><rotate y="1" angle="90"/><scale value="2"/></transform></shape>
    <shape type="sphere"><float name="radius" value="0.5"/>
        <transform name="to_world"><scale value="2"/><rotate y="1" angle="90"/><translate x="2"/></transform></shape>
    <shape type="rectangle"><transform name="to_world"><matrix value="1 0 0 5  0 1 0 0  0 0 1 0  0 0 0 1"/></transform></shape>
    """
    scene = clrender.load(write(tmp_path, "s.xml", '<default name="fov" value="40"/>' + SENSOR + shapes))
    a, b = scene.spheres
    # translate then rotate by +90 about y then scale: (2,0,0) -> (0,0,-2) -> (0,0,-4)
    assert np.allclose(a.center, [0, 0, -4]) and a.radius == pytest.approx(1.0)
    assert np.allclose(b.center, [2, 0, 0]) and b.radius == pytest.approx(1.0)
    assert np.allclose(scene.meshes[0].positions.reshape(-1, 3).mean(0), [5, 0, 0])


def test_includes_refs_and_spectra(tmp_path):
    (tmp_path / "parts").mkdir()
    write(
        tmp_path / "parts",
        "mats.xml",
        """
    <bsdf type="diffuse" id="grey"><spectrum name="reflectance" value="0.25"/></bsdf>
    <bsdf type="diffuse" id="flat"><spectrum name="reflectance" value="400:0.5, 700:0.5"/></bsdf>
    """,
    )
    body = (
        '<default name="fov" value="40"/>'
        + SENSOR
        + """
    <include filename="parts/mats.xml"/>
    <shape type="sphere"><ref id="grey"/></shape>
    <shape type="sphere"><point name="center" x="3" y="0" z="0"/><ref id="flat"/></shape>
    <emitter type="point"><point name="position" value="0, 5, 0"/><rgb name="intensity" value="2, 3, 4"/></emitter>
    <emitter type="constant"><rgb name="radiance" value="0.1"/></emitter>
    """
    )
    scene = clrender.load(write(tmp_path, "s.xml", body))
    kd = [scene.materials[s.material].kd for s in scene.spheres]
    assert np.allclose(kd[0], 0.25)
    assert np.allclose(kd[1], 0.5, atol=2e-3)  # a flat spectrum is grey (the CIE fit is within 1 %)
    assert np.allclose(scene.lights[0].vector, [0, 5, 0]) and np.allclose(scene.lights[0].power, [2, 3, 4])
    assert np.allclose(scene.settings.background, 0.1)
    red = mitsuba.spectrum_to_rgb(np.array([[360, 0], [599, 0], [600, 1], [830, 1]]))
    assert red[0] > 0.7 and red[0] > 3 * abs(red[1]) and abs(red[2]) < 0.05  # long wavelengths are red


def test_unsupported_plugins_are_one_line_each(tmp_path):
    body = (
        '<default name="fov" value="40"/>'
        + SENSOR
        + """
    <shape type="sphere"><bsdf type="hair"/></shape>
    <shape type="sphere"><bsdf type="bumpmap"><bsdf type="diffuse"/></bsdf></shape>
    <emitter type="projector"><point name="position" value="0,1,0"/></emitter>
    <integrator type="path"/>
    """
    )
    path = write(tmp_path, "s.xml", body)
    scene = clrender.load(path)
    lines = scene.warnings
    assert all(line.startswith(f"{path}:") and "\n" not in line for line in lines), lines
    text = "\n".join(lines)
    hair = next(i for i, line in enumerate(path.read_text().splitlines(), 1) if "hair" in line)
    assert f"{path}:{hair}: bsdf type 'hair' is not supported (rendered as diffuse 0.5)" in text
    assert "bsdf 'bumpmap': the map is not supported (rendered without it)" in text
    assert "emitter type 'projector' is not supported (skipped)" in text
    assert "max_depth -1 (unlimited) is rendered with max_depth 64" in text
    assert scene.settings.max_depth == 64 and len(scene.spheres) == 2


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ('<shape type="sphere"><ref id="nope"/></shape>', "names no object declared before it"),
        ("<bogus/>", "unknown element <bogus>"),
        ('<shape type="sphere"><float name="radius" value="big"/></shape>', "not a number: 'big'"),
        ('<shape><float name="radius" value="1"/></shape>', "needs a 'type' attribute"),
        ('<include filename="/etc/passwd"/>', "lies outside the scene's folder"),
        ('<shape type="ply"><string name="filename" value="../x.ply"/></shape>', "lies outside the scene's folder"),
        ('<shape type="sphere"><transform name="to_world"><rotate angle="3"/></transform></shape>', "non-zero axis"),
    ],
)
def test_bad_xml_is_one_line_naming_file_and_line(tmp_path, body, message):
    path = write(tmp_path, "s.xml", '<default name="fov" value="40"/>' + SENSOR + body)
    with pytest.raises(SceneError) as err:
        clrender.load(path)
    text = str(err.value)
    assert "\n" not in text and text.startswith(str(path)) and message in text, text


def test_hostile_xml(tmp_path):
    bomb = '<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol">]><scene version="3.0.0">&lol;</scene>'
    (tmp_path / "bomb.xml").write_text(bomb)
    with pytest.raises(SceneError, match="DOCTYPE declarations are not accepted"):
        clrender.load(tmp_path / "bomb.xml")
    (tmp_path / "broken.xml").write_text('<scene version="3.0.0"><shape type="sphere">')
    with pytest.raises(SceneError, match=r"broken.xml: line 1: invalid XML"):
        clrender.load(tmp_path / "broken.xml")
    (tmp_path / "loop.xml").write_text('<scene version="3.0.0"><include filename="loop.xml"/></scene>')
    with pytest.raises(SceneError, match="nested more than 16 deep"):
        clrender.load(tmp_path / "loop.xml")
    (tmp_path / "deep.xml").write_text('<scene version="3.0.0">' + "<shape>" * 20000 + "</shape>" * 20000 + "</scene>")
    with pytest.raises(SceneError):
        clrender.load(tmp_path / "deep.xml")


def test_ply_ascii_and_binary_and_serialized(tmp_path):
    verts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    uv = verts[:, :2]
    head = "ply\nformat {}\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
    head += "property float u\nproperty float v\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
    ascii_body = "".join(f"{x} {y} {z} {u} {v}\n" for (x, y, z), (u, v) in zip(verts, uv, strict=True)) + "4 0 1 2 3\n"
    (tmp_path / "a.ply").write_text(head.format("ascii 1.0") + ascii_body)
    binary = np.c_[verts, uv].astype("<f4").tobytes() + struct.pack("<B4i", 4, 0, 1, 2, 3)
    (tmp_path / "b.ply").write_bytes(head.format("binary_little_endian 1.0").encode() + binary)
    for name in ("a.ply", "b.ply"):
        v, f, n, t = mitsuba.read_ply(tmp_path / name)
        np.testing.assert_allclose(v, verts)
        np.testing.assert_array_equal(f, [[0, 1, 2], [0, 2, 3]])
        assert n is None and np.allclose(t, uv)
    # Mitsuba's .serialized: header, then a zlib stream with flags, name, counts and arrays;
    # a table of mesh offsets and their count at the end.
    flags = 0x0001  # per-vertex normals, float32
    payload = struct.pack("<I", flags) + b"quad\x00" + struct.pack("<QQ", 4, 2)
    payload += verts.astype("<f4").tobytes() + np.tile([0, 0, 1], (4, 1)).astype("<f4").tobytes()
    payload += np.array([[0, 1, 2], [0, 2, 3]], "<u4").tobytes()
    blob = struct.pack("<HH", 0x041C, 4) + zlib.compress(payload)
    (tmp_path / "m.serialized").write_bytes(blob + struct.pack("<QI", 0, 1))
    v, f, n, t = mitsuba.read_serialized(tmp_path / "m.serialized")
    np.testing.assert_allclose(v, verts) and np.testing.assert_allclose(n, [[0, 0, 1]] * 4)
    assert t is None and f.tolist() == [[0, 1, 2], [0, 2, 3]]
    body = (
        '<default name="fov" value="40"/>'
        + SENSOR
        + """
    <shape type="ply"><string name="filename" value="a.ply"/></shape>
    <shape type="serialized"><string name="filename" value="m.serialized"/></shape>
    <emitter type="directional"><vector name="direction" value="0, 0, -1"/></emitter>"""
    )
    scene = clrender.load(write(tmp_path, "s.xml", body))
    assert scene.triangle_count == 4 and scene.warnings == []
    with pytest.raises(SceneError, match="shape_index 3 out of range"):
        clrender.load(
            write(
                tmp_path,
                "t.xml",
                body.replace('value="m.serialized"/>', 'value="m.serialized"/><integer name="shape_index" value="3"/>'),
            )
        )


def test_cli_renders_xml_with_defines(tmp_path):
    import subprocess
    import sys

    cmd = [
        sys.executable,
        "-m",
        "clrender.cli",
        "render",
        str(CORNELL_XML),
        "-o",
        "c.png",
        "-D",
        "res=16",
        "-D",
        "spp=2",
    ]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "size: 16x16  spp: 2" in proc.stdout
    proc = subprocess.run([*cmd[:7], "-D", "oops"], cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 2 and "-D: expected NAME=VALUE" in proc.stderr


@pytest.mark.parametrize(
    "name", ["cornell_box", "materials", "shapes", "plastic", "conductors", "sheets", "anisotropic", "orthographic"]
)
def test_imported_scenes_match_mitsuba_per_pixel(device, name):
    """Per-pixel Z-test against Mitsuba 3.9.1's own render of the same XML (16 batches of 256 spp
    each side at 32x32: references by benchmarks/mitsuba_references.py, committed). Covers
    rectangle, cube, disk, cylinder, sphere, glass with named iors, mirror and rough conductors,
    named (Au, Cu, Ag, Al) and explicit eta/k conductors, Beckmann and GGX, anisotropic alpha_u /
    alpha_v, blendbsdf, two-sided diffuse, smooth and
    rough plastic (linear, nonlinear, tinted), thin dielectric, rough dielectric, mask, area,
    point, spot, directional and constant emitters, and an emitter's default (black) bsdf."""
    path = REPO / "tests" / "data" / "mitsuba" / f"{name}.xml"
    assert_matches_reference(clrender.load(path, defines={"res": "32"}), path.with_suffix(""), device)


def assert_matches_reference(scene, stem: Path, device, spp: int = 256) -> None:
    """16 renders of `spp` against Mitsuba's reference STEM.ref.exr with its variance
    STEM.ref.var.exr: the per-pixel Z-test passes and the means agree to 0.5 %."""
    from clrender import metrics

    ref = clrender.load_image(stem.with_name(stem.name + ".ref.exr"))
    ref_var = clrender.load_image(stem.with_name(stem.name + ".ref.var.exr"))
    renderer = clrender.make_renderer(scene, "path", device=device)
    stack = np.stack([renderer.render(spp=spp, seed=1000 + i).astype(np.float64) for i in range(16)])
    img, img_var = stack.mean(0), metrics.sample_variance(stack) / 16
    ok, fraction, _ = metrics.z_test(img, img_var, ref, ref_var, dof=15)
    assert ok, f"{stem.name}: {fraction:.4f} of pixels pass"
    assert abs(img.mean() / ref.mean() - 1) < 0.005


@pytest.mark.parametrize(
    "name", ["materials", "sheets", "orthographic", pytest.param("shapes", marks=pytest.mark.slow)]
)
def test_every_method_renders_an_imported_scene(device, name):
    """Whitted, scanline and the photon methods read the imported materials too (one of each
    family of readers: raycast, distributed and hybrid shade as Whitted does, the illumination
    map as the photon methods, SPPM's photon pass as photon mapping's: its visible points on the
    sheets alone; all nine run in the slow-marked scene)."""
    from clrender.methods import make_renderer
    from clrender.scene import METHODS

    res = "32" if name == "orthographic" else "8"  # its film crops 26x24 out of 32x32 pixels
    scene = clrender.load(REPO / "tests" / "data" / "mitsuba" / f"{name}.xml", defines={"res": res})
    size = (scene.camera.height, scene.camera.width, 3)
    methods = ("whitted", "scanline", "photon", *(("sppm",) if name == "sheets" else ()))
    for method in METHODS if name == "shapes" else methods:
        image = make_renderer(scene, method, device=device).render(spp=2, seed=1)
        assert image.shape == size and np.isfinite(image).all() and image.mean() > 0.05, method


def test_film_crop_is_a_window_of_the_full_frame(device, tmp_path):
    """hdrfilm crop_offset/crop_width/crop_height: the pixels of the window, nothing else (ray
    casting is deterministic, so the crop equals the same pixels of the full render)."""
    src = (REPO / "tests" / "data" / "mitsuba" / "materials.xml").read_text()
    full_scene = clrender.load(REPO / "tests" / "data" / "mitsuba" / "materials.xml", defines={"res": "24"})
    full = clrender.render(full_scene, method="raycast", spp=1, device=device)
    crop = '<integer name="crop_offset_x" value="5"/><integer name="crop_offset_y" value="7"/>'
    crop += '<integer name="crop_width" value="11"/><integer name="crop_height" value="9"/>'
    path = tmp_path / "cropped.xml"
    path.write_text(src.replace('<rfilter type="box"/>', '<rfilter type="box"/>' + crop))
    scene = clrender.load(path, defines={"res": "24"})
    assert (scene.camera.width, scene.camera.height) == (11, 9)
    part = clrender.render(scene, method="raycast", spp=1, device=device)
    np.testing.assert_allclose(part, full[7:16, 5:16], rtol=1e-4, atol=1e-5)
    # a crop scales with the image when the CLI resizes it
    assert scene.camera.resized(22, 18).window == (10.0, 14.0, 48.0, 48.0)


def test_flip_normals_and_face_normals(tmp_path):
    """flip_normals turns a mesh's front (an area light shining away lights the floor once
    flipped); face_normals drops a mesh's vertex normals. Spheres cannot flip (one warning)."""
    light = """<shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="-90"/><translate y="2"/></transform>
        <emitter type="area"><rgb name="radiance" value="5"/></emitter>{flip}</shape>"""
    floor = '<shape type="rectangle"><transform name="to_world"><scale value="3"/><rotate x="1" angle="-90"/></transform></shape>'
    cam = SENSOR.replace("$fov", "60").replace('origin="1, 2, 3" target="1, 2, 0"', 'origin="0, 1, 3" target="0, 0, 0"')
    images = []
    for flip in ("", '<boolean name="flip_normals" value="true"/>'):
        scene = clrender.load(write(tmp_path, "f.xml", cam + floor + light.format(flip=flip)))
        images.append(clrender.render(scene, method="path", spp=16))
    assert images[0].mean() < 0.05 and images[1].mean() > 5 * max(images[0].mean(), 0.01)
    ply = tmp_path / "tri.ply"
    ply.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                   "property float nx\nproperty float ny\nproperty float nz\nelement face 1\n"
                   "property list uchar int vertex_indices\nend_header\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n"
                   "3 0 1 2\n")  # fmt: skip
    body = cam + '<shape type="ply"><string name="filename" value="tri.ply"/>{}</shape>'
    smooth = clrender.load(write(tmp_path, "p.xml", body.format("")))
    flat = clrender.load(write(tmp_path, "q.xml", body.format('<boolean name="face_normals" value="true"/>')))
    assert smooth.meshes[0].normals is not None and flat.meshes[0].normals is None
    sphere = '<shape type="sphere"><boolean name="flip_normals" value="true"/></shape>'
    scene = clrender.load(write(tmp_path, "s.xml", cam + sphere))
    assert any("sphere: flip_normals is not supported" in w for w in scene.warnings)


DOC_SCENES = ["bsdf_conductor_gold", "bsdf_roughconductor_anisotropic_aluminium", "bsdf_roughplastic_beckmann",
              "bsdf_thindielectric_glass", "bsdf_roughdielectric_rough"]  # fmt: skip


@pytest.mark.parametrize("name", DOC_SCENES)
def test_mitsuba_documentation_scenes_match_mitsuba(device, name):
    """Mitsuba's own material previews (its documentation's scenes, unchanged: a serialized mesh
    under a rotated museum environment, <path> search folders, includes, a checkerboard with
    to_uv) pass the per-pixel Z-test against Mitsuba's render at 40x30 with a box filter
    (benchmarks/mitsuba_doc_scenes.py)."""
    import dataclasses

    root = REPO / "tests" / "data" / "mitsuba" / "mitsuba-data"
    scene = clrender.load(root / "docs" / "scenes" / f"{name}.xml", allow_paths=[root / "common"])
    assert [w.split(": ", 1)[1] for w in scene.warnings] == [
        "integrator max_depth -1 (unlimited) is rendered with max_depth 64",
        "rfilter 'gaussian' is rendered with a box filter",
    ]
    scene = dataclasses.replace(scene, camera=scene.camera.resized(40, 30))
    # Rough materials at 64 spp: with the environment sampled as a light (0c870b2) a sample's
    # variance is 5.4x lower there (benchmarks/bench_path.py matpreview: RMSE^2 x samples), so
    # 64 spp leave 0.74x the variance 256 did before, in a third of the time (they had become
    # the suite's slowest tests). Smooth ones keep 256: a delta BSDF takes no light sample.
    assert_matches_reference(scene, root / "refs" / name, device, spp=64 if "rough" in name else 256)


DISK_XML = """<scene version="3.0.0">
    <sensor type="perspective"><film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/></film></sensor>
    <bsdf type="diffuse" id="grey"><rgb name="reflectance" value="0.5"/></bsdf>
    <shape type="disk">
        <transform name="to_world">{transform}</transform>
        {inner}
    </shape>
</scene>"""


@pytest.mark.parametrize(
    ("transform", "inner", "plane"),
    [
        ('<scale value="2.5"/><rotate x="1" angle="-90"/><translate y="0.5"/>', '<ref id="grey"/>', True),
        ('<scale value="2"/><translate x="1"/>', '<ref id="grey"/><boolean name="flip_normals" value="true"/>', True),
        ('<scale x="2" y="1" z="1"/>', '<ref id="grey"/>', False),  # an ellipse
        ("", '<emitter type="area"><rgb name="radiance" value="1"/></emitter>', False),  # a light
        ("", '<bsdf type="diffuse"><texture type="checkerboard" name="reflectance"/></bsdf>', False),
    ],
    ids=["rotated", "flipped", "non-uniform", "emitting", "textured"],
)
def test_disks_import_as_bounded_planes_where_exact(tmp_path, transform, inner, plane):
    """A Mitsuba disk scaled uniformly, neither emitting nor textured, is a plane bounded by its
    circle (centre, normal local +z or its flip, radius the scale); else a tessellated mesh."""
    path = tmp_path / "disk.xml"
    path.write_text(DISK_XML.format(transform=transform, inner=inner))
    scene = clrender.load(path)
    assert len(scene.planes) == int(plane)
    assert (scene.triangle_count == 0) == plane
    if not plane:
        return
    (pl,) = scene.planes
    if "rotate" in transform:
        np.testing.assert_allclose(pl.point, [0, 0.5, 0], atol=1e-12)
        np.testing.assert_allclose(pl.normal, [0, 1, 0], atol=1e-12)
        assert pl.radius == pytest.approx(2.5)
    else:
        np.testing.assert_allclose(pl.point, [1, 0, 0], atol=1e-12)
        np.testing.assert_allclose(pl.normal, [0, 0, -1], atol=1e-12)
        assert pl.radius == pytest.approx(2.0)


@pytest.mark.parametrize(("segments", "rings"), [(128, 4), (128, 1), (12, 3), (7, 5)])
def test_disk_rings_triangulate_the_polygon(segments, rings):
    """mitsuba.disk_rings: counter-clockwise triangles (normal +z) that cover the regular
    segments-gon once (their areas sum to its area, every inner edge is shared by exactly two of
    them) with its outline as the boundary, and no sliver of the fan's kind."""
    from collections import Counter

    from clrender.mitsuba import disk_rings

    d = disk_rings(segments, rings)
    v, t = np.array(d["vertices"]), np.array(d["triangles"])
    p = v[t]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert (cross[:, 2] > 0).all()
    np.testing.assert_allclose(cross[:, 2].sum() / 2, segments / 2 * np.sin(2 * np.pi / segments), rtol=1e-12)
    edges = Counter(tuple(sorted(e)) for a, b, c in t for e in ((a, b), (b, c), (c, a)))
    boundary = sorted(e for e, k in edges.items() if k == 1)
    assert set(edges.values()) <= {1, 2}
    a = 2 * np.pi * np.arange(segments) / segments
    np.testing.assert_allclose(v[:segments, :2], np.c_[np.cos(a), np.sin(a)], atol=1e-15)
    assert boundary == sorted(tuple(sorted((i, (i + 1) % segments))) for i in range(segments))
    if rings > 1 and segments >= 64:
        longest = np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2).max(axis=1)
        assert (longest**2 / cross[:, 2]).max() < 8  # a fan of 128 slivers: 20
