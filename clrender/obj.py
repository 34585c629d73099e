"""Wavefront OBJ loading, vectorised with numpy.

Only the polygonal subset of OBJ matters to the renderer: ``v``, ``vt``, ``vn`` and ``f``.
Everything else that the OBJ specification defines (``o``, ``g``, ``s``, ``usemtl``,
``mtllib``, ``l``, ``p``, free-form geometry, ...) is read and ignored; a statement the
specification does not define is an error, since it is usually a sign of a corrupt file.

The parser never builds a Python object per vertex on the normal path. The file is read as
bytes, every line is classified by its first characters, the lines of one kind are gathered
into one buffer (numpy boolean indexing), and that buffer is converted in one call to
``np.fromstring``. Token counts, the ``i/j/k`` structure of face vertices and index ranges
are all checked with array operations. Only when a group fails to convert does a per-line
Python pass run, and only to find the first bad line for the error message.

Accepted syntax:

* ``v x y z [w]`` and ``v x y z r g b`` (vertex colours); only ``x y z`` are kept.
* ``vt u [v [w]]``; ``u v`` are kept, a missing ``v`` is 0.
* ``vn x y z`` (kept as written, not normalised).
* ``f`` with vertices written ``i``, ``i/j``, ``i//k`` or ``i/j/k``; indices are 1-based or
  negative (relative to the last vertex defined before the face). Positive indices may refer
  to vertices defined later in the file. Polygons with more than three vertices are
  fan-triangulated around their first vertex: ``f a b c d`` gives ``(a b c)`` and ``(a c d)``.
* ``#`` starts a comment that runs to the end of the line, a ``\\`` at the end of a line
  continues it on the next one, blank lines are skipped; tabs, CR/LF line ends and a UTF-8
  byte-order mark are accepted.

Degenerate (zero-area) triangles and unreferenced vertices are kept: deciding what to do with
them is the scene layer's job.

Every problem is raised as :class:`~clrender.errors.SceneError` with the scene file as its
source, the scene field that named the OBJ file as its field, and a one-line message that
starts with ``<obj path>:<line>:`` (the line of the OBJ file, counted from 1; a continued line
is reported by the number of its first physical line).
"""

from __future__ import annotations

import codecs
import math
import os
import re
from dataclasses import dataclass

import numpy as np

from clrender.errors import SceneError

__all__ = ["ObjMesh", "load_obj"]


@dataclass(eq=False)
class ObjMesh:
    """A triangle mesh as read from an OBJ file.

    ``face_uv`` / ``face_nrm`` are ``None`` when no face of the file carries texture /
    normal indices. When only some faces carry them, the corners of the other faces hold
    ``-1``: a consumer must treat ``-1`` as "no texture coordinate / no normal for this
    corner" (e.g. fall back to the geometric normal).
    """

    positions: np.ndarray  # (V, 3) float64
    normals: np.ndarray | None  # (Vn, 3) float64, None if the file has no ``vn``
    uvs: np.ndarray | None  # (Vt, 2) float64, None if the file has no ``vt``
    face_pos: np.ndarray  # (F, 3) int32, zero-based into positions
    face_nrm: np.ndarray | None  # (F, 3) int32 into normals (-1: none), or None
    face_uv: np.ndarray | None  # (F, 3) int32 into uvs (-1: none), or None


