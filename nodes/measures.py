"""The measures of the ``evaluate`` node: plain functions, arrays in, numbers out.

Every measure is physical or geometric (no learned score, no imitation of VBench,
WorldScore or GPT-4o ratings); each is tested against a case with a known answer in
tests/report/test_measures.py.  Conventions: y up, metres, seconds, images in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# --- physical validity --------------------------------------------------------------------


def energy_gain(energy: np.ndarray, e_ref: float) -> float:
    """max_t (E(t) - E(0)) / e_ref, clipped at 0: a gain is unphysical, a loss is dissipation."""
    e = np.asarray(energy, dtype=np.float64)
    if e.size == 0 or not np.isfinite(e).all():
        return float("nan")
    return float(max(0.0, float((e - e[0]).max())) / max(e_ref, 1e-12))


def exchanged_energy(ke: np.ndarray, pe: np.ndarray) -> float:
    """The energy an object exchanges: max KE + (max PE - min PE) (the scale of a gain)."""
    return float(np.nanmax(ke)) + float(np.nanmax(pe) - np.nanmin(pe))


def ground_penetration(lowest_y: np.ndarray, ground_height: float | None) -> float:
    """Deepest point below the ground plane over all frames (m, >= 0)."""
    if ground_height is None:
        return 0.0
    y = np.asarray(lowest_y, dtype=np.float64)
    y = y[np.isfinite(y)]
    return float(max(0.0, ground_height - y.min())) if y.size else 0.0


def volume_change(J: np.ndarray) -> tuple[float, float]:
    """(max_t, final) |mean_p det F - 1| of one object's particles, J = det F of shape (time, particle).

    An elastic body compresses while it is loaded but returns to its volume: the final
    value is the validity check, the maximum is the transient."""
    j = np.asarray(J, dtype=np.float64)
    dev = np.abs(np.nanmean(j, axis=1) - 1.0)
    return float(np.nanmax(dev)), float(dev[-1])


def free_flight_velocity_error(
    velocity: np.ndarray, time: np.ndarray, gravity: np.ndarray, free: np.ndarray
) -> float:
    """Relative deviation of the centre-of-mass velocity from v(0) + g t over the free frames.

    ``free`` (time,) marks the leading frames where nothing but gravity acts on the
    object.  max_t |v(t) - v(0) - g t| / max(|v(0)| + |g| t_free, 1e-9); NaN when fewer
    than 2 free frames (no flight to judge)."""
    free = np.asarray(free, dtype=bool)
    n = int(np.argmin(free)) if not free.all() else len(free)
    if n < 2:
        return float("nan")
    v = np.asarray(velocity, dtype=np.float64)[:n]
    t = np.asarray(time, dtype=np.float64)[:n] - float(time[0])
    pred = v[0] + t[:, None] * np.asarray(gravity, dtype=np.float64)[None, :]
    scale = max(float(np.linalg.norm(v[0])) + float(np.linalg.norm(gravity)) * t[-1], 1e-9)
    return float(np.linalg.norm(v - pred, axis=1).max() / scale)


def _poly6(r2: np.ndarray, h: float) -> np.ndarray:
    h2 = h * h
    w = np.where(r2 < h2, (h2 - r2) ** 3, 0.0)
    return 315.0 / (64.0 * np.pi * h**9) * w


def lattice_mass(spacing: float, h: float, rho0: float) -> float:
    """Particle mass that gives rho0 on the rest cubic lattice of ``spacing`` (as PBF does)."""
    k = int(np.ceil(h / spacing)) + 1
    o = np.arange(-k, k + 1) * spacing
    X, Y, Z = np.meshgrid(o, o, o, indexing="ij")
    return float(rho0 / _poly6((X**2 + Y**2 + Z**2).ravel(), h).sum())


def fluid_density_error(
    x: np.ndarray, spacing: float, h: float, rho0: float, interior: int = 0
) -> tuple[float, float]:
    """(mean, max) compression max(rho_i / rho0 - 1, 0) of a fluid's particles (one frame).

    rho_i is the SPH poly6 estimate with the PBF particle mass (rest lattice = rho0);
    only compression counts: a free surface has a kernel deficit, which is not an error
    of an incompressible fluid.  ``interior`` > 0 keeps particles with at least that
    many neighbours (the rest lattice at h = 2 spacings has 32)."""
    from scipy.spatial import cKDTree

    p = np.asarray(x, dtype=np.float64)
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) == 0:
        return float("nan"), float("nan")
    m = lattice_mass(spacing, h, rho0)
    tree = cKDTree(p)
    pairs = tree.query_pairs(h, output_type="ndarray")
    d2 = ((p[pairs[:, 0]] - p[pairs[:, 1]]) ** 2).sum(axis=1)
    w = _poly6(d2, h)
    rho = np.full(len(p), m * _poly6(np.zeros(1), h)[0])
    np.add.at(rho, pairs[:, 0], m * w)
    np.add.at(rho, pairs[:, 1], m * w)
    count = np.bincount(pairs.ravel(), minlength=len(p))
    keep = count >= interior
    if not keep.any():
        return float("nan"), float("nan")
    c = np.maximum(rho[keep] / rho0 - 1.0, 0.0)
    return float(c.mean()), float(c.max())


# --- multi-view consistency ---------------------------------------------------------------


@dataclass(frozen=True)
class View:
    """One rendered image with its camera: rgb (H, W, 3) in [0, 1], depth, alpha (H, W)."""

    rgb: np.ndarray
    depth: np.ndarray
    alpha: np.ndarray
    camera: object  # cp4d_graph.splats.Camera


def reprojection_error(
    ref: View, other: View, *, alpha_min: float = 0.99, depth_tol: float = 0.02
) -> tuple[float, float]:
    """(mean |I_ref(p) - I_other(pi(p))|, coverage) by reprojecting the reference depth.

    Every opaque reference pixel is lifted to 3D with its depth, projected into the other
    camera and compared, colour by colour, with the other render at the nearest pixel;
    pixels that land outside, on a transparent pixel, or behind another surface (depth
    differs by more than ``depth_tol`` relative) are occluded and not compared.  Exact for
    a 3D scene: only view-dependent colour (SH) and splat blending at edges differ.
    ``coverage`` is the share of opaque reference pixels compared (0: nothing to compare,
    the error is NaN)."""
    H, W = ref.depth.shape
    yy, xx = np.nonzero((ref.alpha >= alpha_min) & (ref.depth > 0))
    if len(yy) == 0:
        return float("nan"), 0.0
    X = ref.camera.unproject(np.stack([xx, yy], 1).astype(np.float64), ref.depth[yy, xx])
    uv, z = other.camera.project(X)
    u, v = np.rint(uv[:, 0]).astype(np.int64), np.rint(uv[:, 1]).astype(np.int64)
    Ho, Wo = other.depth.shape
    inside = (z > 0) & (u >= 0) & (u < Wo) & (v >= 0) & (v < Ho)
    ok = np.zeros(len(yy), dtype=bool)
    ui, vi = u[inside], v[inside]
    d_o = other.depth[vi, ui]
    vis = (other.alpha[vi, ui] >= alpha_min) & (np.abs(d_o - z[inside]) <= depth_tol * z[inside])
    ok[np.flatnonzero(inside)[vis]] = True
    if not ok.any():
        return float("nan"), 0.0
    a = ref.rgb[yy[ok], xx[ok]].astype(np.float64)
    b = other.rgb[v[ok], u[ok]].astype(np.float64)
    return float(np.abs(a - b).mean()), float(ok.mean())


# --- temporal smoothness -----------------------------------------------------------------


def static_mask(depth: np.ndarray, alpha: np.ndarray, tol: float = 1e-3) -> np.ndarray:
    """Pixels of a fixed-camera video whose surface never changes: depth and alpha constant
    over time (relative tolerance ``tol``), i.e. the static background no object crosses."""
    d = np.asarray(depth, dtype=np.float64)
    a = np.asarray(alpha, dtype=np.float64)
    dd = np.abs(d - d[:1]).max(axis=0) <= tol * np.maximum(np.abs(d[0]), 1e-6)
    da = np.abs(a - a[:1]).max(axis=0) <= tol
    return dd & da


def flicker(rgb: np.ndarray, mask: np.ndarray) -> float:
    """Mean |I_t - I_{t-1}| over the static pixels ``mask`` and all frame pairs (in [0, 1]).

    A renderer of a static background should give 0; temporal noise of a generator or
    an unstable optimisation shows up here.  NaN with fewer than 2 frames or no static
    pixel."""
    v = np.asarray(rgb, dtype=np.float64)
    if v.shape[0] < 2 or not mask.any():
        return float("nan")
    if v.max() > 1.0:
        v = v / 255.0
    d = np.abs(np.diff(v, axis=0))[:, mask]
    return float(d.mean())


def jerk_rms(com: np.ndarray, dt: float) -> float:
    """RMS |d^3 x / dt^3| of a centre-of-mass track (time, 3) by third differences (m/s^3).

    Zero for any parabola (free flight); contacts give spikes, so compare across scenes
    of one category."""
    x = np.asarray(com, dtype=np.float64)
    x = x[np.isfinite(x).all(axis=1)]
    if len(x) < 4:
        return float("nan")
    j = np.diff(x, n=3, axis=0) / dt**3
    return float(np.sqrt((j**2).sum(axis=1).mean()))


# --- prompt adherence --------------------------------------------------------------------


@dataclass(frozen=True)
class Track:
    """One object's simulated motion: com, velocity (time, 3); bbox lo/hi (time, 3);
    angular_velocity (time, 3) or None; the time step and the ground height (or None)."""

    com: np.ndarray
    velocity: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    dt: float
    ground: float | None = None
    angular_velocity: np.ndarray | None = None


MOVE_MIN = 0.02  # m: less is "stayed where it was"


def _fell(tr: Track) -> tuple[bool, str]:
    drop = float(tr.com[0, 1] - np.nanmin(tr.com[:, 1]))
    return drop >= MOVE_MIN, f"centre of mass dropped {drop:.3f} m (needs >= {MOVE_MIN})"


def _bounced(tr: Track) -> tuple[bool, str]:
    vy = tr.velocity[:, 1]
    down = np.flatnonzero(vy < -0.1)
    if not len(down):
        return False, "never moved down faster than 0.1 m/s"
    up = vy[down[0] :] > 0.1
    rise = 0.0
    if up.any():
        k = down[0] + int(np.argmax(up))
        low = float(np.nanmin(tr.com[down[0] : k + 1, 1]))
        rise = float(np.nanmax(tr.com[k:, 1]) - low)
    ok = bool(up.any()) and rise >= 0.5 * MOVE_MIN
    return ok, f"after falling, rose {rise:.3f} m with vy > 0.1 m/s (needs >= {0.5 * MOVE_MIN})"


def _horizontal(tr: Track) -> float:
    d = tr.com[:, [0, 2]] - tr.com[:1, [0, 2]]
    return float(np.nanmax(np.linalg.norm(d, axis=1)))


def _rolled(tr: Track) -> tuple[bool, str]:
    travel = _horizontal(tr)
    if travel < MOVE_MIN:
        return False, f"travelled {travel:.3f} m horizontally (needs >= {MOVE_MIN})"
    if tr.angular_velocity is None:
        return True, f"travelled {travel:.3f} m (no angular velocity to check rolling)"
    vh = np.linalg.norm(tr.velocity[:, [0, 2]], axis=1)
    r = 0.5 * float(np.nanmedian(tr.hi[:, 1] - tr.lo[:, 1]))
    w = np.linalg.norm(tr.angular_velocity, axis=1)
    sel = vh > 0.05
    ratio = float(np.nanmedian(w[sel] * r / vh[sel])) if sel.any() else 0.0
    return 0.5 <= ratio <= 1.5, (
        f"travelled {travel:.3f} m, median |w| r / |v| = {ratio:.2f} (rolling: 0.5..1.5)"
    )


def _slid(tr: Track) -> tuple[bool, str]:
    travel = _horizontal(tr)
    return travel >= MOVE_MIN, f"travelled {travel:.3f} m horizontally (needs >= {MOVE_MIN})"


def _spread(tr: Track) -> tuple[bool, str]:
    ext = np.linalg.norm((tr.hi - tr.lo)[:, [0, 2]], axis=1)
    ratio = float(np.nanmax(ext) / max(float(ext[0]), 1e-9))
    return ratio >= 1.2, f"horizontal extent grew x{ratio:.2f} (needs >= 1.2)"


def _flowed(tr: Track) -> tuple[bool, str]:
    ok_s, why_s = _spread(tr)
    ok_f, why_f = _fell(tr)
    return ok_s and ok_f, f"{why_s}; {why_f}"


def _squashed(tr: Track) -> tuple[bool, str]:
    h = tr.hi[:, 1] - tr.lo[:, 1]
    ratio = float(np.nanmin(h) / max(float(h[0]), 1e-9))
    return ratio <= 0.9, f"height fell to x{ratio:.2f} of its initial height (needs <= 0.9)"


def _stayed(tr: Track) -> tuple[bool, str]:
    d = float(np.nanmax(np.linalg.norm(tr.com - tr.com[:1], axis=1)))
    return d < MOVE_MIN, f"centre of mass moved {d:.3f} m (stays: < {MOVE_MIN})"


# Verb -> test of the object's own track.  "collides"/"stacked" need the other objects:
# see ``adherence`` (they are tested between tracks).
VERB_TESTS = {
    "fall": _fell, "drop": _fell, "bounce": _bounced, "roll": _rolled, "slide": _slid,
    "flow": _flowed, "pour": _flowed, "splash": _flowed, "spread": _spread,
    "squash": _squashed, "deform": _squashed, "splat": _squashed, "crumble": _spread,
    "collapse": _spread, "rest": _stayed, "stay": _stayed, "sit": _stayed,
}  # fmt: skip


PAIR_VERBS = ("collide", "hit", "strike", "knock", "stack")


def verb_stem(verb: str) -> str:
    """'falls', 'fell', 'falling', 'bounced' -> the table's stem ('fall', 'bounce')."""
    v = verb.strip().lower()
    irregular = {
        "fell": "fall",
        "fallen": "fall",
        "slid": "slide",
        "sat": "sit",
        "spread": "spread",
    }
    if v in irregular:
        return irregular[v]
    for stem in sorted((*VERB_TESTS, *PAIR_VERBS), key=len, reverse=True):
        if v.startswith(stem[:-1] if stem.endswith("e") else stem):
            return stem
    return v


