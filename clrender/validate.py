"""Reading scene dictionaries field by field, so every bad value names its file, path and value."""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from .errors import SceneError

_MISSING = object()


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class Fields:
    """A dict being read: each accessor consumes a key; ``done()`` rejects the ones left over."""

    def __init__(self, data: Any, source: str, path: str) -> None:
        if not isinstance(data, dict):
            raise SceneError(source, path or "<root>", f"must be a table, got {_show(data)}")
        self.data = data
        self.source = source
        self.path = path
        self.used: set[str] = set()

    def field(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, message: str) -> SceneError:
        return SceneError(self.source, self.field(key), message)

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        self.used.add(key)
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            raise SceneError(self.source, self.field(key), "is required")
        return default

    def sub(self, key: str, default: Any = _MISSING) -> Fields:
        return Fields(self.raw(key, default), self.source, self.field(key))

    def items(self, key: str, default: Any = _MISSING) -> list[Any]:
        value = self.raw(key, default)
        if not isinstance(value, list):
            raise self.error(key, f"must be a list, got {_show(value)}")
        return value

    def number(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
    ) -> float:
        value = self.raw(key, default)
        return check_number(value, self.source, self.field(key), lo=lo, hi=hi, lo_open=lo_open)

    def integer(
        self, key: str, default: Any = _MISSING, *, lo: int | None = None, hi: int | None = None
    ) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be an integer, got {_show(value)}")
        if lo is not None and value < lo:
            raise self.error(key, f"must be >= {lo}, got {value}")
        if hi is not None and value > hi:
            raise self.error(key, f"must be <= {hi}, got {value}")
        return value

    def boolean(self, key: str, default: Any = _MISSING) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"must be true or false, got {_show(value)}")
        return value

    def string(
        self, key: str, default: Any = _MISSING, *, choices: Sequence[str] | None = None
    ) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {_show(value)}")
        if choices is not None and value not in choices:
            raise self.error(
                key, f"must be one of {', '.join(choices)}, got {value!r}{_suggest(value, choices)}"
            )
        return value

    def vector(
        self, key: str, default: Any = _MISSING, *, size: int = 3, nonzero: bool = False
    ) -> np.ndarray:
        value = self.raw(key, default)
        return check_vector(value, self.source, self.field(key), size=size, nonzero=nonzero)

    def color(self, key: str, default: Any = 0.0, *, hi: float | None = None) -> np.ndarray:
        """An RGB triple or one number for grey; every channel >= 0 (and <= hi if given)."""
        value = self.raw(key, default)
        if isinstance(value, int | float) and not isinstance(value, bool):
            value = [value] * 3
        rgb = check_vector(value, self.source, self.field(key), size=3)
        if (rgb < 0).any():
            raise self.error(key, f"channels must be >= 0, got {_show(value)}")
        if hi is not None and (rgb > hi).any():
            raise self.error(key, f"channels must be <= {hi}, got {_show(value)}")
        return rgb

    def done(self) -> None:
        """Every key must have been read: unknown keys are typos until proven otherwise."""
        for key in self.data:
            if key not in self.used and not str(key).startswith("_"):
                raise self.error(key, f"unknown key{_suggest(key, sorted(self.used))}")


def _suggest(word: Any, choices: Iterable[str]) -> str:
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_number(
    value: Any,
    source: str,
    field: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SceneError(source, field, f"must be a number, got {_show(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise SceneError(source, field, f"must be finite, got {value}")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise SceneError(source, field, f"must be {'>' if lo_open else '>='} {lo:g}, got {value:g}")
    if hi is not None and value > hi:
        raise SceneError(source, field, f"must be <= {hi:g}, got {value:g}")
    return value


def check_vector(
    value: Any, source: str, field: str, *, size: int = 3, nonzero: bool = False
) -> np.ndarray:
    if not isinstance(value, list | tuple) or len(value) != size:
        raise SceneError(source, field, f"must be a list of {size} numbers, got {_show(value)}")
    out = np.array(
        [check_number(v, source, f"{field}[{i}]") for i, v in enumerate(value)], dtype=np.float64
    )
    if nonzero and not np.any(out):
        raise SceneError(source, field, f"must not be the zero vector, got {_show(value)}")
    return out


def suggest(word: Any, choices: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` when a close choice exists, else empty."""
    return _suggest(word, choices)
