"""Cache keys: stable, unambiguous, and only as wide as what a node reads."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cp4d_graph.keys import UnhashableValueError, cache_key, encode

REPO = Path(__file__).resolve().parents[2]

VALUE = {
    "b": [1, 2.5, "x", None, True, {"z": -0.0, "a": [1, [2, 3]]}],
    "a": {"nested": ("ab", "c"), "arr": np.arange(6, dtype=np.int32).reshape(2, 3)},
    "s": {3, 1, 2},
}
SNIPPET = (
    "import numpy as np; from cp4d_graph.keys import cache_key;"
    "v = {'b': [1, 2.5, 'x', None, True, {'z': -0.0, 'a': [1, [2, 3]]}],"
    " 'a': {'nested': ('ab', 'c'), 'arr': np.arange(6, dtype=np.int32).reshape(2, 3)}, 's': {3, 1, 2}};"
    "print(cache_key('n', '1', {'p': v}, {'up': 'k'}, {'numpy': '2.4'}))"
)


def test_key_stable_across_processes_and_hash_seeds():
    here = cache_key("n", "1", {"p": VALUE}, {"up": "k"}, {"numpy": "2.4"})
    keys = set()
    for seed in ("0", "1", "12345", "random"):
        env = dict(os.environ, PYTHONHASHSEED=seed, PYTHONPATH=str(REPO))
        out = subprocess.run(
            [sys.executable, "-c", SNIPPET], env=env, capture_output=True, text=True, check=True
        )
        keys.add(out.stdout.strip())
    assert keys == {here}
    assert len(here) == 64 and int(here, 16) >= 0


@pytest.mark.parametrize(
    "a, b",
    [
        (("ab", "c"), ("a", "bc")),
        (["a", "b"], "ab"),
        (1, 1.0),
        (1, True),
        (1, "1"),
        (0.0, -0.0),
        (None, ""),
        (b"ab", "ab"),
        ([1, [2]], [[1], 2]),
        ({"a": "bc"}, {"ab": "c"}),
        ({"a": 1}, [["a", 1]]),
        (np.array([1, 2], dtype=np.int32), np.array([1, 2], dtype=np.int64)),
        (np.zeros((2, 3)), np.zeros((3, 2))),
        (np.float32(1.0), 1.0),
    ],
)
def test_encoding_has_no_collisions(a, b):
    assert encode(a) != encode(b)
    assert cache_key("n", "1", {"p": a}, {}, {}) != cache_key("n", "1", {"p": b}, {}, {})


def test_mapping_order_does_not_matter_and_nan_is_one_value():
    assert encode({"a": 1, "b": 2}) == encode({"b": 2, "a": 1})
    assert encode(float("nan")) == encode(-float("nan"))
    assert encode((1, 2)) == encode([1, 2])  # YAML has no tuples: same parameter value


def test_key_parts_are_separated():
    # The name/version boundary must be unambiguous too.
    assert cache_key("ab", "c", {}, {}, {}) != cache_key("a", "bc", {}, {}, {})
    assert cache_key("n", "1", {"p": 1}, {}, {}) != cache_key("n", "1", {}, {"p": "1"}, {})
    assert cache_key("n", "1", {}, {}, {"numpy": "2.3"}) != cache_key(
        "n", "1", {}, {}, {"numpy": "2.4"}
    )


class Opaque:
    pass


@pytest.mark.parametrize("bad", [Opaque(), lambda x: x, object(), np.array([object()])])
def test_unhashable_values_are_errors_naming_where(bad):
    with pytest.raises(UnhashableValueError, match=r"params\['deep'\]\[1\]"):
        encode({"deep": [0, bad]}, where="params")
