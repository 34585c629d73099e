"""Reading and writing images: 8-bit sRGB (PNG/JPEG) and linear float (OpenEXR, PFM).

Arrays are ``float32`` H×W×3 linear radiance with row 0 at the top of the image.
Every failure raises :class:`~clrender.errors.ClrenderError` with one line that
names the file and the problem.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import numpy.typing as npt

from clrender.errors import ClrenderError

__all__ = ["save", "load_image", "srgb_to_linear", "linear_to_srgb"]

PathLike = str | os.PathLike[str]

_LDR_EXTS = {".png", ".jpg", ".jpeg"}
# 2**100 already maps every radiance a float32 holds above 1e-30 to white.
MAX_EXPOSURE_STOPS = 100
_EXR_MAGIC = b"\x76\x2f\x31\x01"
# PFM header: "PF" or "Pf", width, height, scale, then exactly one whitespace byte.
_PFM_HEADER = re.compile(rb"\A(P[Ff])\s+(\d+)\s+(\d+)\s+(\S+)\s")


# --------------------------------------------------------------------------- sRGB


def _as_float(x: npt.ArrayLike) -> np.ndarray:
    """``x`` as a floating array (float inputs keep their precision, others go to float64)."""
    a = np.asarray(x)
    return a if np.issubdtype(a.dtype, np.floating) else a.astype(np.float64)


def srgb_to_linear(x: npt.ArrayLike) -> np.ndarray:
    """Decode sRGB-encoded values to linear (exact IEC 61966-2-1 piecewise curve)."""
    a = _as_float(x)
    dt = a.dtype.type
    power = ((np.maximum(a, dt(0.04045)) + dt(0.055)) / dt(1.055)) ** dt(2.4)
    return np.where(a <= dt(0.04045), a / dt(12.92), power).astype(a.dtype, copy=False)


def linear_to_srgb(x: npt.ArrayLike) -> np.ndarray:
    """Encode linear values with the sRGB transfer function (exact piecewise curve)."""
    a = _as_float(x)
    dt = a.dtype.type
    power = dt(1.055) * np.maximum(a, dt(0.0031308)) ** dt(1.0 / 2.4) - dt(0.055)
    return np.where(a <= dt(0.0031308), a * dt(12.92), power).astype(a.dtype, copy=False)


# 8-bit code -> linear, computed once in float64 for accuracy.
_SRGB8_TO_LINEAR = srgb_to_linear(np.arange(256, dtype=np.float64) / 255.0).astype(np.float32)


# --------------------------------------------------------------------------- save


def check_output_path(path: PathLike, exposure: float = 0.0) -> str:
    """Fail early (before a long render) on an output path ``save`` could not write; returns
    the lower-case extension."""
    name = os.fspath(path)
    p = Path(name)
    ext = p.suffix.lower()
    if ext not in _LDR_EXTS and ext not in (".exr", ".pfm"):
        shown = f"'{p.suffix}'" if p.suffix else "(none)"
        raise ClrenderError(f"{name}: unknown image format {shown} (use .png, .jpg, .exr or .pfm)")
    parent = p.parent
    if not parent.is_dir():
        what = "is not a folder" if parent.exists() else "does not exist"
        raise ClrenderError(f"{name}: cannot write: folder '{parent}' {what}")
    if ext in _LDR_EXTS and not abs(float(exposure)) <= MAX_EXPOSURE_STOPS:
        raise ClrenderError(f"{name}: exposure must be within ±{MAX_EXPOSURE_STOPS} stops, got {exposure}")
    return ext


def save(img: np.ndarray, path: PathLike, *, exposure: float = 0.0) -> None:
    """Write ``img`` (H×W×3 linear radiance; H×W grey and H×W×4 accepted) to ``path``.

    The extension picks the format: ``.png``/``.jpg`` get ``2**exposure`` scaling, a
    clamp to [0, 1] and the sRGB curve, rounded to 8 bits; ``.exr`` (float32, ZIP) and
    ``.pfm`` store the linear values unchanged (``exposure`` is not applied).
    """
    name = os.fspath(path)
    ext = check_output_path(path, exposure)
    rgb = _to_rgb(img, name)

    writer = {".exr": _write_exr, ".pfm": _write_pfm}.get(ext)
    with _atomic(name) as temp:
        if writer is None:
            _write_ldr(rgb, temp, float(exposure), jpeg=ext in (".jpg", ".jpeg"))
        else:
            writer(rgb, temp)


_UMASK = os.umask(0o022)
os.umask(_UMASK)


@contextlib.contextmanager
def _atomic(name: str) -> Iterator[str]:
    """A temporary name beside ``name`` (same folder, same extension) to write to; renamed
    onto ``name`` once complete and flushed to disk. A killed process, a full disk or two
    renders to one file leave either the old file or a whole new one, never a torn one."""
    folder, base = os.path.split(os.path.abspath(name))
    fd, temp = tempfile.mkstemp(prefix=f".{base}.", suffix=Path(base).suffix, dir=folder)
    os.close(fd)
    try:
        yield temp
        with open(temp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(temp, 0o666 & ~_UMASK)  # mkstemp makes it 0600; an image is as readable as any file
        os.replace(temp, name)
    except OSError as err:
        raise ClrenderError(f"{name}: cannot write image: {_reason(err)}") from err
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temp)


def save_layers(path: PathLike, layers: dict[str, np.ndarray]) -> None:
    """One multi-layer OpenEXR file: ``layers[""]`` is the image (R, G, B), every other entry a
    layer of its own, named ``<layer>.R/G/B`` (H x W x 3) or ``<layer>.Z`` (H x W), as
    compositors and Mitsuba's AOV integrator name them."""
    import OpenEXR

    name = os.fspath(path)
    if Path(name).suffix.lower() != ".exr":
        raise ClrenderError(f"{name}: layers need an OpenEXR file (.exr)")
    channels: dict[str, np.ndarray] = {}
    for layer, img in layers.items():
        a = np.ascontiguousarray(img, np.float32)
        if not np.isfinite(a).all():
            raise ClrenderError(f"{name}: layer {layer or 'RGB'!r} has non-finite values; not written")
        prefix = f"{layer}." if layer else ""
        if a.ndim == 2:
            channels[f"{prefix}Z"] = a
        else:
            for i, c in enumerate("RGB"):
                channels[f"{prefix}{c}"] = np.ascontiguousarray(a[:, :, i])
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with _atomic(name) as temp:
        try:
            with OpenEXR.File(header, channels) as f:
                f.write(temp)
        except Exception as err:  # the bindings raise bare RuntimeErrors
            raise ClrenderError(f"{name}: cannot write OpenEXR file: {_reason(err)}") from err


