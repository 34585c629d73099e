"""Builds OpenCL programs from ``kernels/*.cl``, specialised by ``-D`` defines and cached.

Each ``.cl`` file names the files it needs on lines ``// requires: a.cl b.cl``; the builder
concatenates them in dependency order (PoCL compiles in a temporary folder, so ``#include``
with relative paths is fragile) and marks each with ``#line`` so build logs name the file.
"""

from __future__ import annotations

import hashlib
import re
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from pathlib import Path

import pyopencl as cl

from .device import Device
from .errors import KernelBuildError

_REQUIRES = re.compile(r"^//\s*requires:(.*)$", re.MULTILINE)


def kernel_dir() -> Path:
    """Folder holding the ``.cl`` sources (inside the installed package)."""
    try:
        return Path(str(resources.files("clrender.kernels")))
    except ModuleNotFoundError:  # running from a source tree without installing
        return Path(__file__).resolve().parent.parent / "kernels"


@cache
def _read(name: str) -> str:
    path = kernel_dir() / name
    try:
        return path.read_text()
    except FileNotFoundError:
        raise KernelBuildError(f"{path}: kernel source not found") from None


def _dependencies(name: str) -> list[str]:
    return [dep for line in _REQUIRES.findall(_read(name)) for dep in line.split()]


def resolve_order(entries: list[str]) -> list[str]:
    """Entry files and everything they require, each once, dependencies first."""
    order: list[str] = []
    visiting: set[str] = set()

    def visit(name: str) -> None:
        if name in order:
            return
        if name in visiting:
            raise KernelBuildError(f"{name}: circular '// requires:' chain")
        visiting.add(name)
        for dep in _dependencies(name):
            visit(dep)
        visiting.discard(name)
        order.append(name)

    for entry in entries:
        visit(entry)
    return order


def assemble(entries: list[str], extra_source: str = "") -> str:
    """One translation unit: required files in order, then ``extra_source`` (tests use it)."""
    parts = [f'#line 1 "{name}"\n{_read(name)}' for name in resolve_order(entries)]
    if extra_source:
        parts.append(f'#line 1 "<extra>"\n{extra_source}')
    return "\n".join(parts)


def define_options(defines: dict[str, object]) -> list[str]:
    """``-D`` flags in a stable order, so equal scenes give equal cache keys."""
    options = []
    for key in sorted(defines):
        value = defines[key]
        if value is False or value is None:
            continue
        options.append(f"-D{key}" if value is True else f"-D{key}={value}")
    return options


@dataclass
class Program:
    """A built program whose kernel objects are created once and reused."""

    program: cl.Program
    build_seconds: float
    options: list[str]
    _kernels: dict[str, cl.Kernel] = field(default_factory=dict)

    def kernel(self, name: str) -> cl.Kernel:
        if name not in self._kernels:
            self._kernels[name] = cl.Kernel(self.program, name)
        return self._kernels[name]


def _map_log(log: str) -> str:
    """Keep the lines that point at a source location, so the message stays readable."""
    lines = [ln for ln in log.splitlines() if ln.strip()]
    errors = [ln for ln in lines if "error" in ln.lower()]
    return "\n".join(errors or lines[:20])


# Called with a one-line notice when a build has taken BUILD_NOTICE_SECONDS and goes on (the
# CLI prints it: a scene's first render can spend 7-22 s compiling on PoCL; cached after that).
BUILD_NOTICE: Callable[[str], None] | None = None
BUILD_NOTICE_SECONDS = 1.0


@contextmanager
def build_notice(what: str) -> Iterator[None]:
    """Within the block, BUILD_NOTICE gets ``what`` once if the block lasts over a second."""
    notify = BUILD_NOTICE
    timer = threading.Timer(BUILD_NOTICE_SECONDS, notify, (what,)) if notify else None
    if timer is not None:
        timer.daemon = True
        timer.start()
    try:
        yield
    finally:
        if timer is not None:
            timer.cancel()


def build(
    device: Device,
    entries: list[str],
    defines: dict[str, object] | None = None,
    extra_source: str = "",
) -> Program:
    """Compile (or fetch from the in-process cache) the program for these entries and defines."""
    source = assemble(entries, extra_source)
    defines = dict(defines or {})
    for key, value in device.defines.items():
        defines.setdefault(key, value)
    options = define_options(defines) + ["-cl-std=CL1.2"] + device.build_options
    key = hashlib.sha256((source + "\0" + " ".join(options)).encode()).hexdigest()
    cached = device.programs.get(key)
    if cached is not None:
        return cached
    start = time.perf_counter()
    try:
        with warnings.catch_warnings():
            # A successful build's log (PoCL's ABI notes on float16 arguments) is not the
            # user's concern; PYOPENCL_COMPILER_OUTPUT=1 still shows it.
            warnings.simplefilter("ignore", cl.CompilerWarning)
            with build_notice(
                f"compiling kernels ({', '.join(entries)}) for {device.info.name}: once per scene kind, cached after"
            ):
                program = cl.Program(device.context, source).build(options=options)
    except cl.RuntimeError as err:
        # pyopencl puts the device's build log into the message; #line markers name the files.
        raise KernelBuildError(f"OpenCL build failed for {', '.join(entries)}:\n{_map_log(str(err))}") from None
    built = Program(program, time.perf_counter() - start, options)
    device.programs[key] = built
    return built
