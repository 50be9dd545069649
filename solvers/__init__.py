"""cp4d's Numba physics and rasterizers: ``mpm``, ``rigid``, ``pbd``, ``splats``, plus the shared
``colliders`` and ``errors``. Numpy/Numba arrays in and out; nothing here imports the graph.

One process-wide setting lives here, because every solver shares Numba's thread pool: unless
the user has set ``OMP_WAIT_POLICY`` or ``GOMP_SPINCOUNT``, cp4d sets
``OMP_WAIT_POLICY=PASSIVE``. By default the OpenMP workers of Numba and torch spin between
parallel regions. When a machine has more runnable threads than cores, the spinning threads
starve the ones doing the work. That happens on a shared node, with
``cp4d build --workers N``, or when Numba runs next to torch.

Measured with ``python benchmarks/omp_wait_policy.py`` (MPM anchor at 64^3 with 2 threads,
2-core machine, one run per cell), in M particle-substeps/s:

- quiet machine: passive 6.0, libgomp default 8.2, active 8.2;
- two busy processes beside it: passive 4.7, libgomp default 2.0, active 1.6.

The earlier solver studies point the same way. PBF went from 0.41x to 1.31x Taichi
(docs/pbd.md), and a torch rasterizer forward from 27 s to 5 s (docs/splats.md). So a
dedicated machine gives up about a quarter of the MPM speed to passive waiting, while a
loaded one runs 2-3x faster with it. Set ``OMP_WAIT_POLICY=ACTIVE`` when the cores are
yours alone.

It only takes effect if it is set before the first OpenMP pool starts. It is therefore set
when this package is imported, which every solver import does first; the CLI imports it
before any solver, torch or Numba.
"""

import os

if "OMP_WAIT_POLICY" not in os.environ and "GOMP_SPINCOUNT" not in os.environ:
    os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
