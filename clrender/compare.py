"""``clrender compare`` and ``clrender reference``: methods side by side against a reference.

Reference (``render_reference``): a converged render with the unbiased path tracer (``path``;
``whitted`` with a note while there is none), made of two independent half-buffers a and b
(different seeds, n_a + n_b = spp samples). The stored image is their sample-weighted mean and
``REF.var.exr`` its per-pixel variance (a - b)^2 n_a n_b / spp^2, i.e. (a - b)^2 / 4 for equal
halves; ``REF.json`` records scene path, scene hash, spp, seeds, method and timings.

Compare (``compare_methods``): every method gets its own ``Renderer`` (compiled and warmed up
first; compile seconds are reported apart). A time budget of B seconds is one render with
``time_limit=B`` (passes sized to end near the limit, samples accumulated on the device); for a
renderer without ``time_limit`` it is a doubling series of independent chunks (2, 4, 8, ...
samples per pixel, each with its own seed) until the next would overrun, then one chunk sized
to the time left, averaged with weights spp. A budget written ``Nspp`` renders exactly N samples per pixel instead (``1spp`` is
the pixel-centre, unjittered render: deterministic for ray casting and Whitted).

Bias and variance (``clrender.metrics.bias_variance``): each (method, budget) is rendered K =
``repeats`` times with the same sample schedule and independent seeds. The per-pixel sample
variance over the K renders (ddof = 1), averaged over the image, is the variance of one render;
the mean of the K renders has E[MSE(mean, ref)] = bias^2 + variance / K + Var(ref), which gives
bias^2 = MSE(mean, ref) - variance / K - mean(ref var), clamped at 0. A deterministic method at
1 spp has variance 0: its error is all bias. An unbiased method's bias^2 estimate is 0 up to
noise. ``METHOD_KINDS`` says which methods are unbiased estimators of the reference (the path
tracer's light transport); anything not listed counts as biased.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import json
import math
import re
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import aov, distributed, metrics
from .device import Device, get_device
from .errors import ClrenderError
from .imageio import check_output_path, load_image, save
from .methods import make_renderer
from .render import Renderer
from .scene import METHODS, Scene, load

# Unbiased estimators of the full light transport; everything else (ray casting, Whitted,
# distributed ray tracing without indirect diffuse, photon mapping, final gathering,
# rasterisation) is biased with respect to a path-traced reference.
METHOD_KINDS: dict[str, str] = {"path": "unbiased", "bdpt": "unbiased", "light": "unbiased"}
DEFAULT_KIND = "biased"
# Methods whose 1-spp render (pixel centre, no jitter) involves no random numbers at all.
DETERMINISTIC_AT_1SPP = frozenset({"raycast", "whitted", "scanline"})
REFERENCE_METHOD = "path"
FALLBACK_REFERENCE_METHOD = "whitted"
MAX_CHUNK_SPP = 1 << 20
MAX_TOTAL_SPP = 1 << 24
MAX_CHUNKS = 64  # per budget: the last few chunks only top up the time left


def method_kind(name: str) -> str:
    """'unbiased' or 'biased' (the default for methods not in ``METHOD_KINDS``)."""
    return METHOD_KINDS.get(name, DEFAULT_KIND)


def derive_seed(*parts: object) -> int:
    """A 32-bit seed from a tuple of labels: independent streams for every role, method,
    budget and repeat (renders with equal seeds share their first samples)."""
    digest = hashlib.blake2b(repr(parts).encode(), digest_size=4).digest()
    return int.from_bytes(digest, "little")


# --------------------------------------------------------------------------- scene identity


def _feed(h: Any, value: Any) -> None:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        h.update(type(value).__name__.encode())
        for f in dataclasses.fields(value):
            h.update(f.name.encode())
            _feed(h, getattr(value, f.name))
    elif isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        h.update(f"{arr.dtype.str}{arr.shape}".encode())
        h.update(arr.tobytes())
    elif isinstance(value, list | tuple):
        h.update(f"[{len(value)}".encode())
        for v in value:
            _feed(h, v)
    else:
        h.update(repr(value).encode())


def scene_hash(scene: Scene) -> str:
    """SHA-256 of what the image depends on: camera (with its size), materials, geometry,
    lights, background and ambient. Not the file path, comments or render defaults."""
    h = hashlib.sha256()
    for part in (scene.camera, scene.materials, scene.spheres, scene.planes, scene.meshes, scene.lights):
        _feed(h, part)
    _feed(h, scene.settings.background)
    _feed(h, scene.settings.ambient)
    return h.hexdigest()


def resized(scene: Scene, width: int | None, height: int | None) -> Scene:
    """The scene with another image size; a missing side keeps the aspect ratio."""
    cam = scene.camera
    if width is None and height is None:
        return scene
    if width is not None and height is None:
        height = max(1, round(width * cam.height / cam.width))
    if height is not None and width is None:
        width = max(1, round(height * cam.width / cam.height))
    return dataclasses.replace(scene, camera=cam.resized(width, height))


# --------------------------------------------------------------------------- arguments


@dataclass(frozen=True)
class Budget:
    """A wall-clock render budget in seconds, or a fixed number of samples per pixel."""

    kind: str  # "seconds" or "spp"
    value: float
    label: str

    @property
    def seconds(self) -> float | None:
        return self.value if self.kind == "seconds" else None


_BUDGET = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(ms|s|m|min|spp)?\s*$")
_UNIT_SECONDS = {"ms": 1e-3, "s": 1.0, "": 1.0, "m": 60.0, "min": 60.0}


def parse_budgets(text: str) -> list[Budget]:
    """'1s,4s,16s', '250ms', '2.5' (seconds), '1m', or sample counts '1spp,64spp'."""
    budgets = []
    for token in text.split(","):
        m = _BUDGET.match(token)
        if not m:
            raise ClrenderError(f"--budgets: {token.strip()!r} is not a budget (use e.g. 1s, 250ms, 2m or 64spp)")
        number, unit = m.group(1), (m.group(2) or "")
        if unit == "spp":
            if not re.fullmatch(r"[0-9]+", number) or not 1 <= int(number) <= MAX_TOTAL_SPP:
                raise ClrenderError(f"--budgets: {token.strip()!r}: spp must be an integer 1..{MAX_TOTAL_SPP}")
            budgets.append(Budget("spp", float(int(number)), f"{int(number)}spp"))
            continue
        seconds = float(number) * _UNIT_SECONDS[unit]
        if not (math.isfinite(seconds) and 0 < seconds <= 24 * 3600):
            raise ClrenderError(f"--budgets: {token.strip()!r}: must be more than 0 and at most 24 hours")
        budgets.append(Budget("seconds", seconds, f"{number}{unit or 's'}"))
    if not budgets:
        raise ClrenderError("--budgets: no budget given")
    return budgets


def parse_methods(text: str) -> list[str]:
    """A comma-separated list of names in ``clrender.scene.METHODS``, each once."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise ClrenderError(f"--methods: no method given (choose from {', '.join(METHODS)})")
    for name in names:
        if name not in METHODS:
            raise ClrenderError(f"--methods: unknown method {name!r}: choose from {', '.join(METHODS)}")
    seen: list[str] = []
    for name in names:
        if name not in seen:
            seen.append(name)
    return seen


