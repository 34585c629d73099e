"""Progressive rendering: halt conditions (spp, time, noise), progress reports, checkpoints and
bit-identical resume after SIGKILL, SIGINT and SIGTERM (the CLI run as a subprocess)."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np
import pytest

import clrender
from clrender.errors import ClrenderError, KernelBuildError
from clrender.imageio import load_image
from clrender.methods import make_renderer as new_renderer
from clrender.progressive import (
    MIN_NOISE_SPP,
    FilmState,
    Progress,
    kernel_hash,
    load_checkpoint,
    noise_estimate,
    parse_duration,
    save_checkpoint,
    scene_hash,
)
from clrender.render import CPU_PASS_SECONDS, PASS_SECONDS, Renderer

REPO = Path(__file__).resolve().parents[1]
CORNELL_WHITTED = REPO / "scenes" / "cornell_whitted.toml"
CORNELL_PATH = REPO / "scenes" / "cornell.toml"
CORNELL_CAUSTIC = REPO / "scenes" / "cornell_caustic.toml"
METHODS = [("whitted", CORNELL_WHITTED), ("path", CORNELL_PATH)]
RASTER_METHODS = [("scanline", CORNELL_WHITTED), ("hybrid", CORNELL_WHITTED)]
PHOTON_METHODS = [("photon", CORNELL_CAUSTIC), ("sppm", CORNELL_CAUSTIC), ("illumination-map", CORNELL_CAUSTIC)]

# Diffuse spheres on a plane under a point light: the only noise is the box filter at edges,
# of bounded contrast, so the two-half estimate itself is steady (the Cornell scene's estimate
# is dominated by rare glints of the point light in the mirror and glass spheres).
SOFT_SCENE = {
    "camera": {"eye": [0.0, 2.0, 4.0], "look_at": [0.0, 0.4, 0.0], "fov": 40.0, "width": 48, "height": 48},
    "materials": {"floor": {"kd": 0.5}, "ball": {"kd": [0.8, 0.3, 0.2]}},
    "shapes": [
        {"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "floor"},
        {"type": "sphere", "center": [0.0, 0.6, 0.0], "radius": 0.6, "material": "ball"},
        {"type": "sphere", "center": [0.9, 0.25, 0.8], "radius": 0.25, "material": "ball"},
    ],
    "lights": [{"type": "point", "position": [1.0, 3.0, 1.5], "intensity": 12.0}],
    # Independent samples: the two halves are independent and the error falls like 1/sqrt(spp).
    "render": {"background": [0.2, 0.3, 0.4], "method": "whitted", "sampler": "independent"},
}


def sized(path: Path, size: int, **settings: object) -> clrender.Scene:
    scene = clrender.load(path)
    scene = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, **settings))
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=size, height=size))


def make_renderer(scene: clrender.Scene, method: str) -> Renderer:
    try:
        return new_renderer(scene, method)
    except KernelBuildError as err:
        pytest.skip(f"the {method} kernels do not build: {str(err).splitlines()[-1]}")


@pytest.fixture(scope="module")
def soft() -> Renderer:
    return new_renderer(clrender.load_dict(SOFT_SCENE))


def cli(*args: str | Path, cwd: Path, **kw) -> subprocess.Popen[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    return subprocess.Popen(
        [sys.executable, "-m", "clrender.cli", *map(str, args)],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def run(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    proc = cli(*args, cwd=cwd)
    out, err = proc.communicate(timeout=180)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def wait_for(path: Path, proc: subprocess.Popen[str], timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            pytest.fail(f"render ended before writing {path.name}: {proc.communicate()}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"no checkpoint after {timeout} s")
        time.sleep(0.02)


# --------------------------------------------------------------------------- pure helpers


def test_parse_duration() -> None:
    assert parse_duration("30") == 30
    assert parse_duration("30s") == 30
    assert parse_duration("2m") == 120
    assert parse_duration("1.5h") == 5400
    assert parse_duration("250ms") == 0.25
    for bad in ("", "s", "1d", "-3s", "0", "1.5.2h"):
        with pytest.raises(ValueError):
            parse_duration(bad)


def test_noise_estimate_formula() -> None:
    # Two pixels, grey values; 4 samples: halves hold 2 each. Comps are subtracted exactly.
    sums = np.zeros((2, 2, 4), np.float32)
    comps = np.zeros_like(sums)
    sums[0, :, :3] = [[2.0], [4.0]]  # even-half means 1, 2
    sums[1, :, :3] = [[4.0], [4.0]]  # odd-half means 2, 2
    comps[0, 1, :3] = 0.5  # exact even sum of pixel 1 is 3.5: mean 1.75
    a, b = np.array([1.0, 1.75]), np.array([2.0, 2.0])
    expected = np.sqrt(((a - b) ** 2 / 4).mean()) / ((a + b) / 2).mean()
    assert noise_estimate(sums, comps, 4) == pytest.approx(expected, rel=1e-6)
    assert noise_estimate(sums, comps, 1) is None  # the odd half is empty


def test_scene_hash_tracks_what_the_kernels_see() -> None:
    base = sized(CORNELL_WHITTED, 32)
    h = scene_hash(base, "whitted", 8)
    assert h == scene_hash(sized(CORNELL_WHITTED, 32), "whitted", 8)
    assert h != scene_hash(sized(CORNELL_WHITTED, 33), "whitted", 8)
    assert h != scene_hash(base, "whitted", 7)
    assert h != scene_hash(base, "raycast", 8)
    moved = dataclasses.replace(base, lights=[dataclasses.replace(base.lights[0], power=base.lights[0].power * 2)])
    assert h != scene_hash(moved, "whitted", 8)


# What CheckpointWriter records besides the film state (a 4x3 Whitted render).
CHECKPOINT_META = {
    "format": "clrender checkpoint",
    "method": "whitted",
    "max_depth": 3,
    "width": 4,
    "height": 3,
    "scene_hash": "0" * 16,
    "kernel_hash": "1" * 16,
    "target_spp": 16,
    "time_limit": None,
    "noise": None,
    "scene": "scene.toml",
}


def test_checkpoint_round_trip_is_atomic(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    sums = rng.random((2, 12, 4), dtype=np.float32)
    comps = rng.random((2, 12, 4), dtype=np.float32) * 1e-7
    state = FilmState(sums, comps, 7, 3, True, np.array([5, 1, 0, 0], np.int64), 1.25)
    path = tmp_path / "c.npz"
    save_checkpoint(path, state, CHECKPOINT_META)
    save_checkpoint(path, state, CHECKPOINT_META)  # over an old one
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.npz"]  # no temporary left behind
    back, meta = load_checkpoint(path)
    assert np.array_equal(back.sums, sums) and np.array_equal(back.comps, comps)
    assert (back.spp, back.seed, back.jitter, back.render_seconds) == (7, 3, True, 1.25)
    assert meta["method"] == "whitted" and back.counters.tolist() == [5, 1, 0, 0]
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ClrenderError, match="not a clrender checkpoint"):
        load_checkpoint(tmp_path / "junk.npz")


# --------------------------------------------------------------------------- API


@pytest.mark.parametrize(
    ("method", "scene_path", "sampler"),
    [(m, p, "independent") for m, p in METHODS + PHOTON_METHODS + RASTER_METHODS]
    + [("whitted", CORNELL_WHITTED, s) for s in ("stratified", "sobol")],
)
def test_split_and_resumed_renders_are_bit_identical(method: str, scene_path: Path, sampler: str) -> None:
    scene = sized(scene_path, 24, photons=4000) if scene_path == CORNELL_CAUSTIC else sized(scene_path, 24)
    if sampler != "independent":
        if not hasattr(scene.settings, "sampler"):
            pytest.skip("no sampler setting yet")
        scene = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, sampler=sampler))
    r = make_renderer(scene, method)
    whole = r.render(40, 5)
    states: list[FilmState] = []
    # Stop after the first pass (a few spp), continue from the saved state in another call.
    part = r.render_progressive(40, 5, checkpoint=states.append, checkpoint_every=0.0, stop=lambda: bool(states))
    assert r.stats.halt == "interrupted" and 0 < states[-1].spp < 40
    assert not np.array_equal(part, whole)
    resumed = r.render_progressive(40, 5, resume=states[-1])
    assert r.stats.halt == "spp" and r.stats.spp == 40 and r.stats.resumed_spp == states[-1].spp
    assert np.array_equal(resumed.view(np.uint32), whole.view(np.uint32))


def test_progress_callback_and_pass_sizes() -> None:
    r = new_renderer(sized(CORNELL_WHITTED, 64))
    reports = []
    stamps = [time.perf_counter()]

    def progress(p) -> None:
        reports.append(p)
        stamps.append(time.perf_counter())

    r.render_progressive(300, 0, callback=progress)
    spp = [p.spp for p in reports]
    assert spp == sorted(set(spp)) and spp[-1] == 300 and len(spp) == r.stats.passes > 2
    assert all(p.target == 300 and p.pixels == 64 * 64 and p.samples_per_second > 0 for p in reports)
    assert all(a.elapsed <= b.elapsed for a, b in zip(reports, reports[1:], strict=False))
    # Launches are sized to about pass_seconds(); the median is robust to a loaded machine.
    durations = np.diff(stamps)
    assert r.pass_seconds() == (CPU_PASS_SECONDS if r.device.is_cpu else PASS_SECONDS)
    assert np.median(durations) < 2.5 * r.pass_seconds(), durations
    legacy = []
    r.render(20, 0, progress=lambda done, target: legacy.append((done, target)))
    assert legacy[-1] == (20, 20) and [d for d, _ in legacy] == sorted({d for d, _ in legacy})


def test_passes_keep_to_the_checkpoint_interval(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each launch is sized from the last one's time per spp to about pass_seconds() (growing at
    most 4x), and, where checkpoints are asked for, to their interval, never under PASS_SECONDS
    (checkpoints come between passes). A fake clock: every spp takes 10 ms."""
    r = new_renderer(sized(CORNELL_WHITTED, 16))
    clock = [0.0]
    counts: list[int] = []
    launch = r._counted_pass

    def counted(start: int, count: int, *args: object) -> np.ndarray:
        counts.append(count)
        clock[0] += 0.01 * count
        return launch(start, count, *args)

    monkeypatch.setattr(r, "_counted_pass", counted)
    monkeypatch.setattr(sys.modules[Renderer.__module__], "time", types.SimpleNamespace(perf_counter=lambda: clock[0]))
    for every, seconds in ((None, r.pass_seconds()), (0.5, min(r.pass_seconds(), 0.5)), (0.0, PASS_SECONDS)):
        counts.clear()
        kept: list[FilmState] = []
        extra = {} if every is None else {"checkpoint": kept.append, "checkpoint_every": every}
        r.render_progressive(1000, 3, **extra)
        steady = round(seconds / 0.01)
        assert counts[:3] == [1, 4, 16] and sum(counts) == 1000, (every, counts)
        assert abs(max(counts) - steady) <= 1 and counts.count(max(counts)) >= 2, (every, counts)  # (rounding)
        assert every is None or len(kept) > 1


