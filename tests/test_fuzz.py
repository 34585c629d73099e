"""Bad-input fuzzing: generated and mutated scene dicts and TOML files.

Every case must end in one of two ways: ``load_dict`` / ``load`` returns a Scene that renders
(8x8, 1 spp, Whitted at depth 2: the in-process program cache makes repeats cheap) to a finite
image, or it raises ``ClrenderError`` with one line that starts with the file name. Anything else
(another exception, a non-finite pixel, a crash of the OpenCL runtime) fails the test. A few
mutated files also go through the CLI in a subprocess: exit 0 with an image, or exit 2 with one
``error:`` line on stderr and no traceback.

The default run has about 160 examples; ``pytest -m slow tests/test_fuzz.py`` runs 1,200 more.
"""

from __future__ import annotations

import contextlib
import copy
import math
import os
import random
import re
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.errors import InvalidArgument

import clrender
from clrender.compare import resized
from clrender.errors import ClrenderError
from clrender.methods import make_renderer

REPO = Path(__file__).resolve().parents[1]
EXAMPLE_SCENES = sorted((REPO / "scenes").glob("**/*.toml"))
EXAMPLE_TEXTS = {p.name: p.read_bytes() for p in EXAMPLE_SCENES}

COMMON = dict(deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
# The suite's runs draw the same examples every time (derandomize): CI keeps no example
# database, and a failure that kills the worker (one segfault in a cold run, 2026-12-24, not
# reproduced in 32 random seeds) prints no example to reproduce; a fixed draw fails again on
# the next run. The slow profile keeps exploring with random draws.
CI = settings(max_examples=50, derandomize=True, **COMMON)
CI_SMALL = settings(max_examples=40, derandomize=True, **COMMON)
SLOW = settings(max_examples=400, **COMMON)


# --------------------------------------------------------------------------- the check


def note(outcome: str) -> None:
    """Count outcomes for --hypothesis-show-statistics (a no-op outside Hypothesis)."""
    with contextlib.suppress(InvalidArgument):
        event(outcome)


def check_outcome(make, source: str) -> str:
    """Run ``make()`` (a load); returns 'error' or 'rendered', failing on anything else."""
    try:
        scene = make()
    except ClrenderError as err:
        msg = str(err)
        assert msg.strip(), "empty error message"
        assert "\n" not in msg, f"multi-line error: {msg!r}"
        assert msg.startswith(source), f"error does not name the file {source!r}: {msg!r}"
        note("error: " + re.sub(r"[-+]?\d[\w.+-]*|'[^']*'|\"[^\"]*\"|\[[^]]*\]", "#", msg[len(source) :])[:60])
        return "error"
    assert isinstance(scene, clrender.Scene)
    scene = resized(scene, 8, 8)
    try:
        renderer = make_renderer(scene, "whitted", max_depth=2)
        img = renderer.render(spp=1, seed=0)
    except ClrenderError as err:  # allowed only as one clear line
        msg = str(err)
        assert "\n" not in msg, f"render failed with a multi-line error: {msg!r}"
        return "error"
    assert img.shape == (8, 8, 3)
    bad = int((~np.isfinite(img)).sum())
    assert bad == 0, f"{bad} non-finite pixels"
    # Samples that overflow float32 (a 1e6 W/sr light 1e-30 from a wall is a valid scene) are
    # replaced by black and counted by the renderer: allowed, but counted here too.
    if renderer.stats.nonfinite:
        note("rendered with non-finite samples replaced")
    note("rendered")
    return "rendered"


# --------------------------------------------------------------------------- valid-ish scenes


def floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


EXTREMES = [0.0, -0.0, 1e-30, -1e-30, 1e-7, 1e6, -1e6, 1e17, -1e17, 1e18]
coord = st.one_of(floats(-10, 10), st.sampled_from(EXTREMES), st.integers(-5, 5))
vec3 = st.lists(coord, min_size=3, max_size=3)
small_vec3 = st.lists(floats(-1, 1), min_size=3, max_size=3)
unit = floats(0, 1)
colour = st.one_of(unit, st.lists(unit, min_size=3, max_size=3))
positive = st.one_of(floats(1e-4, 1e3), st.sampled_from([1e-18, 1e-6, 1e5, 1e17]))

transform_step = st.one_of(
    st.fixed_dictionaries({"translate": vec3}),
    st.fixed_dictionaries({"scale": st.one_of(positive, st.lists(positive, min_size=3, max_size=3))}),
    st.fixed_dictionaries({"rotate": st.fixed_dictionaries({"axis": vec3, "angle": floats(-720, 720)})}),
    st.fixed_dictionaries(
        {
            "matrix": st.lists(st.lists(floats(-3, 3), min_size=4, max_size=4), min_size=3, max_size=3).map(
                lambda rows: [*rows, [0, 0, 0, 1]]
            )
        }
    ),
)
transform = st.one_of(transform_step, st.lists(transform_step, min_size=1, max_size=3))


def with_optional(required: dict, optional: dict) -> st.SearchStrategy[dict]:
    return st.fixed_dictionaries(required, optional=optional)


material = with_optional(
    {},
    {
        "kd": colour,
        "ks": colour,
        "exponent": floats(0, 1e4),
        "kr": colour,
        "kt": colour,
        "ior": st.one_of(floats(0.1, 3), st.just(1.0)),
        "emission": st.one_of(floats(0, 10), st.lists(floats(0, 1e3), min_size=3, max_size=3)),
    },
)
material_ref = st.one_of(st.sampled_from(["a", "b"]), material)


@st.composite
def mesh_shape(draw) -> dict:
    n = draw(st.integers(3, 8))
    verts = draw(st.lists(vec3, min_size=n, max_size=n))
    tris = draw(st.lists(st.lists(st.integers(0, n - 1), min_size=3, max_size=3), min_size=1, max_size=6))
    shape = {"type": "mesh", "vertices": verts, "triangles": tris}
    if draw(st.booleans()):
        shape["normals"] = draw(st.lists(small_vec3, min_size=n, max_size=n))
    return shape


shape_body = st.one_of(
    with_optional({"type": st.just("sphere")}, {"center": vec3, "radius": positive}),
    with_optional({"type": st.just("plane")}, {"point": vec3, "normal": vec3}),
    with_optional({"type": st.sampled_from(["quad", "rectangle"])}, {"corner": vec3, "edge_u": vec3, "edge_v": vec3}),
    with_optional({"type": st.just("box")}, {"min": vec3, "max": vec3}),
    mesh_shape(),
)


@st.composite
def shape(draw) -> dict:
    s = dict(draw(shape_body))
    if draw(st.booleans()):
        s["material"] = draw(material_ref)
    if draw(st.integers(0, 3)) == 0:
        s["transform"] = draw(transform)
    return s


light = st.one_of(
    with_optional(
        {"type": st.just("point"), "position": vec3},
        {"intensity": st.one_of(floats(0, 100), st.lists(floats(0, 1e6), min_size=3, max_size=3))},
    ),
    with_optional({"type": st.just("directional"), "direction": vec3}, {"irradiance": colour}),
)

camera = with_optional(
    {"eye": vec3, "look_at": small_vec3},
    {"up": vec3, "fov": floats(1e-3, 179), "width": st.integers(1, 64), "height": st.integers(1, 64)},
)

render_table = with_optional(
    {},
    {
        "method": st.sampled_from(list(clrender.scene.METHODS)),
        "spp": st.integers(1, 16),
        "max_depth": st.integers(0, 64),
        "seed": st.integers(0, 2**32 - 1),
        "background": colour,
        "ambient": colour,
    },
)

scene_dict = with_optional(
    {"camera": camera, "materials": st.fixed_dictionaries({"a": material, "b": material})},
    {
        "shapes": st.lists(shape(), max_size=4),
        "lights": st.lists(light, max_size=3),
        "render": render_table,
    },
)


# --------------------------------------------------------------------------- mutations


def paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    """Every position in a nested dict/list structure (the root is ())."""
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += paths(v, (*prefix, k))
    elif isinstance(obj, list) and len(obj) <= 16:  # long arrays: the container is enough
        for i, v in enumerate(obj):
            out += paths(v, (*prefix, i))
    return out


def get(obj: Any, path: tuple) -> Any:
    for k in path:
        obj = obj[k]
    return obj


JUNK_VALUES = [
    math.nan,
    math.inf,
    -math.inf,
    1e300,
    -1e300,
    5e-324,
    10**400,
    -(10**30),
    -0.0,
    0,
    -1,
    "",
    "nan",
    "sphere",
    [],
    {},
    [1, 2],
    [1, 2, 3, 4],
    [[1, 2, 3]],
    [math.nan, 0, 0],
    [0, 0, 0],
    True,
    None,
    {"a": 1},
    (1.0, 2.0, 3.0),
    np.float32(1.5),
    np.int64(2),
    np.array([1.0, 2.0, 3.0]),
]
junk = st.one_of(
    st.sampled_from(JUNK_VALUES),
    st.text(max_size=12),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.lists(st.one_of(st.integers(-3, 3), st.floats(allow_nan=True), st.text(max_size=3)), max_size=5),
    st.dictionaries(st.text(max_size=6), st.integers(), max_size=3),
)
KEYS = ["type", "radius", "center", "kd", "material", "transform", "camera", "shapes", "eye", "scale", "x", ""]


@st.composite
def mutated(draw, base: st.SearchStrategy[dict]) -> dict:
    d = copy.deepcopy(draw(base))
    for _ in range(draw(st.integers(1, 3))):
        where = draw(st.sampled_from(paths(d)))
        op = draw(st.sampled_from(["replace", "replace", "delete", "add_key", "wrap", "drop_item", "dup_item"]))
        parent = get(d, where[:-1]) if where else None
        target = get(d, where)
        if op == "replace" and where:
            parent[where[-1]] = draw(junk)
        elif op == "delete" and where:
            del parent[where[-1]]
        elif op == "add_key" and isinstance(target, dict):
            key = draw(st.one_of(st.sampled_from(KEYS), st.text(max_size=8), st.integers(0, 3)))
            target[key] = draw(junk)
        elif op == "wrap" and where:
            parent[where[-1]] = [target] if draw(st.booleans()) else {"value": target}
        elif op == "drop_item" and isinstance(target, list) and target:
            target.pop(draw(st.integers(0, len(target) - 1)))
        elif op == "dup_item" and isinstance(target, list) and target:
            target.append(copy.deepcopy(target[draw(st.integers(0, len(target) - 1))]))
        elif not where:
            d = {"camera": d} if draw(st.booleans()) else d
    return d


def example_dicts() -> st.SearchStrategy[dict]:
    return st.sampled_from(EXAMPLE_SCENES).map(lambda p: tomllib.loads(p.read_text()))


NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
NUMBER_JUNK = [
    b"nan",
    b"inf",
    b"-inf",
    b"1e999",
    b"-1e999",
    b"1e-400",
    b"-0",
    b"0",
    b"99999999999999999999999",
    b'"x"',
    b"[]",
]


def mutate_text(data: bytes, rng: random.Random) -> bytes:
    """1-3 random edits: byte flips, inserts, deletions, truncation, line edits, number swaps."""
    for _ in range(rng.randint(1, 3)):
        op = rng.choice(["flip", "insert", "delete", "truncate", "del_line", "dup_line", "swap_lines", "number"])
        if not data:
            break
        i = rng.randrange(len(data))
        if op == "flip":
            data = data[:i] + bytes([rng.randrange(256)]) + data[i + 1 :]
        elif op == "insert":
            data = data[:i] + bytes(rng.randrange(256) for _ in range(rng.randint(1, 4))) + data[i:]
        elif op == "delete":
            data = data[:i] + data[i + rng.randint(1, 40) :]
        elif op == "truncate":
            data = data[:i]
        elif op in ("del_line", "dup_line", "swap_lines"):
            lines = data.split(b"\n")
            j, k = rng.randrange(len(lines)), rng.randrange(len(lines))
            if op == "del_line":
                del lines[j]
            elif op == "dup_line":
                lines.insert(j, lines[k])
            else:
                lines[j], lines[k] = lines[k], lines[j]
            data = b"\n".join(lines)
        else:
            numbers = list(NUMBER.finditer(data))
            if numbers:
                m = rng.choice(numbers)
                data = data[: m.start()] + rng.choice(NUMBER_JUNK) + data[m.end() :]
    return data


@pytest.fixture(scope="module")
def scratch() -> Path:
    with tempfile.TemporaryDirectory(prefix="clrender-fuzz-") as folder:
        yield Path(folder)


def check_text(data: bytes, folder: Path) -> str:
    path = folder / "fuzzed.toml"
    path.write_bytes(data)
    return check_outcome(lambda: clrender.load(path), str(path))


# --------------------------------------------------------------------------- the tests


def run_dicts(d: dict) -> None:
    check_outcome(lambda: clrender.load_dict(d, source="<fuzz>"), "<fuzz>")


@CI_SMALL
@given(scene_dict)
def test_generated_scene_dicts(d):
    run_dicts(d)


@CI
@given(mutated(st.one_of(scene_dict, example_dicts())))
def test_mutated_scene_dicts(d):
    run_dicts(d)


@CI
@given(st.sampled_from(sorted(EXAMPLE_TEXTS)), st.randoms(use_true_random=False))
def test_mutated_toml_files(scratch, name, rng):
    check_text(mutate_text(EXAMPLE_TEXTS[name], rng), scratch)


# Mitsuba XML (clrender/mitsuba.py): the repository's XML scenes, mutated as the TOML files are
# (byte flips, truncation, line edits, numbers swapped for nan, 1e999, "x"), and with XML's own
# edits (a tag renamed, an attribute dropped). The promise is the same: a Scene that renders,
# or one line naming the file.
XML_TEXTS = {p.name: p.read_bytes() for p in (REPO / "tests" / "data" / "mitsuba").glob("*.xml")}
XML_EDITS = [(b'type="rectangle"', b'type="cube"'), (b'type="diffuse"', b'type="hair"'), (b"<ref ", b"<rfe "),
             (b'name="to_world"', b'name="to_world2"'), (b"</shape>", b""), (b'id="white"', b'id="grey"'),
             (b'value="$spp"', b'value="$nope"'), (b"<rgb ", b"<spectrum ")]  # fmt: skip


def mutate_xml(data: bytes, rng: random.Random) -> bytes:
    if rng.random() < 0.5:
        old, new = rng.choice(XML_EDITS)
        spots = [m.start() for m in re.finditer(re.escape(old), data)]
        if spots:
            i = rng.choice(spots)
            data = data[:i] + new + data[i + len(old) :]
    return mutate_text(data, rng) if rng.random() < 0.7 else data


def check_xml(data: bytes, folder: Path) -> str:
    path = folder / "fuzzed.xml"
    path.write_bytes(data)
    return check_outcome(lambda: clrender.load(path, defines={"res": "8", "spp": "1"}), str(path))


@CI
@given(st.sampled_from(sorted(XML_TEXTS)), st.randoms(use_true_random=False))
def test_mutated_mitsuba_xml_files(scratch, name, rng):
    check_xml(mutate_xml(XML_TEXTS[name], rng), scratch)


@pytest.mark.slow
@SLOW
@given(st.sampled_from(sorted(XML_TEXTS)), st.randoms(use_true_random=False))
def test_mutated_mitsuba_xml_files_long(scratch, name, rng):
    check_xml(mutate_xml(XML_TEXTS[name], rng), scratch)


# Mitsuba dictionaries (load_dict of {"type": "scene", ...}): the peer Cornell box with 1-3 values
# replaced by junk of every type or removed.
PEER = REPO.parent / "shared" / "peers" / "mitsuba_cornell.json"
MITSUBA_JUNK = [None, "x", -1, 1e999, [1, 2], {"type": "rgb"}, {"type": "ref", "id": "nope"}, True,
                {"matrix4x4": [[1]]}, [], {"type": "bitmap"}, math.nan, 10**30, {"type": "spectrum", "value": "x"},
                {"type": "ref", "id": ["a"]}, {"type": "sphere"}, {"type": "hair"}]  # fmt: skip


def mutate_mitsuba_dict(d: dict, rng: random.Random) -> dict:
    d = copy.deepcopy(d)
    for _ in range(rng.randint(1, 3)):
        spots = [p for p in paths(d) if p]
        where = rng.choice(spots)
        parent = get(d, where[:-1])
        if rng.random() < 0.2 and isinstance(parent, dict):
            del parent[where[-1]]
        else:
            parent[where[-1]] = copy.deepcopy(rng.choice(MITSUBA_JUNK))
    return d


@pytest.mark.skipif(not PEER.exists(), reason="../shared/peers is not beside the clone")
@CI
@given(st.randoms(use_true_random=False))
def test_mutated_mitsuba_dicts(rng):
    import json

    d = mutate_mitsuba_dict(json.loads(PEER.read_text()), rng)
    check_outcome(lambda: clrender.load_dict(d, source="<fuzz>"), "<fuzz>")


@pytest.mark.slow
@SLOW
@given(scene_dict)
def test_generated_scene_dicts_long(d):
    run_dicts(d)


@pytest.mark.slow
@SLOW
@given(mutated(st.one_of(scene_dict, example_dicts())))
def test_mutated_scene_dicts_long(d):
    run_dicts(d)


@pytest.mark.slow
@SLOW
@given(st.sampled_from(sorted(EXAMPLE_TEXTS)), st.randoms(use_true_random=False))
def test_mutated_toml_files_long(scratch, name, rng):
    check_text(mutate_text(EXAMPLE_TEXTS[name], rng), scratch)


def test_some_valid_scenes_render_and_some_fail():
    """The generators reach both outcomes (a fuzzer that only ever errors tests little)."""
    rng = random.Random(5)
    outcomes = set()
    for name in sorted(EXAMPLE_TEXTS):
        outcomes.add(check_text(EXAMPLE_TEXTS[name], Path(tempfile.gettempdir())))
        for _ in range(3):
            outcomes.add(check_text(mutate_text(EXAMPLE_TEXTS[name], rng), Path(tempfile.gettempdir())))
    assert outcomes == {"rendered", "error"}


def cli(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    return subprocess.run(
        [sys.executable, "-m", "clrender.cli", *map(str, args)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize("seed", range(6))
def test_mutated_files_through_the_cli(tmp_path, seed):
    rng = random.Random(1000 + seed)
    names = sorted(EXAMPLE_TEXTS)
    data = mutate_text(EXAMPLE_TEXTS[names[seed % len(names)]], rng)
    scene = tmp_path / "fuzzed.toml"
    scene.write_bytes(data)
    proc = cli("render", scene.name, "--width", "8", "--height", "8", "--spp", "1", "-o", "out.pfm", cwd=tmp_path)
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout, proc.stderr
    if proc.returncode == 0:
        img = clrender.load_image(tmp_path / "out.pfm")
        assert img.shape == (8, 8, 3) and np.isfinite(img).all()
        return
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: fuzzed.toml"), proc.stderr
    assert not (tmp_path / "out.pfm").exists()
