"""Progressive rendering: halt conditions, the two-half noise estimate, progress reports and
checkpoints that let an interrupted render resume bit-identically.

The sample loop itself is :meth:`clrender.render.Renderer.render_progressive`; this module holds
what it and the command line share.

Noise estimate. Samples with even and odd index accumulate into separate half-buffers
(``kernels/film.cl``), two independent estimates ``a`` and ``b`` of each pixel from ``n_a`` and
``n_b`` samples. For the mean of all ``n = n_a + n_b`` samples, the variance is estimated by
``(a - b)**2 * n_a * n_b / n**2`` (``(a - b)**2 / 4`` for equal halves), computed on Rec. 709
luminance. The reported figure is the RMS of the per-pixel standard error relative to the mean
image luminance, ``sqrt(mean(var)) / (mean(luminance) + 1e-12)``: one number for the whole
image that falls like ``1 / sqrt(spp)``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import re
import signal
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .camera import camera_record
from .device_scene import flatten
from .errors import ClrenderError
from .program import assemble
from .scene import MAX_IMAGE_SIZE, METHODS, Scene
from .validate import MAX_DEPTH_LIMIT, MAX_SECONDS, MAX_SEED, MAX_SPP_REQUEST, show

MAX_SPP = 1 << 31  # sample indices are uint32 in the kernels; "no spp limit" means this many
MIN_NOISE_SPP = 8  # below this the two-half estimate is too rough to halt on
CHECKPOINT_VERSION = 1
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709 / sRGB primaries

HALT_SPP = "spp"
HALT_TIME = "time"
HALT_NOISE = "noise"
HALT_INTERRUPTED = "interrupted"


# --------------------------------------------------------------------------- film state


@dataclass
class FilmState:
    """Everything needed to continue a render: both half-buffers (Kahan sums and their
    compensations), how many samples they hold and how they were drawn."""

    sums: np.ndarray  # (2, n_pixels, 4) float32: even / odd sample indices
    comps: np.ndarray  # (2, n_pixels, 4) float32: Kahan compensations (exact half = sum - comp)
    spp: int
    seed: int
    jitter: bool
    counters: np.ndarray = field(default_factory=lambda: np.zeros(4, np.int64))  # rays, nonfinite, overflow
    render_seconds: float = 0.0  # sampling time over every session of this render
    spp_total: int = 0  # the sampler's planned spp (stratified strata); 0: unknown, use the target
    arrays: dict[str, np.ndarray] = field(default_factory=dict)  # a method's state beyond the film (SPPM's)

    def halves(self) -> np.ndarray:
        """The exact per-half sums, (2, n_pixels, 3) float64."""
        return self.sums[..., :3].astype(np.float64) - self.comps[..., :3]

    def image(self, width: int, height: int) -> np.ndarray:
        """H x W x 3 float32 mean radiance (black if no samples yet)."""
        total = self.halves().sum(axis=0)
        return (total / max(self.spp, 1)).astype(np.float32).reshape(height, width, 3)

    def noise(self) -> float | None:
        return noise_estimate(self.sums, self.comps, self.spp)


def noise_estimate(sums: np.ndarray, comps: np.ndarray, spp: int) -> float | None:
    """Relative RMS standard error of the image from its two half-buffers (see the module
    docstring); None with fewer than two samples."""
    n_a, n_b = (spp + 1) // 2, spp // 2  # sample 0 goes to the even half
    if n_b < 1:
        return None
    halves = sums[..., :3].astype(np.float64) - comps[..., :3]
    # Weighted sums, not a matrix product: BLAS would wake OpenBLAS's threads, which then spin
    # for a while on the cores the next render's kernels run on.
    lum = halves[..., 0] * LUMINANCE[0] + halves[..., 1] * LUMINANCE[1] + halves[..., 2] * LUMINANCE[2]
    a, b = lum[0] / n_a, lum[1] / n_b
    var = (a - b) ** 2 * (n_a * n_b / spp**2)
    mean = (lum[0] + lum[1]).mean() / spp
    return float(math.sqrt(var.mean()) / (abs(mean) + 1e-12))


@dataclass
class Progress:
    """What the progress callback gets after each pass."""

    spp: int  # samples per pixel done (including those of a resumed checkpoint)
    target: int | None  # spp limit, None when only time or noise halts the render
    elapsed: float  # seconds of sampling so far (including earlier sessions of a resumed render)
    samples_per_second: float  # pixel samples per second in this session
    noise: float | None  # latest noise estimate, when the noise halt is on (else None)
    passes: int  # launches in this session
    pixels: int  # width * height
    time_limit: float | None = None
    noise_target: float | None = None

    @property
    def spp_per_second(self) -> float:
        return self.samples_per_second / self.pixels if self.pixels else 0.0


# --------------------------------------------------------------------------- durations


_DURATION = re.compile(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(ms|s|m|min|h)?\s*", re.IGNORECASE)
_UNIT_SECONDS = {None: 1.0, "ms": 1e-3, "s": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0}


def parse_duration(text: str) -> float:
    """Seconds in ``30``, ``30s``, ``2m``, ``1.5h`` or ``500ms``; ValueError otherwise."""
    m = _DURATION.fullmatch(text)
    if not m:
        raise ValueError(f"not a duration: {text!r} (use e.g. 30, 30s, 2m or 1.5h)")
    unit = m.group(2).lower() if m.group(2) else None
    seconds = float(m.group(1)) * _UNIT_SECONDS[unit]
    if not math.isfinite(seconds) or seconds <= 0:
        raise ValueError(f"duration must be positive, got {text!r}")
    if seconds > MAX_SECONDS:
        raise ValueError(f"duration must be at most {MAX_SECONDS / 86400:g} days, got {text!r}")
    return seconds


# --------------------------------------------------------------------------- hashes


def scene_hash(scene: Scene, method: str, max_depth: int, arrays: Any | None = None) -> str:
    """SHA-256 of what the kernels see of the scene: the flattened device arrays (geometry,
    materials, lights; not the BVH, whose layout does not change the image), the camera record
    (so also the resolution), world colours and the method settings. ``arrays`` is the
    scene's :class:`~clrender.device_scene.SceneArrays` when already flattened."""
    if arrays is None:
        arrays = flatten(scene)
    h = hashlib.sha256()

    def add(name: str, value: Any) -> None:
        h.update(name.encode() + b"\0")
        if value is None:
            h.update(b"None\0")
            return
        a = np.ascontiguousarray(value)
        h.update(f"{a.dtype.str}{a.shape}\0".encode())
        h.update(a.tobytes())

    for name in (
        "tri_pos",
        "tri_mat",
        "tri_nrm",
        "tri_tangent",
        "spheres",
        "sphere_mat",
        "planes",
        "plane_mat",
        "materials",
        "lights",
        "num_lights",
        "light_tris",
        "light_cdf",
        "tri_light",
        "sphere_light",
    ):
        add(name, getattr(arrays, name, None))
    add("camera", camera_record(scene.camera))
    s = scene.settings
    add("background", np.asarray(s.background, np.float64))
    add("ambient", np.asarray(s.ambient, np.float64))
    add("rr_depth", np.int64(s.rr_depth))
    add("hide_emitters", np.int64(s.hide_emitters))
    h.update(f"sampler={s.sampler}".encode())
    add("max_depth", np.int64(max_depth))
    h.update(f"method={method}".encode())
    return h.hexdigest()


