"""Accuracy of the offline prompt parsers + the plan on the prompt suites, per field.

The floors are what was measured (docs/plan.md has the table): ``heldout`` is 40
standard-format prompts + 10 free sentences that were not used to build the lexicon or
the table (their first failures did prompt general parser rules, see the file's header);
``blind`` was written after every change and measured once.
"""

from __future__ import annotations

import pytest
import yaml

from backends.parse import GrammarParser, SpacyParser, spacy_available
from nodes.plan.estimate import estimate

from .conftest import PROMPTS

FIELDS = ("kind", "material", "count", "motion", "objects")
FLOORS = {"heldout": 0.95, "blind": 0.9}


def _items(split: str) -> list[dict]:
    d = yaml.safe_load((PROMPTS / f"{split}.yaml").read_text())
    return d.get("prompts") or d["standard"] + d["free"]


def accuracy(parser, items) -> tuple[dict[str, float], list]:
    hits = dict.fromkeys(FIELDS, 0)
    misses = []
    for it in items:
        split = parser.split(it["prompt"])
        p = estimate(it["prompt"], split)
        first = next(iter(p["objects"].values()))
        got = {
            "kind": first["category"],
            "material": first["material"]["row"],
            "count": first["count"],
            "motion": p["motion"]["verb"] or "rest",
            "objects": len(split["objects"]),
        }
        for f in FIELDS:
            if got[f] == it[f]:
                hits[f] += 1
            else:
                misses.append((it["prompt"], f, it[f], got[f]))
    return {f: hits[f] / len(items) for f in FIELDS}, misses


def test_suite_sizes():
    d = yaml.safe_load((PROMPTS / "heldout.yaml").read_text())
    assert len(d["standard"]) >= 40 and len(d["free"]) >= 10
    for it in d["standard"]:
        assert it["prompt"].split()[0] in ("In", "On", "At"), it["prompt"]
    dev = {it["prompt"] for it in _items("dev")}
    held = {it["prompt"] for it in _items("heldout")} | {it["prompt"] for it in _items("blind")}
    assert not dev & held, "a development prompt is in a held-out split"


PARSERS = [pytest.param(GrammarParser, id="grammar")]
PARSERS.append(
    pytest.param(
        SpacyParser,
        id="spacy",
        marks=pytest.mark.skipif(not spacy_available(), reason="spaCy model not installed"),
    )
)


@pytest.mark.parametrize("split", ["heldout", "blind"])
@pytest.mark.parametrize("parser_cls", PARSERS)
def test_accuracy_per_field(parser_cls, split, capsys):
    acc, misses = accuracy(parser_cls(), _items(split))
    with capsys.disabled():
        row = "  ".join(f"{f} {acc[f]:.2f}" for f in FIELDS)
        print(f"\n[{parser_cls.name} / {split}] {row}")
        for m in misses:
            print("   miss:", m)
    for f in FIELDS:
        assert acc[f] >= FLOORS[split], (f, acc[f], misses)
