import os

# Torch and Numba both run OpenMP thread pools; on a shared, oversubscribed machine their
# spin-waiting threads slow small-tensor work by 5x or more. Must be set before either starts.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np
import pytest

from cp4d_graph.splats.cameras import Camera, look_at


def random_scene(
    n: int, seed: int = 0, depth: float = 4.0, spread: float = 1.0, smin=0.02, smax=0.15
):
    """Random anisotropic Gaussians in front of a camera at the origin looking down +z."""
    rng = np.random.default_rng(seed)
    means = rng.uniform(-spread, spread, (n, 3))
    means[:, 2] += depth
    scales = rng.uniform(smin, smax, (n, 3))
    quats = rng.normal(size=(n, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    opac = rng.uniform(0.1, 0.9, n)
    colors = rng.uniform(0, 1, (n, 3))
    return means, scales, quats, opac, colors


@pytest.fixture
def cam64():
    return Camera.from_fov(40.0, 48, 40, look_at((0.1, 0.2, -0.1), (0, 0, 4), up=(0, -1, 0)))


@pytest.fixture
def scene():
    return random_scene