def kernel_hash(renderer: Any) -> str:
    """SHA-256 of the renderer's kernel source and build options: a resumed render is
    bit-identical only with the same kernels."""
    source = assemble([renderer.entry])
    return hashlib.sha256((source + "\0" + " ".join(renderer.program.options)).encode()).hexdigest()


# --------------------------------------------------------------------------- checkpoints


def save_checkpoint(path: str | os.PathLike[str], state: FilmState, meta: dict[str, Any]) -> None:
    """Write ``state`` and ``meta`` (JSON-able) to ``path`` as .npz, atomically: a temporary
    file in the same folder, synced, then renamed over ``path``."""
    path = Path(path)
    info = {
        **meta,
        "version": CHECKPOINT_VERSION,
        "spp": int(state.spp),
        "seed": int(state.seed),
        "jitter": bool(state.jitter),
        "render_seconds": float(state.render_seconds),
        "spp_total": int(state.spp_total),
    }
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; a checkpoint is an ordinary file
        with os.fdopen(fd, "wb") as f:
            np.savez(
                f,
                sums=state.sums,
                comps=state.comps,
                counters=np.asarray(state.counters, np.int64),
                **{f"state_{name}": a for name, a in state.arrays.items()},
                meta=np.array(json.dumps(info, sort_keys=True)),
            )
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as err:
        if tmp is not None:
            with suppress(OSError):
                os.unlink(tmp)
        if isinstance(err, OSError):
            raise ClrenderError(f"{path}: cannot write checkpoint: {err.strerror or err}") from err
        raise


