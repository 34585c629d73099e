"""The command line, run as a user would: a subprocess, exit statuses and one-line errors."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CORNELL = REPO / "scenes" / "cornell_whitted.toml"
CUBE_OBJ = REPO / "tests" / "data" / "cube.obj"
TINY = ["--width", "32", "--height", "32", "--spp", "1"]

SCENE_HEAD = """\
[camera]
eye = [0.0, 0.0, 4.0]
look_at = [0.0, 0.0, 0.0]
width = 16
height = 16

[[lights]]
type = "point"
position = [0.0, 3.0, 3.0]
intensity = 10.0
"""


def clrender(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    return subprocess.run(
        [sys.executable, "-m", "clrender.cli", *map(str, args)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
    )


def one_error_line(proc: subprocess.CompletedProcess[str], status: int = 2) -> str:
    """The process failed with ``status`` and said why on exactly one stderr line, no traceback."""
    assert proc.returncode == status, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: "), lines[0]
    return lines[0]


def write_scene(folder: Path, body: str, name: str = "scene.toml") -> Path:
    path = folder / name
    path.write_text(SCENE_HEAD + body)
    return path


def test_tiny_render(tmp_path: Path) -> None:
    proc = clrender("render", CORNELL, *TINY, "-o", "out.png", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    out = proc.stdout.splitlines()
    assert any(line.startswith("device: ") for line in out), proc.stdout
    assert any(line.startswith("method: whitted") and "size: 32x32" in line and "spp: 1" in line for line in out)
    timing = [line for line in out if "compile:" in line]
    assert timing and "render:" in timing[0], proc.stdout
    assert any(line.startswith("samples: ") and "Msamples/s" in line and "Mrays/s" in line for line in out), proc.stdout
    assert "wrote out.png" in out
    image = tmp_path / "out.png"
    assert image.is_file()
    from PIL import Image

    with Image.open(image) as im:
        assert im.size == (32, 32)
        assert im.mode == "RGB"
        assert im.getextrema() != ((0, 0), (0, 0), (0, 0))  # the room is lit


def test_lanes_flag(tmp_path: Path) -> None:
    """--lanes picks the width of the methods on the lane core (printed with the kernel); the
    others refuse it in one line."""
    proc = clrender("render", CORNELL, *TINY, "--method", "path", "--lanes", "16", "-o", "out.png", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "method: path (render_path, 16 lanes)" in proc.stdout
    proc = clrender("render", CORNELL, *TINY, "--method", "whitted", "--lanes", "8", "-o", "w.png", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "method: whitted (render_whitted, 8 lanes)" in proc.stdout
    line = one_error_line(
        clrender("render", CORNELL, *TINY, "--method", "raycast", "--lanes", "8", "-o", "r.png", cwd=tmp_path)
    )
    assert line == "error: --lanes applies to the whitted, distributed, path, sppm methods only"
    assert not (tmp_path / "r.png").exists()


def test_unknown_method_is_an_argparse_error(tmp_path: Path) -> None:
    proc = clrender("render", CORNELL, "--method", "bogus", cwd=tmp_path)
    assert proc.returncode == 2
    assert "invalid choice: 'bogus'" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""


@pytest.mark.parametrize(
    ("flag", "value"),
    [("--spp", "0"), ("--width", "0"), ("--height", "-3"), ("--max-depth", "65"), ("--seed", "-1"), ("--spp", "x")],
)
def test_bad_numeric_flag_exits_2(tmp_path: Path, flag: str, value: str) -> None:
    proc = clrender("render", CORNELL, flag, value, cwd=tmp_path)
    assert proc.returncode == 2
    assert f"argument {flag}: " in proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""


def test_bad_scene_value_is_one_line_before_any_device_work(tmp_path: Path) -> None:
    scene = write_scene(tmp_path, '\n[[shapes]]\ntype = "sphere"\nradius = -1\n')
    proc = clrender("render", scene.name, cwd=tmp_path)
    assert one_error_line(proc) == "error: scene.toml: shapes[0].radius: must be > 0, got -1"
    assert proc.stdout == ""  # rejected before a device was opened
    assert not (tmp_path / "out.png").exists()


def test_unknown_key_in_scene_suggests(tmp_path: Path) -> None:
    scene = write_scene(tmp_path, '\n[[shapes]]\ntype = "sphere"\nradus = 1\n')
    line = one_error_line(clrender("render", scene, cwd=tmp_path))
    assert line == f"error: {scene}: shapes[0].radus: unknown key (did you mean 'radius'?)"


def test_mesh_with_bad_index_is_rejected(tmp_path: Path) -> None:
    body = '\n[[shapes]]\ntype = "mesh"\nvertices = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]\ntriangles = [[0, 1, 3]]\n'
    scene = write_scene(tmp_path, body)
    line = one_error_line(clrender("render", scene.name, cwd=tmp_path))
    assert line == "error: scene.toml: shapes[0].triangles[0][2]: index 3 out of range (mesh has 3 vertices: 0..2)"


def test_invalid_toml_is_one_line(tmp_path: Path) -> None:
    scene = tmp_path / "broken.toml"
    scene.write_text("[camera\neye = [0, 0, 4]\n")
    line = one_error_line(clrender("render", scene.name, cwd=tmp_path))
    assert line.startswith("error: broken.toml: invalid TOML: ")


def test_missing_scene_file(tmp_path: Path) -> None:
    line = one_error_line(clrender("render", "nope.toml", cwd=tmp_path))
    assert line == "error: nope.toml: no such scene file"


def test_scene_file_is_a_directory(tmp_path: Path) -> None:
    (tmp_path / "scene.toml").mkdir()
    line = one_error_line(clrender("render", "scene.toml", cwd=tmp_path))
    assert line == "error: scene.toml: is a directory, not a scene file"


def test_missing_obj_is_named_relative_to_the_scene_folder(tmp_path: Path) -> None:
    (tmp_path / "scenes").mkdir()
    write_scene(tmp_path / "scenes", '\n[[shapes]]\ntype = "mesh"\nfilename = "meshes/bunny.obj"\n')
    line = one_error_line(clrender("render", "scenes/scene.toml", cwd=tmp_path))
    obj = Path("scenes") / "meshes" / "bunny.obj"
    assert line == f"error: scenes/scene.toml: shapes[0].filename: {obj}: OBJ file not found"


def test_unknown_device(tmp_path: Path) -> None:
    line = one_error_line(clrender("render", CORNELL, *TINY, "--device", "nonexistent", cwd=tmp_path))
    assert "unknown device 'nonexistent'" in line
    assert not (tmp_path / "out.png").exists()


def test_output_folder_missing(tmp_path: Path) -> None:
    proc = clrender(
        "render", CORNELL, "--width", "8", "--height", "8", "--spp", "1", "-o", "missing/out.png", cwd=tmp_path
    )
    line = one_error_line(proc)
    assert "missing/out.png" in line and "does not exist" in line
    assert not (tmp_path / "missing").exists()


def test_unsupported_output_extension(tmp_path: Path) -> None:
    proc = clrender("render", CORNELL, "--width", "8", "--height", "8", "--spp", "1", "-o", "out.bmp", cwd=tmp_path)
    line = one_error_line(proc)
    assert "out.bmp" in line and "'.bmp'" in line
    assert not (tmp_path / "out.bmp").exists()


def test_some_degenerate_triangles_warn_and_still_render(tmp_path: Path) -> None:
    folder = tmp_path / "s"
    folder.mkdir()
    shutil.copy(CUBE_OBJ, folder / "cube.obj")
    body = """
