"""Files a scene names (meshes, textures, environment maps), treated as a scene downloaded from
the internet would deserve: resolved under the scene's folder, regular files only, size-checked
before they are read.

A scene may name files only inside its own folder (symlinks are followed and must land there
too) or inside a folder the user allowed (``clrender render --allow-path DIR``, or
``clrender.load(..., allow_paths=[DIR])``). Devices, FIFOs and sockets are refused before they
are opened: ``open()`` on a FIFO blocks forever, ``/dev/zero`` reads until memory runs out.
"""

from __future__ import annotations

import contextlib
import os
import stat
from collections.abc import Iterator, Sequence
from contextvars import ContextVar
from pathlib import Path

from .errors import ClrenderError, SceneError

# The folders the scene being loaded may read from, and the files it read; set by
# scene.load_dict for its duration.
_ROOTS: ContextVar[tuple[Path, ...] | None] = ContextVar("clrender_input_roots", default=None)
_READ: ContextVar[list[Path] | None] = ContextVar("clrender_inputs_read", default=None)

# The largest input file read at all (an OBJ of ~20M triangles); images are also limited by
# their decoded size (textures.MAX_TEXTURE_SIZE), checked from their headers.
MAX_INPUT_BYTES = 2 << 30


@contextlib.contextmanager
def input_roots(base_dir: str | Path, allow_paths: Sequence[str | Path] = ()) -> Iterator[list[Path]]:
    """Within the block, scene files may be read from ``base_dir`` and ``allow_paths``; yields
    the list of the files resolved, filled as they are."""
    roots = tuple(Path(os.path.realpath(p)) for p in (base_dir, *allow_paths))
    read: list[Path] = []
    tokens = _ROOTS.set(roots), _READ.set(read)
    try:
        yield read
    finally:
        _ROOTS.reset(tokens[0])
        _READ.reset(tokens[1])


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether two paths name one file (through symlinks and hard links)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def check_not_an_input(path: str | Path, what: str, inputs: Sequence[str | Path]) -> None:
    """Refuses to write ``what`` (an option name) onto a file the scene was read from."""
    for p in inputs:
        if same_file(path, p):
            raise ClrenderError(
                f"{what}: {os.fspath(path)!r} is one of the scene's own input files; choose another name"
            )


def _inside(path: Path, root: Path) -> bool:
    return path == root or root in path.parents


def resolve_input(source: str, where: str, name: str, base_dir: Path) -> Path:
    """The path of the file ``name`` (relative to ``base_dir``) that field ``where`` of scene
    ``source`` names, or a one-line SceneError if the scene may not read it: outside the
    allowed folders, not a regular file, or too large. A missing file or a folder is returned
    as it is, for the reader's own message."""
    if not name or "\x00" in name:
        raise SceneError(source, where, f"file name must be a non-empty path, got {name!r}")
    path = Path(name) if Path(name).is_absolute() else base_dir / name
    real = Path(os.path.realpath(path))
    roots = _ROOTS.get() or (Path(os.path.realpath(base_dir)),)
    if not any(_inside(real, root) for root in roots):
        raise SceneError(
            source,
            where,
            f"{name!r} lies outside the scene's folder; allow its folder with --allow-path "
            "(allow_paths= in Python) if you trust this scene",
        )
    try:
        st = os.stat(real)
    except OSError:
        return path  # missing or unreadable: the reader says which
    if stat.S_ISDIR(st.st_mode):
        return path
    if not stat.S_ISREG(st.st_mode):
        raise SceneError(source, where, f"{name!r} is not a regular file (a device, FIFO or socket)")
    read = _READ.get()
    if read is not None:
        read.append(real)
    if st.st_size > MAX_INPUT_BYTES:
        size = f"{st.st_size / 2**30:.1f} GiB"
        raise SceneError(source, where, f"{name!r} is {size}; input files may be at most {MAX_INPUT_BYTES >> 30} GiB")
    return path