# What a checkpoint's metadata may hold: key -> (types, check, what the check says). The file
# may come from anywhere (a shared folder, a download): every value is checked like a scene's
# before any of it reaches the renderer or the kernel compiler (max_depth becomes a -D option).
def _int_in(lo: int, hi: int):
    return (int,), lambda v: not isinstance(v, bool) and lo <= v <= hi, f"an integer {lo}..{hi}"


def _positive_or_none(hi: float):
    return (
        (int, float, type(None)),
        lambda v: v is None or (not isinstance(v, bool) and 0 < v <= hi),
        f"a number in (0, {hi:g}] or null",
    )


_META_SCHEMA: dict[str, tuple[tuple[type, ...], Any, str]] = {
    "version": ((int,), lambda v: v == CHECKPOINT_VERSION, f"{CHECKPOINT_VERSION}"),
    "method": ((str,), lambda v: v in METHODS, f"one of {', '.join(METHODS)}"),
    "max_depth": _int_in(0, MAX_DEPTH_LIMIT),
    "width": _int_in(1, MAX_IMAGE_SIZE),
    "height": _int_in(1, MAX_IMAGE_SIZE),
    "seed": _int_in(0, MAX_SEED),
    "spp": _int_in(0, MAX_SPP_REQUEST),
    "spp_total": _int_in(0, MAX_SPP),
    "jitter": ((bool,), lambda v: True, "true or false"),
    "render_seconds": ((int, float), lambda v: not isinstance(v, bool) and 0 <= v <= 1e12, "seconds >= 0"),
    "target_spp": (
        (int, type(None)),
        lambda v: v is None or (not isinstance(v, bool) and 1 <= v <= MAX_SPP_REQUEST),
        f"an integer 1..{MAX_SPP_REQUEST} or null",
    ),
    "time_limit": _positive_or_none(MAX_SECONDS),
    "noise": _positive_or_none(math.inf),
    "scene_hash": ((str,), lambda v: len(v) <= 128, "a hash"),
    "kernel_hash": ((str,), lambda v: len(v) <= 128, "a hash"),
}
_MAX_META_BYTES = 1 << 16


def _checked_meta(name: str, meta: Any) -> dict[str, Any]:
    if not isinstance(meta, dict) or meta.get("format", "clrender checkpoint") != "clrender checkpoint":
        raise ClrenderError(f"{name}: not a clrender checkpoint (no clrender metadata)")
    if meta.get("version") != CHECKPOINT_VERSION:
        raise ClrenderError(f"{name}: checkpoint version {show(meta.get('version'))}, expected {CHECKPOINT_VERSION}")
    for key, (types, ok, what) in _META_SCHEMA.items():
        if key not in meta:
            raise ClrenderError(f"{name}: corrupt checkpoint: metadata has no {key!r}")
        value = meta[key]
        if not isinstance(value, types) or (isinstance(value, float) and not math.isfinite(value)) or not ok(value):
            raise ClrenderError(f"{name}: corrupt checkpoint: {key} must be {what}, got {show(value)}")
    return meta


