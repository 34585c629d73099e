"""Reading scene dictionaries field by field, so every bad value names its file, path and value."""

from __future__ import annotations

import difflib
import json
import math
import numbers
import re
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from .errors import ClrenderError, SceneError

_MISSING = object()

# The device computes in float32 (max ~3.4e38): a coordinate beyond this could overflow a
# squared distance, so every scene number is bounded by it before anything is uploaded.
MAX_MAGNITUDE = 1e18

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def key_text(key: Any) -> str:
    """A table key as it appears in a field path: quoted (TOML style) unless it is a bare key."""
    key = str(key)
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key)


class Fields:
    """A dict being read: each accessor consumes a key; ``done()`` rejects the ones left over."""

    def __init__(self, data: Any, source: str, path: str) -> None:
        if not isinstance(data, dict):
            raise SceneError(source, path or "<root>", f"must be a table, got {_show(data)}")
        self.data = data
        self.source = source
        self.path = path
        self.used: set[str] = set()
        self.known: set[str] = set()  # keys asked about with has(): candidates for did-you-mean

    def field(self, key: str) -> str:
        key = key_text(key)
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, message: str) -> SceneError:
        return SceneError(self.source, self.field(key), message)

    def has(self, key: str) -> bool:
        self.known.add(key)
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

    def integer(self, key: str, default: Any = _MISSING, *, lo: int | None = None, hi: int | None = None) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be an integer, got {_show(value)}")
        if lo is not None and value < lo:
            raise self.error(key, f"must be >= {lo}, got {_show(value)}")
        if hi is not None and value > hi:
            raise self.error(key, f"must be <= {hi}, got {_show(value)}")
        return value

    def boolean(self, key: str, default: Any = _MISSING) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"must be true or false, got {_show(value)}")
        return value

    def string(self, key: str, default: Any = _MISSING, *, choices: Sequence[str] | None = None) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {_show(value)}")
        if choices is not None and value not in choices:
            raise self.error(key, f"must be one of {', '.join(choices)}, got {value!r}{_suggest(value, choices)}")
        return value

    def vector(self, key: str, default: Any = _MISSING, *, size: int = 3, nonzero: bool = False) -> np.ndarray:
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

    def done(self, allowed: Iterable[str] = ()) -> None:
        """Every key must have been read: unknown keys are typos until proven otherwise.

        ``allowed`` names keys that may still be read later (only the others are reported).
        """
        allowed = set(allowed)
        for key in self.data:
            if key not in self.used and key not in allowed and not str(key).startswith("_"):
                candidates = sorted(self.used | self.known | allowed)
                raise self.error(key, f"unknown key{_suggest(key, candidates)}")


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
    try:
        value = float(value)
    except OverflowError:  # an integer beyond float64
        raise SceneError(source, field, f"{magnitude_message()}, got {_show(value)}") from None
    if not math.isfinite(value):
        raise SceneError(source, field, f"must be finite, got {value}")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise SceneError(source, field, f"must be {'>' if lo_open else '>='} {lo:g}, got {value:g}")
    if hi is not None and value > hi:
        raise SceneError(source, field, f"must be <= {hi:g}, got {value:g}")
    if abs(value) > MAX_MAGNITUDE:
        raise SceneError(source, field, f"{magnitude_message()}, got {value:g}")
    return value


def magnitude_message() -> str:
    return f"must be within +-{MAX_MAGNITUDE:g} (the device computes in float32)"


def check_vector(value: Any, source: str, field: str, *, size: int = 3, nonzero: bool = False) -> np.ndarray:
    if not isinstance(value, list | tuple) or len(value) != size:
        raise SceneError(source, field, f"must be a list of {size} numbers, got {_show(value)}")
    out = np.array([check_number(v, source, f"{field}[{i}]") for i, v in enumerate(value)], dtype=np.float64)
    if nonzero and not np.any(out):
        raise SceneError(source, field, f"must not be the zero vector, got {_show(value)}")
    return out


def show(value: Any) -> str:
    """``repr(value)``, shortened to fit in a one-line message."""
    return _show(value)


def suggest(word: Any, choices: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` when a close choice exists, else empty."""
    return _suggest(word, choices)


# --------------------------------------------------------------------------- render requests
# The limits a scene file puts on its [render] table, enforced the same way on the command line
# and in the Python API (Renderer, clrender.render, every method's renderer).

MAX_SPP_REQUEST = 1 << 24
MAX_DEPTH_LIMIT = 64
MAX_SEED = (1 << 32) - 1
MAX_SECONDS = 30 * 24 * 3600.0  # a month of sampling


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def check_request(
    *,
    spp: Any = None,
    seed: Any = None,
    max_depth: Any = None,
    time_limit: Any = None,
    noise: Any = None,
) -> None:
    """One-line ClrenderError for the first argument of a render call outside its range
    (None means "not given" for each)."""
    if spp is not None and not (_is_int(spp) and 1 <= spp <= MAX_SPP_REQUEST):
        raise ClrenderError(f"spp: must be an integer 1..{MAX_SPP_REQUEST}, got {_show(spp)}")
    if seed is not None and not (_is_int(seed) and 0 <= seed <= MAX_SEED):
        raise ClrenderError(f"seed: must be an integer 0..2^32-1, got {_show(seed)}")
    if max_depth is not None and not (_is_int(max_depth) and 0 <= max_depth <= MAX_DEPTH_LIMIT):
        raise ClrenderError(f"max_depth: must be an integer 0..{MAX_DEPTH_LIMIT}, got {_show(max_depth)}")
    if time_limit is not None and not (
        isinstance(time_limit, numbers.Real) and not isinstance(time_limit, bool) and 0 < time_limit <= MAX_SECONDS
    ):
        raise ClrenderError(f"time_limit: must be seconds in (0, {MAX_SECONDS:g}], got {_show(time_limit)}")
    if noise is not None and not (
        isinstance(noise, numbers.Real) and not isinstance(noise, bool) and 0 < noise < math.inf
    ):
        raise ClrenderError(f"noise: must be a positive relative error (e.g. 0.01), got {_show(noise)}")