def load_obj(path: str | os.PathLike, *, source: str, field: str) -> ObjMesh:
    """Read the OBJ file at ``path``.

    ``source`` is the scene file and ``field`` the scene field path (e.g.
    ``"shapes[2].filename"``); both only go into the :class:`SceneError` raised for a
    missing, unreadable or malformed file.
    """
    name = os.fsdecode(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except FileNotFoundError:
        raise SceneError(source, field, f"{name}: OBJ file not found") from None
    except IsADirectoryError:
        raise SceneError(source, field, f"{name}: is a directory, not an OBJ file") from None
    except OSError as err:
        reason = err.strerror or str(err)
        raise SceneError(source, field, f"{name}: cannot read OBJ file ({reason})") from None
    try:
        return _parse(data, name)
    except _ObjError as err:
        where = f"{name}:{err.lineno}" if err.lineno else name
        raise SceneError(source, field, f"{where}: {err.message}") from None


# --------------------------------------------------------------------------------------
# internals


class _ObjError(Exception):
    def __init__(self, lineno: int | None, message: str) -> None:
        super().__init__(message)
        self.lineno = lineno
        self.message = message


_K_SKIP, _K_V, _K_VT, _K_VN, _K_F, _K_OTHER = range(6)

# Statements of the OBJ specification that carry nothing the renderer uses.
_IGNORED = frozenset(
    b"o g s usemtl mtllib l p vp mg maplib usemap lod bevel c_interp d_interp trace_obj "
    b"shadow_obj ctech stech cstype deg bmat step curv curv2 surf parm trim hole scrv sp end "
    b"con call csh".split()
)

_SPACE, _NL, _SLASH = 32, 10, 47
_KEYWORD = re.compile(rb"[A-Za-z_][A-Za-z0-9_]{0,15}")
_WS_TABLE = bytes.maketrans(b"\t\r\f\v", b"    ")
_CONTINUATION = re.compile(rb"\\ *(?:\n|\Z)")
_COMMENT = re.compile(rb"#[^\n]*")
_LEADING_WS = re.compile(rb"(?m)^ +")
_FLOAT_RE = re.compile(rb"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_NONFINITE = frozenset({b"nan", b"inf", b"infinity"})
_I = rb"([+-]?\d+)"
_INT_RE = re.compile(_I)
_FACE_RE = re.compile(_I + rb"(?:/" + _I + rb"|//" + _I + rb"|/" + _I + rb"/" + _I + rb")?")


def _charset(chars: bytes) -> np.ndarray:
    lut = np.zeros(256, dtype=bool)
    lut[np.frombuffer(chars, dtype=np.uint8)] = True
    return lut


_FLOAT_CHARS = _charset(b"0123456789.eE+- \n")
_INT_CHARS = _charset(b"0123456789+- \n")


def _show(token: bytes) -> str:
    """A token quoted for a one-line message."""
    text = token[:40].decode("utf-8", "backslashreplace")
    text = "".join(c if c.isprintable() else ascii(c)[1:-1] for c in text)
    return f"'{text}{'...' if len(token) > 40 else ''}'"


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _normalise(data: bytes) -> tuple[bytes, np.ndarray | None]:
    """Make ``data`` a sequence of '\\n'-terminated logical lines with single-space-like
    whitespace, no comments and no leading blanks; return it and, when line continuations
    changed the numbering, the physical line number of each logical line."""
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8) :]
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n") if b"\n" in data else data.replace(b"\r", b"\n")
    if any(c in data for c in (b"\t", b"\r", b"\f", b"\v")):
        data = data.translate(_WS_TABLE)
    linenos = None
    if b"\\" in data and _CONTINUATION.search(data):
        logical: list[bytes] = []
        numbers: list[int] = []
        parts: list[bytes] = []
        first = 0
        for i, line in enumerate(data.split(b"\n")):
            if not parts:
                first = i + 1
            stripped = line.rstrip(b" ")
            if stripped.endswith(b"\\"):
                parts.append(stripped[:-1])
                continue
            parts.append(line)
            logical.append(b" ".join(parts))
            numbers.append(first)
            parts = []
        if parts:
            logical.append(b" ".join(parts))
            numbers.append(first)
        data = b"\n".join(logical)
        linenos = np.asarray(numbers, dtype=np.int64)
    if b"#" in data:
        data = _COMMENT.sub(b"", data)
    if data.startswith(b" ") or b"\n " in data:
        data = _LEADING_WS.sub(b"", data)
    if not data.endswith(b"\n"):
        data += b"\n"
    return data, linenos


