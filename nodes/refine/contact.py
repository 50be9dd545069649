"""dGamma for phantom contact: close the gap the solver's proxies leave between visible surfaces.

The solvers collide proxies (a rigid body's shape or hull, MPM particles on the grid),
while the camera sees Gaussians. Where the two disagree, the solver reports a collision
that the rendered Gaussians do not show (the paper's Fig. "offset_opt"). dGamma_i is a
constant translation of object i's rendered Gaussians relative to its simulated
trajectory (the physics is unchanged), chosen so that at contact the visible surfaces
touch.

Geometric criterion:
- an object's visible surface is its Gaussians at 2 sigma: along a unit normal n the
  Gaussian at x with covariance Sigma reaches x.n +- 2 sqrt(n^T Sigma n);
- a contact event is a frame where the object's centre of mass accelerates away from a
  receiver (the ground, a static object or another object) by more than half of gravity
  beyond gravity itself: a contact force acts (an impact or resting contact);
- at the first contact event, the receiver is the one with the smallest visible gap;
  dGamma = -n * (the smallest visible gap to that receiver over the clip), so the visible
  surfaces meet at their closest approach and never interpenetrate anywhere else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cp4d_graph.scene.geometry import rotation_matrix


@dataclass
class ContactReport:
    dGamma: np.ndarray  # (k, 3)
    receiver: list[str | None]  # per object: "ground", an object name, or None (no contact)
    first_contact_frame: np.ndarray  # (k,) -1 where none
    gap_before: np.ndarray  # (k,) smallest visible gap to the receiver over the clip [m]
    gap_after: np.ndarray  # (k,) the same after dGamma


def _support(pos, scale, rot, n) -> tuple[np.ndarray, np.ndarray]:
    """(x.n - 2 sigma_n, x.n + 2 sigma_n) per Gaussian."""
    from cp4d_graph.splats.model import quat_to_rotmat

    R = quat_to_rotmat(rot)  # (N, 3, 3)
    ln = np.einsum("nji,j->ni", R, n)  # n in each Gaussian's frame
    sig = np.sqrt(np.einsum("ni,ni->n", ln * ln, scale * scale))
    d = pos @ n
    return d - 2.0 * sig, d + 2.0 * sig


def object_gaussians(lift, sim, objects, t: int) -> list[tuple[np.ndarray, ...] | None]:
    """Per object, its world Gaussians (position, scale, rotation) at frame t (no dGamma)."""
    from nodes.refine.video import empty_compose
    from nodes.render import FrameBuilder

    fb = FrameBuilder(lift, sim, empty_compose(objects, sim), objects)
    solver = sim["solver"].values
    out: list[tuple[np.ndarray, ...] | None] = []
    x = sim["position"].isel(time=t).values if "position" in sim else None
    for j in range(len(objects)):
        if solver[j] == "rigid":
            ds = fb.body(t, j)
            out.append((ds["position"].values, ds["scale"].values, ds["rotation"].values))
        elif solver[j] in ("mpm", "pbd") and x is not None:
            sel = np.flatnonzero(sim["particle_object"].values == j)
            p = x[sel]
            live = np.isfinite(p).all(axis=1)
            li = sim["particle_lift_index"].values[sel][live]
            sc = np.where(
                (li >= 0)[:, None],
                lift["particle_scale"].values[np.maximum(li, 0)],
                0.6 * float(lift["spacing"].values[j]),
            )
            if solver[j] == "mpm" and "F" in sim:  # stretch: the largest singular value of F
                F = sim["F"].isel(time=t).values[sel][live]
                sc = sc * np.linalg.norm(F, ord=2, axis=(1, 2))[:, None]
            out.append((p[live], sc, np.tile([1.0, 0, 0, 0], (int(live.sum()), 1))))
        elif solver[j] == "static":
            sel = np.flatnonzero(lift["gaussian_object"].values == j)
            R = rotation_matrix(sim["orientation"].values[0, j])
            pos = lift["position"].values[sel] @ R.T + sim["com"].values[0, j]
            from cp4d_graph.splats.model import quat_multiply

            q = quat_multiply(
                sim["orientation"].values[0, j][None, :], lift["rotation"].values[sel]
            )
            out.append((pos, lift["scale"].values[sel], q))
        else:
            out.append(None)
    return out


def _gap(a, b, n) -> float:
    """Visible gap from b up to a along n (a above b): min(a's low side) - max(b's high side)."""
    lo_a, _ = _support(*a, n)
    _, hi_b = _support(*b, n)
    return float(lo_a.min() - hi_b.max())


@dataclass
class _Clip:
    """Per-frame visible surfaces and centres of mass of every object."""

    frames: list
    com: np.ndarray
    up: np.ndarray
    ground_height: float | None

    def normal(self, t: int, j: int, m: int | None) -> np.ndarray:
        """Unit normal from receiver m (None: the ground) towards object j at frame t."""
        if m is None:
            return self.up
        d = self.com[t, j] - self.com[t, m]
        nd = np.linalg.norm(d)
        return d / nd if nd > 1e-12 else self.up

    def gap(self, t: int, j: int, m: int | None, shift=None) -> float:
        """Visible gap between object j (moved by ``shift``) and receiver m at frame t."""
        a = self.frames[t][j]
        if a is None or not len(a[0]):
            return np.inf
        if shift is not None:
            a = (a[0] + shift, a[1], a[2])
        if m is None:
            lo, _ = _support(*a, self.up)
            return float(lo.min() - self.ground_height)
        b = self.frames[t][m]
        if b is None or not len(b[0]):
            return np.inf
        return _gap(a, b, self.normal(t, j, m))


def phantom_contact(
    lift, sim, objects, gravity, ground_height: float | None, fps: int
) -> ContactReport:
    """dGamma per object by the geometric criterion (module docstring)."""
    k = len(objects)
    solver = sim["solver"].values
    T = sim.sizes["time"]
    g = np.asarray(gravity, float)
    gmag = float(np.linalg.norm(g)) or 9.81
    com, vel = sim["com"].values, sim["velocity"].values
    acc = np.gradient(vel, 1.0 / fps, axis=0)  # (T, k, 3)
    up = -g / gmag if np.linalg.norm(g) > 0 else np.array([0.0, 1.0, 0.0])
    clip = _Clip(
        [object_gaussians(lift, sim, objects, t) for t in range(T)], com, up, ground_height
    )
    dG = np.zeros((k, 3))
    receiver: list[str | None] = [None] * k
    first = np.full(k, -1)
    before = np.full(k, np.nan)
    after = np.full(k, np.nan)
    for j in range(k):
        if solver[j] in ("static", "pbd") or clip.frames[0][j] is None:
            continue
        cands: list[tuple[str, int | None]] = (
            [("ground", None)] if ground_height is not None else []
        )
        cands += [(objects[m], m) for m in range(k) if m != j and clip.frames[0][m] is not None]
        for t in range(T):
            if not np.isfinite(com[t, j]).all():
                continue
            best = None
            for label, m in cands:
                push = float((acc[t, j] - g) @ clip.normal(t, j, m))
                if push > 0.5 * gmag:  # a contact force acts: impact or resting contact
                    gp = clip.gap(t, j, m)
                    if best is None or gp < best[0]:
                        best = (gp, label, m)
            if best is None:
                continue
            first[j], receiver[j], m = t, best[1], best[2]
            gaps = [clip.gap(s, j, m) for s in range(T)]
            i = int(np.argmin(gaps))
            before[j] = gaps[i]
            dG[j] = -gaps[i] * clip.normal(i, j, m)
            after[j] = min(clip.gap(s, j, m, dG[j]) for s in range(T))
            break
    return ContactReport(dG, receiver, first, before, after)