def test_time_limit_stops_near_it() -> None:
    r = new_renderer(sized(CORNELL_WHITTED, 48))
    r.render_progressive(time_limit=1.0, seed=1)
    st = r.stats
    assert st.halt == "time" and st.spp > 1
    assert 0.7 <= st.render_seconds <= 3.0, st.render_seconds
    r.render_progressive(8, time_limit=60.0)  # whichever comes first
    assert r.stats.halt == "spp" and r.stats.spp == 8


def test_noise_halt_stops_below_the_target(soft: Renderer) -> None:
    soft.render(16, 2)
    n16 = soft.stats.noise
    target = n16 / 2  # about 4x the samples
    reports = []
    soft.render_progressive(noise=target, seed=2, callback=reports.append)
    st = soft.stats
    assert st.halt == "noise" and st.noise <= target
    assert MIN_NOISE_SPP <= st.spp <= 1000, st.spp
    assert reports[-1].noise == st.noise and reports[-1].noise_target == target and reports[-1].target is None
    assert all(p.noise is None or p.noise > target or p.spp < MIN_NOISE_SPP for p in reports[:-1])


def test_noise_estimate_falls_like_inverse_sqrt_spp(soft: Renderer) -> None:
    ratios = []
    for seed in (0, 1):
        soft.render(16, seed)
        n16 = soft.stats.noise
        soft.render(256, seed)
        ratios.append(n16 / soft.stats.noise)
        assert soft.noise_estimate() == soft.stats.noise
    assert 3.0 < np.mean(ratios) < 5.3, ratios  # sqrt(256 / 16) = 4


