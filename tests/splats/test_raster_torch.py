"""The differentiable torch rasterizer: agreement with Numba, gradients, bounded memory, S/P fit."""

import numpy as np
import pytest
import torch

from cp4d_graph.splats import Camera, look_at, primitive_splats, splat_arrays
from solvers.splats.raster_numba import rasterize
from solvers.splats.raster_torch import (
    apply_object_transforms,
    rasterize_dense_torch,
    rasterize_torch,
    similarity_transform,
)

f64 = torch.float64


def T(x, grad=False):
    return torch.tensor(np.asarray(x), dtype=f64, requires_grad=grad)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_torch_agrees_with_numba_on_random_scenes(scene, seed):
    m, s, q, o, c = scene(400, seed=seed)
    W, H = 45, 37
    rng = np.random.default_rng(seed)
    V = look_at(rng.normal(0, 0.2, 3), (0, 0, 4), up=(0, -1, 0))
    K = np.array([50.0, 55.0, 21.7, 18.2])
    bg = rng.uniform(0, 1, (H, W, 3))
    ref = rasterize(m, s, q, o, c, V, K, W, H, bg, tile=8)
    out = rasterize_torch(T(m), T(s), T(q), T(o), T(c), V, K, W, H, bg, tile=8)
    dense = rasterize_dense_torch(T(m), T(s), T(q), T(o), T(c), V, K, W, H, bg, chunk=64)
    for k in range(3):
        assert np.abs(out[k].detach().numpy() - ref[k]).max() < 1e-4
        assert np.abs(dense[k].detach().numpy() - ref[k]).max() < 1e-4
    assert np.abs(out[0].detach().numpy() - ref[0]).max() < 1e-10  # in fact to rounding


def test_gradcheck_on_a_small_scene(scene):
    m, s, q, o, c = scene(5, seed=7, spread=0.5, smin=0.15, smax=0.3)
    o = np.full(5, 0.5)
    V = look_at((0.05, 0.1, 0.0), (0, 0, 4), up=(0, -1, 0))
    K = np.array([14.0, 14.0, 5.3, 4.6])
    inputs = [T(m, True), T(s, True), T(q, True), T(o, True), T(c, True)]
    S, P = T(1.1, True), T([0.02, -0.03, 0.1], True)

    def f(m, s, q, o, c, S, P):
        m2, s2, q2 = similarity_transform(m, s, q, S, P)
        rgb, alpha, depth = rasterize_torch(m2, s2, q2, o, c, V, K, 11, 9, (0.1, 0.2, 0.3), tile=4)
        return rgb, alpha, depth

    assert torch.autograd.gradcheck(f, (*inputs, S, P), eps=1e-6, atol=1e-5, rtol=1e-4)


def test_gradcheck_with_object_rotation_and_ids(scene):
    m, s, q, o, c = scene(4, seed=3, spread=0.5, smin=0.15, smax=0.3)
    V = np.eye(4)
    K = np.array([12.0, 12.0, 4.6, 4.4])
    ids = torch.tensor([0, 0, 1, -1])
    base = [T(m), T(s), T(q)]

    def f(S, P, qo, o):
        m2, s2, q2 = apply_object_transforms(*base, ids, S, P, qo)
        return rasterize_torch(m2, s2, q2, o, T(c), V, K, 10, 9, (0.5, 0.5, 0.5), tile=4)[0]

    S = T([1.05, 0.9], True)
    P = T([[0.01, 0.0, 0.05], [-0.02, 0.03, 0.0]], True)
    qo = T([[0.99, 0.05, -0.1, 0.02], [1.0, 0.0, 0.1, 0.0]], True)
    assert torch.autograd.gradcheck(f, (S, P, qo, T(np.full(4, 0.5), True)), eps=1e-6, atol=1e-5)