def boxes_touch(a: Track, b: Track, margin: float = 0.01) -> np.ndarray:
    """Per frame: do the two objects' bounding boxes come within ``margin``?"""
    gap = np.maximum(a.lo - b.hi, b.lo - a.hi).max(axis=1)
    return gap <= margin


def trimmed(tr: Track, k: int) -> Track:
    """The track from frame k on."""
    w = None if tr.angular_velocity is None else tr.angular_velocity[k:]
    return Track(tr.com[k:], tr.velocity[k:], tr.lo[k:], tr.hi[k:], tr.dt, tr.ground, w)


def adherence(verb: str, track: Track, others: dict[str, Track] | None = None) -> tuple[float, str]:
    """(1 / 0 / NaN, reason): did the object move as ``verb`` says?  NaN: no test for it.

    The track is judged from its first frame with a position and a box (an emitted fluid
    has none before its emitter starts)."""
    stem = verb_stem(verb)
    ok = np.isfinite(track.com).all(axis=1) & np.isfinite(track.lo).all(axis=1)
    if not ok.any():
        return float("nan"), "the object never has a position"
    k = int(np.argmax(ok))
    if k:
        track = trimmed(track, k)
        others = {n: trimmed(o, k) for n, o in (others or {}).items()}
    if stem in PAIR_VERBS[:-1]:
        if not others:
            return float("nan"), f"'{verb}' needs another object; the scene has none"
        hit = [n for n, o in others.items() if boxes_touch(track, o).any()]
        return float(bool(hit)), f"touched {hit}" if hit else "touched no other object"
    if stem == "stack":
        below = [n for n, o in (others or {}).items()
                 if (boxes_touch(track, o)[-1]) and o.hi[-1, 1] <= track.com[-1, 1]]  # fmt: skip
        return float(bool(below)), f"rests on {below}" if below else "rests on no other object"
    test = VERB_TESTS.get(stem)
    if test is None:
        return float(
            "nan"
        ), f"no trajectory test for the verb '{verb}' (known: {sorted(VERB_TESTS)})"
    ok, why = test(track)
    return float(ok), why
