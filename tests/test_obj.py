"""Tests for clrender.obj: the OBJ subset, fan triangulation, index forms and error lines."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import clrender.obj as obj_module
from clrender.errors import SceneError
from clrender.obj import ObjMesh, load_obj

DATA = Path(__file__).parent / "data"
SOURCE = "scene.json"
FIELD = "shapes[2].filename"

QUAD = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"  # lines 1-4


def _load(path: Path | str) -> ObjMesh:
    return load_obj(path, source=SOURCE, field=FIELD)


def _write(tmp_path: Path, text: str | bytes, name: str = "mesh.obj") -> Path:
    path = tmp_path / name
    if isinstance(text, str):
        text = text.encode()
    path.write_bytes(text)
    return path


def _loads(tmp_path: Path, text: str | bytes) -> ObjMesh:
    return _load(_write(tmp_path, text))


def _error(path: Path) -> SceneError:
    with pytest.raises(SceneError) as info:
        _load(path)
    err = info.value
    assert err.source == SOURCE and err.field == FIELD
    assert str(err).startswith(f"{SOURCE}: {FIELD}: {path}")
    assert "\n" not in str(err)
    return err


# --------------------------------------------------------------------------- valid files


def test_cube_with_uvs_and_normals() -> None:
    m = _load(DATA / "cube.obj")
    assert m.positions.shape == (8, 3) and m.positions.dtype == np.float64
    assert m.uvs is not None and m.uvs.shape == (4, 2) and m.uvs.dtype == np.float64
    assert m.normals is not None and m.normals.shape == (6, 3)
    assert m.normals.dtype == np.float64
    for a in (m.face_pos, m.face_uv, m.face_nrm):
        assert a is not None and a.shape == (12, 3) and a.dtype == np.int32
    np.testing.assert_array_equal(m.positions[6], [1, 1, 1])
    np.testing.assert_array_equal(m.uvs[2], [1, 1])
    # First quad "1/1/1 4/4/1 3/3/1 2/2/1" -> two triangles fanned around its first vertex.
    np.testing.assert_array_equal(m.face_pos[:2], [[0, 3, 2], [0, 2, 1]])
    np.testing.assert_array_equal(m.face_uv[:2], [[0, 3, 2], [0, 2, 1]])
    np.testing.assert_array_equal(m.face_nrm[:2], [[0, 0, 0], [0, 0, 0]])
    # Every triangle faces the way its vertex normal says, and the cube is closed.
    p = m.positions[m.face_pos]
    geo = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert (np.einsum("ij,ij->i", geo, m.normals[m.face_nrm[:, 0]]) > 0).all()
    assert np.bincount(m.face_pos.ravel(), minlength=8).min() > 0
    area = 0.5 * np.linalg.norm(geo, axis=1).sum()
    assert area == pytest.approx(24.0)


def test_positions_only(tmp_path: Path) -> None:
    m = _loads(tmp_path, QUAD + "f 1 2 3\n")
    assert m.normals is None and m.uvs is None
    assert m.face_nrm is None and m.face_uv is None
    np.testing.assert_array_equal(m.face_pos, [[0, 1, 2]])
    assert m.face_pos.dtype == np.int32


def test_polygons_are_fan_triangulated(tmp_path: Path) -> None:
    text = QUAD + "v 0.5 2 0\nf 1 2 3 4\nf 1 2 3\nf 1 2 3 5 4\n"
    m = _loads(tmp_path, text)
    np.testing.assert_array_equal(
        m.face_pos,
        [[0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 1, 2], [0, 2, 4], [0, 4, 3]],
    )


def test_negative_indices_are_relative_to_the_line(tmp_path: Path) -> None:
    text = (
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvn 0 0 1\n"
        "f -3/-2/-1 -2/-1/-1 -1/-1/-1\n"
        "v 5 5 5\nv 6 5 5\nv 5 6 5\nvn 0 1 0\n"
        "f -3//-1 -2//-2 -1//-1\n"
        "f 1 -5 -1\n"
    )
    m = _loads(tmp_path, text)
    np.testing.assert_array_equal(m.face_pos, [[0, 1, 2], [3, 4, 5], [0, 1, 5]])
    assert m.face_uv is not None and m.face_nrm is not None
    np.testing.assert_array_equal(m.face_uv, [[0, 1, 1], [-1, -1, -1], [-1, -1, -1]])
    np.testing.assert_array_equal(m.face_nrm, [[0, 0, 0], [1, 0, 1], [-1, -1, -1]])


def test_mixed_face_forms_fill_missing_with_minus_one(tmp_path: Path) -> None:
    text = (
        QUAD + "vt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\nvn 0 0 -1\n"
        "f 1 2 3\n"
        "f 1/1 2/2 3/3\n"
        "f 1//2 2//2 3//2\n"
        "f 1/3/1 2/2/1 3/1/1\n"
        "f 1/1 2//1 3/2/2 4\n"  # mixed within one polygon too
    )
    m = _loads(tmp_path, text)
    assert m.face_uv is not None and m.face_nrm is not None
    np.testing.assert_array_equal(m.face_pos[:4], [[0, 1, 2]] * 4)
    np.testing.assert_array_equal(m.face_pos[4:], [[0, 1, 2], [0, 2, 3]])
    np.testing.assert_array_equal(
        m.face_uv,
        [[-1, -1, -1], [0, 1, 2], [-1, -1, -1], [2, 1, 0], [0, -1, 1], [0, 1, -1]],
    )
    np.testing.assert_array_equal(
        m.face_nrm,
        [[-1, -1, -1], [-1, -1, -1], [1, 1, 1], [0, 0, 0], [-1, 0, 1], [-1, 1, -1]],
    )


def test_normals_without_face_normal_indices(tmp_path: Path) -> None:
    m = _loads(tmp_path, QUAD + "vn 0 0 1\nvt 0.25 0.5\nf 1 2 3\n")
    assert m.normals is not None and m.normals.shape == (1, 3)
    assert m.uvs is not None
    np.testing.assert_array_equal(m.uvs, [[0.25, 0.5]])
    assert m.face_nrm is None and m.face_uv is None


def test_optional_components(tmp_path: Path) -> None:
    text = (
        "v 1 2 3 1.0\n"  # w
        "v 4 5 6 0.1 0.2 0.3\n"  # vertex colour
        "v 7 8 9\n"
        "vt 0.5\n"  # v defaults to 0
        "vt 0.25 0.75 0.0\n"  # w dropped
        "f 1/1 2/2 3/1\n"
    )
    m = _loads(tmp_path, text)
    np.testing.assert_array_equal(m.positions, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])
    assert m.uvs is not None
    np.testing.assert_array_equal(m.uvs, [[0.5, 0.0], [0.25, 0.75]])


def test_number_formats(tmp_path: Path) -> None:
    m = _loads(tmp_path, "v -1.5e-3 +2. .25\nv 1E2 -0 3\nv 0 0 1\nf 1 2 +3\n")
    np.testing.assert_array_equal(m.positions, [[-1.5e-3, 2.0, 0.25], [100, 0, 3], [0, 0, 1]])
    np.testing.assert_array_equal(m.face_pos, [[0, 1, 2]])


def test_comments_blank_lines_continuations_and_ignored_statements(tmp_path: Path) -> None:
    text = (
        "\ufeff# exported by something\n"
        "mtllib scene.mtl\n"
        "\n"
        "o thing\n"
        "g a b\n"
        "   \n"
        "\tv 0 0 0   # trailing comment\r\n"
        "v 1 \\\n"
        "  0 0\n"
        "v\t0\t1\t0\n"
        "vp 0.5\n"
        "s 1\n"
        "usemtl red\n"
        "l 1 2\n"
        "f 1 \\\n2 \\\n 3\n"
        "   f 3 2 1"  # no final newline
    )
    m = _loads(tmp_path, text)
    np.testing.assert_array_equal(m.positions, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(m.face_pos, [[0, 1, 2], [2, 1, 0]])


def test_degenerate_triangles_are_kept(tmp_path: Path) -> None:
    m = _loads(tmp_path, QUAD + "f 1 1 2\nf 1 2 3\nv 2 0 0\nf 1 2 5\n")
    np.testing.assert_array_equal(m.face_pos, [[0, 0, 1], [0, 1, 2], [0, 1, 4]])


def test_forward_references_are_allowed(tmp_path: Path) -> None:
    m = _loads(tmp_path, "f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n")
    np.testing.assert_array_equal(m.face_pos, [[0, 1, 2]])


def test_accepts_str_and_pathlike(tmp_path: Path) -> None:
    path = _write(tmp_path, QUAD + "f 1 2 3\n")
    np.testing.assert_array_equal(_load(str(path)).face_pos, _load(path).face_pos)


# --------------------------------------------------------------------------- errors

ERROR_CASES = [
    # (id, text, line, substring of the message)
    (
        "index-out-of-range",
        QUAD + "f 1 2 9\n",
        5,
        "face index 9 out of range (file has 4 vertices)",
    ),
    ("index-zero", QUAD + "f 0 1 2\n", 5, "face index 0"),
    ("negative-too-far", QUAD + "f 1 2 -5\nv 1 1 1\n", 5, "face index -5 out of range"),
    ("uv-out-of-range", QUAD + "vt 0 0\nf 1/1 2/2 3/1\n", 6, "texture coordinate index 2"),
    ("normal-without-vn", QUAD + "f 1//1 2//1 3//1\n", 5, "normal index 1 out of range"),
    ("two-vertex-face", QUAD + "f 1 2 3\nf 1 2\n", 6, "face has 2 vertices"),
    ("empty-face", QUAD + "f\n", 5, "face has 0 vertices"),
    ("letters-in-vertex", "v 1 2 x\n" + QUAD + "f 1 2 3\n", 1, "'x' is not a number"),
    ("comma-decimal", QUAD + "v 1,5 2 3\nf 1 2 3\n", 5, "'1,5' is not a number"),
    ("underscore", QUAD + "v 1_0 2 3\nf 1 2 3\n", 5, "'1_0' is not a number"),
    ("double-dot", QUAD + "v 1.5.3 2 3\nf 1 2 3\n", 5, "'1.5.3' is not a number"),
    ("nan", QUAD + "v nan 0 0\nf 1 2 3\n", 5, "'nan' is not finite"),
    ("inf-word", QUAD + "vn -Infinity 0 0\nf 1 2 3\n", 5, "'-Infinity' is not finite"),
    ("overflow", QUAD + "vt 1e999 0\nf 1 2 3\n", 5, "'1e999' is not finite"),
    ("short-vertex", QUAD + "v 1 2\nf 1 2 3\n", 5, "vertex needs x y z"),
    ("long-normal", QUAD + "vn 1 2 3 4\nf 1 2 3\n", 5, "normal needs x y z, got 4 values"),
    ("empty-vt", QUAD + "vt\nf 1 2 3\n", 5, "texture coordinate needs u"),
    ("float-index", QUAD + "f 1 2.0 3\n", 5, "bad face vertex '2.0'"),
    ("letter-index", QUAD + "f 1 2 c\n", 5, "bad face vertex 'c'"),
    ("trailing-slash", QUAD + "f 1/ 2 3\n", 5, "bad face vertex '1/'"),
    ("leading-slash", QUAD + "f 1 2 3\nf /1 2 3\n", 6, "bad face vertex '/1'"),
    ("spaced-slash", QUAD + "f 1 / 2 3\n", 5, "bad face vertex '/'"),
    ("triple-slash", QUAD + "f 1///1 2 3\n", 5, "bad face vertex '1///1'"),
    ("four-parts", QUAD + "f 1/1/1/1 2 3\n", 5, "bad face vertex '1/1/1/1'"),
    ("double-then-single", QUAD + "f 1//1/1 2 3\n", 5, "bad face vertex '1//1/1'"),
    ("dash-inside", QUAD + "f 1 2 3-4\n", 5, "bad face vertex '3-4'"),
    ("unknown-statement", QUAD + "vx 1 2 3\nf 1 2 3\n", 5, "unknown statement 'vx'"),
    ("binary-garbage", QUAD + "\x00\x01\x02\nf 1 2 3\n", 5, "unknown statement"),
    ("after-continuation", "v 0 0 0\nv 1 \\\n 0 0\nv 0 1 0\nf 1 \\\n 2 7\n", 5, "face index 7"),
    ("earliest-line-wins", QUAD + "f 1 2 9\nv 1 2 x\nf 1\n", 5, "face index 9"),
    ("earliest-line-wins-2", QUAD + "vn 1 2 q\nf 0 1 2\n", 5, "'q' is not a number"),
    ("earliest-line-wins-3", QUAD + "f 1 2 9\nf 1 2 x\n", 5, "face index 9"),
    ("earliest-line-wins-4", QUAD + "f 1 2 3\nf 1 2 x\nf 1 2 9\n", 6, "bad face vertex 'x'"),
    (
        "slash-at-line-start",
        QUAD + "vt 0 0\nvn 0 0 1\nf 1 2 3/1/1\nf /1 2 3\n",
        8,
        "bad face vertex '/1'",
    ),
    ("crlf", QUAD.replace("\n", "\r\n") + "f 1 2 0\r\n", 5, "face index 0"),
]


@pytest.mark.parametrize(("text", "line", "part"), [c[1:] for c in ERROR_CASES], ids=[c[0] for c in ERROR_CASES])
def test_error_names_the_obj_file_and_line(tmp_path: Path, text: str, line: int, part: str) -> None:
    path = _write(tmp_path, text)
    err = _error(path)
    assert f"{path}:{line}: " in err.message
    assert part in err.message


def test_missing_file(tmp_path: Path) -> None:
    err = _error(tmp_path / "nope.obj")
    assert "not found" in err.message


def test_directory_is_not_a_file(tmp_path: Path) -> None:
    (tmp_path / "dir.obj").mkdir()
    err = _error(tmp_path / "dir.obj")
    assert "directory" in err.message


def test_unreadable_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = _write(tmp_path, QUAD + "f 1 2 3\n")

    def denied(*args: object, **kwargs: object) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(obj_module, "open", denied, raising=False)
    err = _error(path)
    assert "cannot read" in err.message and "Permission denied" in err.message


@pytest.mark.parametrize("text", ["", "\n\n# only a comment\n", QUAD, QUAD + "l 1 2\n"])
def test_file_without_faces(tmp_path: Path, text: str) -> None:
    err = _error(_write(tmp_path, text))
    assert "no faces" in err.message


def test_long_garbage_token_is_shortened(tmp_path: Path) -> None:
    err = _error(_write(tmp_path, QUAD + "v 1 2 " + "z" * 10_000 + "\nf 1 2 3\n"))
    assert "not a number" in err.message and len(err.message) < 300


# --------------------------------------------------------------------------- property test


@st.composite
def _obj_files(draw: st.DrawFn) -> tuple[str, dict[str, list]]:
    """A random valid OBJ text and what it should load as."""
    lines: list[str] = []
    pos: list[list[float]] = []
    uvs: list[list[float]] = []
    nrm: list[list[float]] = []
    tris_p: list[list[int]] = []
    tris_t: list[list[int]] = []
    tris_n: list[list[int]] = []
    coord = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
    sp = st.sampled_from([" ", "  ", "\t", " \t "])

    def ref(count: int) -> tuple[str, int]:
        i = draw(st.integers(0, count - 1))
        return (str(i + 1), i) if draw(st.booleans()) else (str(i - count), i)

    for _ in range(draw(st.integers(1, 25))):
        what = draw(st.sampled_from(["v", "v", "vt", "vn", "f", "f", "junk"]))
        if what == "v":
            xyz = draw(st.lists(coord, min_size=3, max_size=3))
            pos.append(xyz)
            lines.append("v" + "".join(draw(sp) + repr(x) for x in xyz))
        elif what == "vt":
            uv = draw(st.lists(coord, min_size=2, max_size=2))
            uvs.append(uv)
            lines.append("vt " + " ".join(repr(x) for x in uv))
        elif what == "vn":
            n = draw(st.lists(coord, min_size=3, max_size=3))
            nrm.append(n)
            lines.append("vn " + " ".join(repr(x) for x in n))
        elif what == "junk":
            lines.append(draw(st.sampled_from(["", "# c", "g grp", "s off", "usemtl m", "o x"])))
        elif pos:
            corners = []
            for _ in range(draw(st.integers(3, 6))):
                p_txt, p = ref(len(pos))
                forms = ["i"] + ["i/j"] * bool(uvs) + ["i//k"] * bool(nrm)
                forms += ["i/j/k"] * bool(uvs and nrm)
                form = draw(st.sampled_from(forms))
                t_txt, t = ref(len(uvs)) if "j" in form else ("", -1)
                n_txt, n = ref(len(nrm)) if "k" in form else ("", -1)
                txt = {"i": p_txt, "i/j": f"{p_txt}/{t_txt}", "i//k": f"{p_txt}//{n_txt}"}
                txt["i/j/k"] = f"{p_txt}/{t_txt}/{n_txt}"
                corners.append((txt[form], p, t, n))
            lines.append("f " + " ".join(c[0] for c in corners))
            for k in range(1, len(corners) - 1):
                tri = [corners[0], corners[k], corners[k + 1]]
                tris_p.append([c[1] for c in tri])
                tris_t.append([c[2] for c in tri])
                tris_n.append([c[3] for c in tri])
    if not tris_p:
        pos.append([0.0, 0.0, 0.0])
        lines.append("v 0 0 0")
        lines.append("f -1 -1 -1")
        tris_p.append([len(pos) - 1] * 3)
        tris_t.append([-1] * 3)
        tris_n.append([-1] * 3)
    end = draw(st.sampled_from(["\n", "\r\n"]))
    expected = {"pos": pos, "uv": uvs, "nrm": nrm, "fp": tris_p, "ft": tris_t, "fn": tris_n}
    return end.join(lines) + end, expected


def _check(m: ObjMesh, exp: dict[str, list]) -> None:
    np.testing.assert_array_equal(m.positions, np.array(exp["pos"]).reshape(-1, 3))
    for got, key, width in ((m.uvs, "uv", 2), (m.normals, "nrm", 3)):
        if exp[key]:
            assert got is not None
            np.testing.assert_array_equal(got, np.array(exp[key]).reshape(-1, width))
        else:
            assert got is None
    np.testing.assert_array_equal(m.face_pos, exp["fp"])
    for got, key in ((m.face_uv, "ft"), (m.face_nrm, "fn")):
        if (np.array(exp[key]) >= 0).any():
            assert got is not None
            np.testing.assert_array_equal(got, exp[key])
        else:
            assert got is None


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=_obj_files())
def test_random_files_load_as_written(case: tuple[str, dict[str, list]]) -> None:
    import tempfile

    text, exp = case
    with tempfile.TemporaryDirectory() as tmp:
        path = _write(Path(tmp), text)
        _check(_load(path), exp)


def test_per_line_fallback_agrees_with_bulk_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The per-line conversion (used to locate errors) reads valid files the same way."""
    text = (DATA / "cube.obj").read_text() + "v 1.5e-3 -2.25 +.5\nf -1 1/1 2//3\n"
    bulk = _loads(tmp_path, text)
    never = np.zeros(256, dtype=bool)
    monkeypatch.setattr(obj_module, "_FLOAT_CHARS", never)
    monkeypatch.setattr(obj_module, "_INT_CHARS", never)
    slow = _loads(tmp_path, text)
    for name in ("positions", "normals", "uvs", "face_pos", "face_nrm", "face_uv"):
        np.testing.assert_array_equal(getattr(slow, name), getattr(bulk, name))


