"""Shared helpers of the spine tests: build scenes through the real engine and pipeline."""

from __future__ import annotations

from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
EXAMPLE_FILES = sorted(p for p in EXAMPLES.glob("*.yaml") if p.name != "dataset.yaml")


def build_files(paths, store, overrides=None):
    """Build scene files with the spine pipeline; returns the engine's BuildReport."""
    from cp4d_graph import build
    from nodes.pipeline import PIPELINE

    scenes = [PIPELINE.load_scene(Path(p).resolve(), {}, overrides or {}) for p in paths]
    return build(PIPELINE, scenes, str(store), progress=False)


def executed_stages(report, scene: str) -> set[str]:
    """Stages of ``scene`` that ran (cache misses of any reason) in a build."""
    return {e.node for e in report.events if e.scene == scene and e.kind.value != "hit"}


def errors(report) -> dict:
    out = {}
    for s, rec in report.records.items():
        for st, r in rec["stages"].items():
            if r.get("error") and r["status"] == "failed":
                out[(s, st)] = r["error"]
    return out