def _to_rgb(img: np.ndarray, name: str) -> np.ndarray:
    """Validate ``img`` and return it as a C-contiguous float32 H×W×3 array."""
    a = np.asarray(img)
    if not np.issubdtype(a.dtype, np.floating):
        raise ClrenderError(f"{name}: expected a floating-point image, got dtype {a.dtype}")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    elif a.ndim == 3 and a.shape[2] in (3, 4):
        a = a[:, :, :3]
    else:
        raise ClrenderError(f"{name}: expected an H×W, H×W×3 or H×W×4 image, got shape {tuple(a.shape)}")
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise ClrenderError(f"{name}: image is empty (shape {tuple(a.shape)})")
    a = np.ascontiguousarray(a, dtype=np.float32)
    bad = a.size - int(np.count_nonzero(np.isfinite(a)))
    if bad:
        values = "value" if bad == 1 else "values"
        raise ClrenderError(f"{name}: image has {bad} non-finite {values} (NaN or Inf); not written")
    return a


def _write_ldr(rgb: np.ndarray, name: str, exposure: float, jpeg: bool) -> None:
    """8-bit sRGB through Pillow (PNG, or JPEG at quality 95)."""
    from PIL import Image

    scaled = np.clip(rgb.astype(np.float64) * 2.0**exposure, 0.0, 1.0)
    codes = np.rint(linear_to_srgb(scaled) * 255.0).astype(np.uint8)
    options = {"quality": 95} if jpeg else {}
    try:
        Image.fromarray(codes, "RGB").save(name, **options)
    except (OSError, ValueError) as err:
        raise ClrenderError(f"{name}: cannot write image: {_reason(err)}") from err


def _write_exr(rgb: np.ndarray, name: str) -> None:
    """Linear float32 RGB, ZIP-compressed scanlines, through the OpenEXR bindings."""
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    try:
        with OpenEXR.File(header, {"RGB": rgb}) as f:
            f.write(name)
    except Exception as err:  # the bindings raise bare RuntimeErrors
        raise ClrenderError(f"{name}: cannot write OpenEXR file: {_reason(err)}") from err


