"""Scene files, checkpoints and arguments as a scene downloaded from the internet, or a careless
user, would hand them to us: every case is one line naming what is wrong and a non-zero exit
(ClrenderError in Python), never a traceback, a hang, a file read outside the scene's folder, a
destroyed input or a torn output."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import clrender
from clrender.errors import ClrenderError, SceneError, printable
from clrender.progressive import FilmState, load_checkpoint, save_checkpoint

ROOT = Path(__file__).resolve().parents[1]
SCENE = {
    "camera": {"eye": [0, 0, 5], "look_at": [0, 0, 0], "width": 8, "height": 8},
    "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1}],
    "lights": [{"type": "point", "position": [2, 2, 2], "intensity": 5}],
}


def cli(*args: str, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "CLRENDER_DEVICE": "cpu"}
    return subprocess.run(
        [sys.executable, "-m", "clrender.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env
    )


def one_line_error(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert "Traceback" not in proc.stderr
    return lines[0]


def mesh_scene(filename: str) -> dict:
    return {**SCENE, "shapes": [{"type": "mesh", "filename": filename}]}


def texture_scene(filename: str) -> dict:
    return {
        **SCENE,
        "materials": {"m": {"kd": {"texture": filename}}},
        "shapes": [{**SCENE["shapes"][0], "material": "m"}],
    }


# --------------------------------------------------------------------------- paths


@pytest.mark.parametrize("name", ["/etc/passwd", "../outside.obj", "sub/../../outside.obj"])
def test_files_outside_the_scene_folder_are_refused(tmp_path: Path, name: str) -> None:
    (tmp_path / "outside.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    folder = tmp_path / "scene"
    (folder / "sub").mkdir(parents=True)
    with pytest.raises(SceneError, match="lies outside the scene's folder") as err:
        clrender.load_dict(mesh_scene(name), source="s.toml", base_dir=folder)
    assert "root:" not in str(err.value)
    with pytest.raises(SceneError, match="lies outside the scene's folder"):
        clrender.load_dict(texture_scene(name), source="s.toml", base_dir=folder)


def shared_and_scene_folders(tmp_path: Path) -> tuple[Path, Path]:
    """tmp/shared/tri.obj (one triangle) and an empty tmp/scene folder beside it."""
    shared, folder = tmp_path / "shared", tmp_path / "scene"
    shared.mkdir()
    folder.mkdir()
    (shared / "tri.obj").write_text("v -1 -1 0\nv 1 -1 0\nv 0 1 0\nf 1 2 3\n")
    return shared, folder


def test_allow_paths_lets_a_trusted_folder_in(tmp_path: Path) -> None:
    shared, folder = shared_and_scene_folders(tmp_path)
    name = str(shared / "tri.obj")
    with pytest.raises(SceneError, match="outside"):
        clrender.load_dict(mesh_scene(name), base_dir=folder)
    scene = clrender.load_dict(mesh_scene(name), base_dir=folder, allow_paths=[shared])
    assert scene.triangle_count == 1 and (shared / "tri.obj").resolve() in scene.inputs


def test_a_symlink_out_of_the_folder_is_refused(tmp_path: Path) -> None:
    (tmp_path / "secret.obj").write_text("v 0 0 0\n")
    folder = tmp_path / "scene"
    folder.mkdir()
    (folder / "link.obj").symlink_to(tmp_path / "secret.obj")
    with pytest.raises(SceneError, match="outside"):
        clrender.load_dict(mesh_scene("link.obj"), base_dir=folder)


def test_fifos_and_devices_are_refused_without_opening_them(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "pipe.obj")  # open() would block forever
    with pytest.raises(SceneError, match="not a regular file"):
        clrender.load_dict(mesh_scene("pipe.obj"), base_dir=tmp_path)
    with pytest.raises(SceneError, match="not a regular file"):
        clrender.load_dict(mesh_scene("/dev/zero"), base_dir="/dev")  # reads forever
    os.mkfifo(tmp_path / "scene.toml")
    with pytest.raises(SceneError, match="not a regular file"):
        clrender.load(tmp_path / "scene.toml")


def test_obj_errors_do_not_echo_another_file_s_content(tmp_path: Path) -> None:
    (tmp_path / "notes.obj").write_text("root:x:0:0:root:/root:/bin/bash\n")
    with pytest.raises(SceneError) as err:
        clrender.load_dict(mesh_scene("notes.obj"), base_dir=tmp_path)
    assert "root" not in str(err.value).replace(str(tmp_path), "") and "not shown" in str(err.value)


def test_control_characters_in_names_are_escaped(tmp_path: Path) -> None:
    with pytest.raises(SceneError) as err:
        clrender.load_dict(mesh_scene("a\nb\x1b[31m.obj"), source="s\x07.toml", base_dir=tmp_path)
    text = str(err.value)
    assert all(c.isprintable() for c in text), repr(text)
    assert "\\n" in text and "\\x1b" in text and "\\x07" in text
    assert printable("ok\tgo\n", keep_newlines=True) == "ok\\tgo\n"


def test_cli_refuses_outside_paths_then_allows_them(tmp_path: Path) -> None:
    shared, folder = shared_and_scene_folders(tmp_path)
    (folder / "s.toml").write_text(
        "[camera]\neye = [0, 0, 5]\nlook_at = [0, 0, 0]\nwidth = 8\nheight = 8\n"
        f'[[shapes]]\ntype = "mesh"\nfilename = "{shared / "tri.obj"}"\n'
    )
    line = one_line_error(cli("render", "scene/s.toml", "-o", "a.png", cwd=tmp_path))
    assert "--allow-path" in line and not (tmp_path / "a.png").exists()
    proc = cli("render", "scene/s.toml", "-o", "a.png", "--allow-path", "shared", "--method", "raycast", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "a.png").stat().st_size > 0


# --------------------------------------------------------------------------- sizes


def test_an_image_bomb_is_refused_from_its_header(tmp_path: Path) -> None:
    Image.new("L", (16385, 8)).save(tmp_path / "wide.png")  # small file, too wide
    with pytest.raises(SceneError, match=r"16385x8; at most 16384"):
        clrender.load_dict(texture_scene("wide.png"), base_dir=tmp_path)


def test_texels_that_would_overflow_float32_are_refused(tmp_path: Path) -> None:
    hot = np.full((4, 4, 3), 3e38, np.float32)
    clrender.save(hot, tmp_path / "hot.exr")
    with pytest.raises(SceneError, match="values above"):
        clrender.load_dict(texture_scene("hot.exr"), base_dir=tmp_path)
    env = {**SCENE, "environment": {"type": "latlong", "file": "hot.exr"}}
    with pytest.raises(SceneError, match="values above"):
        clrender.load_dict(env, base_dir=tmp_path)


def test_deeply_nested_toml_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "deep.toml").write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(SceneError, match="invalid TOML"):
        clrender.load(tmp_path / "deep.toml")


# --------------------------------------------------------------------------- arguments


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"spp": 1.5}, "spp: must be an integer"),
        ({"spp": "4"}, "spp: must be an integer"),
        ({"spp": 2**40}, "spp: must be an integer"),
        ({"spp": True}, "spp: must be an integer"),
        ({"seed": -1}, "seed: must be an integer"),
        ({"seed": 2**70}, "seed: must be an integer"),
        ({"max_depth": 1000}, "max_depth: must be an integer 0..64"),
        ({"max_depth": -1}, "max_depth: must be an integer 0..64"),
    ],
)
@pytest.mark.parametrize("method", ["raycast", "path", "photon", "scanline"])
def test_api_arguments_are_checked_like_scene_fields(kwargs: dict, message: str, method: str) -> None:
    scene = clrender.load_dict(SCENE)
    with pytest.raises(ClrenderError, match=message):
        clrender.render(scene, method=method, **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"time_limit": -1}, "time_limit"), ({"time_limit": math.nan}, "time_limit"), ({"noise": 0}, "noise")],
)
def test_progressive_halts_are_checked(kwargs: dict, message: str) -> None:
    renderer = clrender.make_renderer(clrender.load_dict(SCENE), "raycast")
    with pytest.raises(ClrenderError, match=message):
        renderer.render_progressive(**kwargs)


def test_cli_spp_has_the_scene_file_limit(tmp_path: Path) -> None:
    proc = cli("render", str(ROOT / "scenes/cornell.toml"), "--spp", str(2**40), "-o", "x.png", cwd=tmp_path)
    assert proc.returncode == 2 and "at most 16777216" in proc.stderr and not (tmp_path / "x.png").exists()


# --------------------------------------------------------------------------- outputs


def test_outputs_never_overwrite_inputs(tmp_path: Path) -> None:
    (tmp_path / "tex.png").write_bytes((ROOT / "scenes/textures/bricks.png").read_bytes())
    before = (tmp_path / "tex.png").read_bytes()
    (tmp_path / "s.toml").write_text(
        "[camera]\neye = [0, 0, 5]\nlook_at = [0, 0, 0]\nwidth = 8\nheight = 8\n"
        '[materials.m]\nkd = { texture = "tex.png" }\n'
        '[[shapes]]\ntype = "sphere"\ncenter = [0, 0, 0]\nradius = 1\nmaterial = "m"\n'
    )
    line = one_line_error(cli("render", "s.toml", "-o", "tex.png", cwd=tmp_path))
    assert "-o" in line and "input" in line
    line = one_line_error(cli("render", "s.toml", "-o", "a.png", "--checkpoint", "s.toml", cwd=tmp_path))
    assert "--checkpoint" in line
    line = one_line_error(cli("render", "s.toml", "-o", "a.exr", "--checkpoint", "a.exr", cwd=tmp_path))
    assert (tmp_path / "tex.png").read_bytes() == before and "[camera]" in (tmp_path / "s.toml").read_text()


def test_exposure_out_of_range_is_refused_before_rendering(tmp_path: Path) -> None:
    line = one_line_error(
        cli("render", str(ROOT / "scenes/cornell.toml"), "--exposure", "2000", "-o", "x.png", cwd=tmp_path)
    )
    assert "exposure" in line and not (tmp_path / "x.png").exists()


def test_image_writes_replace_the_file_whole(tmp_path: Path) -> None:
    img = np.full((4, 5, 3), 0.25, np.float32)
    for ext in ("png", "exr", "pfm"):
        path = tmp_path / f"a.{ext}"
        path.write_bytes(b"old")
        clrender.save(img, path)
        np.testing.assert_allclose(clrender.load_image(path, srgb=False if ext != "png" else None), img, atol=2e-3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.exr", "a.pfm", "a.png"]  # no temporary left
    with pytest.raises(ClrenderError, match="non-finite"):
        clrender.save(np.full((2, 2, 3), np.nan, np.float32), tmp_path / "a.png")
    assert clrender.load_image(tmp_path / "a.png").shape == (4, 5, 3)  # the old image survives


def test_a_closed_stdout_pipe_does_not_lose_the_image(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "clrender.cli", "render", str(ROOT / "scenes/cornell_whitted.toml")]
    cmd += ["--width", "16", "--height", "16", "-o", "p.png"]
    env = {**os.environ, "CLRENDER_DEVICE": "cpu"}
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    proc.stdout.close()  # the reader is gone before the first line
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert b"Traceback" not in err and (tmp_path / "p.png").stat().st_size > 0


# --------------------------------------------------------------------------- checkpoints


def checkpoint(tmp_path: Path, **changes) -> Path:
    from test_progressive import CHECKPOINT_META

    state = FilmState(
        np.zeros((2, 12, 4), np.float32), np.zeros((2, 12, 4), np.float32), 7, 3, True, np.zeros(4, np.int64), 1.0, 16
    )
    path = tmp_path / "c.npz"
    save_checkpoint(path, state, CHECKPOINT_META)
    if changes:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        meta = {**json.loads(str(arrays["meta"][()])), **changes}
        arrays["meta"] = np.array(json.dumps(meta))
        np.savez(path, **arrays)
    return path


@pytest.mark.parametrize(
    "changes",
    [
        {"max_depth": "3 -DEVIL -I/tmp"},
        {"max_depth": 1000},
        {"width": -4},
        {"width": "4"},
        {"spp": 2**40},
        {"spp": -1},
        {"seed": 2**40},
        {"jitter": "yes"},
        {"method": "rm -rf"},
        {"render_seconds": float("nan")},
        {"time_limit": -1},
        {"noise": 0},
        {"target_spp": 1.5},
        {"version": 99},
    ],
)
def test_checkpoint_metadata_is_validated(tmp_path: Path, changes: dict) -> None:
    with pytest.raises(ClrenderError) as err:
        load_checkpoint(checkpoint(tmp_path, **changes))
    key = next(iter(changes))
    assert key in str(err.value) and "\n" not in str(err.value)


def test_a_checkpoint_bomb_is_refused_before_inflating(tmp_path: Path) -> None:
    path = checkpoint(tmp_path)
    with np.load(path) as z:
        meta = z["meta"]
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:  # 400 MB of zeros in a small file
        zf.writestr("meta.npy", _npy_bytes(meta))
        with zf.open("sums.npy", "w", force_zip64=True) as f:
            block = bytes(1 << 20)
            for _ in range(400):
                f.write(block)
    assert path.stat().st_size < 4 << 20
    with pytest.raises(ClrenderError, match="does not fit"):
        load_checkpoint(path)


def _npy_bytes(a: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()


def test_a_good_checkpoint_still_loads(tmp_path: Path) -> None:
    state, meta = load_checkpoint(checkpoint(tmp_path))
    assert state.spp == 7 and meta["max_depth"] == 3


# --------------------------------------------------------------------------- device limits


def test_buffers_beyond_the_device_s_limits_are_refused(device) -> None:
    from clrender.device import HOST_COPIES, check_allocation

    dev = device.device
    with pytest.raises(clrender.ClrenderError, match="per buffer: lower photons"):
        check_allocation(dev, dev.max_mem_alloc_size + 1, "a 1M-photon map", "lower photons")
    big = clrender.load_dict({**SCENE, "camera": {**SCENE["camera"], "width": 16384, "height": 16384}})
    need = 4 * 16384 * 16384 * 16 * (HOST_COPIES if device.is_cpu else 1)
    if need <= dev.global_mem_size:
        pytest.skip("this device holds a 16384^2 film")
    with pytest.raises(clrender.ClrenderError, match=r"the 16384x16384 film needs .* GiB"):
        clrender.make_renderer(big, "raycast", device=device)


def test_an_illumination_map_too_large_is_refused_before_allocating(device) -> None:
    scene = clrender.load(ROOT / "scenes/hard/smallpt_walls.toml")
    with pytest.raises(SceneError, match=r"render.illum_res: an illumination map .* needs 3.03e\+14 texels"):
        clrender.render(scene, method="illumination-map", device=device)
