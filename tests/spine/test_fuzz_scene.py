"""Fuzzing the scene loader (issue 16): malformed scene files load cleanly or fail with a
``ConfigError`` naming the file and line (the CLI's exit 2, see test_reliability.py),
never any other exception, never a hang. Nothing is built: this is the validation path
that runs before any node (YAML, schema, assets, the MPM stiffness budget).

100 cases in CI, 1,000 in the slow suite (``pytest -m slow``).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cp4d_graph.scene.load import SceneError
from solvers.errors import ConfigError
from tests.spine.conftest import EXAMPLES

BASES = [(EXAMPLES / f"{n}.yaml").read_text() for n in ("bounce", "jelly_drop", "sand_pile")]
# Document-level refusals that have no single line to name.
NO_LINE = ("nested too deeply", "a scene file is at most", "characters; a scene file")


def _paths(value, prefix=()):
    """Every path into a parsed document (the places a mutation may hit)."""
    yield prefix
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _paths(v, prefix + (i,))


def _set(doc, path, new):
    if not path:
        return new
    cur = doc
    for p in path[:-1]:
        cur = cur[p]
    cur[path[-1]] = new
    return doc


nasty_numbers = st.one_of(
    st.integers(min_value=-(10**400), max_value=10**400),
    st.sampled_from([0, -1, 1e-300, 1e300, 1e308, -1e308, 5e-324, 2**63, 2**64 + 1, 10**20]),
    st.floats(allow_nan=True, allow_infinity=True),
)
nasty_strings = st.one_of(
    st.text(max_size=40),
    st.sampled_from(["x" * 300, "bounce\n", "../../x", "a/b", ".hidden", "", "nan", "1e400"]),
    st.text(alphabet=st.characters(codec="utf-8"), min_size=200, max_size=400),
)
leaves = st.one_of(st.none(), st.booleans(), nasty_numbers, nasty_strings)
values = st.recursive(
    leaves,
    lambda children: st.one_of(
        st.lists(children, max_size=5), st.dictionaries(st.text(max_size=12), children, max_size=5)
    ),
    max_leaves=20,
)


@st.composite
def structural(draw) -> bytes:
    """A valid scene with one value replaced (numbers, strings, containers, nesting)."""
    doc = yaml.safe_load(draw(st.sampled_from(BASES)))
    paths = list(_paths(doc))
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(paths))
        try:
            doc = _set(doc, path, draw(values))
        except (KeyError, IndexError, TypeError):  # an earlier mutation removed the parent
            pass
        paths = list(_paths(doc))
    return yaml.safe_dump(doc, allow_unicode=True).encode("utf-8")


@st.composite
def textual(draw) -> bytes:
    """A valid scene with bytes inserted, deleted or duplicated (binary, control
    characters, YAML punctuation, anchors and aliases)."""
    data = bytearray(draw(st.sampled_from(BASES)).encode())
    alphabet = st.sampled_from(
        list(b"\x00\x07\x1b\x7f\x85\xff{}[]:,&*!|>%@`'\"#-\n\t 019e.") + [0xC3]
    )
    for _ in range(draw(st.integers(1, 6))):
        i = draw(st.integers(0, len(data)))
        op = draw(st.sampled_from(["insert", "delete", "duplicate"]))
        if op == "insert":
            data[i:i] = bytes(draw(st.lists(alphabet, min_size=1, max_size=8)))
        elif op == "delete":
            del data[i : i + draw(st.integers(1, 30))]
        else:
            data[i:i] = data[i : i + draw(st.integers(1, 200))]
    return bytes(data)


@st.composite
def adversarial(draw) -> bytes:
    """Alias bombs, deep nesting, huge integers and long names in an otherwise valid scene."""
    base = draw(st.sampled_from(BASES))
    kind = draw(st.sampled_from(["bomb", "nest", "int", "name"]))
    if kind == "bomb":
        levels, width = draw(st.integers(2, 12)), draw(st.integers(2, 12))
        lines = ["a0: &a0 [" + ",".join(["x"] * width) + "]"]
        lines += [
            f"a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * width) + "]" for i in range(1, levels)
        ]
        where = draw(st.sampled_from(["top", "value"]))
        if where == "top":
            return ("\n".join(lines) + "\n" + base).encode()
        return (base + "\n".join(lines).replace(f"a{levels - 1}: ", "description: ", 1)).encode()
    if kind == "nest":
        depth = draw(st.integers(1, 2000))  # RecursionError from ~500; deeper costs time only
        opener, closer = draw(st.sampled_from([("[", "]"), ("{a: ", "}")]))
        return (base + "settings: " + opener * depth + closer * depth + "\n").encode()
    if kind == "int":
        field = draw(st.sampled_from(["seed", "fps", "duration"]))
        digits = draw(st.integers(15, 6000))
        return (base + f"{field}: " + "7" * digits + "\n").encode().replace(b"fps: 30\n", b"", 1)
    n = draw(st.integers(90, 3000))
    return base.replace("name: ", "name: " + "n" * n, 1).encode()


documents = st.one_of(structural(), textual(), adversarial())


def _check(data: bytes) -> None:
    from nodes.pipeline import PIPELINE

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "fuzz.yaml"
        path.write_bytes(data)
        t0 = time.perf_counter()
        try:
            PIPELINE.load_scene(path.resolve(), {}, {})
        except SceneError as exc:
            for issue in exc.issues:
                assert issue.file == str(path.resolve()), issue
                assert issue.line is not None or any(w in issue.message for w in NO_LINE), issue
        except ConfigError as exc:  # the engine's own checks (names): file named
            assert str(path.resolve()) in str(exc), exc
        # Generous: CI machines are shared; a hang or an expanded alias bomb takes minutes.
        assert time.perf_counter() - t0 < 30, "a malformed file must be refused quickly"


@settings(max_examples=100, deadline=None, database=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])  # fmt: skip
@given(documents)
def test_fuzzed_scene_files_load_or_fail_with_file_and_line(data):
    _check(data)


@pytest.mark.slow
@pytest.mark.timeout(3600)  # about 0.05-0.3 s per case, by machine load
@settings(max_examples=1000, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])  # fmt: skip
@given(documents)
def test_fuzzed_scene_files_load_or_fail_with_file_and_line_slow(data):
    _check(data)