def reference_method() -> tuple[str, str | None]:
    """The method references are made with, and a note when it is not the path tracer."""
    if REFERENCE_METHOD in METHODS:
        return REFERENCE_METHOD, None
    return FALLBACK_REFERENCE_METHOD, (
        f"note: no unbiased path tracer ('{REFERENCE_METHOD}') in this build; the reference is rendered with"
        f" '{FALLBACK_REFERENCE_METHOD}' (converged pixel averages of Whitted's model, not of global illumination)"
    )


# --------------------------------------------------------------------------- reference


@dataclass
class Reference:
    image: np.ndarray  # H x W x 3 float32
    var: np.ndarray | None  # per-pixel variance of image, or None when unknown
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def noise(self) -> float:
        """Mean per-pixel variance: the MSE floor any comparison against it inherits."""
        return float(np.mean(self.var)) if self.var is not None else 0.0


def render_reference(
    scene: Scene,
    spp: int,
    *,
    seed: int = 0,
    method: str | None = None,
    max_depth: int | None = None,
    device: Device | str | None = None,
    scene_path: str | None = None,
    progress: Callable[[str], None] | None = None,
    client: Any = None,
) -> Reference:
    """Two independent half-buffers of spp // 2 and spp - spp // 2 samples; their weighted mean
    and its per-pixel variance (see ``clrender.metrics.half_buffer_variance``). With ``client``
    (a ``dask.distributed.Client``) each half is rendered on its workers (clrender/distributed.py)."""
    if spp < 4:
        raise ClrenderError(f"--spp: a reference needs at least 4 samples per pixel (two half-buffers), got {spp}")
    if spp > MAX_TOTAL_SPP:
        raise ClrenderError(f"--spp: must be at most {MAX_TOTAL_SPP}, got {spp}")
    if method is None:
        method = reference_method()[0]
    if method not in METHODS:
        raise ClrenderError(f"unknown method {method!r}: choose one of {', '.join(METHODS)}")
    n_a = spp // 2
    n_b = spp - n_a
    seeds = [derive_seed(seed, "reference", half) for half in (0, 1)]
    halves, seconds, rays, nonfinite = [], 0.0, 0, 0
    if client is not None:
        spec = device.info.spec if isinstance(device, Device) else device
        where, compile_seconds = f"Dask cluster at {client.scheduler.address}", 0.0
        for n, s in zip((n_a, n_b), seeds, strict=True):
            start = time.perf_counter()
            image, state = distributed.render(scene, client, method, n, s, max_depth=max_depth, device=spec)
            halves.append(image.astype(np.float64))
            seconds += time.perf_counter() - start
            rays += int(state.counters[0])
            nonfinite += int(state.counters[1])
            if progress is not None:
                progress(f"half-buffer of {n} spp on the cluster: {time.perf_counter() - start:.2f} s")
        max_depth_used = scene.settings.max_depth if max_depth is None else max_depth
    else:
        dev = device if isinstance(device, Device) else get_device(device)
        try:
            renderer = make_renderer(scene, method, max_depth=max_depth, device=dev)
        except ImportError as err:  # a method listed before its code landed
            raise ClrenderError(f"{method}: unavailable ({_first_line(err)})") from None
        compile_seconds = renderer.stats.compile_seconds + renderer.warm_up()
        where, max_depth_used = dev.describe(), renderer.settings.max_depth
        for n, s in zip((n_a, n_b), seeds, strict=True):
            halves.append(renderer.render(spp=n, seed=s).astype(np.float64))
            st = renderer.stats
            seconds += st.render_seconds
            rays += st.rays
            nonfinite += st.nonfinite
            if progress is not None:
                progress(f"half-buffer of {n} spp: {st.render_seconds:.2f} s")
    a, b = halves
    image = ((n_a * a + n_b * b) / spp).astype(np.float32)
    var = metrics.half_buffer_variance(a, b, n_a, n_b).astype(np.float32)
    meta = {
        "scene": scene_path or scene.source,
        "scene_hash": scene_hash(scene),
        "method": method,
        "spp": spp,
        "seed": seed,
        "half_buffers": [{"spp": n_a, "seed": seeds[0]}, {"spp": n_b, "seed": seeds[1]}],
        "max_depth": max_depth_used,
        "width": scene.camera.width,
        "height": scene.camera.height,
        "render_seconds": seconds,
        "compile_seconds": compile_seconds,
        "rays": rays,
        "nonfinite_samples": nonfinite,
        "device": where,
        "noise_mean_variance": float(np.mean(var, dtype=np.float64)),
        "noise_rmse": math.sqrt(float(np.mean(var, dtype=np.float64))),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    return Reference(image, var, meta)


def sidecar_paths(path: str | Path) -> tuple[Path, Path]:
    """``ref.exr`` -> (``ref.var.exr``, ``ref.json``)."""
    p = Path(path)
    return p.with_name(p.stem + ".var" + p.suffix), p.with_suffix(".json")


def save_reference(ref: Reference, path: str | Path) -> list[Path]:
    """Write the image, its variance beside it and the metadata; returns the paths written."""
    p = Path(path)
    ext = check_output_path(p)
    if ext not in (".exr", ".pfm"):
        raise ClrenderError(f"{p}: a reference must be linear floating point: use .exr or .pfm")
    var_path, json_path = sidecar_paths(p)
    save(ref.image, p)
    written = [p]
    if ref.var is not None:
        save(ref.var, var_path)
        written.append(var_path)
    meta = dict(ref.meta, image=p.name, variance=var_path.name if ref.var is not None else None)
    json_path.write_text(json.dumps(_jsonable(meta), indent=2) + "\n")
    written.append(json_path)
    return written


def load_reference(path: str | Path) -> Reference:
    """An image plus, when they exist beside it, its ``.var`` image and ``.json`` metadata."""
    p = Path(path)
    image = load_image(p)
    var_path, json_path = sidecar_paths(p)
    var = load_image(var_path) if var_path.is_file() else None
    if var is not None:
        if var.shape != image.shape:
            raise ClrenderError(f"{var_path}: variance image is {_size(var)} but {p} is {_size(image)}")
        if not np.isfinite(var).all() or (var < 0).any():
            raise ClrenderError(f"{var_path}: variance image has negative or non-finite values")
    if not np.isfinite(image).all():
        raise ClrenderError(f"{p}: reference has non-finite values (NaN or Inf)")
    meta: dict[str, Any] = {}
    if json_path.is_file():
        try:
            meta = json.loads(json_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise ClrenderError(f"{json_path}: unreadable reference metadata ({' '.join(str(err).split())})") from None
        if not isinstance(meta, dict):
            raise ClrenderError(f"{json_path}: reference metadata must be a JSON object")
    return Reference(image, var, meta)


def _size(img: np.ndarray) -> str:
    return f"{img.shape[1]}x{img.shape[0]}"


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def _check_size(reference: Reference, scene: Scene) -> None:
    h, w = scene.camera.height, scene.camera.width
    if reference.image.shape != (h, w, 3):
        raise ClrenderError(
            f"reference is {_size(reference.image)} but the scene renders {w}x{h} (match it with --width/--height)"
        )


# --------------------------------------------------------------------------- budgets


@dataclass
class Run:
    """One render at one budget: the image and what it cost."""

    image: np.ndarray
    spp: int
    seconds: float
    rays: int
    photons: int | None
    nonfinite: int
    chunks: list[int]


def _render_chunks(renderer: Renderer, chunks: Sequence[int], seeds: Sequence[int]) -> Run:
    """Render the given chunks (spp each) with their seeds and average them, weighted by spp."""
    total = np.zeros((renderer.height, renderer.width, 3), np.float64)
    done: list[int] = []
    seconds, rays, nonfinite = 0.0, 0, 0
    photons: int | None = None
    for k, s in zip(chunks, seeds, strict=False):
        img = renderer.render(spp=k, seed=s)
        st = renderer.stats
        total += k * img.astype(np.float64)
        seconds += st.render_seconds
        rays += st.rays
        nonfinite += st.nonfinite
        ph = st.photons
        if ph is not None:
            photons = (photons or 0) + int(ph)
        done.append(k)
    spp = sum(done)
    return Run((total / spp).astype(np.float32), spp, seconds, rays, photons, nonfinite, done)


def _timed_render(renderer: Renderer, budget: float, seeds: Callable[[int], int]) -> Run:
    """``budget`` seconds of sampling: one time-limited render where more samples of one render
    converge (they accumulate on the device), else ``_timed_schedule`` (photon maps: renders with
    fresh photon passes, averaged)."""
    if not renderer.converges_in_one_render:
        return _timed_schedule(renderer, budget, seeds)
    img = renderer.render(spp=None, seed=seeds(0), time_limit=budget)
    st = renderer.stats
    if st.spp < 2:  # replays render exactly this many spp: 1 would be the unjittered centre sample
        img = renderer.render(spp=2, seed=seeds(0))
        st = renderer.stats
    ph = st.photons
    return Run(img, st.spp, st.render_seconds, st.rays, None if ph is None else int(ph), st.nonfinite, [st.spp])


def _timed_schedule(renderer: Renderer, budget: float, seeds: Callable[[int], int]) -> Run:
    """Doubling chunks of 2, 4, 8, ... spp while the next fits in what is left of ``budget``
    seconds of render time, else a chunk sized to what is left (from the last chunk's measured
    seconds per spp), until not even 2 spp fit."""
    total = np.zeros((renderer.height, renderer.width, 3), np.float64)
    chunks: list[int] = []
    seconds, rays, nonfinite = 0.0, 0, 0
    photons: int | None = None
    k = 2
    while True:
        img = renderer.render(spp=k, seed=seeds(len(chunks)))
        st = renderer.stats
        total += k * img.astype(np.float64)
        seconds += st.render_seconds
        rays += st.rays
        nonfinite += st.nonfinite
        ph = st.photons
        if ph is not None:
            photons = (photons or 0) + int(ph)
        chunks.append(k)
        left = budget - seconds
        room = MAX_TOTAL_SPP - sum(chunks)
        per_spp = max(st.render_seconds / k, 1e-9)
        k = min(2 * k, int(left / per_spp), MAX_CHUNK_SPP, room)
        if left <= 0 or k < 2 or len(chunks) >= MAX_CHUNKS:
            break
    spp = sum(chunks)
    return Run((total / spp).astype(np.float32), spp, seconds, rays, photons, nonfinite, chunks)


def _spp_schedule(spp: int) -> list[int]:
    """A fixed sample count in chunks the device handles (one chunk unless it is huge)."""
    n = -(-spp // MAX_CHUNK_SPP)  # equal chunks: none of 1 spp (unjittered) unless spp is 1
    return [spp // n + (1 if i < spp % n else 0) for i in range(n)]


def estimate_with_variance(
    renderer: Renderer, spp: int, batches: int = 16, *, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Mean of ``batches`` independent renders of ``spp`` samples each, and the per-pixel
    variance of that mean (sample variance over the batches / batches): the inputs
    ``clrender.metrics.z_test`` wants for a render under test."""
    if batches < 2:
        raise ValueError("need at least two batches to estimate a variance")
    stack = np.stack(
        [renderer.render(spp=spp, seed=derive_seed(seed, "batch", i)).astype(np.float64) for i in range(batches)]
    )
    return stack.mean(axis=0), metrics.sample_variance(stack) / batches


# --------------------------------------------------------------------------- compare


@dataclass
class CompareRow:
    method: str
    kind: str
    budget: str
    budget_seconds: float | None
    spp: int
    photons: int | None
    seconds: float  # mean render seconds per repeat, compile excluded
    compile_seconds: float
    rmse: float
    rel_mse: float
    mse: float
    bias2: float
    variance: float
    samples_per_second: float
    rays_per_second: float
    repeats: int
    nonfinite: int
    ref_noise: float
    flip: float | None = None  # mean HDR-FLIP of the first repeat against the reference (flip-evaluator)
    denoised: bool = False  # a "+oidn" row: the same renders through OIDN (seconds include it)


def flip_error(image: np.ndarray, reference: np.ndarray) -> float | None:
    """Mean HDR-FLIP (NVIDIA's perceptual difference, over the exposures the reference spans) of
    ``image`` against ``reference``; None without the flip-evaluator package."""
    try:
        import flip_evaluator
    except ImportError:
        return None
    ref = np.ascontiguousarray(np.maximum(reference, 0), np.float32)
    test = np.ascontiguousarray(np.maximum(image, 0), np.float32)
    return float(flip_evaluator.evaluate(ref, test, "HDR", applyMagma=False)[1])


@dataclass
class CompareResult:
    scene: str
    scene_hash: str
    device: str
    width: int
    height: int
    max_depth: int | None
    reference: dict[str, Any]
    rows: list[CompareRow]
    compile_seconds: dict[str, float]
    images: dict[tuple[str, str], np.ndarray]  # (method, budget label) -> first repeat
    reference_image: np.ndarray
    notes: list[str] = field(default_factory=list)


def compare_methods(
    scene: Scene,
    methods: Sequence[str],
    budgets: Sequence[Budget],
    reference: Reference,
    *,
    repeats: int = 3,
    seed: int = 0,
    max_depth: int | None = None,
    device: Device | str | None = None,
    progress: Callable[[str], None] | None = None,
    denoise: bool = False,
) -> CompareResult:
    """Render every method at every budget ``repeats`` times and measure it (module text).
    With ``denoise``, the ray and path tracers get a second row per budget: the same renders
    denoised by OIDN with the first-hit albedo and normal (clrender/aov.py), its time added."""
    if repeats < 1:
        raise ClrenderError(f"--repeats: must be >= 1, got {repeats}")
    ref = reference.image
    h, w = scene.camera.height, scene.camera.width
    _check_size(reference, scene)
    dev = device if isinstance(device, Device) else get_device(device)
    rows: list[CompareRow] = []
    images: dict[tuple[str, str], np.ndarray] = {}
    compile_seconds: dict[str, float] = {}
    notes: list[str] = []
    for method in methods:
        try:
            renderer = make_renderer(scene, method, max_depth=max_depth, device=dev)
            compile_seconds[method] = renderer.stats.compile_seconds + renderer.warm_up()
        except (ImportError, ClrenderError) as err:  # a method listed before its code landed
            if len(methods) == 1:
                raise ClrenderError(f"{method}: unavailable ({_first_line(err)})") from None
            notes.append(f"{method}: unavailable, skipped ({_first_line(err)})")
            if progress is not None:
                progress(f"{method:<12} unavailable, skipped ({_first_line(err)})")
            continue
        for bi, budget in enumerate(budgets):
            runs: list[Run] = []
            for rep in range(repeats):

                def seeds(i: int, rep: int = rep, bi: int = bi, method: str = method) -> int:
                    return derive_seed(seed, "compare", method, bi, rep, i)

                if runs:  # replay the first repeat's schedule: same spp, new seeds
                    chunks = runs[0].chunks
                    run = _render_chunks(renderer, chunks, [seeds(i) for i in range(len(chunks))])
                elif budget.kind == "spp":
                    chunks = _spp_schedule(int(budget.value))
                    run = _render_chunks(renderer, chunks, [seeds(i) for i in range(len(chunks))])
                else:
                    run = _timed_render(renderer, budget.value, seeds)
                runs.append(run)
            deterministic = method in DETERMINISTIC_AT_1SPP and runs[0].spp == 1
            nonfinite = sum(r.nonfinite for r in runs)
            if nonfinite:
                notes.append(f"{method} at {budget.label}: {nonfinite} non-finite sample(s) replaced by black")
            variants = [(method, runs, 0.0)]
            if denoise and method in aov.AOV_METHODS:
                guide = aov.first_hit_aovs(renderer, seed)
                start = time.perf_counter()
                cleaned = [
                    dataclasses.replace(r, image=aov.denoise(r.image, guide["albedo"], guide["normal"])) for r in runs
                ]
                variants.append((f"{method}+oidn", cleaned, (time.perf_counter() - start) / len(runs)))
            for label, variant_runs, extra_seconds in variants:
                row = _row(label, method, budget, variant_runs, extra_seconds, ref, reference, deterministic)
                row.compile_seconds, row.nonfinite, row.denoised = compile_seconds[method], nonfinite, label != method
                rows.append(row)
                images[(label, budget.label)] = variant_runs[0].image
                if progress is not None:
                    progress(format_row(row))
    return CompareResult(
        scene=scene.source,
        scene_hash=scene_hash(scene),
        device=dev.describe(),
        width=w,
        height=h,
        max_depth=max_depth,
        reference=dict(reference.meta),
        rows=rows,
        compile_seconds=compile_seconds,
        images=images,
        reference_image=ref,
        notes=notes,
    )


def _row(label, method, budget, runs, extra_seconds, ref, reference, deterministic) -> CompareRow:
    """One table row from a budget's repeats (``extra_seconds`` per repeat: the denoiser's)."""
    h, w = ref.shape[:2]
    bv = metrics.bias_variance([r.image for r in runs], ref, reference.var, deterministic=deterministic)
    seconds = float(np.mean([r.seconds for r in runs])) + extra_seconds
    spp = runs[0].spp
    return CompareRow(
        method=label,
        kind=method_kind(method),
        budget=budget.label,
        budget_seconds=budget.seconds,
        spp=spp,
        photons=runs[0].photons,
        seconds=seconds,
        compile_seconds=0.0,
        rmse=bv.rmse,
        rel_mse=bv.relative_mse,
        mse=bv.mse,
        bias2=bv.bias2,
        variance=bv.variance,
        samples_per_second=spp * w * h / seconds if seconds > 0 else math.nan,
        rays_per_second=float(np.mean([r.rays / r.seconds for r in runs if r.seconds > 0] or [math.nan])),
        repeats=len(runs),
        nonfinite=0,
        ref_noise=reference.noise,
        flip=flip_error(runs[0].image, ref),
    )


# --------------------------------------------------------------------------- output

TABLE_HEADER = (
    f"{'method':<12} {'kind':<8} {'budget':>8} {'spp':>8} {'photons':>9} {'seconds':>8} {'RMSE':>10} "
    f"{'relMSE':>10} {'bias^2':>10} {'variance':>10} {'Msamples/s':>10} {'FLIP':>7}"
)


def _g(x: float | None) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    return f"{x:.3e}"


def format_row(row: CompareRow) -> str:
    photons = "-" if row.photons is None else f"{row.photons:.3g}"
    rate = row.samples_per_second / 1e6 if row.samples_per_second == row.samples_per_second else math.nan
    return (
        f"{row.method:<12} {row.kind:<8} {row.budget:>8} {row.spp:>8} {photons:>9} {row.seconds:>8.3f} "
        f"{_g(row.rmse):>10} {_g(row.rel_mse):>10} {_g(row.bias2):>10} {_g(row.variance):>10} {rate:>10.3f} "
        f"{'n/a' if row.flip is None else f'{row.flip:.4f}':>7}"
    )


def _jsonable(value: Any) -> Any:
    """JSON without NaN/Inf (they become null) and with numpy scalars as Python numbers."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def diverging_colour(diff: np.ndarray, scale: float) -> np.ndarray:
    """H x W signed values -> H x W x 3 uint8: white at 0, red where diff = +scale (brighter
    than the reference), blue at -scale (darker), saturating beyond; NaN shows magenta."""
    t = np.clip(np.nan_to_num(diff / scale, nan=0.0), -1.0, 1.0)[..., None]
    white = np.array([1.0, 1.0, 1.0])
    red = np.array([0.70, 0.02, 0.10])
    blue = np.array([0.05, 0.20, 0.70])
    rgb = np.where(t >= 0, white + t * (red - white), white - t * (blue - white))
    rgb[np.isnan(diff)] = [1.0, 0.0, 1.0]
    return np.rint(rgb * 255).astype(np.uint8)


def _safe(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", label)


def _luminance(img: np.ndarray) -> np.ndarray:
    return np.asarray(img, np.float64) @ np.array([0.2126, 0.7152, 0.0722])


def write_outputs(result: CompareResult, out_dir: str | Path) -> dict[str, Any]:
    """compare.json, compare.csv, renders, signed difference images and (with matplotlib) the
    error-vs-time plot into ``out_dir``; returns {'files': [...], 'diff_scale': s, 'plot': ...}."""
    from PIL import Image

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ClrenderError(f"{out}: cannot create output folder ({err.strerror or err})") from None
    files: list[str] = []
    ref_l = _luminance(result.reference_image)
    diffs = {key: _luminance(img) - ref_l for key, img in result.images.items()}
    scale = max((float(np.percentile(np.abs(d), 99.5)) for d in diffs.values()), default=0.0)
    scale = scale if scale > 0 else 1e-6
    save(result.reference_image, out / "reference.png")
    files.append("reference.png")
    for (method, label), img in result.images.items():
        name = f"{_safe(method)}_{_safe(label)}.png"
        save(img, out / name)
        diff_name = f"diff_{_safe(method)}_{_safe(label)}.png"
        Image.fromarray(diverging_colour(diffs[(method, label)], scale), "RGB").save(out / diff_name)
        files += [name, diff_name]
    rows = [dataclasses.asdict(r) for r in result.rows]
    with open(out / "compare.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["method"])
        writer.writeheader()
        for r in rows:
            writer.writerow({k: ("" if v is None else v) for k, v in r.items()})
    files.append("compare.csv")
    plot_note = write_plot(result, out / "error_vs_time.png")
    if plot_note is None:
        files.append("error_vs_time.png")
    summary = {
        "scene": result.scene,
        "scene_hash": result.scene_hash,
        "device": result.device,
        "width": result.width,
        "height": result.height,
        "max_depth": result.max_depth,
        "reference": result.reference,
        "compile_seconds": result.compile_seconds,
        "diff_scale": scale,
        "diff_colours": "white = equal, red = brighter than the reference, blue = darker; full colour at +-diff_scale"
        " (luminance)",
        "rows": rows,
        "notes": result.notes + ([plot_note] if plot_note else []),
        "files": files + ["compare.json"],
    }
    (out / "compare.json").write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
    files.append("compare.json")
    return {"files": files, "diff_scale": scale, "plot": plot_note}


def write_plot(result: CompareResult, path: Path) -> str | None:
    """Log-log RMSE and relative MSE against render seconds, one line per method. Returns None
    when written, else the reason it was skipped (matplotlib is the optional ``plot`` extra)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "plot skipped: matplotlib is not installed (pip install 'clrender[plot]')"
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for method in dict.fromkeys(r.method for r in result.rows):
        rows = [r for r in result.rows if r.method == method and r.seconds > 0]
        xs = [r.seconds for r in rows]
        for ax, key in zip(axes, ("rmse", "rel_mse"), strict=True):
            ys = [getattr(r, key) for r in rows]
            pts = [(x, y) for x, y in zip(xs, ys, strict=True) if y > 0]
            if pts:
                ax.plot(*zip(*pts, strict=True), marker="o", label=f"{method} ({method_kind(method)})")
    for ax, name in zip(axes, ("RMSE", "relative MSE"), strict=True):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("render seconds (compile excluded)")
        ax.set_ylabel(name)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{Path(result.scene).name} {result.width}x{result.height}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return None


# --------------------------------------------------------------------------- command line


def add_subcommands(sub: Any, *, positive: Callable, size: Callable, depth: Callable, seed: Callable) -> None:
    """Register ``compare`` and ``reference`` on the CLI's subparsers (argument types from cli)."""
    c = sub.add_parser("compare", help="render methods at increasing budgets and measure their error")
    c.add_argument("scene", type=Path, help="scene file (.toml)")
    c.add_argument("--methods", default=",".join(METHODS), help=f"comma-separated, from {', '.join(METHODS)}")
    c.add_argument("--reference", type=Path, help="reference image (.exr/.pfm); REF.var.exr and REF.json are used")
    c.add_argument("--reference-spp", type=positive, help="render a reference with this many spp first")
    c.add_argument("--reference-method", choices=METHODS, help="method for --reference-spp (default: path if any)")
    c.add_argument("--budgets", default="1s,4s,16s", help="render budgets: 1s,4s,16s or 250ms or 64spp")
    c.add_argument("--repeats", type=positive, default=3, help="independent renders per budget (bias/variance)")
    c.add_argument("--out", type=Path, default=Path("compare_out"), help="output folder (default compare_out/)")
    c.add_argument(
        "--denoise",
        action="store_true",
        help="add a denoised (OIDN) row per budget for raycast/whitted/distributed/path",
    )
    _common(c, size, depth, seed)
    c.set_defaults(run=run_compare)
    r = sub.add_parser("reference", help="render a converged reference with a noise estimate")
    r.add_argument("scene", type=Path, help="scene file (.toml)")
    r.add_argument("-o", "--output", type=Path, default=Path("ref.exr"), help="ref.exr (ref.var.exr, ref.json beside)")
    r.add_argument("--spp", type=positive, default=1024, help="samples per pixel (>= 4)")
    r.add_argument("--method", choices=METHODS, help="default: path if available, else whitted")
    cluster = r.add_mutually_exclusive_group()
    cluster.add_argument("--workers", type=positive, metavar="N", help="render on a local Dask cluster of N processes")
    cluster.add_argument("--cluster", metavar="ADDRESS", help="render on a Dask scheduler: tcp://host:8786")
    _common(r, size, depth, seed)
    r.set_defaults(run=run_reference)


def _common(p: Any, size: Callable, depth: Callable, seed: Callable) -> None:
    p.add_argument("--width", type=size)
    p.add_argument("--height", type=size)
    p.add_argument("--max-depth", type=depth, help="ray depth limit (secondary bounces)")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--device", help="gpu, cpu, P:D or part of a device name (default: GPU if any)")


def _warn(text: str) -> None:
    print(f"warning: {text}", file=sys.stderr)


def _load_scene(args: Any) -> Scene:
    scene = resized(load(args.scene), args.width, args.height)
    for w in scene.warnings:
        _warn(w)
    return scene


def run_reference(args: Any) -> None:
    out = Path(args.output)
    ext = check_output_path(out)
    if ext not in (".exr", ".pfm"):
        raise ClrenderError(f"{out}: a reference must be linear floating point: use .exr or .pfm")
    if args.spp < 4:
        raise ClrenderError(f"--spp: a reference needs at least 4 samples per pixel (two half-buffers), got {args.spp}")
    scene = _load_scene(args)
    method = args.method
    if method is None:
        method, note = reference_method()
        if note:
            print(note)
    with contextlib.ExitStack() as stack:
        client = None
        if args.workers or args.cluster:
            client = stack.enter_context(distributed.open_client(args.workers, args.cluster))
            print(f"cluster: {distributed.describe(client)}")
            device = args.device
        else:
            device = get_device(args.device)
            print(f"device: {device.describe()}")
        ref = render_reference(
            scene,
            args.spp,
            seed=args.seed,
            method=method,
            max_depth=args.max_depth,
            device=device,
            scene_path=str(args.scene),
            client=client,
            progress=lambda s: print(f"  {s}"),
        )
    written = save_reference(ref, out)
    m = ref.meta
    print(
        f"method: {m['method']}  size: {m['width']}x{m['height']}  spp: {m['spp']}  max_depth: {m['max_depth']}"
        f"  compile: {m['compile_seconds']:.3f} s  render: {m['render_seconds']:.3f} s"
    )
    print(f"noise estimate (half-buffers): mean variance {m['noise_mean_variance']:.3e}, RMSE {m['noise_rmse']:.3e}")
    if m["nonfinite_samples"]:
        _warn(f"{m['nonfinite_samples']} non-finite sample(s) replaced by black")
    print("wrote " + ", ".join(str(p) for p in written))


def run_compare(args: Any) -> None:
    methods = parse_methods(args.methods)
    budgets = parse_budgets(args.budgets)
    if args.reference_method is not None and args.reference_spp is None:
        raise ClrenderError("--reference-method needs --reference-spp (it says how to render a new reference)")
    if (args.reference is None) == (args.reference_spp is None):
        raise ClrenderError("give exactly one of --reference REF.exr or --reference-spp N")
    if args.reference_spp is not None and args.reference_spp < 4:
        raise ClrenderError(f"--reference-spp: needs at least 4 samples per pixel, got {args.reference_spp}")
    if args.out.exists() and not args.out.is_dir():
        raise ClrenderError(f"{args.out}: exists and is not a folder")
    reference = load_reference(args.reference) if args.reference is not None else None
    width, height = args.width, args.height
    if reference is not None and width is None and height is None:
        # Render at the reference's size unless told otherwise.
        width, height = reference.image.shape[1], reference.image.shape[0]
    scene = resized(_load_scene(args), width, height)
    if reference is not None:
        _check_size(reference, scene)
    device = get_device(args.device)
    print(f"device: {device.describe()}")
    if reference is None:
        method, note = (args.reference_method, None) if args.reference_method else reference_method()
        if note:
            print(note)
        print(f"reference: {method}, {args.reference_spp} spp")
        reference = render_reference(
            scene,
            args.reference_spp,
            seed=args.seed,
            method=method,
            max_depth=args.max_depth,
            device=device,
            scene_path=str(args.scene),
        )
        args.out.mkdir(parents=True, exist_ok=True)
        save_reference(reference, args.out / "reference.exr")
    else:
        meta = reference.meta
        if reference.var is None:
            _warn(f"{args.reference}: no variance image beside it: treating the reference as noise-free")
        if meta.get("scene_hash") not in (None, scene_hash(scene)):
            _warn(f"{args.reference}: made from a different scene or size than {args.scene} (scene hash differs)")
        if args.max_depth is not None and meta.get("max_depth") not in (None, args.max_depth):
            _warn(f"{args.reference}: made with max_depth {meta.get('max_depth')}, comparing at {args.max_depth}")
        ref_desc = f"{meta.get('method', '?')}, {meta.get('spp', '?')} spp" if meta else "no metadata"
        print(f"reference: {args.reference} ({ref_desc})")
    print(f"reference noise floor (mean variance): {reference.noise:.3e}")
    if args.denoise:
        aov.check_denoiser()
    print(TABLE_HEADER)
    result = compare_methods(
        scene,
        methods,
        budgets,
        reference,
        repeats=args.repeats,
        seed=args.seed,
        max_depth=args.max_depth,
        device=device,
        progress=print,
        denoise=args.denoise,
    )
    result.scene = str(args.scene)
    info = write_outputs(result, args.out)
    print("compile (excluded above): " + ", ".join(f"{m} {s:.3f} s" for m, s in result.compile_seconds.items()))
    for note in result.notes:
        _warn(note)
    if info["plot"]:
        print(f"note: {info['plot']}")
    print(f"difference images: red = brighter than the reference, blue = darker, full at +-{info['diff_scale']:.3g}")
    print(f"wrote {len(info['files'])} files to {args.out}/ (compare.json, compare.csv, diff_*.png)")
