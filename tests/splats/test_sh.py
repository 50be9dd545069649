"""Spherical harmonics: rotating the coefficients, rotated scenes, and SH in the torch rasterizer."""

import numpy as np
import pytest
import torch

from cp4d_graph.splats import deform_splats, make_splats, render, transform_splats
from cp4d_graph.splats.model import quat_to_rotmat, rotmat_to_quat
from solvers.splats.raster_numba import rasterize
from solvers.splats.sh import eval_sh, rotate_sh, sh_rotation_matrix, view_colors

f64 = torch.float64
N_COEFF = {1: 3, 2: 8, 3: 15}


def random_rotations(rng, n):
    q = rng.normal(size=(n, 4))
    return quat_to_rotmat(q / np.linalg.norm(q, axis=1, keepdims=True))


def unit(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_rotated_sh_at_d_equals_original_at_RT_d(degree):
    rng = np.random.default_rng(degree)
    n = 50
    sh = rng.normal(size=(n, N_COEFF[degree], 3))
    d = unit(rng, n)
    R = random_rotations(rng, n)  # one rotation per Gaussian
    ref = eval_sh(sh, np.einsum("nji,nj->ni", R, d))
    assert np.abs(eval_sh(rotate_sh(sh, R), d) - ref).max() < 1e-10
    R0 = R[0]  # one rotation for all
    assert np.abs(eval_sh(rotate_sh(sh, R0), d) - eval_sh(sh, d @ R0)).max() < 1e-10
    # the basis is orthonormal, so D is orthogonal, composes like R, and never mixes degrees
    D = sh_rotation_matrix(R0, degree)
    np.testing.assert_allclose(D @ D.T, np.eye(D.shape[0]), atol=1e-12)
    np.testing.assert_allclose(
        sh_rotation_matrix(R[1] @ R0, degree), sh_rotation_matrix(R[1], degree) @ D, atol=1e-12
    )
    for lo, hi in ((0, 3), (3, 8), (8, 15))[:degree]:
        off = D[lo:hi].copy()
        off[:, lo:hi] = 0
        assert np.abs(off).max() < 1e-12
    if degree == 1:  # degree 1 is the direction itself: (-y, z, -x) rotates with R
        P = np.array([[0, -1, 0], [0, 0, 1], [-1, 0, 0]], float)
        np.testing.assert_allclose(D, P @ R0 @ P.T, atol=1e-12)


def sh_scene(scene, n=150, seed=4):
    m, s, q, o, c = scene(n, seed=seed, spread=0.8, smin=0.04, smax=0.15)
    rng = np.random.default_rng(seed)
    sh = rng.normal(0, 0.25, (n, 15, 3))
    return make_splats(m, s, q, o, c, sh=sh)


def test_rotated_scene_renders_like_the_original_from_the_rotated_camera(scene, cam64):
    ds = sh_scene(scene)
    rng = np.random.default_rng(5)
    R, t = random_rotations(rng, 1)[0], np.array([0.3, -0.2, 0.5])
    moved = transform_splats(ds, R=R, t=t)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    cam_moved = cam64.with_pose(cam64.world_to_camera @ np.linalg.inv(T))
    ref = render(ds, cam64)
    out = render(moved, cam_moved)
    for k in range(3):
        assert np.abs(out[k] - ref[k]).max() < 1e-9
    # the test can fail: the same motion without rotating the SH changes the image
    stale = moved.copy()
    stale["sh"] = ds["sh"]
    assert np.abs(render(stale, cam_moved).rgb - ref.rgb).max() > 0.05
    # a quaternion R gives the same, and a rigid F in deform_splats (the MPM path) too
    q_moved = transform_splats(ds, R=rotmat_to_quat(R), t=t)
    np.testing.assert_allclose(q_moved.sh.values, moved.sh.values, atol=1e-12)
    F = np.broadcast_to(R, (ds.sizes["gaussian"], 3, 3))
    rigid = deform_splats(ds, F, moved.position.values)
    np.testing.assert_allclose(rigid.sh.values, moved.sh.values, atol=1e-12)


def test_sh_keeps_its_dtype_and_identity_keeps_the_array(scene):
    ds = sh_scene(scene, n=5)
    ds32 = ds.assign(sh=ds.sh.astype(np.float32))
    assert transform_splats(ds32, R=random_rotations(np.random.default_rng(0), 1)[0]).sh.dtype == (
        np.float32
    )
    assert transform_splats(ds32, R=np.eye(3), t=(1, 0, 0)).sh.values is ds32.sh.values


# --- torch ------------------------------------------------------------------------------------


def objects_scene(scene, n, seed, degree, sh_sigma):
    m, s, q, o, c = scene(n, seed=seed, spread=0.6, smin=0.1, smax=0.25)
    rng = np.random.default_rng(seed)
    sh = rng.normal(0, sh_sigma, (n, N_COEFF[degree], 3))
    ids = rng.integers(-1, 2, n)
    return m, s, q, o, c, sh, ids


def T(x, grad=False):
    return torch.tensor(np.asarray(x), dtype=f64, requires_grad=grad)


@pytest.mark.parametrize("degree", [1, 3])
def test_torch_sh_with_rotated_objects_agrees_with_numba(scene, degree):
    from solvers.splats.raster_torch import (
        apply_object_transforms,
        object_rotations,
        rasterize_torch,
    )

    m, s, q, o, c, sh, ids = objects_scene(scene, 120, 8 + degree, degree, 0.3)
    rng = np.random.default_rng(degree)
    S, P = T([1.1, 0.9]), T(rng.normal(0, 0.1, (2, 3)))
    qo = T(np.c_[np.ones(2), rng.normal(0, 0.15, (2, 3))])  # a few degrees about the origin
    from cp4d_graph.splats import look_at

    V = look_at((0.4, -0.3, -0.2), (0, 0, 4), up=(0, -1, 0))
    K = np.array([40.0, 42.0, 19.5, 16.0])
    W, H = 40, 33
    m2, s2, q2 = apply_object_transforms(T(m), T(s), T(q), ids, S, P, qo)
    Rs = object_rotations(ids, qo)
    out = rasterize_torch(m2, s2, q2, T(o), T(c), V, K, W, H, (0.2, 0.1, 0.3), tile=8,
                          sh=T(sh), sh_rotations=Rs)  # fmt: skip
    # Numba path: rotate the coefficients themselves, evaluate per view, rasterize
    m2, s2, q2 = (x.numpy() for x in (m2, s2, q2))
    sh_world = rotate_sh(sh, Rs.numpy())
    cam_center = -V[:3, :3].T @ V[:3, 3]
    colors = view_colors(c, sh_world, m2, cam_center)
    ref = rasterize(m2, s2, q2, o, colors, V, K, W, H, (0.2, 0.1, 0.3), tile=8)
    assert ref[3] > 50  # most Gaussians visible
    for k in range(3):
        assert np.abs(out[k].detach().numpy() - ref[k]).max() < 1e-10
    # and both matter: without the SH, or without rotating it with the objects, the image differs
    plain = rasterize(m2, s2, q2, o, c, V, K, W, H, (0.2, 0.1, 0.3), tile=8)
    assert np.abs(plain[0] - ref[0]).max() > 0.05
    stale = rasterize(m2, s2, q2, o, view_colors(c, sh, m2, cam_center), V, K, W, H,
                      (0.2, 0.1, 0.3), tile=8)  # fmt: skip
    assert np.abs(stale[0] - ref[0]).max() > 0.02


def test_gradcheck_with_degree_1_sh_and_object_rotation(scene):
    from solvers.splats.raster_torch import (
        apply_object_transforms,
        object_rotations,
        rasterize_torch,
    )

    m, s, q, o, c, sh, ids = objects_scene(scene, 4, 3, 1, 0.05)
    ids = np.array([0, 0, 1, -1])
    c = np.full((4, 3), 0.5)  # colour + SH stays inside (0, 1), away from the clip
    V = np.eye(4)
    K = np.array([12.0, 12.0, 4.6, 4.4])
    base = [T(m), T(s), T(q)]

    def f(mean_shift, sh_, c_, qo):
        m2, s2, q2 = apply_object_transforms(base[0] + mean_shift, *base[1:], ids, S, P, qo)
        rgb, _, _ = rasterize_torch(m2, s2, q2, T(np.full(4, 0.5)), c_, V, K, 10, 9,
                                    (0.5, 0.5, 0.5), tile=4, sh=sh_,
                                    sh_rotations=object_rotations(ids, qo))  # fmt: skip
        return rgb

    S, P = T([1.05, 0.9]), T([[0.01, 0.0, 0.05], [-0.02, 0.03, 0.0]])
    qo = T([[0.99, 0.05, -0.1, 0.02], [1.0, 0.0, 0.1, 0.0]], True)
    args = (T(np.zeros((4, 3)), True), T(sh, True), T(c, True), qo)
    assert torch.autograd.gradcheck(f, args, eps=1e-6, atol=1e-5, rtol=1e-4)
    # the gradient really reaches the SH coefficients and the object rotation through them
    f(*args).sum().backward()
    assert args[1].grad.abs().max() > 1e-3 and qo.grad.abs().max() > 0


def test_bad_sh_shapes_are_named():
    from solvers.errors import ConfigError
    from solvers.splats.raster_torch import rasterize_torch

    with pytest.raises(ConfigError, match="4 coefficients per channel"):
        rotate_sh(np.zeros((2, 4, 3)), np.eye(3))
    with pytest.raises(ConfigError, match="R \\(3, 3\\) or \\(N, 3, 3\\)"):
        rotate_sh(np.zeros((2, 3, 3)), np.eye(3)[None].repeat(3, 0))
    z = torch.zeros(2, 3, dtype=f64)
    with pytest.raises(ConfigError, match="sh must have shape \\(2, n_coeff, 3\\)"):
        rasterize_torch(z, z + 0.1, torch.tensor([[1.0, 0, 0, 0]] * 2, dtype=f64),
                        torch.ones(2, dtype=f64), z, np.eye(4), [10.0, 10, 5, 5], 10, 10,
                        sh=torch.zeros(3, 3, 3, dtype=f64))  # fmt: skip