# --------------------------------------------------------------------------- speed


def _grid_obj(path: Path, n: int) -> int:
    """Write an n x n grid as v/vt/vn triangles; return the triangle count."""
    ys, xs = np.mgrid[0 : n + 1, 0 : n + 1]
    verts = np.stack([xs.ravel() / n, ys.ravel() / n, np.zeros(xs.size)], axis=1)
    i = (ys[:-1, :-1] * (n + 1) + xs[:-1, :-1]).ravel() + 1
    tris = np.concatenate([np.stack([i, i + 1, i + n + 2], 1), np.stack([i, i + n + 2, i + n + 1], 1)])
    with open(path, "w") as fh:
        np.savetxt(fh, verts, fmt="v %.6f %.6f %.6f")
        np.savetxt(fh, verts[:, :2], fmt="vt %.6f %.6f")
        np.savetxt(fh, np.tile([0.0, 0.0, 1.0], (len(verts), 1)), fmt="vn %.1f %.1f %.1f")
        np.savetxt(fh, np.repeat(tris, 3, axis=1), fmt="f %d/%d/%d %d/%d/%d %d/%d/%d")
    return len(tris)


def test_large_file_loads_quickly(tmp_path: Path) -> None:
    path = tmp_path / "grid.obj"
    ntri = _grid_obj(path, 317)  # ~200k triangles, ~100k vertices
    t0 = time.perf_counter()
    m = _load(path)
    elapsed = time.perf_counter() - t0
    assert m.face_pos.shape == (ntri, 3) and ntri > 200_000
    assert m.face_uv is not None and m.face_nrm is not None
    np.testing.assert_array_equal(m.face_pos, m.face_uv)
    assert m.face_pos.max() == len(m.positions) - 1
    assert elapsed < 10.0, f"{ntri} triangles took {elapsed:.1f} s"