class _Lines:
    """The normalised file as one byte array, with the offset and kind of every line."""

    _MAX_RUNS = 4096

    def __init__(self, data: bytes) -> None:
        self.buf = np.frombuffer(data, dtype=np.uint8)
        self.nl = np.flatnonzero(self.buf == _NL)
        self.n = len(self.nl)
        self.starts = np.zeros(self.n, dtype=np.intp)
        self.starts[1:] = self.nl[:-1] + 1
        self.lens = self.nl - self.starts
        padded = np.concatenate([self.buf, np.full(3, _NL, dtype=np.uint8)])
        st = self.starts
        c0, c1, c2 = padded[st], padded[st + 1], padded[st + 2]
        end1 = (c1 == _SPACE) | (c1 == _NL)
        end2 = (c2 == _SPACE) | (c2 == _NL)
        is_v = c0 == ord("v")
        kind = np.full(self.n, _K_OTHER, dtype=np.uint8)
        kind[(c0 == _NL) | (np.isin(c0, np.frombuffer(b"ogs", np.uint8)) & end1)] = _K_SKIP
        kind[is_v & end1] = _K_V
        kind[is_v & (c1 == ord("t")) & end2] = _K_VT
        kind[is_v & (c1 == ord("n")) & end2] = _K_VN
        kind[(c0 == ord("f")) & end1] = _K_F
        self.kind = kind
        change = np.flatnonzero(kind[1:] != kind[:-1]) + 1
        self.run_first = np.concatenate([[0], change]).astype(np.intp)
        self.run_end = np.concatenate([change, [self.n]]).astype(np.intp)
        self.run_kind = kind[self.run_first] if self.n else kind[:0]
        self._char_kind: np.ndarray | None = None

    def gather(self, k: int) -> np.ndarray:
        """A copy of all lines of kind ``k``, newlines included, in file order."""
        runs = np.flatnonzero(self.run_kind == k)
        if len(runs) == 0:
            return np.zeros(0, dtype=np.uint8)
        if len(runs) <= self._MAX_RUNS:  # usually: each kind comes in a few long runs
            lo = self.starts[self.run_first[runs]]
            hi = self.nl[self.run_end[runs] - 1] + 1
            return np.concatenate([self.buf[a:b] for a, b in zip(lo, hi, strict=True)])
        if self._char_kind is None:
            self._char_kind = np.repeat(self.kind, self.lens + 1)
        return self.buf[self._char_kind == k]


