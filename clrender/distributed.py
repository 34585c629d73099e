"""Rendering spread over a Dask cluster (the ``distributed`` extra: ``dask.distributed``).

The unit of work is a range of sample indices. Every random number a sample draws depends on
(pixel, sample index, seed) alone (kernels/sampling.cl), so a range renders the same bits on any
worker, and the ranges of a render add up to it: the merged half-buffers are the sum, in order
of their first sample, of each range's exact (Kahan-compensated) half sums, in float64. One
machine instead carries a single float32 Kahan sum through all samples, so the two images agree
to float32 rounding (at most a few ulps: tests/test_distributed_dask.py), and two cluster runs of
one render agree bit for bit, whichever worker did which range and however many died.

A worker that dies mid-render loses its ranges; the scheduler runs them again elsewhere (tasks
are pure functions of their arguments). The scene goes to each worker once (``scatter`` with
broadcast); each worker process builds its Renderer, and compiles its kernels, once per scene
and method and keeps it for the render's other ranges.

What a real cluster needs: the same clrender version and an OpenCL device on every worker, the
scene's files embedded in it (meshes and textures travel inside the Scene object, not as paths),
and a kernel compile per worker process (seconds on PoCL, cached in its disk cache after that).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from .errors import ClrenderError
from .methods import make_renderer
from .progressive import FilmState, noise_estimate, scene_hash
from .scene import Scene
from .validate import check_request

METHODS = ("raycast", "whitted", "distributed", "path")  # one film, samples independent of each other
RANGES_PER_WORKER = 4  # enough ranges that a slow or lost worker delays the render little

_RENDERERS: dict[tuple, Any] = {}  # per worker process: (scene key, method, depth, device) -> Renderer


def _worker_render(
    scene: Scene,
    key: str,
    method: str,
    max_depth: int | None,
    device: str | None,
    seed: int,
    start: int,
    count: int,
    spp_total: int,
):
    """Runs on a worker: the range's half sums and counters."""
    cache_key = (key, method, max_depth, device)
    renderer = _RENDERERS.get(cache_key)
    if renderer is None:
        _RENDERERS.clear()  # one scene at a time per worker: device memory is finite
        renderer = _RENDERERS[cache_key] = make_renderer(scene, method, max_depth=max_depth, device=device)
    halves, counters = renderer.render_range(start, count, seed, spp_total)
    return start, count, halves, counters


def sample_ranges(spp: int, pieces: int) -> list[tuple[int, int]]:
    """``spp`` samples cut into about ``pieces`` consecutive ranges (start, count)."""
    size = max(1, math.ceil(spp / max(pieces, 1)))
    return [(s, min(size, spp - s)) for s in range(0, spp, size)]


def merge(results: list[tuple[int, int, np.ndarray, np.ndarray]], spp: int, seed: int, jitter: bool) -> FilmState:
    """The film state of all ranges: their half sums added in order of their first sample."""
    results = sorted(results, key=lambda r: r[0])
    end = 0
    for start, count, _, _ in results:
        if start != end:
            raise ClrenderError(f"distributed render: samples {end}..{start} are missing")
        end += count
    if end != spp:
        raise ClrenderError(f"distributed render: {end} of {spp} samples")
    total = np.zeros_like(results[0][2])
    counters = np.zeros(4, np.int64)
    for _, _, halves, c in results:
        total += halves
        counters += c
    sums = np.zeros((*total.shape[:2], 4), np.float32)
    comps = np.zeros_like(sums)
    sums[..., :3] = total.astype(np.float32)
    comps[..., :3] = (sums[..., :3].astype(np.float64) - total).astype(np.float32)  # sums - comps == total
    return FilmState(sums, comps, spp, seed, jitter, counters, spp_total=spp)


@contextlib.contextmanager
def open_client(workers: int | None = None, address: str | None = None) -> Iterator[Any]:
    """A Dask client: on a local cluster of ``workers`` processes, or on the scheduler at
    ``address`` (``tcp://host:8786``); one-line errors without Dask or without the scheduler."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ClrenderError("distributed rendering needs Dask: pip install 'clrender[distributed]'") from None
    with contextlib.ExitStack() as stack:
        if workers:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
            stack.enter_context(cluster)
            yield stack.enter_context(Client(cluster))
            return
        try:
            client = stack.enter_context(Client(address, timeout=30))
        except (OSError, TimeoutError, ValueError) as err:
            raise ClrenderError(f"--cluster: cannot reach {address!r} ({' '.join(str(err).split())})") from None
        yield client


def describe(client: Any) -> str:
    """``2 worker(s) at tcp://...``: what the CLI prints about the cluster it renders on."""
    return f"{len(client.scheduler_info().get('workers', {}))} worker(s) at {client.scheduler.address}"


def render(
    scene: Scene,
    client: Any,
    method: str | None = None,
    spp: int | None = None,
    seed: int | None = None,
    *,
    max_depth: int | None = None,
    device: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, FilmState]:
    """Render ``scene`` on the workers of ``client`` (a ``dask.distributed.Client``); returns
    the image (H x W x 3) and the merged film state (a checkpoint of the whole render).
    ``progress(spp_done, spp)`` is called as ranges finish; ``device`` is each worker's."""
    try:
        from distributed import as_completed
    except ImportError:
        raise ClrenderError("distributed rendering needs Dask: pip install 'clrender[distributed]'") from None
    method = method or scene.settings.method
    if method not in METHODS:
        raise ClrenderError(
            f"{method}: distributed rendering supports {', '.join(METHODS)} (their samples are independent)"
        )
    check_request(spp=spp, seed=seed, max_depth=max_depth)
    spp = spp or scene.settings.spp
    seed = scene.settings.seed if seed is None else seed
    key = scene_hash(scene, method, max_depth if max_depth is not None else scene.settings.max_depth)
    workers = max(1, len(client.scheduler_info().get("workers", {})))
    # A fresh data key per render (hash=False): scattered by its content hash, a second render of
    # the same scene (render_reference's second half-buffer, a re-render) reused the key that the
    # first render's future was releasing, and its tasks were cancelled for "lost dependencies"
    # (test_distributed_dask.py under pytest -n 2: 6 of 10 runs failed, 0 of 8 with this). The
    # workers' renderer cache keys on scene_hash, not on this.
    scene_future = client.scatter(scene, broadcast=True, hash=False)
    futures = [
        client.submit(
            _worker_render, scene_future, key, method, max_depth, device, seed, start, count, spp, pure=True, retries=2
        )
        for start, count in sample_ranges(spp, workers * RANGES_PER_WORKER)
    ]
    results, done = [], 0
    for future in as_completed(futures):
        result = future.result()
        results.append(result)
        done += result[1]
        if progress is not None:
            progress(done, spp)
    state = merge(results, spp, seed, jitter=spp > 1)
    return state.image(scene.camera.width, scene.camera.height), state


def noise(state: FilmState) -> float | None:
    """The merged render's relative noise estimate (as a single machine's)."""
    return noise_estimate(state.sums, state.comps, state.spp)