def _write_pfm(rgb: np.ndarray, name: str) -> None:
    """Little-endian colour PFM, rows stored bottom-to-top as the format requires."""
    h, w, _ = rgb.shape
    data = np.ascontiguousarray(rgb[::-1], dtype="<f4").tobytes()
    try:
        with open(name, "wb") as f:
            f.write(f"PF\n{w} {h}\n-1.0\n".encode("ascii"))
            f.write(data)
    except OSError as err:
        raise ClrenderError(f"{name}: cannot write: {_reason(err)}") from err


# --------------------------------------------------------------------------- load


def _check_side(name: str, width: int, height: int, max_side: int | None) -> None:
    """Refuses an image larger than ``max_side`` on a side, from its header, before decoding
    (a 164 KB PNG can hold 13000 x 13000 texels: 2 GB decoded)."""
    if max_side is not None and max(width, height) > max_side:
        raise ClrenderError(f"{name}: image is {width}x{height}; at most {max_side} texels on a side")


def load_image(path: PathLike, *, srgb: bool | None = None, max_side: int | None = None) -> np.ndarray:
    """Read an image as float32 H×W×3 linear values (alpha dropped, grey broadcast).

    ``.exr`` and ``.pfm`` are read as stored; anything else goes through Pillow.
    ``srgb`` says whether stored values are sRGB-encoded and must be decoded: ``None``
    (default) decodes 8- and 16-bit integer images and leaves float data linear;
    ``True`` or ``False`` forces the choice for every format. ``max_side`` refuses, from the
    file's header, an image larger than that on a side.
    """
    name = os.fspath(path)
    p = Path(name)
    if not p.exists():
        raise ClrenderError(f"{name}: no such file")
    if p.is_dir():
        raise ClrenderError(f"{name}: is a folder, not an image file")
    try:
        with open(name, "rb") as f:
            head = f.read(4)
    except OSError as err:
        raise ClrenderError(f"{name}: cannot read: {_reason(err)}") from err

    ext = p.suffix.lower()
    if head == _EXR_MAGIC:
        rgb = _read_exr(name, max_side)
    elif head[:2] in (b"PF", b"Pf") and head[2:3].isspace():
        rgb = _read_pfm(name, max_side)
    elif ext == ".exr":
        raise ClrenderError(f"{name}: not an OpenEXR file (bad magic number)")
    elif ext == ".pfm":
        raise ClrenderError(f"{name}: not a PFM file (header must start with 'PF' or 'Pf')")
    else:
        return _read_pillow(name, srgb, max_side)

    return srgb_to_linear(rgb) if srgb else rgb


def _grey_to_rgb(a: np.ndarray) -> np.ndarray:
    """Broadcast an H×W array to a writable float32 H×W×3 array."""
    return np.repeat(np.asarray(a, dtype=np.float32)[:, :, None], 3, axis=2)


def _read_exr(name: str, max_side: int | None = None) -> np.ndarray:
    """R, G, B (or Y) channels of the first part, half or float, as float32."""
    import OpenEXR

    try:
        if max_side is not None:
            with OpenEXR.File(name, header_only=True) as f:
                (x0, y0), (x1, y1) = f.header()["dataWindow"]
            _check_side(name, int(x1) - int(x0) + 1, int(y1) - int(y0) + 1, max_side)
        with OpenEXR.File(name, separate_channels=True) as f:
            channels = {k: v.pixels for k, v in f.channels().items()}
    except ClrenderError:
        raise
    except Exception as err:  # the bindings raise bare RuntimeErrors
        raise ClrenderError(f"{name}: corrupt or unreadable OpenEXR file ({_reason(err)})") from err

    picked = _pick_exr_channels(channels)
    if picked is None:
        found = ", ".join(sorted(channels)) or "none"
        raise ClrenderError(f"{name}: OpenEXR file has no R, G, B or Y channels (found: {found})")
    planes = [np.asarray(channels[c]) for c in picked]
    shapes = {pl.shape for pl in planes}
    if len(shapes) != 1 or planes[0].ndim != 2:
        raise ClrenderError(
            f"{name}: OpenEXR channels {', '.join(picked)} have unsupported shapes "
            f"{sorted(shapes)} (subsampled channels are not supported)"
        )
    if len(planes) == 1:
        return _grey_to_rgb(planes[0])
    return np.stack([pl.astype(np.float32, copy=False) for pl in planes], axis=2)


