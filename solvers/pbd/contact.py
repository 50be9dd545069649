"""Fluid particles against the shared colliders (solvers.colliders): projection and response.

Particles are spheres of radius r: a particle is in contact when the signed distance phi of
its centre is below r, and projection moves it to phi = r along the collider normal, so no
particle centre ever ends up closer than r to (or inside) a collider. Moving rigid bodies are
one-way: their poses for the end of the substep come from a PoseTrack (or set_pose by the
caller), and the response works in the body's frame (its surface velocity).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from solvers.colliders import PoseTrack, query, respond_velocity
from solvers.errors import ConfigError


@njit(cache=True, nogil=True, parallel=True)
def project(xs, r, lo, hi, planes, fields, data, poses, cphi, cn):
    """Push x* out of every collider to phi >= r, then clamp into [lo, hi]; store phi and n."""
    n = xs.shape[0]
    for i in prange(n):
        x, y, z = xs[i, 0], xs[i, 1], xs[i, 2]
        phi = np.inf
        nx = 0.0
        ny = 1.0
        nz = 0.0
        # two passes resolve a particle wedged between two colliders
        for _ in range(2):
            phi, nx, ny, nz, _vx, _vy, _vz, _mu, _e, _c, _k = query(
                x, y, z, planes, fields, data, poses
            )
            if phi < r:
                d = r - phi
                x += d * nx
                y += d * ny
                z += d * nz
                phi = r
            else:
                break
        x = min(max(x, lo[0]), hi[0])
        y = min(max(y, lo[1]), hi[1])
        z = min(max(z, lo[2]), hi[2])
        xs[i, 0], xs[i, 1], xs[i, 2] = x, y, z
        cphi[i] = phi
        cn[i, 0], cn[i, 1], cn[i, 2] = nx, ny, nz


@njit(cache=True, nogil=True, parallel=True)
def respond(xs, v, v_pred, r, planes, fields, data, poses):
    """Velocity response of the particles in contact (phi <= r + small): the collider's
    boundary condition (sticky / slip / separate + Coulomb) on the relative velocity, and
    restitution e on the approaching normal speed of the predicted velocity."""
    n = xs.shape[0]
    tol = 1e-3 * r
    for i in prange(n):
        phi, nx, ny, nz, cvx, cvy, cvz, mu, e, cond, k = query(
            xs[i, 0], xs[i, 1], xs[i, 2], planes, fields, data, poses
        )
        if k < 0 or phi > r + tol:
            continue
        vx, vy, vz = respond_velocity(
            v[i, 0], v[i, 1], v[i, 2], nx, ny, nz, cvx, cvy, cvz, mu, cond
        )
        if e > 0.0 and cond != 0:
            vn_pred = (
                (v_pred[i, 0] - cvx) * nx + (v_pred[i, 1] - cvy) * ny + (v_pred[i, 2] - cvz) * nz
            )
            if vn_pred < 0.0:
                vn = (vx - cvx) * nx + (vy - cvy) * ny + (vz - cvz) * nz
                dv = -e * vn_pred - vn
                vx += dv * nx
                vy += dv * ny
                vz += dv * nz
        v[i, 0], v[i, 1], v[i, 2] = vx, vy, vz


class ColliderContact:
    """The colliders of one fluid: packed arrays, the pose track, per-particle contact state."""

    def __init__(
        self,
        colliders,
        r: float,
        pose_track: PoseTrack | None,
        pose_fields=None,
        lo=None,
        hi=None,
        capacity: int = 0,
    ) -> None:
        self.c = colliders
        self.arr = colliders.pack()
        self.r = float(r)
        self.track = pose_track
        n_fields = self.arr.fields.shape[0]
        if pose_track is not None:
            if pose_fields is None:
                pose_fields = list(range(n_fields))
            pose_fields = [int(k) for k in pose_fields]
            if len(pose_fields) != pose_track.n_bodies:
                raise ConfigError(
                    f"pose_track has {pose_track.n_bodies} bodies but pose_fields names {len(pose_fields)}"
                    f" collider fields (the colliders hold {n_fields}); pass pose_fields=[field index per body]"
                )
            if any(k < 0 or k >= n_fields for k in pose_fields):
                raise ConfigError(
                    f"pose_fields {pose_fields} must index the {n_fields} collider fields"
                )
        self.pose_fields = pose_fields
        self.lo = np.asarray(lo, float)
        self.hi = np.asarray(hi, float)
        self.phi = np.full(capacity, np.inf)
        self.n = np.zeros((capacity, 3))

    def set_time(self, t: float) -> None:
        """Poses of the moving bodies at time t (end of the coming substep)."""
        if self.track is not None:
            self.c.set_poses(self.pose_fields, self.track.sample(t))

    def project(self, xs: np.ndarray) -> None:
        a = self.arr
        m = len(xs)
        project(
            xs,
            self.r,
            self.lo,
            self.hi,
            a.planes,
            a.fields,
            a.data,
            a.poses,
            self.phi[:m],
            self.n[:m],
        )

    def respond(self, xs: np.ndarray, v: np.ndarray, v_pred: np.ndarray) -> None:
        a = self.arr
        respond(xs, v, v_pred, self.r, a.planes, a.fields, a.data, a.poses)