# --------------------------------------------------------------------------- command line


@pytest.mark.parametrize(("method", "scene_path"), [*METHODS, ("sppm", CORNELL_CAUSTIC)])
def test_sigkill_then_resume_is_bit_identical(tmp_path: Path, method: str, scene_path: Path) -> None:
    size, seed = 64, 7
    if scene_path == CORNELL_CAUSTIC:  # fewer photons an iteration: a quick one
        text = scene_path.read_text()
        assert "photons = 200000" in text
        scene_path = tmp_path / scene_path.name
        scene_path.write_text(text.replace("photons = 200000", "photons = 5000"))
    r = make_renderer(sized(scene_path, size), method)
    r.render(16, seed)
    spp = max(64, int(2.0 * 16 / r.stats.render_seconds) // 16 * 16)  # about 2 s of sampling
    common = ["render", scene_path, "--method", method, "--width", size, "--seed", seed]
    ckpt = tmp_path / "c.npz"
    proc = cli(
        *common, "--spp", spp, "-o", "killed.exr", "--checkpoint", ckpt, "--checkpoint-every", "0.5", cwd=tmp_path
    )
    wait_for(ckpt, proc)
    time.sleep(0.1)  # land the kill inside a later pass
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    state, meta = load_checkpoint(ckpt)
    assert 0 < state.spp < spp and meta["target_spp"] == spp, (state.spp, spp)
    assert not (tmp_path / "killed.exr").exists()

    resumed = run("render", scene_path, "--checkpoint", ckpt, "--resume", "-o", "resumed.exr", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert f"resumed: {state.spp} spp" in resumed.stdout and f"spp: {spp}" in resumed.stdout

    assert meta["kernel_hash"] == kernel_hash(r), "the kernel sources changed during the test"
    reference = r.render(spp, seed)  # uninterrupted, in one call
    clrender.save(reference, tmp_path / "reference.exr")
    got = load_image(tmp_path / "resumed.exr")
    differ = (got.view(np.uint32) != reference.view(np.uint32)).any(axis=2)
    assert not differ.any(), (
        f"{differ.sum()} pixels differ (first {np.argwhere(differ)[:4].tolist()}), killed at {state.spp} of {spp} spp; "
        f"resumed stdout: {resumed.stdout!r}"
    )
    assert (tmp_path / "resumed.exr").read_bytes() == (tmp_path / "reference.exr").read_bytes()


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupt_writes_a_checkpoint_and_fails(tmp_path: Path, sig: int, status: int) -> None:
    ckpt = tmp_path / "c.npz"
    args = ["render", CORNELL_WHITTED, "--width", "48", "--spp", "1000000", "-o", "out.exr"]
    proc = cli(*args, "--checkpoint", ckpt, "--checkpoint-every", "0.5", cwd=tmp_path)
    wait_for(ckpt, proc)
    first = load_checkpoint(ckpt)[0].spp
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == status, (out, err)
    assert "Traceback" not in err
    assert f"interrupted by {signal.Signals(sig).name}" in err and "--resume" in err, err
    state, _ = load_checkpoint(ckpt)
    assert first <= state.spp < 1000000
    assert not (tmp_path / "out.exr").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["c.npz"]


def test_resume_after_completion_and_mismatches(tmp_path: Path) -> None:
    ckpt = tmp_path / "c.npz"
    args = ["render", CORNELL_WHITTED, "--width", "32", "--spp", "8", "--checkpoint", ckpt]
    done = run(*args, "-o", "a.exr", "--progress", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "spp" in done.stderr and "Msamples/s" in done.stderr  # the progress bar, on request
    again = run("render", CORNELL_WHITTED, "--checkpoint", ckpt, "--resume", "-o", "b.exr", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert again.stderr == ""  # stderr is not a terminal: no progress bar
    assert "resumed: 8 spp" in again.stdout and "rays: 0 " in again.stdout  # nothing left to render
    assert np.array_equal(load_image(tmp_path / "a.exr"), load_image(tmp_path / "b.exr"))

    def one_error(proc: subprocess.CompletedProcess[str]) -> str:
        assert proc.returncode == 2, (proc.stdout, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
        return lines[0]

    line = one_error(run(*args, "--resume", "--seed", "3", "-o", "c.exr", cwd=tmp_path))
    assert "seed" in line
    line = one_error(run(*args, "--resume", "--method", "raycast", "-o", "c.exr", cwd=tmp_path))
    assert "method" in line
    changed = tmp_path / "scene.toml"
    changed.write_text(CORNELL_WHITTED.read_text().replace("intensity = [5.0, 5.0, 5.0]", "intensity = 4.0"))
    line = one_error(run("render", changed, "--checkpoint", ckpt, "--resume", "-o", "c.exr", cwd=tmp_path))
    assert "scene differs" in line
    line = one_error(run("render", changed, "--checkpoint", tmp_path / "none.npz", "--resume", cwd=tmp_path))
    assert "no checkpoint" in line
    assert not (tmp_path / "c.exr").exists()


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--noise", "0.01"], "sppm: the noise halt is not supported: the two-half estimate sees only the direct part"),
        (["--workers", "2"], "sppm: sample ranges are not supported: SPPM iterations refine shared per-pixel radii"),
    ],
)
def test_sppm_refuses_what_cannot_apply_in_one_line(tmp_path: Path, flags: list[str], message: str) -> None:
    done = run(
        "render", REPO / "scenes/cornell_caustic.toml", "--method", "sppm", "--width", "8", "--height", "8",
        *flags, "-o", tmp_path / "x.png", cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {message}"), done.stderr
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("method", ["photon", "sppm", "illumination-map"])
def test_photon_methods_take_every_halt(method: str) -> None:
    scene = sized(CORNELL_CAUSTIC, 16, photons=4000)
    r = new_renderer(scene, method)
    reports: list[Progress] = []
    r.render_progressive(time_limit=0.5, seed=1, callback=reports.append)
    assert r.stats.halt == "time" and r.stats.spp == reports[-1].spp > 0
    reports.clear()
    r.render_progressive(1000, 1, stop=lambda: len(reports) >= 3, callback=reports.append)
    assert r.stats.halt == "interrupted" and 0 < r.stats.spp < 1000
    if method != "sppm":
        img = r.render_progressive(noise=0.5, seed=1)
        assert r.stats.halt == "noise" and r.stats.noise <= 0.5 and np.isfinite(img).all()
