"""Tests for clrender.imageio: formats, round trips, sRGB curve and error lines."""

from __future__ import annotations

import numpy as np
import OpenEXR
import pytest
from PIL import Image

from clrender.errors import ClrenderError
from clrender.imageio import linear_to_srgb, load_image, save, srgb_to_linear


def _hdr_image(h: int = 7, w: int = 5, seed: int = 0) -> np.ndarray:
    """A non-square float32 image with HDR, tiny, zero and negative values."""
    rng = np.random.default_rng(seed)
    img = rng.uniform(0.0, 4.0, size=(h, w, 3)).astype(np.float32)
    img[0, 0] = [0.0, 1e-30, 65504.0 * 3]  # zero, denormal-ish, beyond half range
    img[1, 1] = [-0.5, 1.0 / 3.0, np.pi]
    return img


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float32).view(np.uint32)


# --------------------------------------------------------------------------- sRGB


def test_srgb_known_values() -> None:
    assert linear_to_srgb(0.0) == 0.0
    assert srgb_to_linear(0.0) == 0.0
    assert linear_to_srgb(1.0) == pytest.approx(1.0, abs=1e-12)
    assert srgb_to_linear(1.0) == pytest.approx(1.0, abs=1e-12)
    # The breakpoints: linear 0.0031308 <-> encoded 0.04045 (12.92 slope below).
    assert linear_to_srgb(0.0031308) == pytest.approx(0.0031308 * 12.92, abs=1e-12)
    assert linear_to_srgb(0.0031308) == pytest.approx(0.04045, abs=1e-6)
    assert srgb_to_linear(0.04045) == pytest.approx(0.04045 / 12.92, abs=1e-12)
    assert srgb_to_linear(0.04045) == pytest.approx(0.0031308, abs=1e-6)
    # Mid-range values of the exact curve (not gamma 2.2, which gives 0.2176 here).
    assert srgb_to_linear(0.5) == pytest.approx(0.214041140, abs=1e-8)
    assert linear_to_srgb(0.18) == pytest.approx(0.461356129, abs=1e-8)


def test_srgb_curve_is_continuous_at_breakpoints() -> None:
    eps = 1e-9
    for f, x0 in ((linear_to_srgb, 0.0031308), (srgb_to_linear, 0.04045)):
        assert f(x0 - eps) == pytest.approx(f(x0 + eps), abs=1e-6)


def test_srgb_functions_invert_each_other() -> None:
    x = np.linspace(0.0, 1.0, 10001)
    np.testing.assert_allclose(srgb_to_linear(linear_to_srgb(x)), x, atol=1e-12)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=1e-12)


def test_srgb_keeps_float32_and_shape() -> None:
    x = np.linspace(-0.1, 1.2, 24, dtype=np.float32).reshape(2, 4, 3)
    for f in (linear_to_srgb, srgb_to_linear):
        with np.errstate(all="raise"):  # no warnings from the branch not taken
            y = f(x)
        assert y.dtype == np.float32
        assert y.shape == x.shape
        assert np.all(np.isfinite(y))


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("ext", [".exr", ".pfm"])
def test_linear_round_trip_is_bit_exact(tmp_path, ext: str) -> None:
    img = _hdr_image()
    path = tmp_path / f"out{ext}"
    save(img, path, exposure=3.0)  # exposure must not touch linear outputs
    back = load_image(path)
    assert back.dtype == np.float32
    assert back.shape == img.shape
    np.testing.assert_array_equal(_bits(back), _bits(img))


def test_png_round_trip_within_one_code(tmp_path) -> None:
    rng = np.random.default_rng(1)
    img = rng.uniform(0.0, 1.0, size=(9, 6, 3)).astype(np.float32)
    path = tmp_path / "out.png"
    save(img, path)
    back = load_image(path)
    assert back.dtype == np.float32
    assert back.shape == img.shape
    diff = np.abs(linear_to_srgb(back.astype(np.float64)) - linear_to_srgb(img.astype(np.float64)))
    assert diff.max() <= 1.0 / 255.0


def test_png_encoding_is_exact_srgb_rounded(tmp_path) -> None:
    img = np.array([[[0.0, 1.0, 0.5], [0.0031308, 0.18, 2.0]]], dtype=np.float32)
    path = tmp_path / "codes.png"
    save(img, path)
    codes = np.asarray(Image.open(path))
    expected = np.rint(linear_to_srgb(np.clip(img.astype(np.float64), 0, 1)) * 255).astype(np.uint8)
    np.testing.assert_array_equal(codes, expected)
    assert codes[0, 0].tolist() == [0, 255, 188]  # 0.5 linear -> 187.5... -> 188
    assert codes[0, 1, 2] == 255  # HDR values clamp


