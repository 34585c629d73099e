"""Smooth vertex normals for meshes without normals (clrender/scene.py smooth_vertex_normals):
Mitsuba gives every obj, ply and serialized mesh that has none angle-weighted vertex normals
unless face_normals is set, so its scenes import with them; tessellated cylinders carry their
analytic radial normal."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import clrender
from clrender.errors import SceneError
from clrender.scene import smooth_vertex_normals


def reference_normals(pos: np.ndarray, vertex: np.ndarray) -> np.ndarray:
    """Corner by corner, with arccos: the definition, written independently."""
    acc = {}
    for face, ids in zip(pos, vertex, strict=True):
        n = np.cross(face[1] - face[0], face[2] - face[0])
        if np.linalg.norm(n) == 0:
            continue
        n = n / np.linalg.norm(n)
        for k in range(3):
            a, b = face[(k + 1) % 3] - face[k], face[(k + 2) % 3] - face[k]
            angle = np.arccos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)), -1, 1))
            acc[ids[k]] = acc.get(ids[k], 0) + angle * n
    out = np.zeros(pos.shape)
    for f, ids in enumerate(vertex):
        for k in range(3):
            v = acc.get(ids[k], np.zeros(3))
            out[f, k] = v / np.linalg.norm(v) if np.linalg.norm(v) > 0 else 0
    return out


def test_random_meshes_match_the_definition():
    rng = np.random.default_rng(7)
    for _ in range(20):
        verts = rng.normal(size=(rng.integers(3, 30), 3))
        tris = rng.integers(0, len(verts), size=(rng.integers(1, 40), 3))
        tris = tris[(tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])]
        if not len(tris):
            continue
        got = smooth_vertex_normals(verts[tris], tris)
        np.testing.assert_allclose(got, reference_normals(verts[tris], tris), atol=1e-9)


def test_a_cube_corner_does_not_depend_on_how_its_faces_are_cut():
    """Angle weights, not area weights: the face z = 0 is cut into two triangles at the corner
    and the faces x = 0 and y = 0 are one triangle each, yet each face meets the corner at 90
    degrees, so the corner's normal is the diagonal (area weights would lean it towards -z)."""
    o, x, y, z, xy = (np.array(p, float) for p in ([0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]))
    pos = np.array([[o, y, xy], [o, xy, x], [o, z, y], [o, x, z]])  # wound outwards: -z, -z, -x, -y
    table: dict = {}
    ids = np.array([[table.setdefault(tuple(p), len(table)) for p in face] for face in pos])
    normals = smooth_vertex_normals(pos, ids)
    np.testing.assert_allclose(normals[:, 0], np.tile(-np.ones(3) / np.sqrt(3), (4, 1)), atol=1e-12)


def test_zero_area_faces_add_nothing_and_lone_vertices_get_zero():
    pos = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 0], [2, 0, 0], [4, 0, 0]]], float)
    ids = np.array([[0, 1, 2], [0, 3, 4]])
    normals = smooth_vertex_normals(pos, ids)
    np.testing.assert_allclose(normals[0], np.tile([0, 0, 1], (3, 1)))
    np.testing.assert_array_equal(normals[1, 1:], 0)  # vertices of the degenerate face alone
    assert np.isfinite(normals).all()


def test_a_closed_sphere_mesh_gets_nearly_radial_normals():
    rows, cols = 24, 48
    theta, phi = np.meshgrid(np.linspace(0, np.pi, rows + 1), np.linspace(0, 2 * np.pi, cols, endpoint=False))
    verts = np.c_[(np.sin(theta) * np.cos(phi)).ravel(), np.cos(theta).ravel(), (np.sin(theta) * np.sin(phi)).ravel()]
    index = np.arange(verts.shape[0]).reshape(cols, rows + 1)
    tris = []
    for c in range(cols):
        for r in range(rows):
            a, b, d, e = index[c, r], index[(c + 1) % cols, r], index[c, r + 1], index[(c + 1) % cols, r + 1]
            tris += [[a, b, d], [b, e, d]]
    tris = np.array(tris)
    normals = smooth_vertex_normals(verts[tris], tris)
    radial = verts[tris]
    inside = np.abs(radial[..., 1]) < 0.99  # (the poles repeat a vertex per column: separate vertices)
    cos = np.einsum("ijk,ijk->ij", normals, radial)[inside]
    assert cos.min() > 0.999


