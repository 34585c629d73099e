"""Rendering methods of the notes, one module each; ``get`` maps a name to its module."""

from __future__ import annotations

import importlib
from types import ModuleType

from ..errors import ClrenderError
from ..scene import METHODS


def get(name: str) -> ModuleType:
    if name not in METHODS:
        raise ClrenderError(f"unknown method {name!r}: choose one of {', '.join(METHODS)}")
    return importlib.import_module(f"{__name__}.{name.replace('-', '_')}")  # illumination-map