def test_png_srgb_false_returns_raw_codes(tmp_path) -> None:
    codes = np.array([[[0, 128, 255]]], dtype=np.uint8)
    path = tmp_path / "raw.png"
    Image.fromarray(codes, "RGB").save(path)
    np.testing.assert_allclose(load_image(path, srgb=False), codes / 255.0, rtol=0, atol=1e-7)
    np.testing.assert_allclose(load_image(path), srgb_to_linear(codes / 255.0), atol=1e-7)


def test_exposure_doubles_linear_values(tmp_path) -> None:
    base = np.linspace(0.0, 0.45, 30, dtype=np.float32).reshape(2, 5, 3)
    save(base * 2.0, tmp_path / "double.png")
    save(base, tmp_path / "exposed.png", exposure=1.0)
    a = np.asarray(Image.open(tmp_path / "double.png"))
    b = np.asarray(Image.open(tmp_path / "exposed.png"))
    np.testing.assert_array_equal(a, b)
    save(base, tmp_path / "plain.png")
    assert not np.array_equal(b, np.asarray(Image.open(tmp_path / "plain.png")))
    # ... and -1 stop halves them.
    save(base * 2.0, tmp_path / "halved.png", exposure=-1.0)
    save(base, tmp_path / "plain2.png")
    np.testing.assert_array_equal(
        np.asarray(Image.open(tmp_path / "halved.png")),
        np.asarray(Image.open(tmp_path / "plain2.png")),
    )


def test_jpg_writes_and_reads(tmp_path) -> None:
    img = np.full((8, 8, 3), 0.2, dtype=np.float32)
    path = tmp_path / "out.jpg"
    save(img, path)
    back = load_image(path)
    assert back.shape == (8, 8, 3)
    np.testing.assert_allclose(linear_to_srgb(back), linear_to_srgb(img), atol=3 / 255)


@pytest.mark.parametrize("ext", [".exr", ".pfm", ".png"])
def test_grey_and_rgba_inputs(tmp_path, ext: str) -> None:
    grey = np.linspace(0.0, 1.0, 12, dtype=np.float32).reshape(3, 4)
    rgba = np.dstack([np.stack([grey] * 3, axis=2), np.full_like(grey, 0.25)])
    save(grey, tmp_path / f"grey{ext}")
    save(rgba, tmp_path / f"rgba{ext}")
    g = load_image(tmp_path / f"grey{ext}")
    r = load_image(tmp_path / f"rgba{ext}")
    assert g.shape == r.shape == (3, 4, 3)
    np.testing.assert_array_equal(g, r)
    if ext != ".png":
        np.testing.assert_array_equal(g, np.stack([grey] * 3, axis=2))


# --------------------------------------------------------------------------- PFM details


def _gradient() -> np.ndarray:
    """Row index in R, column index in G: the top row has R == 0."""
    h, w = 3, 4
    img = np.zeros((h, w, 3), dtype=np.float32)
    img[:, :, 0] = np.arange(h, dtype=np.float32)[:, None]
    img[:, :, 1] = np.arange(w, dtype=np.float32)[None, :]
    img[:, :, 2] = 0.5
    return img


def test_pfm_layout_on_disk(tmp_path) -> None:
    img = _gradient()
    path = tmp_path / "g.pfm"
    save(img, path)
    raw = path.read_bytes()
    header = b"PF\n4 3\n-1.0\n"
    assert raw.startswith(header)
    data = np.frombuffer(raw[len(header) :], dtype="<f4").reshape(3, 4, 3)
    # First stored row is the bottom of the image.
    np.testing.assert_array_equal(data[0], img[-1])
    np.testing.assert_array_equal(data[-1], img[0])
    top = load_image(path)[0]
    np.testing.assert_array_equal(top[:, 0], 0.0)  # top row stays top


@pytest.mark.parametrize(("scale", "dtype"), [("-1.0", "<f4"), ("1.0", ">f4"), ("4.0", ">f4")])
def test_pfm_reads_both_endiannesses(tmp_path, scale: str, dtype: str) -> None:
    img = _gradient()
    path = tmp_path / "e.pfm"
    body = np.ascontiguousarray(img[::-1], dtype=dtype).tobytes()
    path.write_bytes(f"PF\n4 3\n{scale}\n".encode() + body)
    back = load_image(path)
    assert back.dtype == np.float32 and back.dtype.isnative
    np.testing.assert_array_equal(back, img)


@pytest.mark.parametrize("dtype", ["<f4", ">f4"])
def test_pfm_reads_greyscale(tmp_path, dtype: str) -> None:
    grey = np.arange(6, dtype=np.float32).reshape(2, 3)
    scale = "-1.0" if dtype == "<f4" else "1.0"
    path = tmp_path / "grey.pfm"
    path.write_bytes(f"Pf\n3 2\n{scale}\n".encode() + grey[::-1].astype(dtype).tobytes())
    back = load_image(path)
    assert back.shape == (2, 3, 3)
    for c in range(3):
        np.testing.assert_array_equal(back[:, :, c], grey)


