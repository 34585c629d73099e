"""The example scenes shipped inside the package (the repository's scenes/ folder), so that
``clrender render --example cornell_whitted`` works from a wheel, without a clone."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

from .errors import ClrenderError


def _folder() -> Path:
    try:
        return Path(str(resources.files("clrender.scenes")))
    except ModuleNotFoundError:  # running from a source tree without installing
        return Path(__file__).resolve().parent.parent / "scenes"


def names() -> list[str]:
    """Every example's name: ``cornell``, ``hard/smallpt_walls``, ..."""
    root = _folder()
    return sorted(str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.toml"))


def path(name: str) -> Path:
    """The scene file of example ``name`` (with or without ``.toml``)."""
    stem = name[:-5] if name.endswith(".toml") else name
    if stem not in names():
        raise ClrenderError(f"--example: no example scene {name!r}; `clrender examples` lists them")
    return _folder() / f"{stem}.toml"


def describe(name: str) -> str:
    """The first comment line of the example's file, its one-line description."""
    for line in path(name).read_text(encoding="utf-8").splitlines():
        text = line.strip()
        if text.startswith("#"):
            return text.lstrip("#").strip()
        if text:
            break
    try:
        return str(tomllib.loads(path(name).read_text(encoding="utf-8")).get("render", {}).get("method", ""))
    except tomllib.TOMLDecodeError:
        return ""
