"""clrender: ray casting, Whitted, distributed and path tracing, photon mapping, SPPM,
illumination maps and scanline rendering, every hot loop an OpenCL kernel.

commands:
  render SCENE     render a scene (TOML) to PNG, JPEG, EXR or PFM
  compare SCENE    render methods at increasing budgets and measure their error against time
  reference SCENE  render a converged reference image with its noise estimate
  devices          list the OpenCL devices and the one used by default
  examples         list the example scenes bundled with clrender (render --example NAME)

`clrender COMMAND --help` lists each command's options.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import pyopencl as cl

from . import aov, distributed, examples, methods, program, progressive
from .compare import add_subcommands
from .device import get_device, list_devices, why_default
from .errors import ClrenderError
from .imageio import check_output_path, save, save_layers
from .paths import check_not_an_input
from .render import LaneRenderer
from .scene import MAX_DEPTH_LIMIT, MAX_IMAGE_SIZE, METHODS, SAMPLERS, Scene, load
from .validate import MAX_SPP_REQUEST


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer 0..4096, got {text!r}") from None
    if not 0 <= value <= 4096:
        raise argparse.ArgumentTypeError(f"must be an integer 0..4096, got {text!r}")
    return value


def _spp(text: str) -> int:
    value = _positive(text)
    if value > MAX_SPP_REQUEST:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_SPP_REQUEST} (as in scene files), got {text!r}")
    return value


def _size(text: str) -> int:
    value = _positive(text)
    if value > MAX_IMAGE_SIZE:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_IMAGE_SIZE}, got {text!r}")
    return value


def _depth(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer 0..{MAX_DEPTH_LIMIT}, got {text!r}") from None
    if not 0 <= value <= MAX_DEPTH_LIMIT:
        raise argparse.ArgumentTypeError(f"must be an integer 0..{MAX_DEPTH_LIMIT}, got {text!r}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer 0..2^32-1, got {text!r}") from None
    if not 0 <= value < 1 << 32:
        raise argparse.ArgumentTypeError(f"must be an integer 0..2^32-1, got {text!r}")
    return value


MAX_DEPTH_HELP = (
    "ray depth limit: for raycast, whitted, distributed, scanline, hybrid the secondary bounces "
    "(0: primary rays only); for path the path segments including the camera ray, as Mitsuba counts "
    "(1: emitters seen directly, 2: direct light); for photon, sppm, illumination-map the segments of "
    "camera paths and the surface interactions of photon paths"
)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="clrender", description=__doc__.replace("`", ""), formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("render", help="render a scene to an image")
    r.add_argument("scene", type=Path, nargs="?", help="scene file (.toml, or Mitsuba 3 .xml)")
    r.add_argument(
        "-D",
        dest="defines",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="Mitsuba XML scenes: set the $NAME parameter, as Mitsuba's -D does",
    )
    r.add_argument("--example", metavar="NAME", help="render a bundled example scene instead (see `clrender examples`)")
    r.add_argument("-o", "--output", type=Path, default=Path("out.png"), help="out.png, out.jpg, out.exr or out.pfm")
    r.add_argument("--method", choices=METHODS, help="rendering method (default: the scene's)")
    r.add_argument("--width", type=_size)
    r.add_argument("--height", type=_size)
    r.add_argument("--spp", type=_spp, help="samples per pixel")
    r.add_argument("--max-depth", type=_depth, help=MAX_DEPTH_HELP)
    r.add_argument("--seed", type=_seed)
    r.add_argument("--sampler", choices=SAMPLERS, help="pixel/lens/time samples (default: the scene's)")
    r.add_argument("--final-gather", type=_count, metavar="N", help="photon: final-gather rays per camera sample")
    r.add_argument("--device", help="gpu, cpu, P:D or part of a device name (default: GPU if any)")
    r.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops")
    r.add_argument("--affine", action="store_true", help="scanline, hybrid: no perspective-correct interpolation")
    r.add_argument(
        "--lanes",
        type=int,
        choices=(1, 8, 16),
        help="path, whitted, distributed, sppm: pixels per work-item (default 1 on GPUs, else the CPU's width)",
    )
    r.add_argument(
        "--allow-path",
        action="append",
        default=[],
        type=Path,
        metavar="DIR",
        help="let the scene read files under DIR too (by default only under the scene's own folder)",
    )
    progressive.add_arguments(r)  # --time --noise --progress --checkpoint --checkpoint-every --resume
    r.add_argument(
        "--aov",
        metavar="LIST",
        help="also write albedo,normal,depth,variance (raycast, whitted, distributed, path): layers of an "
        ".exr output, else OUT.<aov>.exr files",
    )
    r.add_argument("--denoise", action="store_true", help="denoise with Intel Open Image Denoise (the denoise extra)")
    cluster = r.add_mutually_exclusive_group()
    cluster.add_argument("--workers", type=_positive, metavar="N", help="render on a local Dask cluster of N processes")
    cluster.add_argument("--cluster", metavar="ADDRESS", help="render on a Dask scheduler: tcp://host:8786")
    quiet = r.add_mutually_exclusive_group()
    quiet.add_argument("-q", "--quiet", action="store_true", help="print nothing but warnings and errors")
    quiet.add_argument("--json", action="store_true", help="print the summary as one JSON object (for scripts)")
    sub.add_parser("devices", help="list OpenCL devices")
    sub.add_parser("examples", help="list the bundled example scenes (clrender render --example NAME)")
    add_subcommands(sub, positive=_positive, size=_size, depth=_depth, seed=_seed)
    return p


def _resized(scene: Scene, width: int | None, height: int | None) -> Scene:
    cam = scene.camera
    if width is None and height is None:
        return scene
    if width is not None and height is None:  # keep the aspect ratio
        height = max(1, round(width * cam.height / cam.width))
    if height is not None and width is None:
        width = max(1, round(height * cam.width / cam.height))
    return dataclasses.replace(scene, camera=cam.resized(width, height))


def _render(args: argparse.Namespace) -> int:
    if (args.scene is None) == (args.example is None):
        raise ClrenderError("render: give a scene file or --example NAME (one of them)")
    if args.example is not None:
        args.scene = examples.path(args.example)
    check_output_path(args.output, args.exposure)
    aovs = aov.parse_aovs(args.aov) if args.aov is not None else []
    if args.resume and args.checkpoint is None:
        raise ClrenderError("--resume needs --checkpoint FILE")
    resumed = meta = None
    if args.resume:
        resumed, meta = progressive.load_checkpoint(args.checkpoint)
    width, height = args.width, args.height
    if meta is not None and width is None and height is None:  # settings not given: the checkpoint's
        width, height = meta["width"], meta["height"]
    defines = {}
    for item in args.defines:
        name, eq, value = item.partition("=")
        if not eq or not name.isidentifier():
            raise ClrenderError(f"-D: expected NAME=VALUE, got {item!r}")
        defines[name] = value
    scene = _resized(load(args.scene, allow_paths=args.allow_path, defines=defines or None), width, height)
    check_not_an_input(args.output, "-o", scene.inputs)
    if args.checkpoint is not None:
        check_not_an_input(args.checkpoint, "--checkpoint", [*scene.inputs, args.output])
    if args.sampler is not None:
        scene = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, sampler=args.sampler))
    if args.final_gather is not None:
        scene = dataclasses.replace(scene, settings=dataclasses.replace(scene.settings, final_gather=args.final_gather))
    for warning in scene.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    say = (lambda *_: None) if args.quiet or args.json else print
    if not args.quiet:
        program.BUILD_NOTICE = lambda text: print(text, file=sys.stderr, flush=True)
    if args.workers or args.cluster:
        return _render_on_cluster(args, scene, say)
    device = get_device(args.device)
    say(f"device: {device.describe()}")
    method, max_depth, seed = args.method, args.max_depth, args.seed
    if meta is not None:
        method = method or meta["method"]
        max_depth = meta["max_depth"] if max_depth is None else max_depth
        seed = meta["seed"] if seed is None else seed
    method_class = methods.get(method or scene.settings.method)
    extra: dict[str, object] = {"affine": True} if args.affine else {}
    if extra and (method or scene.settings.method) not in ("scanline", "hybrid"):
        raise ClrenderError("--affine applies to the scanline and hybrid methods only")
    if args.lanes is not None:
        if not issubclass(method_class, LaneRenderer):
            on_lanes = ", ".join(m for m in METHODS if issubclass(methods.get(m), LaneRenderer))
            raise ClrenderError(f"--lanes applies to the {on_lanes} methods only")
        extra["lanes"] = args.lanes
    halts = progressive.halts_from(args, meta)
    if halts.noise is not None:  # refused before anything compiles
        method_class.require("noise")
    if args.checkpoint is not None:
        method_class.require("checkpoint")
    renderer = methods.make_renderer(scene, method, max_depth=max_depth, device=device, **extra)
    seed = renderer.settings.seed if seed is None else seed
    if (aovs or args.denoise) and renderer.method_name not in aov.AOV_METHODS:
        flag = "--aov" if aovs else "--denoise"
        raise ClrenderError(f"{flag}: applies to the {', '.join(aov.AOV_METHODS)} methods, not {renderer.method_name}")
    if args.denoise:
        aov.check_denoiser()
    writer = None
    if args.checkpoint is not None:
        writer = progressive.CheckpointWriter(args.checkpoint, renderer, halts, str(args.scene))
    if meta is not None and resumed is not None and writer is not None:
        progressive.check_checkpoint(args.checkpoint, meta, writer.expected(seed))
        if meta.get("kernel_hash") != writer.meta["kernel_hash"]:
            print(
                "warning: the kernels changed since the checkpoint: the image may differ in the last bits",
                file=sys.stderr,
            )
        say(f"resumed: {resumed.spp} spp from {args.checkpoint}")
        if halts.spp is not None and resumed.spp > halts.spp:
            print(
                f"warning: the checkpoint already holds {resumed.spp} spp, more than --spp {halts.spp}", file=sys.stderr
            )
    show = args.progress if args.progress is not None else sys.stderr.isatty()
    target = (
        halts.spp if halts.spp is not None else (None if halts.time_limit or halts.noise else renderer.settings.spp)
    )
    bar = progressive.ProgressBar(target, resumed.spp if resumed else 0, time_limit=halts.time_limit) if show else None
    interrupts = progressive.deferred_interrupts() if writer is not None else contextlib.nullcontext(None)
    try:
        with interrupts as flag:
            image = renderer.render_progressive(
                halts.spp,
                seed,
                time_limit=halts.time_limit,
                noise=halts.noise,
                callback=bar,
                resume=resumed,
                checkpoint=writer,
                checkpoint_every=args.checkpoint_every,
                stop=flag,
            )
    finally:
        if bar is not None:
            bar.close()
    st = renderer.stats
    if st.halt == progressive.HALT_INTERRUPTED and flag is not None:
        print(
            f"interrupted by {flag.name} at {st.spp} spp: checkpoint written to {args.checkpoint}; "
            "continue with --resume",
            file=sys.stderr,
        )
        return flag.exit_status
    layers = aov.render_aovs(renderer, sorted({*aovs, *(["albedo", "normal"] if args.denoise else [])}), seed, st.spp)
    if args.denoise:
        image = aov.denoise(image, layers["albedo"], layers["normal"])
    layers = {k: v for k, v in layers.items() if k in aovs}
    if layers and args.output.suffix.lower() == ".exr":
        save_layers(args.output, {"": image, **layers})
    else:
        save(image, args.output, exposure=args.exposure)
        for name, layer in layers.items():
            path = args.output.with_name(f"{args.output.stem}.{name}.exr")
            check_not_an_input(path, "--aov", scene.inputs)
            save_layers(path, {"": layer} if layer.ndim == 3 else {"depth": layer})
            say(f"wrote {path}")
    samples = (st.spp - st.resumed_spp) * renderer.width * renderer.height
    samples_per_second = samples / st.render_seconds if st.render_seconds > 0 else 0.0
    say(
        f"method: {st.method}{f' ({st.kernel})' if st.kernel else ''}  size: {renderer.width}x{renderer.height}  spp: {st.spp}  "
        f"max_depth: {renderer.settings.max_depth}"
    )
    say(f"bvh build: {st.bvh_seconds:.3f} s  compile: {st.compile_seconds:.3f} s  render: {st.render_seconds:.3f} s")
    say(
        f"samples: {samples}  ({samples_per_second / 1e6:.3f} Msamples/s)  "
        f"rays: {st.rays}  ({st.rays_per_second / 1e6:.2f} Mrays/s)"
    )
    if renderer.summary():
        say(renderer.summary())
    if halts.time_limit is not None or halts.noise is not None:
        noise = "n/a" if st.noise is None else f"{st.noise:.4g}"
        say(f"halted: {st.halt}  ({halts.describe()})  noise: {noise}  passes: {st.passes}")
    if writer is not None:
        say(f"checkpoint: {args.checkpoint}")
    if args.json:
        summary = {
            "output": str(args.output),
            "device": device.describe(),
            "method": st.method,
            "kernel": st.kernel,
            "width": renderer.width,
            "height": renderer.height,
            "spp": st.spp,
            "resumed_spp": st.resumed_spp,
            "max_depth": renderer.settings.max_depth,
            "seed": seed,
            "bvh_seconds": st.bvh_seconds,
            "compile_seconds": st.compile_seconds,
            "render_seconds": st.render_seconds,
            "samples_per_second": samples_per_second,
            "rays": st.rays,
            "rays_per_second": st.rays_per_second,
            "halt": st.halt,
            "noise": st.noise,
            "passes": st.passes,
            "nonfinite_samples": st.nonfinite,
            "checkpoint": str(args.checkpoint) if writer is not None else None,
        }
        print(json.dumps(summary))
    if st.nonfinite:
        print(f"warning: {st.nonfinite} non-finite sample(s) replaced by black", file=sys.stderr)
    if st.stack_overflows:
        print(
            f"warning: {st.stack_overflows} secondary ray(s) dropped: ray stack full",
            file=sys.stderr,
        )
    if st.medium_overflows:
        print(
            f"warning: {st.medium_overflows} ray(s) entered more than 4 nested media: deeper ones use the 4th's index",
            file=sys.stderr,
        )
    say(f"wrote {args.output}")
    return 0


def _render_on_cluster(args: argparse.Namespace, scene: Scene, say) -> int:
    """``clrender render --workers N`` / ``--cluster ADDRESS``: sample ranges on Dask workers."""
    flag = "--workers" if args.workers else "--cluster"
    for name, given in (("--resume", args.resume), ("--time", args.time), ("--noise", args.noise)):
        if given:
            raise ClrenderError(f"{name}: not with {flag} (a cluster renders a fixed number of samples: use --spp)")
    if args.aov or args.denoise:
        raise ClrenderError(f"--aov/--denoise: not with {flag} yet")
    method = args.method or scene.settings.method
    methods.get(method).require("range")
    spp = args.spp or scene.settings.spp
    seed = scene.settings.seed if args.seed is None else args.seed
    max_depth = args.max_depth
    with distributed.open_client(args.workers, args.cluster) as client:
        say(f"cluster: {distributed.describe(client)}")
        show = args.progress if args.progress is not None else sys.stderr.isatty()
        bar = progressive.ProgressBar(spp) if show else None
        report = None
        if bar is not None:
            report = lambda done, total: bar.bar.update(done - bar.bar.n)  # noqa: E731
        start = time.perf_counter()
        try:
            image, state = distributed.render(
                scene, client, method, spp, seed, max_depth=max_depth, device=args.device, progress=report
            )
        finally:
            if bar is not None:
                bar.close()
        seconds = time.perf_counter() - start
    if args.checkpoint is not None:  # the merged film, resumable on one machine
        renderer = methods.make_renderer(scene, method, max_depth=max_depth, device=args.device)
        writer = progressive.CheckpointWriter(
            args.checkpoint, renderer, progressive.Halts(spp, None, None), str(args.scene)
        )
        state.render_seconds = seconds
        writer(state)
    save(image, args.output, exposure=args.exposure)
    samples = spp * scene.camera.width * scene.camera.height
    noise = distributed.noise(state)
    say(f"method: {method}  size: {scene.camera.width}x{scene.camera.height}  spp: {spp}  (on the cluster)")
    say(
        f"render: {seconds:.3f} s (scene upload, kernel builds and sampling)  samples: {samples}  ({samples / seconds / 1e6:.3f} Msamples/s)"
    )
    say(f"rays: {int(state.counters[0])}  noise: {'n/a' if noise is None else f'{noise:.4g}'}")
    if args.json:
        print(
            json.dumps(
                {
                    "output": str(args.output),
                    "method": method,
                    "spp": spp,
                    "render_seconds": seconds,
                    "samples_per_second": samples / seconds,
                    "rays": int(state.counters[0]),
                    "noise": noise,
                    "workers": args.workers,
                    "cluster": args.cluster,
                }
            )
        )
    say(f"wrote {args.output}")
    return 0


def _devices() -> None:
    for d in list_devices():
        note = "  (simulator/untrusted: only when named)" if d.simulated else ""
        print(
            f"{d.spec}  {d.kind:5s}  {d.name}  [{d.platform}]  {d.compute_units} CUs  "
            f"{d.global_mem_mb} MiB, {d.max_alloc_mb} MiB per buffer{note}"
        )
    chosen = get_device()
    named = next((f"{v}={os.environ[v]}" for v in ("CLRENDER_DEVICE", "PYOPENCL_CTX") if os.environ.get(v)), None)
    reason = f"named by {named}" if named else why_default(chosen.info)
    print(f"default: {chosen.describe()}: {reason}")


class _SurvivingStdout:
    """stdout that outlives its reader (``clrender render ... | head -1``): once the pipe is
    closed further summary lines go nowhere, while the render goes on and its image is saved."""

    def __init__(self, stream) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._discard()
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._discard()

    def _discard(self) -> None:
        # Point the descriptor at /dev/null so the interpreter's own flush at exit stays quiet.
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), self._stream.fileno())

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


def main(argv: list[str] | None = None) -> int:
    stdout = sys.stdout
    if stdout is not None and not isinstance(stdout, _SurvivingStdout):
        sys.stdout = _SurvivingStdout(stdout)
    try:
        return _main(argv)
    finally:
        sys.stdout = stdout


def _main(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "render":
            return _render(args)
        elif hasattr(args, "run"):  # subcommands that bring their own handler (compare, reference)
            args.run(args)
        elif args.command == "examples":
            for name in examples.names():
                print(f"{name:22s} {examples.describe(name)}")
        else:
            _devices()
    except ClrenderError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except cl.Error as err:
        print(f"error: OpenCL: {str(err).splitlines()[0]}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
