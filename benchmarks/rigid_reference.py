"""cp4d rigid solver side by side with PyBullet and MuJoCo (the optional [bench] extras).

Same scenes in every engine, one run, one table:
  bounce   ball r=0.1, e=0.8, dropped with its bottom at 1 m: apexes 1 and 2 (analytic 0.640 / 0.4096 m)
  slide    box half 0.1 m, mu=0.5, v0=2 m/s: stopping distance (analytic v0^2/(2 mu g) = 0.4077 m)
  incline  box on a 20 deg (holds, mu=0.5) and a 35 deg (slides) slope, as tilted gravity:
           displacement after 1 s (analytic 0 and a t^2/2 with a = g(sin - mu cos))
  cradle   5 balls r=0.05 with 1 mm gaps, e=1, no gravity, the first at 1 m/s:
           final velocities of balls 1 and 5 (analytic 0 and 1)
  spin     torque-free body, I = (1, 2, 3), near the intermediate axis, 20 s:
           max relative drift of energy and |L| (analytic 0)
  100      the anchor's 100 bodies (50 spheres, 50 boxes) dropped on a plane, dt = 1/240,
           2400 steps: body-steps/s, median of 3 (after one warm-up run)
PyBullet and MuJoCo are set up as in ../shared/anchors/rigid_anchor.py (z up there, y up here).
MuJoCo has no restitution: the bounce uses the anchor's tuned spring-damper (zeta for e = 0.8),
the cradle the same with e = 1 (zeta = 0).

Run:  python benchmarks/rigid_reference.py [--json out.json] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from solvers.colliders import Colliders  # noqa: E402
from solvers.rigid import Body, MassProperties, World, box_shape  # noqa: E402

G = 9.81
DT = 1.0 / 240.0


def apexes(zs, n=2):
    zs = np.asarray(zs)
    # after the first impact: the first local minimum (a speculative contact may bounce a
    # body before it gets within 1 cm, so no height threshold)
    first = next(i for i in range(1, len(zs) - 1) if zs[i] <= zs[i - 1] and zs[i] < zs[i + 1])
    idx = [
        i
        for i in range(1, len(zs) - 1)
        if zs[i] >= zs[i - 1] and zs[i] > zs[i + 1] and zs[i] > 0.05
    ]
    return [float(zs[i]) for i in idx if i > first][:n]


def layout():
    out = []
    for i in range(10):
        for j in range(10):
            k = 10 * i + j
            h = 0.5 + 0.2 * ((i + 2 * j) % 5)
            out.append(("sphere" if k % 2 == 0 else "box", (i - 4.5) * 0.35, (j - 4.5) * 0.35, h))
    return out


def drift(x):
    x = np.asarray(x, dtype=float)
    return float(np.abs(x / x[0] - 1).max())


# ------------------------------------------------------------------------------- cp4d
def ground(mu=0.5, e=0.0):
    c = Colliders()
    c.add_plane((0, 0, 0), (0, 1, 0), friction=mu, restitution=e)
    return c


def ours_bounce(max_dt):
    w = World(colliders=ground(), max_dt=max_dt)
    w.add(Body.sphere(0.1, mass=1.0, restitution=0.8, position=(0, 1.1, 0)))
    r = w.run(int(4 * 240), 240)
    return apexes(r.position[:, 0, 1] - 0.1)


def ours_slide(max_dt):
    w = World(colliders=ground(0.5), max_dt=max_dt)
    w.add(Body.box((0.1,) * 3, mass=1.0, friction=0.5, position=(0, 0.1, 0), can_sleep=False))
    w.run(120, 240)
    x0 = w.state()[0, 0]
    w.set_velocity(0, velocity=(2.0, 0, 0))
    r = w.run(480, 240)
    stop = np.flatnonzero(np.abs(r.velocity[:, 0, 0]) < 1e-3)
    return float(r.position[-1, 0, 0] - x0), float(r.times[stop[0]] - r.times[0]) if len(
        stop
    ) else None


def ours_incline(theta, max_dt):
    g = (G * math.sin(theta), -G * math.cos(theta), 0.0)
    w = World(colliders=ground(0.5), gravity=g, max_dt=max_dt)
    w.add(Body.box((0.1,) * 3, mass=1.0, friction=0.5, position=(0, 0.1, 0), can_sleep=False))
    r = w.run(240, 240)
    return float(r.position[-1, 0, 0] - r.position[0, 0, 0])


def ours_cradle(max_dt):
    w = World(gravity=(0, 0, 0), max_dt=max_dt)
    for i in range(5):
        x = i * 0.101 - (0.2 if i == 0 else 0.0)
        w.add(
            Body.sphere(
                0.05,
                mass=0.1,
                restitution=1.0,
                position=(x, 0, 0),
                velocity=(1.0 if i == 0 else 0, 0, 0),
            )
        )
    r = w.run(240, 240)
    return float(r.velocity[-1, 0, 0]), float(r.velocity[-1, 4, 0])


def ours_spin(max_dt):
    w = World(gravity=(0, 0, 0), max_dt=max_dt)
    mp = MassProperties(1.0, np.zeros(3), np.diag([1.0, 2.0, 3.0]))
    w.add(
        Body.from_mass_properties(
            mp, box_shape((0.1,) * 3), angular_velocity=(0.05, 5.0, 0.05), can_sleep=False
        )
    )
    r = w.run(20 * 60, 60)
    return drift(r.kinetic_energy), drift(np.linalg.norm(r.angular_momentum, axis=1))


def ours_hundred(can_sleep=True):
    w = World(colliders=ground(0.5), max_dt=DT)
    for kind, x, z, h in layout():
        kw = dict(mass=1.0, position=(x, h, z), can_sleep=can_sleep)
        w.add(Body.sphere(0.1, **kw) if kind == "sphere" else Body.box((0.1,) * 3, **kw))
    t = time.perf_counter()
    r = w.run(2400, 240)
    t = time.perf_counter() - t
    assert (r.substeps[1:] == 1).all()  # the same dt as the others
    return t, float(r.position[-1, :, 1].mean()), float(r.max_penetration.max())


# ------------------------------------------------------------------------------- PyBullet
def pybullet_suite(quick):
    import pybullet as p

    def world(grav=(0, 0, -G)):
        cid = p.connect(p.DIRECT)
        p.setGravity(*grav, physicsClientId=cid)
        p.setTimeStep(DT, physicsClientId=cid)
        plane = p.createMultiBody(
            0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid
        )
        return cid, plane

    def pos(b, cid):
        return p.getBasePositionAndOrientation(b, physicsClientId=cid)[0]

    out = {}
    cid, plane = world()
    p.changeDynamics(plane, -1, restitution=1.0, physicsClientId=cid)
    b = p.createMultiBody(
        1.0,
        p.createCollisionShape(p.GEOM_SPHERE, radius=0.1, physicsClientId=cid),
        basePosition=[0, 0, 1.1],
        physicsClientId=cid,
    )
    p.changeDynamics(b, -1, restitution=0.8, linearDamping=0, angularDamping=0, physicsClientId=cid)
    zs = []
    for _ in range(int(4 / DT)):
        p.stepSimulation(physicsClientId=cid)
        zs.append(pos(b, cid)[2] - 0.1)
    out["bounce"] = apexes(zs)
    p.disconnect(cid)

    def box_on_plane(grav):
        cid, plane = world(grav)
        p.changeDynamics(plane, -1, lateralFriction=1.0, physicsClientId=cid)
        b = p.createMultiBody(
            1.0,
            p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.1] * 3, physicsClientId=cid),
            basePosition=[0, 0, 0.1],
            physicsClientId=cid,
        )
        p.changeDynamics(
            b, -1, lateralFriction=0.5, linearDamping=0, angularDamping=0, physicsClientId=cid
        )
        return cid, b

    cid, b = box_on_plane((0, 0, -G))
    for _ in range(120):
        p.stepSimulation(physicsClientId=cid)
    x0 = pos(b, cid)[0]
    p.resetBaseVelocity(b, [2.0, 0, 0], [0, 0, 0], physicsClientId=cid)
    tstop = None
    for n in range(int(2 / DT)):
        p.stepSimulation(physicsClientId=cid)
        if tstop is None and abs(p.getBaseVelocity(b, physicsClientId=cid)[0][0]) < 1e-3:
            tstop = (n + 1) * DT
    out["slide"] = (pos(b, cid)[0] - x0, tstop)
    p.disconnect(cid)

    out["incline"] = []
    for th in (math.radians(20), math.radians(35)):
        cid, b = box_on_plane((G * math.sin(th), 0, -G * math.cos(th)))
        x0 = pos(b, cid)[0]
        for _ in range(240):
            p.stepSimulation(physicsClientId=cid)
        out["incline"].append(pos(b, cid)[0] - x0)
        p.disconnect(cid)

    cid, _ = world((0, 0, 0))
    balls = []
    for i in range(5):
        x = i * 0.101 - (0.2 if i == 0 else 0.0)
        bb = p.createMultiBody(
            0.1,
            p.createCollisionShape(p.GEOM_SPHERE, radius=0.05, physicsClientId=cid),
            basePosition=[x, 0, 1.0],
            physicsClientId=cid,
        )
        p.changeDynamics(
            bb,
            -1,
            restitution=1.0,
            linearDamping=0,
            angularDamping=0,
            lateralFriction=0,
            physicsClientId=cid,
        )
        balls.append(bb)
    p.resetBaseVelocity(balls[0], [1.0, 0, 0], [0, 0, 0], physicsClientId=cid)
    for _ in range(240):
        p.stepSimulation(physicsClientId=cid)
    out["cradle"] = (
        p.getBaseVelocity(balls[0], physicsClientId=cid)[0][0],
        p.getBaseVelocity(balls[4], physicsClientId=cid)[0][0],
    )
    p.disconnect(cid)

    cid, _ = world((0, 0, 0))
    bb = p.createMultiBody(
        1.0,
        p.createCollisionShape(p.GEOM_SPHERE, radius=0.05, physicsClientId=cid),
        basePosition=[0, 0, 5],
        physicsClientId=cid,
    )
    p.changeDynamics(
        bb,
        -1,
        localInertiaDiagonal=[1.0, 2.0, 3.0],
        linearDamping=0,
        angularDamping=0,
        physicsClientId=cid,
    )
    p.resetBaseVelocity(bb, [0, 0, 0], [0.05, 5.0, 0.05], physicsClientId=cid)
    E, L = [], []
    inertia = np.diag([1.0, 2.0, 3.0])
    for n in range(int(20 / DT)):
        p.stepSimulation(physicsClientId=cid)
        if n % 4 == 0:
            q = p.getBasePositionAndOrientation(bb, physicsClientId=cid)[1]
            R = np.array(p.getMatrixFromQuaternion(q)).reshape(3, 3)
            wb = R.T @ np.array(p.getBaseVelocity(bb, physicsClientId=cid)[1])
            E.append(0.5 * wb @ inertia @ wb)
            L.append(np.linalg.norm(inertia @ wb))
    out["spin"] = (drift(E), drift(L))
    p.disconnect(cid)

    def hundred():
        cid, _ = world()
        sph = p.createCollisionShape(p.GEOM_SPHERE, radius=0.1, physicsClientId=cid)
        box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.1] * 3, physicsClientId=cid)
        for kind, x, y, z in layout():
            b = p.createMultiBody(
                1.0, sph if kind == "sphere" else box, basePosition=[x, y, z], physicsClientId=cid
            )
            p.changeDynamics(b, -1, linearDamping=0, angularDamping=0, physicsClientId=cid)
        t = time.perf_counter()
        for _ in range(2400):
            p.stepSimulation(physicsClientId=cid)
        t = time.perf_counter() - t
        p.disconnect(cid)
        return t

    out["hundred_s"] = [hundred() for _ in range(1 if quick else 3)]
    out["version"] = f"pybullet API {p.getAPIVersion()}"
    return out


# ------------------------------------------------------------------------------- MuJoCo
def mujoco_suite(quick):
    import mujoco

    def model(body_xml, opt="", gravity=f"0 0 -{G}"):
        xml = (
            f'<mujoco><option timestep="{DT}" gravity="{gravity}" {opt}/><worldbody>'
            f'<geom name="floor" type="plane" size="0 0 1" friction="0.5 0.005 0.0001"/>{body_xml}</worldbody></mujoco>'
        )
        return mujoco.MjModel.from_xml_string(xml)

    def spring(e, omega=75.0):
        zeta = 0.0 if e >= 1.0 else -math.log(e) / math.sqrt(math.pi**2 + math.log(e) ** 2)
        return omega**2, 2 * zeta * omega

    out = {}
    k, b = spring(0.8)
    m = model(
        f'<body pos="0 0 1.1"><freejoint/><geom type="sphere" size="0.1" mass="1" solref="-{k} -{b}" solimp="0.99 0.99 0.001"/></body>'
    )
    fl = m.geom("floor").id
    m.geom_solref[fl] = [-k, -b]
    m.geom_solimp[fl, :3] = [0.99, 0.99, 0.001]
    d = mujoco.MjData(m)
    zs = []
    for _ in range(int(4 / DT)):
        mujoco.mj_step(m, d)
        zs.append(d.qpos[2] - 0.1)
    out["bounce"] = apexes(zs)

    box = '<body pos="0 0 0.1"><freejoint/><geom type="box" size="0.1 0.1 0.1" mass="1" friction="0.5 0.005 0.0001"/></body>'
    m = model(box)
    d = mujoco.MjData(m)
    for _ in range(120):
        mujoco.mj_step(m, d)
    x0 = d.qpos[0]
    d.qvel[:] = 0
    d.qvel[0] = 2.0
    tstop = None
    for n in range(int(2 / DT)):
        mujoco.mj_step(m, d)
        if tstop is None and abs(d.qvel[0]) < 1e-3:
            tstop = (n + 1) * DT
    out["slide"] = (float(d.qpos[0] - x0), tstop)

    out["incline"] = []
    for th in (math.radians(20), math.radians(35)):
        m = model(box, gravity=f"{G * math.sin(th)} 0 {-G * math.cos(th)}")
        d = mujoco.MjData(m)
        for _ in range(240):
            mujoco.mj_step(m, d)
        out["incline"].append(float(d.qpos[0]))

    k, b = spring(1.0)
    balls = "".join(
        f'<body pos="{i * 0.101 - (0.2 if i == 0 else 0.0)} 0 1"><freejoint/><geom type="sphere" size="0.05" mass="0.1" '
        f'friction="0 0 0" solref="-{k} -{b}" solimp="0.99 0.99 0.001"/></body>'
        for i in range(5)
    )
    m = model(balls, gravity="0 0 0")
    d = mujoco.MjData(m)
    d.qvel[0] = 1.0
    for _ in range(240):
        mujoco.mj_step(m, d)
    out["cradle"] = (float(d.qvel[0]), float(d.qvel[24]))

    m = model(
        '<body pos="0 0 5"><freejoint/><inertial pos="0 0 0" mass="1" diaginertia="1 2 3"/>'
        '<geom type="sphere" size="0.05" contype="0" conaffinity="0"/></body>',
        gravity="0 0 0",
    )
    d = mujoco.MjData(m)
    d.qvel[3:6] = [0.05, 5.0, 0.05]  # body-frame angular velocity for a free joint
    inertia = np.array([1.0, 2.0, 3.0])
    E, L = [], []
    for n in range(int(20 / DT)):
        mujoco.mj_step(m, d)
        if n % 4 == 0:
            wb = d.qvel[3:6]
            E.append(0.5 * (inertia * wb * wb).sum())
            L.append(np.linalg.norm(inertia * wb))
    out["spin"] = (drift(E), drift(L))

    def hundred():
        bx = ""
        for n, (kind, x, y, z) in enumerate(layout()):
            geom = (
                '<geom type="sphere" size="0.1" mass="1"/>'
                if kind == "sphere"
                else '<geom type="box" size="0.1 0.1 0.1" mass="1"/>'
            )
            bx += f'<body name="b{n}" pos="{x} {y} {z}"><freejoint/>{geom}</body>'
        m = model(bx)
        d = mujoco.MjData(m)
        t = time.perf_counter()
        for _ in range(2400):
            mujoco.mj_step(m, d)
        return time.perf_counter() - t

    out["hundred_s"] = [hundred() for _ in range(1 if quick else 3)]
    out["version"] = f"mujoco {mujoco.__version__}"
    return out


def ours_suite(quick, max_dt):
    out = {
        "bounce": ours_bounce(max_dt),
        "slide": ours_slide(max_dt),
        "incline": [ours_incline(math.radians(20), max_dt), ours_incline(math.radians(35), max_dt)],
        "cradle": ours_cradle(max_dt),
        "spin": ours_spin(max_dt),
    }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--json", type=Path, help="also write the raw numbers here")
    ap.add_argument(
        "--quick", action="store_true", help="one timed run of the 100-body scene instead of 3"
    )
    args = ap.parse_args()

    ours_hundred()  # JIT warm-up (cached after the first run)
    res = {"cp4d dt=1ms": ours_suite(args.quick, 1e-3), "cp4d dt=1/240": ours_suite(args.quick, DT)}
    res["cp4d dt=1ms"]["hundred_s"] = None
    runs = [ours_hundred() for _ in range(1 if args.quick else 3)]
    res["cp4d dt=1/240"]["hundred_s"] = [r[0] for r in runs]
    n_awake = 1 if args.quick else 3
    res["cp4d dt=1/240"]["hundred_awake_s"] = [ours_hundred(False)[0] for _ in range(n_awake)]
    res["cp4d dt=1/240"]["hundred_final"] = {
        "mean_height": runs[0][1],
        "max_penetration": runs[0][2],
    }
    res["cp4d dt=1/240"]["version"] = "cp4d (this repo)"
    res["cp4d dt=1ms"]["version"] = "cp4d (this repo)"
    for name, suite in (("PyBullet", pybullet_suite), ("MuJoCo", mujoco_suite)):
        try:
            res[name] = suite(args.quick)
        except ImportError as e:  # optional [bench] extras
            res[name] = {"error": f"not installed ({e})"}

    a = 0.5 * G * (math.sin(math.radians(35)) - 0.5 * math.cos(math.radians(35)))
    print("| scene | analytic | " + " | ".join(res) + " |")
    print("|---|---|" + "---|" * len(res))

    def row(label, analytic, fn):
        cells = []
        for r in res.values():
            try:
                cells.append(fn(r))
            except (KeyError, TypeError, IndexError):
                cells.append("n/a")
        print(f"| {label} | {analytic} | " + " | ".join(cells) + " |")

    row(
        "bounce apex 1 / 2 (m)",
        "0.640 / 0.410",
        lambda r: f"{r['bounce'][0]:.3f} / {r['bounce'][1]:.3f}",
    )
    row(
        "slide distance (m) / stop (s)",
        "0.408 / 0.408",
        lambda r: f"{r['slide'][0]:.4f} / {r['slide'][1]:.3f}",
    )
    row("incline 20 deg, 1 s (m)", "0", lambda r: f"{r['incline'][0]:.2e}")
    row("incline 35 deg, 1 s (m)", f"{a:.4f}", lambda r: f"{r['incline'][1]:.4f}")
    row("cradle v1 / v5 (m/s)", "0 / 1", lambda r: f"{r['cradle'][0]:.3f} / {r['cradle'][1]:.3f}")
    row(
        "spin 20 s: max drift E / abs(L)",
        "0 / 0",
        lambda r: f"{r['spin'][0]:.1e} / {r['spin'][1]:.1e}",
    )
    row(
        "100 bodies, dt 1/240: body-steps/s",
        "-",
        lambda r: f"{100 * 2400 / statistics.median(r['hundred_s']) / 1e3:.0f}k",
    )
    row(
        "  the same, sleeping off",
        "-",
        lambda r: f"{100 * 2400 / statistics.median(r['hundred_awake_s']) / 1e3:.0f}k",
    )
    ref = res.get("PyBullet", {}).get("hundred_s")
    if ref:
        ours = 100 * 2400 / statistics.median(res["cp4d dt=1/240"]["hundred_s"])
        pb = 100 * 2400 / statistics.median(ref)
        awake = 100 * 2400 / statistics.median(res["cp4d dt=1/240"]["hundred_awake_s"])
        print(
            f"\ncp4d / PyBullet body-steps/s on the 100-body scene: {ours / pb:.2f}x "
            f"({awake / pb:.2f}x with sleeping off; same run)"
        )
    if args.json:
        args.json.write_text(json.dumps(res, indent=1, default=float))


if __name__ == "__main__":
    main()
