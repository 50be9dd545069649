"""Regenerate the reference-view figures of every example (docs/figures/).

    python docs/make_figures.py                      # "after": this checkout's code
    python docs/make_figures.py --tree OLD --label before   # the same views from another checkout
    python docs/make_figures.py --sheet              # docs/figures/before_after.png from both

Each example is built through the engine at the draft preset (half resolution) with its
duration cut to the moment shown (``SHOW_AT``, in seconds) and no orbit, and the last
reference frame is written to ``docs/figures/<label>/<scene>.png``.  ``--tree`` runs the
build in a subprocess whose ``sys.path`` starts with that checkout, so "before" is rendered
by the original code (e.g. ``git archive cfb7965 | tar -x -C /tmp/before``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "figures"
# The moment each example is shown: mid-action, where contact, shading and shadows read.
SHOW_AT = {
    "bounce": 0.4,
    "shuffleboard": 0.8,
    "dominoes": 0.8,
    "jelly_drop": 0.5,
    "rubber_ball_ramp": 0.8,
    "plasticine_squash": 0.4,
    "sand_pile": 0.6,
    "snowball": 0.3,
    "dam_break": 1.5,
    "pour": 1.0,
    "ball_on_jelly": 0.5,
}


def _build(tree: Path, out: Path, scenes: list[str], store: Path) -> None:
    """Build the cut-down examples with the code under ``tree`` and write the PNGs."""
    sys.path.insert(0, str(tree))
    import numpy as np
    from PIL import Image

    from cp4d_graph import build, open_scene
    from nodes.pipeline import PIPELINE

    out.mkdir(parents=True, exist_ok=True)
    for name in scenes:
        path = tree / "examples" / f"{name}.yaml"  # that checkout's examples
        over = {"duration": SHOW_AT[name], "preset": "draft", "cameras": {"orbit": None}}
        scene = PIPELINE.load_scene(path.resolve(), {}, over)
        report = build(PIPELINE, [scene], str(store), progress=False)
        stages = report.records[name]["stages"]
        bad = {s: r.get("error") for s, r in stages.items() if r["status"] == "failed"}
        if bad:
            print(f"{name}: failed {bad}", file=sys.stderr)
            continue
        arts = open_scene(str(store), name)
        rgb = np.asarray(arts["render"]["reference_rgb"].values[-1])
        Image.fromarray(rgb).save(out / f"{name}.png")
        valid = bool(arts["metrics"]["valid"].values)
        print(f"{name}: {rgb.shape[1]}x{rgb.shape[0]} valid={valid} -> {out / (name + '.png')}")


def _sheet(scenes: list[str]) -> None:
    """One image: a row per example, before | after."""
    from PIL import Image, ImageDraw

    rows = []
    for name in scenes:
        pair = [FIGURES / lab / f"{name}.png" for lab in ("before", "after")]
        if not all(p.exists() for p in pair):
            continue
        ims = [Image.open(p).convert("RGB") for p in pair]
        h = max(i.height for i in ims)
        row = Image.new("RGB", (sum(i.width for i in ims) + 8, h + 14), "white")
        x = 0
        for im in ims:
            row.paste(im, (x, 14))
            x += im.width + 8
        ImageDraw.Draw(row).text((2, 1), f"{name}: before | after", fill="black")
        rows.append(row)
    if not rows:
        raise SystemExit("no before/after pairs found; render both labels first")
    cols = 3
    w = max(r.width for r in rows)
    h = max(r.height for r in rows)
    sheet = Image.new("RGB", (cols * w, -(-len(rows) // cols) * h), "white")
    for k, r in enumerate(rows):
        sheet.paste(r, ((k % cols) * w, (k // cols) * h))
    sheet.save(FIGURES / "before_after.png")
    print(FIGURES / "before_after.png")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", type=Path, default=ROOT, help="checkout whose code renders")
    ap.add_argument("--label", default="after", help="sub-folder of docs/figures")
    ap.add_argument("--scenes", nargs="*", default=list(SHOW_AT))
    ap.add_argument(
        "--store", type=Path, default=None, help="store (default /tmp/cp4d_fig_<label>)"
    )
    ap.add_argument("--sheet", action="store_true", help="only compose before_after.png")
    ap.add_argument("--_child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.sheet:
        _sheet(a.scenes)
        return 0
    store = a.store or Path(f"/tmp/cp4d_fig_{a.label}")
    if a._child or a.tree.resolve() == ROOT:
        _build(a.tree.resolve(), FIGURES / a.label, a.scenes, store)
        return 0
    # Another checkout: a fresh interpreter, so its modules (not this one's) are imported.
    cmd = [sys.executable, __file__, "--_child", "--tree", str(a.tree.resolve()), "--label",
           a.label, "--store", str(store), "--scenes", *a.scenes]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(a.tree.resolve()))
    return subprocess.call(cmd, env=env, cwd=str(a.tree.resolve()))


if __name__ == "__main__":
    raise SystemExit(main())
