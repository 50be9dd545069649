"""Open the example dataset's artifacts the way a notebook would, and tabulate them.

    cp4d build datasets/heat/dataset.yaml          # writes ./.cp4d/store
    python examples/engine/heat_report.py [--store .cp4d/store]

For each scene: its parameters (read back from the artifacts' provenance), the maximum
relative L2 error against the noise-free analytic solution (noisy scenes carry their
noise in it), the fitted vs exact decay rate of the mode, and where its video is.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from cp4d_graph import ArtifactStore, open_scene  # noqa: E402
from cp4d_graph.index import read_index, scenes  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", default=".cp4d/store")
    args = ap.parse_args()
    store = ArtifactStore(args.store)
    head = [
        "scene",
        "n",
        "alpha",
        "modes",
        "noise",
        "max rel L2 err",
        "rate fit",
        "rate exact",
        "video",
    ]
    print("| " + " | ".join(head) + " |")
    print("|" + "|".join("---" for _ in head) + "|")
    for name in scenes(store):
        if read_index(store, name)["status"] != "ok":
            print(f"| {name} | failed: see `cp4d status {name}` |")
            continue
        arts = open_scene(store, name)
        params = {
            **arts["simulate"].attrs["cp4d"]["params"],
            **arts["initial"].attrs["cp4d"]["params"],
        }
        met = arts["metrics"]
        video = store.files("render", arts["render"].attrs["cp4d"]["key"]).get("heat.mp4")
        row = [
            name,
            arts["grid"].sizes["x"],
            params["heat.alpha"],
            params["heat.modes"],
            params["init.noise"],
            f"{float(met.rel_l2_error.max()):.3e}",
            f"{float(met.decay_rate):.5f}",
            f"{float(met.decay_rate_exact):.5f}",
            video,
        ]
        print("| " + " | ".join(str(v) for v in row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