class _Group:
    """All lines of one kind, gathered into one buffer with the keywords blanked out."""

    def __init__(self, lines: _Lines, k: int, kw: int):
        self.lines = np.flatnonzero(lines.kind == k)  # global line indices
        self.n = len(self.lines)
        self.buf = lines.gather(k)  # a copy: safe to modify
        self.starts = np.zeros(self.n, dtype=np.intp)  # offset of each line in buf
        if self.n > 1:
            self.starts[1:] = np.flatnonzero(self.buf == _NL)[:-1] + 1
        for j in range(kw):
            self.buf[self.starts + j] = _SPACE

    def token_starts(self) -> np.ndarray:
        """Offset of the first byte of every whitespace-separated token of the buffer."""
        buf = self.buf
        ws = (buf == _SPACE) | (buf == _NL)
        start = ~ws
        start[1:] &= ws[:-1]
        return np.flatnonzero(start)

    def per_line(self, tstart: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For sorted token offsets: the number of tokens on each line, and each token's
        line."""
        bounds = np.searchsorted(tstart, np.append(self.starts, len(self.buf)))
        counts = np.diff(bounds)
        return counts, np.repeat(np.arange(self.n, dtype=np.intp), counts)

    def word_at(self, offset: int) -> bytes:
        """The whitespace-delimited word of the buffer holding byte ``offset``."""
        buf = self.buf
        lo = hi = int(offset)
        stop_lo, stop_hi = max(lo - 64, 0), min(hi + 64, len(buf))  # enough for a message
        while lo > stop_lo and buf[lo - 1] != _SPACE and buf[lo - 1] != _NL:
            lo -= 1
        while hi < stop_hi and buf[hi] != _SPACE and buf[hi] != _NL:
            hi += 1
        return buf[lo:hi].tobytes()

    def line_of(self, offset: int) -> int:
        """Global line index of the line holding byte ``offset``."""
        return int(self.lines[np.searchsorted(self.starts, offset, side="right") - 1])

    def text_lines(self) -> list[bytes]:
        return self.buf.tobytes().split(b"\n")[: self.n]


class _Errors:
    """Collects candidate errors; the one on the earliest line wins."""

    def __init__(self, linenos: np.ndarray | None) -> None:
        self.linenos = linenos
        self.best: tuple[int, str] | None = None

    def lineno(self, line_index: int) -> int:
        if self.linenos is None:
            return int(line_index) + 1
        return int(self.linenos[line_index])

    def add(self, line_index: int, message: str) -> None:
        lineno = self.lineno(line_index)
        if self.best is None or lineno < self.best[0]:
            self.best = (lineno, message)

    def raise_first(self) -> None:
        if self.best is not None:
            raise _ObjError(*self.best)


def _parse(data: bytes, name: str) -> ObjMesh:
    data, linenos = _normalise(data)
    errors = _Errors(linenos)
    lines = _Lines(data)
    kind, starts, lens = lines.kind, lines.starts, lines.lens
    for i in np.flatnonzero(kind == _K_OTHER):
        keyword = data[starts[i] : starts[i] + lens[i]].split(None, 1)[0]
        if keyword not in _IGNORED:
            # Only a word that looks like a keyword is quoted: a scene pointing at some other
            # text file must not get its content printed.
            shown = _show(keyword) if _KEYWORD.fullmatch(keyword) else "(not shown: this is not an OBJ file's line)"
            errors.add(i, f"unknown statement {shown}")
            break

    v = _Group(lines, _K_V, 1)
    vt = _Group(lines, _K_VT, 2)
    vn = _Group(lines, _K_VN, 2)
    f = _Group(lines, _K_F, 1)

    positions = _floats(v, errors, (3, 4, 6, 7), 3, "vertex needs x y z [w] (or x y z r g b), got {}")
    uvs = _floats(vt, errors, (1, 2, 3), 2, "texture coordinate needs u [v [w]], got {}")
    normals = _floats(vn, errors, (3,), 3, "normal needs x y z, got {}")
    faces = _faces(f, kind, errors)
    errors.raise_first()
    if f.n == 0:
        if not data.strip():
            raise _ObjError(None, "no faces: the file is empty")
        has = _plural_word(v.n, "vertex", "vertices")
        raise _ObjError(None, f"no faces: the file has no 'f' lines ({has})")
    assert positions is not None and faces is not None
    face_pos, face_uv, face_nrm = faces
    return ObjMesh(
        positions=positions,
        normals=normals if vn.n else None,
        uvs=uvs if vt.n else None,
        face_pos=face_pos,
        face_nrm=face_nrm,
        face_uv=face_uv,
    )


def _floats(g: _Group, errors: _Errors, allowed: tuple[int, ...], keep: int, count_msg: str) -> np.ndarray | None:
    """Parse a group of ``v``/``vt``/``vn`` lines into an (n, keep) float64 array."""
    tstart = g.token_starts()
    counts, tline = g.per_line(tstart)
    bad = np.flatnonzero(~np.isin(counts, allowed))
    if len(bad):
        j = bad[0]
        errors.add(g.lines[j], count_msg.format(_plural(int(counts[j]), "value")))

    values = None
    if _FLOAT_CHARS[g.buf].all():
        try:
            values = np.fromstring(g.buf.tobytes(), dtype=np.float64, sep=" ")
        except ValueError:
            values = None
        if values is not None and len(values) != len(tstart):
            values = None
    if values is None:
        values = _floats_slow(g, errors)
        if values is None:
            return None
    else:
        nonfinite = np.flatnonzero(~np.isfinite(values))
        if len(nonfinite):
            t = nonfinite[0]
            errors.add(g.lines[tline[t]], f"value {_show(g.word_at(tstart[t]))} is not finite")
            return None
    if len(bad):
        return None

    if g.n and (counts == keep).all():
        return values.reshape(g.n, keep)
    out = np.zeros((g.n, keep), dtype=np.float64)
    if g.n == 0:
        return out
    first = np.zeros(g.n, dtype=np.intp)
    np.cumsum(counts[:-1], out=first[1:])
    for c in range(keep):
        present = counts > c
        out[present, c] = values[first[present] + c]
    return out


def _floats_slow(g: _Group, errors: _Errors) -> np.ndarray | None:
    """Per-line conversion, run only when the bulk conversion failed: finds the first bad
    value (and returns the values should there be none)."""
    values: list[float] = []
    for j, line in enumerate(g.text_lines()):
        for token in line.split():
            if _FLOAT_RE.fullmatch(token):
                x = float(token)
                if math.isfinite(x):
                    values.append(x)
                    continue
                errors.add(g.lines[j], f"value {_show(token)} is not finite")
            elif token.lower().lstrip(b"+-") in _NONFINITE:
                errors.add(g.lines[j], f"value {_show(token)} is not finite")
            else:
                errors.add(g.lines[j], f"value {_show(token)} is not a number")
            return None
    return np.asarray(values, dtype=np.float64)


def _faces(
    g: _Group, kind: np.ndarray, errors: _Errors
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None] | None:
    """Parse the ``f`` lines: check, resolve and fan-triangulate their indices."""
    buf = g.buf
    # Split every face vertex at its slashes into pieces, and code each piece by what comes
    # before it: 0 whitespace (the vertex starts here), 1 "/", 2 "//". A slash must sit
    # between two non-blank bytes and slashes come at most two in a row, so the codes of
    # one vertex spell its form: 0 = i, 01 = i/j, 02 = i//k, 011 = i/j/k.
    spos = np.flatnonzero(buf == _SLASH)
    prev, succ = buf[spos - 1], buf[spos + 1]  # byte 0 is the blanked keyword: never a slash
    bad_slash = np.flatnonzero(
        (prev == _SPACE) | (prev == _NL) | (succ == _SPACE) | (succ == _NL) | ((prev == _SLASH) & (succ == _SLASH))
    )
    if len(bad_slash):
        offset = spos[bad_slash[0]]
        errors.add(g.line_of(offset), _malformed(g.word_at(offset)))
    buf[spos] = _SPACE
    pstart = g.token_starts()
    nums = None
    if _INT_CHARS[buf].all():
        try:
            nums = np.fromstring(buf.tobytes(), dtype=np.int64, sep=" ")
        except ValueError:
            nums = None
        if nums is not None and len(nums) != len(pstart):
            nums = None
    buf[spos] = _SLASH
    after_slash = buf[pstart - 1] == _SLASH
    code = after_slash.astype(np.int8)
    code[after_slash] += buf[pstart[after_slash] - 2] == _SLASH
    del after_slash
    # A malformed vertex such as "/2" at the start of a line must not be taken for a part
    # of the last vertex of the line before (its error is reported as a bad slash anyway).
    line_first = np.searchsorted(pstart, g.starts)
    code[line_first[line_first < len(pstart)]] = 0

    first = np.flatnonzero(code == 0)  # first piece of each face vertex
    tstart = pstart[first]
    ntok = len(first)
    npiece = np.diff(np.append(first, len(pstart)))
    last = max(len(pstart) - 1, 0)
    c1 = code[np.minimum(first + 1, last)] if ntok else code[:0]
    c2 = code[np.minimum(first + 2, last)] if ntok else code[:0]
    malformed = np.flatnonzero((npiece > 3) | ((npiece == 3) & ((c1 != 1) | (c2 != 1))))
    if len(malformed):
        offset = tstart[malformed[0]]
        errors.add(g.line_of(offset), _malformed(g.word_at(offset)))

    counts, tline = g.per_line(tstart)
    short = np.flatnonzero(counts < 3)
    if len(short):
        j = short[0]
        n = int(counts[j])
        errors.add(g.lines[j], f"face has {_plural_word(n, 'vertex', 'vertices')}, needs 3 or more")

    parsed = nums is not None
    if nums is None:
        nums, parsed = _faces_slow(g, errors)
    if g.n == 0 or len(nums) != len(pstart):
        return None

    has_uv = (npiece == 3) | ((npiece == 2) & (c1 == 1))
    has_nrm = (npiece == 3) | ((npiece == 2) & (c1 == 2))
    line_of_tok = g.lines[tline]
    pos = _resolve(errors, nums[first], None, kind, _K_V, line_of_tok)
    uv = nrm = None
    if has_uv.any():
        raw = np.where(has_uv, nums[np.minimum(first + 1, last)], 0)
        uv = _resolve(errors, raw, has_uv, kind, _K_VT, line_of_tok)
    if has_nrm.any():
        raw = np.where(has_nrm, nums[first + npiece - 1], 0)
        nrm = _resolve(errors, raw, has_nrm, kind, _K_VN, line_of_tok)
    if pos is None or (has_uv.any() and uv is None) or (has_nrm.any() and nrm is None):
        return None
    if not parsed or len(bad_slash) or len(malformed) or len(short):
        return None

    # Fan triangulation: face with vertices t0..t(n-1) -> (t0, tk, tk+1) for k = 1..n-2.
    if (counts == 3).all():
        return (
            pos.reshape(-1, 3),
            uv.reshape(-1, 3) if uv is not None else None,
            nrm.reshape(-1, 3) if nrm is not None else None,
        )
    tfirst = np.zeros(g.n, dtype=np.intp)
    np.cumsum(counts[:-1], out=tfirst[1:])
    ntri = counts - 2
    tri_first = np.zeros(g.n, dtype=np.intp)
    np.cumsum(ntri[:-1], out=tri_first[1:])
    base = np.repeat(tfirst, ntri)
    k = np.arange(len(base), dtype=np.intp) - np.repeat(tri_first, ntri)
    corners = np.stack([base, base + k + 1, base + k + 2], axis=1)
    return (
        pos[corners],
        uv[corners] if uv is not None else None,
        nrm[corners] if nrm is not None else None,
    )


def _malformed(token: bytes) -> str:
    return f"bad face vertex {_show(token)} (expected i, i/j, i//k or i/j/k with integers)"


def _faces_slow(g: _Group, errors: _Errors) -> tuple[np.ndarray, bool]:
    """Per-line conversion of face indices, run only when the bulk conversion failed.

    Reports the first bad vertex, and returns one number per slash-separated piece (the
    same pieces as the bulk path), with 1 standing in for a piece that is not an integer,
    so that index errors on earlier lines can still be found; and whether all were good."""
    nums: list[int] = []
    good = True
    for j, line in enumerate(g.text_lines()):
        for token in line.split():
            if good and _FACE_RE.fullmatch(token) is None:
                errors.add(g.lines[j], _malformed(token))
                good = False
            for piece in token.split(b"/"):
                if piece:
                    nums.append(int(piece) if _INT_RE.fullmatch(piece) else 1)
    return np.asarray(nums, dtype=np.int64), good


_WHAT = {
    _K_V: ("vertex", "vertices"),
    _K_VT: ("texture coordinate", "texture coordinates"),
    _K_VN: ("normal", "normals"),
}


def _resolve(
    errors: _Errors,
    raw: np.ndarray,
    present: np.ndarray | None,
    kind: np.ndarray,
    k: int,
    line_of_tok: np.ndarray,
) -> np.ndarray | None:
    """Turn 1-based / negative OBJ indices into zero-based int32 ones (-1 where absent)."""
    one, many = _WHAT[k]
    total = int(np.count_nonzero(kind == k))
    negative = raw < 0
    if negative.any():
        defined = np.cumsum(kind == k)  # per line: how many were defined up to it
        before = np.where(negative, defined[line_of_tok], 0)
        idx = np.where(negative, before + raw, raw - 1)
    else:
        before = np.zeros_like(raw)
        idx = raw - 1
    bad = (raw == 0) | (raw > total) | (idx < 0)
    if present is not None:
        bad &= present
        idx = np.where(present, idx, -1)
    hits = np.flatnonzero(bad)
    if len(hits):
        t = hits[0]
        r = int(raw[t])
        what = "face index" if k == _K_V else f"face {one} index"
        if r == 0:
            msg = f"{what} 0 is invalid (OBJ indices start at 1)"
        elif r > 0:
            msg = f"{what} {r} out of range (file has {_plural_word(total, one, many)})"
        else:
            n = int(before[t])
            msg = f"{what} {r} out of range ({_plural_word(n, one, many)} defined before this line)"
        errors.add(line_of_tok[t], msg)
        return None
    return idx.astype(np.int32)


def _plural_word(n: int, one: str, many: str) -> str:
    return f"{n} {one if n == 1 else many}"