def test_memory_is_tiled_not_n_by_h_by_w(scene):
    """128x128 with 20k Gaussians: the largest block is one tile's pixels x its Gaussians."""
    m, s, q, o, c = scene(20_000, seed=11, spread=1.5, smin=0.005, smax=0.03)
    K = np.array([150.0, 150.0, 63.5, 63.5])
    st = {}
    args = [T(m, True), T(s, True), T(q, True), T(o, True), T(c, True)]
    rgb, _, _ = rasterize_torch(*args, np.eye(4), K, 128, 128, stats=st)
    rgb.sum().backward()
    assert st["n_visible"] > 10_000
    assert st["max_tile_elements"] <= 16 * 16 * 20_000
    assert st["max_tile_elements"] * 200 < 20_000 * 128 * 128
    assert all(torch.isfinite(a.grad).all() and a.grad.abs().sum() > 0 for a in args)


def _box_object(n):
    obj = primitive_splats("box", size=(0.5, 0.3, 0.4), n=n, seed=0, color="random")
    a = splat_arrays(obj)
    return [T(a["means"]), T(a["scales"]), T(a["quats"])], T(a["opacities"]), T(a["colors"])


def test_one_view_cannot_separate_S_from_depth():
    """Scaling the object about the camera centre by lam leaves the image unchanged, exactly:
    (S, P) and (lam S, c + lam (P - c)) render the same. So a single view fixes S only once P_z is
    known (the paper takes P_z from monocular depth); two views identify both (next test)."""
    base, op, col = _box_object(150)
    eye = np.array([0.0, 0.4, -0.6])
    cam = Camera.from_fov(40.0, 24, 24, look_at(eye, (0.1, 0.0, 3.0)))
    args = (cam.world_to_camera, cam.intrinsics, 24, 24, (0.3, 0.3, 0.3))

    def image(S, P):
        m, s, q = similarity_transform(*base, T(S), T(P))
        return rasterize_torch(m, s, q, op, col, *args)[0].detach().numpy()

    P = np.array([0.1, -0.05, 3.0])
    lam = 0.9
    np.testing.assert_allclose(image(1.2, P), image(lam * 1.2, eye + lam * (P - eye)), atol=1e-10)


def test_checkpointed_tiles_give_the_same_gradients(scene):
    m, s, q, o, c = scene(300, seed=4)
    K = np.array([40.0, 40.0, 15.5, 15.5])
    grads = []
    for ck in (False, True):
        args = [T(m, True), T(s, True), T(q, True), T(o, True), T(c, True)]
        rgb, alpha, depth = rasterize_torch(*args, np.eye(4), K, 32, 32, tile=8, checkpoint=ck)
        (rgb.sum() + alpha.sum() + 0.1 * depth.sum()).backward()
        grads.append([a.grad for a in args])
    for g0, g1 in zip(*grads):
        torch.testing.assert_close(g0, g1, rtol=1e-10, atol=1e-12)


def test_optimising_S_and_P_recovers_a_known_similarity():
    """Render an object at a known (S, P) in two views, then fit only S and P from a wrong start."""
    base, op, col = _box_object(200)
    target_pt = (0.1, 0.0, 3.0)
    cams = [
        Camera.from_fov(40.0, 24, 24, look_at(e, target_pt))
        for e in [(0.0, 0.4, -0.6), (1.5, 0.3, 0.5)]
    ]
    S_true, P_true = 1.2, np.array([0.1, -0.05, 3.0])

    def images(S, P):
        m, s, q = similarity_transform(*base, S, P)
        return [
            rasterize_torch(
                m, s, q, op, col, c.world_to_camera, c.intrinsics, 24, 24, (0.3, 0.3, 0.3)
            )[0]
            for c in cams
        ]

    targets = [x.detach() for x in images(T(S_true), T(P_true))]
    S = T(1.1, True)  # 8% off
    P = T(P_true + [0.03, 0.02, -0.08], True)  # 9 cm off
    opt = torch.optim.LBFGS([S, P], lr=1, max_iter=30, line_search_fn="strong_wolfe",
                            tolerance_grad=1e-14, tolerance_change=1e-16)  # fmt: skip

    def closure():
        opt.zero_grad()
        loss = sum(((x - y) ** 2).sum() for x, y in zip(images(S, P), targets))
        loss.backward()
        return loss

    opt.step(closure)
    assert abs(S.item() / S_true - 1) < 0.01
    assert np.abs(P.detach().numpy() - P_true).max() < 1e-3
