"""Fast paths of the substep must not change what it computes."""

import numpy as np

import solvers.rigid.kernels as k
from solvers.colliders import Colliders, query
from solvers.rigid import Body, World


def _reference_contacts(w, i, planes, fields, data, poses, dt, skin, speed):
    """Every static contact of body i by querying each particle (no culling)."""
    S, R = w.S, w.R
    out = []
    reach = skin + speed * dt
    for p in range(w.poff[i], w.poff[i] + w.K[i, k.K_NPLANE]):
        r = [float(x) for x in w.ppos[p]]
        # the kernel's arithmetic, term by term, so that the distances agree to the bit
        o = [R[i, a, 0] * r[0] + R[i, a, 1] * r[1] + R[i, a, 2] * r[2] for a in range(3)]
        x = [S[i, a] + o[a] for a in range(3)]
        phi, nx, ny, nz, cvx, cvy, cvz, *_ = query(*x, planes, fields, data, poses)
        phi -= w.prad[p]
        if phi > reach:
            continue
        rax, ray, raz = o[0] - nx * w.prad[p], o[1] - ny * w.prad[p], o[2] - nz * w.prad[p]
        vax = S[i, 7] + S[i, 11] * raz - S[i, 12] * ray
        vay = S[i, 8] + S[i, 12] * rax - S[i, 10] * raz
        vaz = S[i, 9] + S[i, 10] * ray - S[i, 11] * rax
        vn = (vax - cvx) * nx + (vay - cvy) * ny + (vaz - cvz) * nz
        if phi < skin + max(0.0, -vn) * dt:
            out.append((p, phi))
    return out


def test_plane_culling_keeps_exactly_the_contacts_query_makes():
    c = Colliders()
    c.add_plane((0, 0, 0), (0, 1, 0), friction=0.5, name="ground")
    c.add_box_walls((-0.3, -1.0, -0.3), (0.3, 2.0, 0.3), name="wall")  # 7 planes
    w = World(colliders=c)
    w.add(Body.box((0.1, 0.05, 0.02), mass=1.0))
    w.add(Body.cylinder(0.05, 0.04, mass=1.0))
    w._pack()
    ca = c.pack()
    rng = np.random.default_rng(3)
    dt, skin = 1e-3, w.prm[k.P_SKIN]
    ci = np.zeros((256, 3), dtype=np.int64)
    cf = np.zeros((256, k.NCF))
    cull_d = np.empty(k._MAX_CULL_PLANES)
    cull_n = np.empty((k._MAX_CULL_PLANES, 3))
    n_contacts = 0
    for trial in range(400):
        q = rng.normal(size=4)
        for i in range(2):
            w.S[i, 3:7] = q / np.linalg.norm(q)
            w.S[i, 0:3] = rng.uniform(-0.25, 0.25, 3) * (1, 0, 1) + (0, rng.uniform(0.0, 0.15), 0)
            w.S[i, 7:13] = rng.normal(size=6) * (0.5 if trial % 4 == 2 else 0.0)
            if trial % 2:  # falling straight down: the speculative reach is the cull's reach
                w.S[i, 8] = -rng.uniform(0.1, 2.0)
            k.quat_to_matrix(w.S, i, w.R)
            speed = float(
                np.linalg.norm(w.S[i, 7:10]) + np.linalg.norm(w.S[i, 10:13]) * w.F[i, k.F_RB]
            )
            if trial % 2:
                # the lowest particle within round-off of the reach: the cull's edge case
                o = w.R[i] @ w.ppos[w.poff[i] : w.poff[i + 1]].T
                p0 = int(np.argmin(o[1] - w.prad[w.poff[i] : w.poff[i + 1]]))
                low = w.S[i, 1] + o[1, p0] - w.prad[w.poff[i] + p0]
                w.S[i, 1] += skin + speed * dt - low + rng.choice([-1e-15, -1e-16, 0.0, 1e-15])
            nc = k._static_contacts(
                i, w.S, w.R, w.F, w.K, w.poff, w.ppos, w.prad, *ca, dt, skin, speed, ci, cf, 0,
                cull_d, cull_n,
            )  # fmt: skip
            ref = _reference_contacts(w, i, *ca, dt, skin, speed)
            assert [(int(ci[j, 2]), cf[j, k.C_PHI]) for j in range(nc)] == ref
            n_contacts += nc
    assert n_contacts > 100  # the poses do make contacts


def test_box_corners_are_its_deepest_points_against_any_plane():
    """Why a box meets planes with its 8 corners only (Shape.n_plane): no edge sample is
    ever deeper than the deepest corner, whatever the pose and the plane."""
    b = Body.box((0.1, 0.05, 0.02), mass=1.0, edge_spacing=0.01).shape
    assert b.n_plane == 8 and b.n_static > 8
    rng = np.random.default_rng(5)
    for _ in range(500):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        n = rng.normal(size=3)
        d = (b.particles[: b.n_static] @ R.T) @ (n / np.linalg.norm(n))
        assert d[:8].min() <= d.min() + 1e-15
