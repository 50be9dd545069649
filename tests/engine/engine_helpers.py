"""Helpers of the engine tests: run the CLI as a user would, write datasets."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]
TOY = "tests.engine.toy_pipeline:PIPELINE"


def cli_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("CP4D_STORE", None)
    return env


def cp4d(*args: str, check: bool = False, **kw) -> subprocess.CompletedProcess:
    """Run the CLI in a fresh process (as a user would)."""
    proc = subprocess.run(
        [sys.executable, "-m", "cp4d_graph.cli", *args],
        cwd=REPO,
        env=cli_env(),
        capture_output=True,
        text=True,
        timeout=300,
        **kw,
    )
    if check and proc.returncode != 0:
        raise AssertionError(
            f"cp4d {' '.join(args)} -> {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
        )
    return proc


def write_dataset(root: Path, scenes: dict[str, dict], defaults: dict | None = None) -> Path:
    """Scene files + a dataset file under ``root``; returns the dataset file."""
    (root / "scenes").mkdir(parents=True, exist_ok=True)
    for name, params in scenes.items():
        (root / "scenes" / f"{name}.yaml").write_text(yaml.safe_dump({"name": name, **params}))
    ds = root / "dataset.yaml"
    ds.write_text(
        yaml.safe_dump({"defaults": defaults or {}, "scenes": [f"scenes/{n}.yaml" for n in scenes]})
    )
    return ds
