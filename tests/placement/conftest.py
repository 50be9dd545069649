"""Shared fixtures of the placement tests: small procedural composites with known S and P."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(autouse=True)
def _one_thread():
    """One Numba and one torch thread: the optimisation is a long chain of small renders, and
    on a shared machine a parallel kernel per render costs more than it saves."""
    import numba
    import torch

    n, t = numba.get_num_threads(), torch.get_num_threads()
    numba.set_num_threads(1)
    torch.set_num_threads(1)
    yield
    numba.set_num_threads(n)
    torch.set_num_threads(t)


def scene_with(G_f, S, P, supports, seed=0, width=64, height=48):
    """A composite of canonical objects placed at (S, P) over the procedural G_b."""
    from solvers.compose.placement import render_composite
    from solvers.compose.validation import PlacementScene, background_splats, reference_camera

    cam = reference_camera(width, height, 50.0, (0.0, 1.0, 2.2), 26.0)
    G_b = background_splats(seed, 14)
    S, P = np.asarray(S, float), np.asarray(P, float).reshape(-1, 3)
    rgb, _, depth, vis = render_composite(G_b, G_f, S, P, cam, background=PlacementScene.background)
    return PlacementScene(G_b, G_f, S, P, cam, rgb, depth, (vis > 0.5).astype(np.uint8), supports)


def ball_scene(**kw):
    """A ball of 0.3 m resting on the ground (y = 0), off-centre."""
    from solvers.compose.validation import primitive

    g = primitive("sphere", 200, np.random.default_rng(1))
    S = 0.3
    P = [0.15, -S * g["position"][:, 1].min(), -0.1]
    return scene_with([g], [S], P, [0.0], **kw)


def two_scene(**kw):
    """A box resting on the ground and a ball floating in front of it to the left."""
    from solvers.compose.validation import primitive

    rng = np.random.default_rng(2)
    box = primitive("box", 200, rng, dims=(1.0, 0.7, 0.8))
    ball = primitive("sphere", 200, rng)
    S = [0.35, 0.3]
    P = [[0.2, -0.35 * box["position"][:, 1].min(), -0.3], [-0.4, 0.35, 0.3]]
    return scene_with([box, ball], S, P, [0.0, None], seed=3, **kw)


@pytest.fixture(scope="module")
def one_ball():
    return ball_scene()


@pytest.fixture(scope="module")
def two_objects():
    return two_scene()
