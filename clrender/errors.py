"""Errors that reach the user as one clear line."""

from __future__ import annotations


def printable(text: str, keep_newlines: bool = False) -> str:
    """``text`` with every control or unprintable character written as its escape (``\\n``,
    ``\\x1b``): names taken from a scene file cannot move the cursor, recolour the terminal or
    forge further lines of output."""
    return "".join(c if c.isprintable() or (keep_newlines and c == "\n") else ascii(c)[1:-1] for c in text)


class ClrenderError(Exception):
    """Base class: the CLI prints ``str(err)`` on one line and exits with status 2."""

    def __init__(self, message: str = "") -> None:
        super().__init__(printable(str(message)))


class SceneError(ClrenderError):
    """A bad value in a scene: names the file, the field path and the value."""

    def __init__(self, source: str, field: str, message: str) -> None:
        self.source = source
        self.field = field
        self.message = message
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {message}")


class DeviceError(ClrenderError):
    """No usable OpenCL device, an unknown one was asked for, or a render does not fit it."""


class KernelBuildError(ClrenderError):
    """An OpenCL program failed to build; the message holds the mapped build log."""

    def __init__(self, message: str = "") -> None:
        Exception.__init__(self, printable(str(message), keep_newlines=True))
