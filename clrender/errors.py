"""Errors that reach the user as one clear line."""

from __future__ import annotations


class ClrenderError(Exception):
    """Base class: the CLI prints ``str(err)`` on one line and exits with status 2."""


class SceneError(ClrenderError):
    """A bad value in a scene: names the file, the field path and the value."""

    def __init__(self, source: str, field: str, message: str) -> None:
        self.source = source
        self.field = field
        self.message = message
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {message}")


class DeviceError(ClrenderError):
    """No usable OpenCL device, or an unknown one was asked for."""


class KernelBuildError(ClrenderError):
    """An OpenCL program failed to build; the message holds the mapped build log."""