def load_checkpoint(path: str | os.PathLike[str]) -> tuple[FilmState, dict[str, Any]]:
    """Read a checkpoint written by :func:`save_checkpoint`; one-line ClrenderError if the file
    is missing or is not one. Its metadata is validated, and the sizes of its arrays checked
    against it, before any array is inflated."""
    name = os.fspath(path)
    if not os.path.exists(name):
        raise ClrenderError(f"{name}: no checkpoint to resume (run without --resume to start one)")
    if not os.path.isfile(name):
        raise ClrenderError(f"{name}: not a checkpoint file (a folder, device or FIFO)")
    try:
        with np.load(name, allow_pickle=False) as z:
            sizes = {info.filename: info.file_size for info in z.zip.infolist()}
            if sizes.get("meta.npy", _MAX_META_BYTES + 1) > _MAX_META_BYTES:
                raise ClrenderError(f"{name}: not a clrender checkpoint (no metadata of a sane size)")
            meta = _checked_meta(name, json.loads(str(z["meta"][()])))
            n = meta["width"] * meta["height"]
            film_bytes = 2 * n * 4 * 4 + 256  # float32 (2, n, 4) and its .npy header
            for member, limit in (("sums.npy", film_bytes), ("comps.npy", film_bytes), ("counters.npy", 512)):
                if sizes.get(member, limit + 1) > limit:
                    raise ClrenderError(
                        f"{name}: corrupt checkpoint: {member[:-4]} does not fit a {meta['width']}x{meta['height']} film"
                    )
            for member, limit in sizes.items():
                if member.startswith("state_") and limit > 4 * film_bytes:
                    raise ClrenderError(
                        f"{name}: corrupt checkpoint: {member[:-4]} does not fit a {meta['width']}x{meta['height']} film"
                    )
            sums, comps, counters = z["sums"], z["comps"], z["counters"]
            arrays = {m[6:-4]: z[m[:-4]] for m in sizes if m.startswith("state_") and m.endswith(".npy")}
    except ClrenderError:
        raise
    except Exception as err:  # zipfile, KeyError, JSON and numpy errors alike
        reason = " ".join(f"{type(err).__name__}: {err}".split())[:120]
        raise ClrenderError(f"{name}: not a clrender checkpoint ({reason})") from None
    shape = (2, n, 4)
    if sums.shape != shape or comps.shape != shape or sums.dtype != np.float32 or comps.dtype != np.float32:
        raise ClrenderError(f"{name}: corrupt checkpoint: buffers {sums.shape} do not match {shape}")
    if counters.shape != (4,) or not np.issubdtype(counters.dtype, np.integer):
        raise ClrenderError(f"{name}: corrupt checkpoint: counters {counters.shape} are not 4 integers")
    if not (np.isfinite(sums).all() and np.isfinite(comps).all()):
        raise ClrenderError(f"{name}: corrupt checkpoint: the film holds NaN or Inf")
    state = FilmState(
        sums=sums,
        comps=comps,
        spp=meta["spp"],
        seed=meta["seed"],
        jitter=meta["jitter"],
        counters=np.asarray(counters, np.int64).copy(),
        render_seconds=float(meta["render_seconds"]),
        spp_total=meta["spp_total"],
        arrays=arrays,
    )
    return state, meta


def check_checkpoint(path: str | os.PathLike[str], meta: dict[str, Any], expected: dict[str, Any]) -> None:
    """One-line ClrenderError naming the first setting in which ``meta`` differs from
    ``expected`` (keys: width, height, method, max_depth, seed, scene_hash)."""
    name = os.fspath(path)
    if (meta.get("width"), meta.get("height")) != (expected["width"], expected["height"]):
        raise ClrenderError(
            f"{name}: checkpoint is {meta.get('width')}x{meta.get('height')}, "
            f"not {expected['width']}x{expected['height']}"
        )
    for key in ("method", "max_depth", "seed"):
        if meta.get(key) != expected[key]:
            raise ClrenderError(f"{name}: checkpoint was rendered with {key} {meta.get(key)}, not {expected[key]}")
    if meta.get("scene_hash") != expected["scene_hash"]:
        raise ClrenderError(f"{name}: the scene differs from the one the checkpoint was rendered from")


# --------------------------------------------------------------------------- signals


