"""``metrics``: a physical-validity report per scene (a dataset's quality filter).

All quantities are computed from the ``simulate`` artifact alone (plus the scene's
colliders), so they are the same whichever solver produced the frames:

- ``energy_drift``: (E(T) - E(0)) / E_ref and ``energy_gain``: max_t (E(t) - E(0)) / E_ref,
  with E = kinetic + potential (-m g . com) + MPM elastic energy where reported, and
  E_ref = max_t KE + (max_t PE - min_t PE), the energy the scene exchanges.  A gain is
  unphysical; a loss is dissipation (contacts, plasticity, numerical damping).
- ``max_penetration``: deepest point of any particle inside the ground, a static collider
  or a rigid body (posed per frame), and the rigid solver's own contact depth.
- ``volume_change(object)``: max_t |sum V0 det F / V0 - 1| for MPM objects.
- ``momentum_error``: relative deviation of the total momentum from P(0) + M g t over the
  frames before any object comes within ``contact_margin`` of the ground or a static
  collider, i.e. where no external force but gravity acts (NaN when there are none).
- ``leaked_particles``: particles (MPM or PBD, present at t = 0) that start inside a
  container and end outside it.  A container is a group of static objects whose world
  boxes touch (a tank's walls, a bowl), its box their union; inside means within its
  x-z footprint and above its floor (fluid may slosh above the rim); outside at the end
  means beyond the footprint grown by half a particle spacing.
- ``out_of_bounds_particles``: fluid particles that end on or beyond PBD's walls (the
  scene's t = 0 bounds grown by a quarter of its size, ``runs.fluid_domain``): held by a
  wall that is not in the scene.
- ``substeps_<solver>``, ``wall_time_s``, ``peak_rss_bytes`` of the simulation.
- ``valid``: no NaN, energy_gain <= 5 %, max_penetration <= 5 mm (or one particle spacing),
  leaked + out-of-bounds particles <= 0.2 % of the particles at the end.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import numpy as np

from cp4d_graph.contract import node
from nodes.world import static_colliders

if TYPE_CHECKING:  # xarray is imported where used: `cp4d` startup stays light
    import xarray as xr

VERSION = "2"  # 2: leaked_particles, out_of_bounds_particles
ENERGY_GAIN_MAX = 0.05
PENETRATION_MAX = 5e-3
# A stray splash particle (PBD can eject one at a hard impact: pour at draft, 1 of 931) is
# counted but tolerated; a leak (issue 17: about 1 % of dam_break's water over 0.5 m walls) is not.
LEAK_MAX_FRACTION = 0.002


def _meta(ds: xr.Dataset) -> dict:
    cp = ds.attrs.get("cp4d", {})
    if isinstance(cp, str):
        cp = json.loads(cp)
    return cp.get("meta", {}) if isinstance(cp, dict) else {}


@node(
    "metrics",
    version=VERSION,
    params={
        "objects": "objects",
        "geometry": "geometry",
        "initial": "initial",
        "materials": "materials",
        "ground": "ground.collider",
        "gravity": "gravity",
    },
    inputs={"simulate": "simulate", "lift": "lift"},
)
def metrics(
    ctx, simulate, lift, *, objects, geometry, initial, materials, ground, gravity
) -> xr.Dataset:
    """The validity report (module docstring)."""
    import xarray as xr

    sim = simulate
    g = np.asarray(gravity, dtype=float)
    mass = sim["mass"].values
    dyn = np.isfinite(mass)
    ke = np.nansum(sim["kinetic_energy"].values[:, dyn], axis=1)
    pe = np.nansum(sim["potential_energy"].values[:, dyn], axis=1)
    el = sim["mpm_elastic_energy"].values if "mpm_elastic_energy" in sim else np.zeros_like(ke)
    el = np.nan_to_num(el)
    E = ke + pe + el
    e_ref = max(float(ke.max()) + float(pe.max() - pe.min()), 1e-12)
    drift = float((E[-1] - E[0]) / e_ref)
    gain = float(max(0.0, (E - E[0]).max()) / e_ref)
    # Penetration: particles against ground, static objects and rigid bodies per frame.
    solver = sim["solver"].values
    rigid = [j for j, s in enumerate(solver) if s == "rigid"]
    pen = 0.0
    if "position" in sim:
        from nodes import _kernels
        from nodes.simulate import _with_moving_bodies

        base = static_colliders(objects, geometry, initial, materials, ground)
        c, idx = _with_moving_bodies(
            base, [objects[j] for j in rigid], geometry, initial, materials
        )
        arr = c.pack()
        x = sim["position"].values
        for t in range(x.shape[0]):
            for jj, k in zip(rigid, idx):
                c.set_pose(
                    k,
                    sim["com"].values[t, jj],
                    sim["orientation"].values[t, jj],
                    np.zeros(3),
                    np.zeros(3),
                )
            if not c.is_empty:
                pen = max(
                    pen,
                    float(
                        _kernels.deepest(
                            x[t].astype(np.float64), arr.planes, arr.fields, arr.data, arr.poses
                        )
                    ),
                )
    if "rigid_max_penetration" in sim:
        pen = max(pen, float(np.nanmax(sim["rigid_max_penetration"].values)))
    # Volume change of MPM objects.
    vol = np.full(len(objects), np.nan)
    if "F" in sim:
        J = np.linalg.det(sim["F"].values.astype(np.float64))
        owner = sim["particle_object"].values
        for j, s in enumerate(solver):
            if s == "mpm":
                Jj = J[:, owner == j]
                vol[j] = float(np.nanmax(np.abs(Jj.mean(axis=1) - 1.0)))
    # Momentum error in free flight (before any external contact).
    mom = _free_flight_momentum_error(sim, lift, objects, geometry, initial, ground, g)
    nan_free = _nan_free(sim, dyn)
    emitting = any(materials[n].get("emitter") for n in objects)
    spacing = (
        np.nanmin(lift["spacing"].values) if np.isfinite(lift["spacing"].values).any() else np.inf
    )
    pen_limit = max(PENETRATION_MAX, float(spacing) if np.isfinite(spacing) else 0.0)
    leaked, oob = leak_counts(sim, lift, objects, geometry, initial, ground)
    n_particles = (
        int(np.isfinite(sim["position"].values[-1]).all(axis=1).sum()) if "position" in sim else 0
    )
    meta = _meta(sim)
    eng = sim.attrs.get("cp4d", {}) if isinstance(sim.attrs.get("cp4d"), dict) else {}
    data = {
        "energy": (("time",), E, {"units": "J", "long_name": "kinetic + potential + elastic"}),
        "energy_drift": ((), drift),
        "energy_gain": ((), gain),
        "max_penetration": ((), pen, {"units": "m"}),
        "volume_change": (("object",), vol),
        "momentum_error": ((), mom),
        "nan_free": ((), nan_free),
        # An emitter injects energy: the energy test does not apply to such scenes.
        "valid": (
            (),
            bool(
                nan_free
                and (emitting or gain <= ENERGY_GAIN_MAX)
                and pen <= pen_limit
                and leaked + oob <= LEAK_MAX_FRACTION * n_particles
            ),
        ),
        "leaked_particles": (
            (),
            leaked,
            {"long_name": "particles that left the container they started in"},
        ),
        "out_of_bounds_particles": (
            (),
            oob,
            {"long_name": "fluid particles held by PBD's domain walls"},
        ),
        "wall_time_s": (
            (),
            float(eng.get("wall_time_s", meta.get("wall_time_s", np.nan))),
            {"units": "s"},
        ),
        "peak_rss_bytes": (
            (),
            float(eng.get("peak_rss_bytes", meta.get("peak_rss_bytes", np.nan))),
            {"units": "B", "long_name": "peak resident memory of the process that ran simulate"},
        ),
    }
    for v in sim.data_vars:
        if v.startswith("substeps_"):
            data[v] = ((), int(sim[v].values.sum()))
    ds = xr.Dataset(data, coords={"object": list(objects), "time": sim["time"].values})
    ds.attrs["thresholds"] = json.dumps(
        {
            "energy_gain": ENERGY_GAIN_MAX,
            "penetration_m": pen_limit,
            "leak_fraction": LEAK_MAX_FRACTION,
        }
    )
    return ds


def containers(objects, geometry, initial) -> list[tuple[np.ndarray, np.ndarray]]:
    """World boxes (lo, hi) of the groups of static objects whose boxes touch (1 mm)."""
    from cp4d_graph.scene.geometry import world_aabb
    from cp4d_graph.scene.schema import SceneObject, StaticMaterial
    from nodes.shapes import shape_from_params

    boxes = []
    for n in objects:
        g = geometry[n]
        if g["solver"] != "static" or g["shape"] is None:
            continue
        o = SceneObject(name=n, shape=shape_from_params(g["shape"]), material=StaticMaterial(),
                        position=tuple(initial[n]["position"]),
                        orientation=tuple(initial[n]["orientation"]))  # fmt: skip
        boxes.append(tuple(np.asarray(b, float) for b in world_aabb(o)))
    groups = [[b] for b in boxes]
    merged = True
    while merged:  # union of touching boxes until no two groups touch
        merged = False
        for a in range(len(groups)):
            for b in range(a + 1, len(groups)):
                lo_a, hi_a = _union(groups[a])
                lo_b, hi_b = _union(groups[b])
                if np.all(lo_a <= hi_b + 1e-3) and np.all(lo_b <= hi_a + 1e-3):
                    groups[a] += groups.pop(b)
                    merged = True
                    break
            if merged:
                break
    return [_union(g) for g in groups]


def _union(boxes):
    return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)


def leak_counts(sim, lift, objects, geometry, initial, ground) -> tuple[int, int]:
    """(leaked_particles, out_of_bounds_particles): see the module docstring."""
    if "position" not in sim:
        return 0, 0
    from nodes.runs import fluid_domain
    from nodes.world import world_bounds

    x = sim["position"].values
    x0, x1 = x[0].astype(np.float64), x[-1].astype(np.float64)
    owner = sim["particle_object"].values
    spacing = lift["spacing"].values[owner]
    spacing = np.where(np.isfinite(spacing), spacing, 0.0)
    alive = np.isfinite(x0).all(axis=1) & np.isfinite(x1).all(axis=1)
    leaked = np.zeros(len(x0), bool)
    for lo, hi in containers(objects, geometry, initial):
        xz = [0, 2]
        start = alive & np.all((x0[:, xz] > lo[xz]) & (x0[:, xz] < hi[xz]), axis=1)
        start &= x0[:, 1] >= lo[1] - spacing
        g = 0.5 * spacing[:, None]
        out = np.any((x1[:, xz] < lo[xz] - g) | (x1[:, xz] > hi[xz] + g), axis=1)
        leaked |= start & out
    oob = 0
    fluid = np.asarray([geometry[n]["solver"] == "pbd" for n in objects])[owner]
    if fluid.any():
        dlo, dhi = fluid_domain(*world_bounds(objects, geometry, initial), ground)
        g = 0.5 * spacing[:, None]
        end = np.isfinite(x1).all(axis=1) & fluid
        side = [0, 2]
        held = np.any((x1[:, side] <= dlo[side] + g) | (x1[:, side] >= dhi[side] - g), axis=1)
        held |= x1[:, 1] >= dhi[1] - g[:, 0]
        oob = int(np.sum(end & held))
    return int(leaked.sum()), oob


def _nan_free(sim: xr.Dataset, dyn: np.ndarray) -> bool:
    """No NaN/inf anywhere a value must exist: every dynamic object's COM once it has mass in
    the scene (a fluid before its emitter starts has none), every live particle."""
    com = sim["com"].values[:, dyn]
    if "position" in sim:
        x = sim["position"].values
        owner = sim["particle_object"].values
        live = np.zeros(com.shape[:2], dtype=bool)
        cols = np.flatnonzero(dyn)
        for c, j in enumerate(cols):
            sel = owner == j
            live[:, c] = np.isfinite(x[:, sel, 0]).any(axis=1) if sel.any() else True
        if np.isinf(x).any():
            return False
        return bool(np.isfinite(com[live]).all())
    return bool(np.isfinite(com).all())


def _free_flight_momentum_error(sim, lift, objects, geometry, initial, ground, g) -> float:
    """Relative |P(t) - P(0) - M g t| over the frames before any external contact."""
    from nodes.compose import object_bounds

    mass = sim["mass"].values
    dyn = np.flatnonzero(np.isfinite(mass))
    if not len(dyn):
        return float("nan")
    solver = sim["solver"].values
    statics = [j for j, s in enumerate(solver) if s == "static"]
    margin = 1e-3
    T = sim.sizes["time"]
    com, vel = sim["com"].values, sim["velocity"].values
    # Per-frame lowest point and bounding box of each dynamic object.
    lift_lo, lift_hi = object_bounds(sim.isel(time=[0]), lift, objects)
    r = 0.5 * np.linalg.norm(lift_hi - lift_lo, axis=1)
    stop = T
    for t in range(T):
        for j in dyn:
            c = com[t, j]
            if ground is not None and c[1] - r[j] <= ground["height"] + margin:
                stop = min(stop, t)
            for s in statics:
                cs = np.asarray(initial[objects[s]]["position"])
                if np.linalg.norm(c - cs) <= r[j] + r[s] + margin:
                    stop = min(stop, t)
        if stop < T:
            break
    if stop < 2:
        return float("nan")
    M = mass[dyn].sum()
    P = (mass[dyn][None, :, None] * vel[:stop, dyn]).sum(axis=1)
    t = sim["time"].values[:stop]
    expect = P[0][None, :] + M * g[None, :] * t[:, None]
    scale = np.linalg.norm(P[0]) + M * np.linalg.norm(g) * t[-1] + 1e-12
    return float(np.max(np.linalg.norm(P - expect, axis=1)) / scale)
