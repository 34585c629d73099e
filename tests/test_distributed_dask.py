"""Rendering on a Dask cluster (clrender/distributed.py): sample ranges merge into the image one
machine renders (to float32 rounding), cluster runs agree bit for bit however the ranges fell,
and a worker killed mid-render changes nothing."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import clrender
from clrender import distributed as dist

pytest.importorskip("distributed", reason="the distributed extra is not installed")
from distributed import Client, LocalCluster  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def client():
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    with cluster, Client(cluster) as c:
        yield c


def scene(size=32):
    s = clrender.load(REPO / "scenes/cornell.toml")
    return dataclasses.replace(s, camera=dataclasses.replace(s.camera, width=size, height=size))


def test_sample_ranges_cover_every_sample_once():
    for spp, pieces in ((64, 8), (7, 3), (1, 8), (100, 1)):
        ranges = dist.sample_ranges(spp, pieces)
        assert [s for s, _ in ranges] == list(np.cumsum([0] + [c for _, c in ranges])[:-1])
        assert sum(c for _, c in ranges) == spp and all(c >= 1 for _, c in ranges)


def test_ranges_merge_into_the_single_machine_image(client, device):
    s = scene()
    single = clrender.make_renderer(s, "path", device=device)
    expected = single.render(spp=48, seed=4)
    image = clrender.render(s, "path", spp=48, seed=4, client=client)
    # one float32 Kahan sum against a float64 sum of per-range Kahan sums: float32 rounding
    np.testing.assert_allclose(image, expected, rtol=2e-6, atol=1e-7)
    # the merged noise estimate is the single machine's
    _, state = dist.render(s, client, "path", 48, 4)
    assert dist.noise(state) == pytest.approx(single.stats.noise, rel=1e-5)
    # and the merged half sums are those of all 48 samples as one range on this machine
    halves, _ = single.render_range(0, 48, 4, 48)
    np.testing.assert_allclose(state.halves(), halves, rtol=2e-6, atol=1e-6)


def test_a_killed_worker_changes_nothing(client):
    s = scene(48)
    reference = clrender.render(s, "whitted", spp=64, seed=2, client=client)
    pids = client.run(os.getpid)
    victim = next(iter(pids.values()))
    killed = []

    def kill_once(done, total):
        if not killed:
            os.kill(victim, signal.SIGKILL)
            killed.append(done)

    image, _ = dist.render(s, client, "whitted", 64, 2, progress=kill_once)
    assert killed and killed[0] < 64  # the kill landed while ranges were still to come
    np.testing.assert_array_equal(image, reference)
    client.wait_for_workers(2, timeout=60)  # the nanny restarts it for the other tests


def test_methods_with_passes_of_their_own_are_refused(client):
    with pytest.raises(clrender.ClrenderError, match="distributed rendering supports"):
        dist.render(scene(), client, "sppm", 4, 0)


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "clrender.cli", *args]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=300)


def test_cli_workers(tmp_path: Path):
    cornell = str(REPO / "scenes/cornell.toml")
    proc = cli("render", cornell, "-o", "c.pfm", "--width", "16", "--spp", "8", "--workers", "2", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "cluster: 2 worker(s)" in proc.stdout and (tmp_path / "c.pfm").stat().st_size > 0
    proc = cli("render", cornell, "-o", "c.pfm", "--workers", "2", "--time", "2s", cwd=tmp_path)
    assert proc.returncode == 2 and "--time: not with --workers" in proc.stderr


def test_reference_on_the_cluster_is_the_local_one(client, device, tmp_path: Path):
    from clrender.compare import render_reference

    s = scene(16)
    local = render_reference(s, 32, seed=5, method="path", device=device)
    remote = render_reference(s, 32, seed=5, method="path", client=client)
    np.testing.assert_allclose(remote.image, local.image, rtol=2e-6, atol=1e-7)
    np.testing.assert_allclose(remote.var, local.var, rtol=1e-4, atol=1e-9)
    assert remote.meta["device"].startswith("Dask cluster") and remote.meta["rays"] == local.meta["rays"]
    proc = cli(
        "reference",
        str(REPO / "scenes/cornell.toml"),
        "-o",
        "r.exr",
        "--width",
        "16",
        "--spp",
        "8",
        "--workers",
        "2",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert "cluster: 2 worker(s)" in proc.stdout and (tmp_path / "r.var.exr").is_file()
