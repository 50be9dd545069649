"""Helpers of the text -> plan tests: the real CLI, engine and pipeline, in process."""

from __future__ import annotations

import json
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
PROMPTS = ROOT / "datasets" / "prompts"


def cli(*args: str) -> int:
    from cp4d_graph.cli import main

    return main([*args, "-q"] if args[0] in ("run", "build") else list(args))


def write_yaml(path: Path, data) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def index(store: Path, scene: str) -> dict:
    return json.loads((store / "_index" / f"{scene}.json").read_text())


def built_plan(store: Path, scene: str) -> dict:
    from cp4d_graph import open_scene
    from nodes.plan import read_plan

    return read_plan(open_scene(str(store), scene)["plan"])


def executed(report, scene: str) -> set[str]:
    """Stages of ``scene`` that ran in a build (every event that is not a hit)."""
    return {e.node for e in report.events if e.scene == scene and e.kind.value != "hit"}
