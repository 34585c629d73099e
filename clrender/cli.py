"""Command line: ``clrender render SCENE ...`` and ``clrender devices``."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import pyopencl as cl

from .device import get_device, list_devices
from .errors import ClrenderError
from .imageio import check_output_path, save
from .render import Renderer
from .scene import MAX_DEPTH_LIMIT, MAX_IMAGE_SIZE, METHODS, Scene, load


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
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


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="clrender", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("render", help="render a scene to an image")
    r.add_argument("scene", type=Path, help="scene file (.toml)")
    r.add_argument("-o", "--output", type=Path, default=Path("out.png"), help="out.png, out.jpg, out.exr or out.pfm")
    r.add_argument("--method", choices=METHODS, help="rendering method (default: the scene's)")
    r.add_argument("--width", type=_size)
    r.add_argument("--height", type=_size)
    r.add_argument("--spp", type=_positive, help="samples per pixel")
    r.add_argument("--max-depth", type=_depth, help="ray depth limit (secondary bounces)")
    r.add_argument("--seed", type=_seed)
    r.add_argument("--device", help="gpu, cpu, P:D or part of a device name (default: GPU if any)")
    r.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops")
    sub.add_parser("devices", help="list OpenCL devices")
    return p


def _resized(scene: Scene, width: int | None, height: int | None) -> Scene:
    cam = scene.camera
    if width is None and height is None:
        return scene
    if width is not None and height is None:  # keep the aspect ratio
        height = max(1, round(width * cam.height / cam.width))
    if height is not None and width is None:
        width = max(1, round(height * cam.width / cam.height))
    return dataclasses.replace(scene, camera=dataclasses.replace(cam, width=width, height=height))


def _render(args: argparse.Namespace) -> None:
    check_output_path(args.output, args.exposure)
    scene = _resized(load(args.scene), args.width, args.height)
    for warning in scene.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    device = get_device(args.device)
    print(f"device: {device.describe()}")
    renderer = Renderer(scene, args.method, max_depth=args.max_depth, device=device)
    image = renderer.render(args.spp, args.seed)
    st = renderer.stats
    save(image, args.output, exposure=args.exposure)
    print(
        f"method: {st.method}  size: {renderer.width}x{renderer.height}  spp: {st.spp}  "
        f"max_depth: {renderer.settings.max_depth}"
    )
    print(f"bvh build: {st.bvh_seconds:.3f} s  compile: {st.compile_seconds:.3f} s  render: {st.render_seconds:.3f} s")
    print(f"rays: {st.rays}  ({st.rays_per_second / 1e6:.2f} Mrays/s)")
    if st.nonfinite:
        print(f"warning: {st.nonfinite} non-finite sample(s) replaced by black", file=sys.stderr)
    if st.stack_overflows:
        print(
            f"warning: {st.stack_overflows} secondary ray(s) dropped: ray stack full",
            file=sys.stderr,
        )
    print(f"wrote {args.output}")


def _devices() -> None:
    for d in list_devices():
        print(f"{d.spec}  {d.kind:5s}  {d.name}  [{d.platform}]  {d.compute_units} CUs  {d.global_mem_mb} MiB")
    print(f"default: {get_device().describe()}")


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "render":
            _render(args)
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
