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


def _wait_policy_after(code: str, **env: str) -> str:
    import os

    full = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    full.update(env)
    out = subprocess.run(
        [sys.executable, "-c", code + "; import os; print(os.environ.get('OMP_WAIT_POLICY'))"],
        capture_output=True, text=True, check=True, env=full,
    )  # fmt: skip
    return out.stdout.rstrip("\n").split("\n")[-1]


def test_solvers_default_openmp_threads_to_passive_waiting_before_numba_starts():
    # every solver package, and the CLI's first solver import, get the default
    for mod in ("solvers.mpm", "solvers.pbd", "solvers.rigid", "solvers.splats", "solvers.errors"):
        assert _wait_policy_after(f"import {mod}") == "PASSIVE", mod
    # it must be in place before Numba's thread pool exists, i.e. before numba is imported
    assert _wait_policy_after("import solvers, sys; assert 'numba' not in sys.modules") == "PASSIVE"


def test_a_users_openmp_wait_policy_is_kept():
    assert _wait_policy_after("import solvers.mpm", OMP_WAIT_POLICY="ACTIVE") == "ACTIVE"
    assert _wait_policy_after("import solvers.mpm", OMP_WAIT_POLICY="") == ""
    # a user tuning libgomp's spinning directly is left alone too
    assert _wait_policy_after("import solvers.mpm", GOMP_SPINCOUNT="10000") == "None"


def test_the_cli_sets_the_policy_before_any_solver_or_numba_import():
    code = (
        "import sys; from cp4d_graph import cli; "
        "assert 'numba' not in sys.modules and 'torch' not in sys.modules; "
        "cli.main(['status', '--store', '/nonexistent/x.none'])"
    )
    assert _wait_policy_after(code) == "PASSIVE"