def _pick_exr_channels(channels: dict[str, np.ndarray]) -> list[str] | None:
    """Channel names to use: R,G,B; else Y; else one layer's ``<layer>.R/G/B`` or Y."""
    if all(c in channels for c in "RGB"):
        return ["R", "G", "B"]
    if "Y" in channels:
        return ["Y"]
    layers = {k.rsplit(".", 1)[0] for k in channels if "." in k}
    rgb = [lay for lay in layers if all(f"{lay}.{c}" in channels for c in "RGB")]
    if len(rgb) == 1:
        return [f"{rgb[0]}.{c}" for c in "RGB"]
    grey = [lay for lay in layers if f"{lay}.Y" in channels]
    if not rgb and len(grey) == 1:
        return [f"{grey[0]}.Y"]
    return None


def _read_pfm(name: str, max_side: int | None = None) -> np.ndarray:
    """Portable Float Map: 'PF' colour or 'Pf' grey; the scale's sign gives the byte order."""
    try:
        with open(name, "rb") as f:
            m = _PFM_HEADER.match(f.read(256))
            if m is None:
                raise ClrenderError(f"{name}: corrupt PFM header (expected 'PF|Pf <w> <h> <scale>')")
            kind, w, h = m.group(1), int(m.group(2)), int(m.group(3))
            _check_side(name, w, h, max_side)
            f.seek(0)
            raw = f.read()
    except OSError as err:
        raise ClrenderError(f"{name}: cannot read: {_reason(err)}") from err
    try:
        scale = float(m.group(4))
    except ValueError:
        scale = float("nan")
    if not np.isfinite(scale) or scale == 0.0:
        raise ClrenderError(f"{name}: corrupt PFM header: bad scale {m.group(4).decode(errors='replace')!r}")
    if w == 0 or h == 0:
        raise ClrenderError(f"{name}: PFM image is empty ({w}×{h})")
    nch = 3 if kind == b"PF" else 1
    expected = w * h * nch * 4
    body = raw[m.end() :]
    if len(body) < expected:
        raise ClrenderError(
            f"{name}: truncated PFM: expected {expected} bytes of pixels for {w}×{h}, found {len(body)}"
        )
    dtype = "<f4" if scale < 0 else ">f4"
    a = np.frombuffer(body, dtype=dtype, count=w * h * nch).reshape(h, w, nch)
    a = a[::-1].astype(np.float32)  # bottom-to-top on disk; native-endian copy
    return a if nch == 3 else _grey_to_rgb(a[:, :, 0])


def _read_pillow(name: str, srgb: bool | None, max_side: int | None = None) -> np.ndarray:
    """Any format Pillow reads (first frame): 8/16-bit integer or 32-bit float data."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(name) as im:  # reads the header only: the size is known before decoding
            _check_side(name, *im.size, max_side)
            im.load()
            mode = im.mode
            if mode in ("I;16", "I;16L", "I;16B", "I;16N", "I"):
                a = np.asarray(im).astype(np.float32) / np.float32(65535.0)
                kind = "int16"
            elif mode == "F":
                a = np.asarray(im, dtype=np.float32)
                kind = "float"
            else:
                a = np.asarray(im.convert("RGB"))
                kind = "int8"
    except ClrenderError:
        raise
    except UnidentifiedImageError as err:
        raise ClrenderError(f"{name}: not an image file Pillow can read") from err
    except Exception as err:  # Pillow raises many types for bad or truncated files
        raise ClrenderError(f"{name}: corrupt or unreadable image ({_reason(err)})") from err

    decode = kind != "float" if srgb is None else srgb
    if kind == "int8":
        rgb = _SRGB8_TO_LINEAR[a] if decode else a.astype(np.float32) / np.float32(255.0)
        return np.ascontiguousarray(rgb, dtype=np.float32)
    if decode:
        a = srgb_to_linear(a)
    return _grey_to_rgb(a) if a.ndim == 2 else np.ascontiguousarray(a[:, :, :3], np.float32)


def _reason(err: BaseException) -> str:
    """The gist of an exception on one line, without a repeated file name."""
    if isinstance(err, OSError) and err.strerror:
        return err.strerror
    return " ".join(str(err).split()) or type(err).__name__
