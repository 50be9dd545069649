"""Finite differences and the chain rule of nodes/refine against analytic gradients."""

from __future__ import annotations

import numpy as np

from nodes.refine.fd import (
    Adam,
    FDCheck,
    central_derivatives,
    central_points,
    chain,
    fd_gradient,
    run_all,
)
from nodes.refine.theta import FIELDS, ThetaParam, apply_theta, theta_params


def test_fd_gradient_of_a_smooth_objective_matches_its_analytic_gradient_to_1_percent():
    def f(u):
        return float(np.sum(np.sin(u) * np.exp(u / 3.0)) + u[0] * u[1] ** 2)

    def grad(u):
        g = np.cos(u) * np.exp(u / 3.0) + np.sin(u) * np.exp(u / 3.0) / 3.0
        g[0] += u[1] ** 2
        g[1] += 2 * u[0] * u[1]
        return g

    u = np.array([0.3, -1.1, 2.0])
    est = fd_gradient(f, u, np.full(3, 0.05), workers=2)
    np.testing.assert_allclose(est, grad(u), rtol=1e-2)


def _blob_video(u, T=5, H=24, W=24):
    """A Gaussian blob whose centre and width follow u: a smooth stand-in for V(theta)."""
    t = np.arange(T)[:, None, None]
    y, x = np.mgrid[0:H, 0:W]
    y, x = y[None], x[None]
    cx = 8.0 + u[0] * t
    s = np.exp(u[1])
    g = np.exp(-((x - cx) ** 2 + (y - 12.0) ** 2) / (2 * s * s))
    return np.repeat(g[..., None], 3, axis=-1)


def test_chained_fd_gradient_of_a_video_loss_matches_autograd():
    import torch

    target = _blob_video(np.array([1.5, np.log(3.0)]))
    u = np.array([1.0, np.log(2.2)])
    h = np.array([1e-3, 1e-3])
    V = _blob_video(u)
    dLdV = 2.0 * (V - target) / V.size
    vals = [_blob_video(p) for p in central_points(u, h)]
    g_fd = chain(dLdV, central_derivatives(vals, h))

    ut = torch.tensor(u, requires_grad=True)
    T, H, W = 5, 24, 24
    t = torch.arange(T, dtype=torch.float64)[:, None, None]
    yy, xx = torch.meshgrid(
        torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij"
    )
    cx = 8.0 + ut[0] * t
    s = torch.exp(ut[1])
    gt = torch.exp(-((xx - cx) ** 2 + (yy - 12.0) ** 2) / (2 * s * s))
    Vt = gt[..., None].expand(T, H, W, 3)
    loss = torch.mean((Vt - torch.tensor(target)) ** 2)
    loss.backward()
    np.testing.assert_allclose(g_fd, ut.grad.numpy(), rtol=1e-2)


def test_fd_check_reports_the_truncation_error_of_a_cubic():
    # f = u^3: the central estimate at h has error h^2 exactly, at h/2 a quarter of it.
    u, h = np.array([1.0]), np.array([0.1])
    g_h = fd_gradient(lambda v: float(v[0] ** 3), u, h)
    g_h2 = fd_gradient(lambda v: float(v[0] ** 3), u, h / 2)
    np.testing.assert_allclose(g_h, 3.0 + 0.01, rtol=1e-12)
    np.testing.assert_allclose(g_h2, 3.0 + 0.0025, rtol=1e-12)
    np.testing.assert_allclose(FDCheck(g_h, g_h2).rel_error, 0.0075 / 3.0025, rtol=1e-9)


def test_adam_minimises_a_quadratic():
    opt = Adam(np.array([0.1, 0.1]))
    u = np.array([3.0, -2.0])
    for _ in range(300):
        u = opt.step(u, 2 * (u - np.array([0.5, 1.0])))
    np.testing.assert_allclose(u, [0.5, 1.0], atol=0.02)


def test_run_all_keeps_order_with_threads():
    pts = [np.array([float(i)]) for i in range(7)]
    assert run_all(lambda p: p[0] * 2, pts, workers=2) == [2.0 * i for i in range(7)]


def test_theta_maps_round_trip_and_stay_feasible():
    for f, (kind, lo, hi) in FIELDS.items():
        p = ThetaParam("a", f)
        v = lo + 0.37 * (hi - lo) if kind == "logit" else np.sqrt(lo * hi)
        assert abs(p.from_u(p.to_u(v)) - v) <= 1e-9 * max(abs(v), 1.0)
        assert lo <= p.from_u(1e3) <= hi and lo <= p.from_u(-1e3) <= hi
    mats = {
        "j": {"kind": "elastic", "E": 5e4, "nu": 0.3, "density": 1000.0},
        "b": {"kind": "rigid", "restitution": 0.5, "density": 1.0},
    }
    ps = theta_params(["j", "b"], mats, None)
    assert [p.label for p in ps] == ["j.E", "j.nu", "j.density", "b.restitution"]
    out = apply_theta(mats, ps[:1], np.array([np.log(1e5)]))
    assert abs(out["j"]["E"] - 1e5) < 1e-6 and mats["j"]["E"] == 5e4