[[shapes]]
type = "mesh"
filename = "cube.obj"
transform = { scale = 0.5 }

[[shapes]]
type = "mesh"
vertices = [[-2, -2, -1], [2, -2, -1], [-2, 2, -1], [0, 0, -1]]
triangles = [[0, 1, 2], [0, 3, 3], [0, 0, 0]]
"""
    write_scene(folder, body)
    proc = clrender("render", "s/scene.toml", "-o", "img.pfm", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    warnings = [line for line in proc.stderr.splitlines() if line.startswith("warning: ")]
    assert warnings == ["warning: s/scene.toml: skipped 2 zero-area triangle(s) (shapes[1]: 2)"], proc.stderr
    assert (tmp_path / "img.pfm").is_file()
    assert "wrote img.pfm" in proc.stdout


def test_devices_lists_a_cpu_device(tmp_path: Path) -> None:
    proc = clrender("devices", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    out = proc.stdout
    assert "pthread" in out or "Portable Computing Language" in out, out
    assert any(line.startswith("default: ") for line in out.splitlines())


# --------------------------------------------------------------------------- polish (issue: users' tools)


def test_help_lists_every_command_without_markup(tmp_path: Path) -> None:
    proc = clrender("--help", cwd=tmp_path)
    assert proc.returncode == 0
    for command in ("render", "compare", "reference", "devices", "examples"):
        assert f"  {command} " in proc.stdout, command
    assert "`" not in proc.stdout
    render_help = clrender("render", "--help", cwd=tmp_path).stdout
    assert "path the path segments" in " ".join(render_help.split())


def test_summary_gives_samples_per_second_and_json_for_scripts(tmp_path: Path) -> None:
    import json

    proc = clrender("render", CORNELL, "-o", "a.png", *TINY, cwd=tmp_path)
    assert proc.returncode == 0 and "Msamples/s" in proc.stdout
    proc = clrender("render", CORNELL, "-o", "b.png", *TINY, "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)  # nothing but the JSON object on stdout
    assert summary["spp"] == 1 and summary["width"] == 32 and summary["samples_per_second"] > 0
    assert summary["output"] == "b.png" and (tmp_path / "b.png").stat().st_size > 0
    proc = clrender("render", CORNELL, "-o", "c.png", *TINY, "--quiet", cwd=tmp_path)
    assert proc.returncode == 0 and proc.stdout == "" and (tmp_path / "c.png").is_file()


def test_examples_ship_with_the_package(tmp_path: Path) -> None:
    proc = clrender("examples", cwd=tmp_path)
    assert proc.returncode == 0
    names = [line.split()[0] for line in proc.stdout.splitlines()]
    assert "cornell_whitted" in names and "hard/smallpt_walls" in names
    proc = clrender("render", "--example", "cornell_whitted", "-o", "e.png", *TINY, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    proc = clrender("render", "--example", "nope", "-o", "e.png", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.strip() == (
        "error: --example: no example scene 'nope'; `clrender examples` lists them"
    )
    assert clrender("render", "-o", "e.png", cwd=tmp_path).returncode == 2


def test_a_slow_build_announces_itself(monkeypatch: pytest.MonkeyPatch) -> None:
    import time

    from clrender import program

    said: list[str] = []
    monkeypatch.setattr(program, "BUILD_NOTICE", said.append)
    monkeypatch.setattr(program, "BUILD_NOTICE_SECONDS", 0.05)
    with program.build_notice("compiling x"):
        time.sleep(0.3)
    with program.build_notice("compiling y"):
        pass
    time.sleep(0.1)
    assert said == ["compiling x"]