# --------------------------------------------------------------------------- EXR details


@pytest.mark.parametrize(
    "compression",
    [OpenEXR.NO_COMPRESSION, OpenEXR.PIZ_COMPRESSION, OpenEXR.RLE_COMPRESSION],
)
def test_exr_reads_half_channels(tmp_path, compression) -> None:
    img = _gradient().astype(np.float16)
    path = tmp_path / "half.exr"
    header = {"compression": compression, "type": OpenEXR.scanlineimage}
    # The bindings ignore strides, so each plane must be its own contiguous array.
    planes = [np.ascontiguousarray(img[:, :, c]) for c in (0, 1, 2, 0)]
    chans = dict(zip("RGBA", planes, strict=True))
    with OpenEXR.File(header, chans) as f:
        f.write(str(path))
    back = load_image(path)
    assert back.dtype == np.float32
    np.testing.assert_array_equal(back, img.astype(np.float32))


def test_exr_luminance_only_is_grey(tmp_path) -> None:
    y = np.arange(6, dtype=np.float32).reshape(2, 3)
    path = tmp_path / "y.exr"
    with OpenEXR.File({}, {"Y": y}) as f:
        f.write(str(path))
    back = load_image(path)
    assert back.shape == (2, 3, 3)
    for c in range(3):
        np.testing.assert_array_equal(back[:, :, c], y)


def test_exr_orientation_top_row_stays_top(tmp_path) -> None:
    img = _gradient()
    path = tmp_path / "g.exr"
    save(img, path)
    with OpenEXR.File(str(path), separate_channels=True) as f:
        r = f.channels()["R"].pixels
    np.testing.assert_array_equal(r[0], 0.0)


# --------------------------------------------------------------------------- errors


def test_unknown_extension(tmp_path) -> None:
    path = tmp_path / "out.xyz"
    with pytest.raises(ClrenderError) as exc:
        save(np.zeros((2, 2, 3), np.float32), path)
    msg = str(exc.value)
    assert msg == f"{path}: unknown image format '.xyz' (use .png, .jpg, .exr or .pfm)"
    assert not path.exists()


def test_missing_folder_is_an_error(tmp_path) -> None:
    path = tmp_path / "nowhere" / "out.png"
    with pytest.raises(ClrenderError, match="does not exist") as exc:
        save(np.zeros((2, 2, 3), np.float32), path)
    assert str(path) in str(exc.value)
    assert not path.parent.exists()


@pytest.mark.parametrize("name", ["missing.png", "missing.exr", "missing.pfm"])
def test_missing_file(tmp_path, name: str) -> None:
    path = tmp_path / name
    with pytest.raises(ClrenderError, match="no such file") as exc:
        load_image(path)
    assert str(exc.value).startswith(f"{path}: ")


@pytest.mark.parametrize(
    ("name", "content"),
    [
        ("bad.png", b"not an image at all"),
        ("bad.exr", b"garbage" * 20),
        ("bad.pfm", b"PX\n2 2\n-1.0\n" + bytes(48)),
        ("short.pfm", b"PF\n2 2\n-1.0\n" + bytes(40)),
        ("zero.pfm", b"PF\n2 2\n0.0\n" + bytes(48)),
    ],
)
def test_corrupt_file(tmp_path, name: str, content: bytes) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ClrenderError) as exc:
        load_image(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: ")
    assert "\n" not in msg


@pytest.mark.parametrize("ext", [".png", ".exr"])
def test_truncated_file(tmp_path, ext: str) -> None:
    good = tmp_path / f"good{ext}"
    save(np.random.default_rng(2).uniform(size=(64, 64, 3)).astype(np.float32), good)
    raw = good.read_bytes()
    path = tmp_path / f"trunc{ext}"
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ClrenderError) as exc:
        load_image(path)
    assert str(exc.value).startswith(f"{path}: ")
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("ext", [".png", ".exr", ".pfm"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input(tmp_path, ext: str, bad: float) -> None:
    img = np.zeros((3, 3, 3), np.float32)
    img[0, 0, 0] = bad
    img[2, 1, 2] = bad
    path = tmp_path / f"out{ext}"
    with pytest.raises(ClrenderError, match="2 non-finite") as exc:
        save(img, path)
    assert str(exc.value).startswith(f"{path}: ")
    assert not path.exists()


def test_bad_shape_and_dtype(tmp_path) -> None:
    path = tmp_path / "out.exr"
    with pytest.raises(ClrenderError, match="shape"):
        save(np.zeros((2, 2, 2), np.float32), path)
    with pytest.raises(ClrenderError, match="dtype"):
        save(np.zeros((2, 2, 3), np.uint8), path)
    assert not path.exists()


def test_folder_is_not_an_image(tmp_path) -> None:
    with pytest.raises(ClrenderError, match="folder"):
        load_image(tmp_path)