def _mesh_scene(tmp_path: Path, shape: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(
        "[camera]\neye = [0, 0, 4]\nlook_at = [0, 0, 0]\nwidth = 8\nheight = 8\n"
        '[[lights]]\ntype = "point"\nposition = [0, 2, 4]\nintensity = [5, 5, 5]\n'
        f'[[shapes]]\ntype = "mesh"\n{shape}\n'
    )
    return path


TRIS = "vertices = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1]]\ntriangles = [[0, 1, 2], [1, 3, 2]]\n"


def test_toml_meshes_smooth_in_world_space_and_keep_their_own_normals(tmp_path):
    m = [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    scene = clrender.load(_mesh_scene(tmp_path, TRIS + f"smooth_normals = true\ntransform = {{matrix = {m}}}"))
    mesh = scene.meshes[0]
    np.testing.assert_allclose(mesh.normals, smooth_vertex_normals(mesh.positions, np.array([[0, 1, 2], [1, 3, 2]])))
    flat = clrender.load(_mesh_scene(tmp_path, TRIS)).meshes[0]
    assert flat.normals is None
    given = TRIS + "normals = [[0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, 1]]\nsmooth_normals = true"
    np.testing.assert_allclose(
        clrender.load(_mesh_scene(tmp_path, given)).meshes[0].normals, np.tile([0, 0, 1.0], (2, 3, 1))
    )
    # flipped, the normals follow the other side
    flipped = clrender.load(_mesh_scene(tmp_path, TRIS + "smooth_normals = true\nflip_normals = true")).meshes[0]
    assert (np.einsum("ijk,ik->ij", flipped.normals, np.cross(
        flipped.positions[:, 1] - flipped.positions[:, 0], flipped.positions[:, 2] - flipped.positions[:, 0])) > 0).all()  # fmt: skip


def test_smooth_and_face_normals_together_is_one_clear_error(tmp_path):
    with pytest.raises(SceneError, match="smooth_normals.*cannot be combined with face_normals"):
        clrender.load(_mesh_scene(tmp_path, TRIS + "smooth_normals = true\nface_normals = true"))


def _ply(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(verts)}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")  # fmt: skip
    body = "".join(" ".join(map(str, v)) + "\n" for v in verts) + "".join(
        "3 " + " ".join(map(str, f)) + "\n" for f in faces
    )
    path.write_text(head + body)


XML = """<scene version="3.0.0">
<sensor type="perspective"><transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
<film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/></film></sensor>
<emitter type="constant"/>
{}
</scene>"""


def test_mitsuba_meshes_without_normals_import_smooth_unless_face_normals(tmp_path):
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1]], float)
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    _ply(tmp_path / "m.ply", verts, faces)
    (tmp_path / "m.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in verts) + "f 1 2 3\nf 2 4 3\n")
    rot = '<transform name="to_world"><rotate y="1" angle="30"/><scale x="2"/></transform>'
    for kind in ("ply", "obj"):
        shape = f'<shape type="{kind}"><string name="filename" value="m.{kind}"/>{rot}{{}}</shape>'
        (tmp_path / "a.xml").write_text(XML.format(shape.format("")))
        mesh = clrender.load(tmp_path / "a.xml").meshes[0]
        np.testing.assert_allclose(mesh.normals, smooth_vertex_normals(mesh.positions, faces), atol=1e-12)
        flat = '<boolean name="face_normals" value="true"/>'
        (tmp_path / "b.xml").write_text(XML.format(shape.format(flat)))
        assert clrender.load(tmp_path / "b.xml").meshes[0].normals is None


def test_obj_uv_seams_split_the_smoothing_as_mitsuba_does(tmp_path):
    """Mitsuba's OBJ reader makes one vertex per distinct position and uv: across a uv seam a
    shared position is two vertices, each smoothed over its own faces."""
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 0 1\nvt 0.5 0.5\n"
    text += "f 1/1 2/2 3/3\nf 1/4 4/3 2/2\n"  # position 1 carries uv 1 on one face, uv 4 on the other
    (tmp_path / "m.obj").write_text(text)
    (tmp_path / "a.xml").write_text(XML.format('<shape type="obj"><string name="filename" value="m.obj"/></shape>'))
    normals = clrender.load(tmp_path / "a.xml").meshes[0].normals
    np.testing.assert_allclose(normals[0, 0], [0, 0, 1], atol=1e-12)  # its own face's normal alone
    np.testing.assert_allclose(normals[1, 0], [0, 1, 0], atol=1e-12)
    both = normals[0, 1]  # position 2 has uv 2 in both faces: one vertex, the two faces averaged
    np.testing.assert_allclose(both, np.array([0, 1, 1]) / np.sqrt(2), atol=1e-12)


def test_tessellated_cylinders_carry_the_radial_normal(tmp_path):
    cyl = ('<shape type="cylinder"><float name="radius" value="0.5"/><point name="p0" x="1" y="0" z="0"/>'
           '<point name="p1" x="1" y="2" z="0"/></shape>')  # fmt: skip
    (tmp_path / "c.xml").write_text(XML.format(cyl))
    mesh = clrender.load(tmp_path / "c.xml").meshes[0]
    off_axis = mesh.positions - np.array([1.0, 0, 0])
    off_axis[..., 1] = 0
    np.testing.assert_allclose(mesh.normals, off_axis / 0.5, atol=1e-6)