class InterruptFlag:
    """Set by the first SIGINT/SIGTERM while :func:`deferred_interrupts` is active; calling it
    says whether the render should stop."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def __call__(self) -> bool:
        return self.signum is not None

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum is not None else ""

    @property
    def exit_status(self) -> int:
        return 128 + (self.signum or 0)


@contextmanager
def deferred_interrupts(signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[InterruptFlag]:
    """While active, the first SIGINT/SIGTERM only sets the flag (the render finishes its pass
    and checkpoints); a second one raises KeyboardInterrupt at once. The previous handlers come
    back on exit. Outside the main thread no handler is installed."""
    flag = InterruptFlag()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum: int, frame: object) -> None:
        if flag.signum is not None:
            raise KeyboardInterrupt
        flag.signum = signum

    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield flag
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


# --------------------------------------------------------------------------- progress bar


class ProgressBar:
    """tqdm bar on stderr: spp done of the target, spp/s, ETA, samples/s and the noise
    estimate as a postfix. Used as the render's progress callback."""

    def __init__(self, target: int | None, initial: int = 0, *, time_limit: float | None = None) -> None:
        import sys

        from tqdm import tqdm

        self.time_limit = time_limit
        self.bar = tqdm(
            total=target,
            initial=initial,
            unit="spp",
            file=sys.stderr,
            dynamic_ncols=True,
            smoothing=0.3,
            leave=True,
        )
        self.done = initial

    def __call__(self, p: Progress) -> None:
        self.bar.update(p.spp - self.done)
        self.done = p.spp
        parts = [f"{p.samples_per_second / 1e6:.2f} Msamples/s"]
        if p.noise is not None:
            shown = f"noise {p.noise:.4g}"
            parts.append(shown + (f"/{p.noise_target:g}" if p.noise_target else ""))
            if p.noise_target and p.noise > p.noise_target and p.spp_per_second > 0:
                needed = p.spp * (p.noise / p.noise_target) ** 2  # error ~ 1/sqrt(spp)
                parts.append(f"ETA ~{(needed - p.spp) / p.spp_per_second:.0f}s")
        if p.time_limit is not None:
            parts.append(f"{max(0.0, p.time_limit - p.elapsed):.0f}s left")
        self.bar.set_postfix_str(", ".join(parts), refresh=False)

    def close(self) -> None:
        self.bar.close()


# --------------------------------------------------------------------------- command line


def _duration_arg(text: str) -> float:
    try:
        return parse_duration(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _noise_arg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number (relative error, e.g. 0.01), got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``clrender render`` flags for halting, progress and checkpoints."""
    parser.add_argument(
        "--time", type=_duration_arg, metavar="DURATION", help="stop after this much sampling: 30, 30s, 2m, 1.5h"
    )
    parser.add_argument(
        "--noise",
        type=_noise_arg,
        metavar="REL",
        help="stop when the relative noise estimate (RMS standard error / mean luminance) is at most REL",
    )
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: only when stderr is a terminal)",
    )
    parser.add_argument("--checkpoint", type=Path, metavar="FILE", help="save the film to FILE (.npz) as it renders")
    parser.add_argument(
        "--checkpoint-every",
        type=_duration_arg,
        default=10.0,
        metavar="DURATION",
        help="seconds between checkpoints (default 10)",
    )
    parser.add_argument("--resume", action="store_true", help="continue the render saved in --checkpoint FILE")


@dataclass
class Halts:
    spp: int | None
    time_limit: float | None
    noise: float | None

    def describe(self) -> str:
        parts = []
        if self.spp is not None:
            parts.append(f"{self.spp} spp")
        if self.time_limit is not None:
            parts.append(f"{self.time_limit:g} s")
        if self.noise is not None:
            parts.append(f"noise {self.noise:g}")
        return " or ".join(parts) or "the scene's spp"


def halts_from(args: argparse.Namespace, meta: dict[str, Any] | None) -> Halts:
    """The halt conditions on the command line; a resume without any reuses the checkpoint's."""
    if args.spp is None and args.time is None and args.noise is None and meta is not None:
        return Halts(meta.get("target_spp"), meta.get("time_limit"), meta.get("noise"))
    return Halts(args.spp, args.time, args.noise)


class CheckpointWriter:
    """The render's checkpoint callback: writes the film with what identifies the render."""

    def __init__(self, path: Path, renderer: Any, halts: Halts, scene_path: str = "") -> None:
        if not path.parent.is_dir():  # fail before the render, not at its first checkpoint
            raise ClrenderError(f"{path}: cannot write checkpoint: folder '{path.parent}' does not exist")
        self.path = path
        self.writes = 0
        self.meta: dict[str, Any] = {
            "format": "clrender checkpoint",
            "method": renderer.method_name,
            "max_depth": int(renderer.settings.max_depth),
            "width": int(renderer.width),
            "height": int(renderer.height),
            "scene_hash": scene_hash(
                renderer.scene, renderer.method_name, renderer.settings.max_depth, renderer.dscene.arrays
            ),
            "kernel_hash": kernel_hash(renderer),
            "target_spp": halts.spp,
            "time_limit": halts.time_limit,
            "noise": halts.noise,
            "scene": scene_path,
        }

    def expected(self, seed: int) -> dict[str, Any]:
        return {**self.meta, "seed": seed}

    def __call__(self, state: FilmState) -> None:
        save_checkpoint(self.path, state, self.meta)
        self.writes += 1
