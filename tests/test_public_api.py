"""The top-level names that notebooks use exist, stay lazy, and do what they say."""

import subprocess
import sys

import numpy as np


def test_read_write_splats_at_top_level_round_trip(tmp_path):
    import cp4d_graph
    from cp4d_graph.splats.model import make_splats

    rng = np.random.default_rng(3)
    ds = make_splats(
        rng.normal(size=(7, 3)),
        rng.uniform(0.01, 0.1, size=(7, 3)),
        opacity=rng.uniform(0.1, 0.9, size=7),
        color=rng.uniform(0, 1, size=(7, 3)),
    )
    path = cp4d_graph.write_splats(ds, tmp_path / "s.ply")
    back = cp4d_graph.read_splats(path)
    np.testing.assert_allclose(back["position"].values, ds["position"].values, rtol=0, atol=1e-6)
    np.testing.assert_allclose(back["opacity"].values, ds["opacity"].values, atol=1e-6)


def test_package_import_pulls_in_no_heavy_library():
    code = (
        "import sys, cp4d_graph; cp4d_graph.read_splats; "
        "print(sorted(m for m in ('torch', 'numba', 'dask', 'zarr') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
