"""Rigid bodies: shape (contact particles + signed distance), mass properties, material, state.

A body lives in its centre-of-mass frame, with the axes of its model frame. The shape is
what the narrow phase sees: contact particles (points with a radius, tested against other
shapes' SDFs and the static colliders) and an SDF (analytic for primitives, a grid for
meshes and particle clouds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from solvers.errors import ConfigError
from solvers.rigid import mass as _mass
from solvers.rigid.mass import MassProperties
from solvers.rigid.sdf import BOX, CAPSULE, CYLINDER, GRID, KIND_NAMES, SPHERE

# Contact particles on flat-faced shapes sit this fraction inside the surface. Two boxes with
# coincident edges (a perfect stack) would otherwise put particles exactly on the other box's
# edge, where its SDF normal is a tie between two faces; the inset makes the face the particle
# pushes through win, at the cost of a 2e-4 * size resting overlap.
INSET = 2e-4
FACE_INSET = 0.05


@dataclass(frozen=True)
class Shape:
    """Collision shape in the COM frame.

    kind: sdf.SPHERE/BOX/CYLINDER/CAPSULE/GRID; params: (4,) (sphere r; box hx hy hz;
    cylinder r, half height; capsule r, half segment length); particles (P, 3) and radii
    (P,); grid: (phi[nx, ny, nz], origin (3,), spacing) for GRID; bound_radius: bounding
    sphere about the COM; thickness: the thinnest dimension (sets the anti-tunnelling substep).
    """

    kind: int
    params: np.ndarray
    particles: np.ndarray
    radii: np.ndarray
    bound_radius: float
    thickness: float
    grid: tuple[np.ndarray, np.ndarray, float] | None = None
    n_static: int | None = None
    """Only the first n_static particles meet static colliders (None: all). The set-back face
    outlines only break SDF ties between bodies; a plane or field normal has no such tie."""
    n_plane: int | None = None
    """Only the first n_plane particles meet static colliders when those are all planes
    (None: n_static). Against a plane the deepest point of a convex polytope is a vertex,
    so a box's 8 corners find every plane contact its edge samples would."""

    @property
    def kind_name(self) -> str:
        return KIND_NAMES[self.kind]


def _pos(v, what: str) -> float:
    v = float(v)
    if not (np.isfinite(v) and v > 0):
        raise ConfigError(f"{what} must be finite and > 0, got {v}")
    return v


def _box_particles(h: np.ndarray, spacing: float | None) -> np.ndarray:
    """Corners and edge samples (they catch edge-edge and edge-face contacts), plus every
    face's own outline inset by FACE_INSET: where two boxes' edges coincide (a perfect stack)
    a point on the edge is a tie between two faces of the other box's SDF, and a face point
    set back from the edge keeps the face normal until the overlap reaches the set-back."""
    if spacing is None:
        spacing = min(2 * h.min(), 2 * h.max() / 2)
    pts = []
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    pts.extend(signs * h)
    for axis in range(3):
        n = max(int(math.ceil(2 * h[axis] / spacing)), 1)
        ts = np.linspace(-h[axis], h[axis], n + 1)[1:-1]
        o = [a for a in range(3) if a != axis]
        for s1 in (-1, 1):
            for s2 in (-1, 1):
                for t in ts:
                    p = np.zeros(3)
                    p[axis] = t
                    p[o[0]] = s1 * h[o[0]]
                    p[o[1]] = s2 * h[o[1]]
                    pts.append(p)
    n_static = len(pts)
    for axis in range(3):
        o = [a for a in range(3) if a != axis]
        g = h[o] * (1.0 - FACE_INSET)
        n0 = max(int(math.ceil(2 * g[0] / spacing)), 1)
        n1 = max(int(math.ceil(2 * g[1] / spacing)), 1)
        u0 = np.linspace(-g[0], g[0], n0 + 1)
        u1 = np.linspace(-g[1], g[1], n1 + 1)
        ring = [(a, b) for a in u0 for b in (u1[0], u1[-1])] + [
            (a, b) for b in u1[1:-1] for a in (u0[0], u0[-1])
        ]
        for side in (-1, 1):
            for a, b in ring:
                p = np.zeros(3)
                p[axis] = side * h[axis]
                p[o[0]] = a
                p[o[1]] = b
                pts.append(p)
    return np.array(pts, dtype=np.float64), n_static


def sphere_shape(r: float) -> Shape:
    r = _pos(r, "sphere radius")
    return Shape(SPHERE, np.array([r, 0, 0, 0.0]), np.zeros((1, 3)), np.array([r]), r, 2 * r)


def box_shape(half_extents, spacing: float | None = None) -> Shape:
    h = np.asarray(half_extents, dtype=np.float64).reshape(-1)
    if h.shape != (3,) or not (np.isfinite(h).all() and (h > 0).all()):
        raise ConfigError(f"box half_extents must be 3 numbers > 0, got {half_extents!r}")
    pts, n_static = _box_particles(h, spacing)
    pts = pts * (1.0 - INSET)
    return Shape(
        BOX,
        np.array([*h, 0.0]),
        pts,
        np.zeros(len(pts)),
        float(np.linalg.norm(h)),
        2 * h.min(),
        n_static=n_static,
        n_plane=8,  # the corners come first
    )


def cylinder_shape(r: float, height: float, ring: int = 32) -> Shape:
    """Rings of points on both rims and, every <= r along the axis, in between (side contacts)."""
    r = _pos(r, "cylinder radius")
    hh = 0.5 * _pos(height, "cylinder height")
    n_levels = max(int(math.ceil(2 * hh / r)), 1) + 1
    ys = np.linspace(-hh, hh, n_levels)
    if n_levels == 2:
        ys = np.array([-hh, 0.0, hh])
    th = 2 * math.pi * np.arange(ring) / ring
    pts = [np.stack([r * np.cos(th), np.full(ring, y), r * np.sin(th)], 1) for y in ys]
    ri = r * (1.0 - FACE_INSET)  # cap outlines set back from the rim (see _box_particles)
    pts += [np.stack([ri * np.cos(th), np.full(ring, y), ri * np.sin(th)], 1) for y in (-hh, hh)]
    pts.append(np.array([[0.0, -hh, 0.0], [0.0, hh, 0.0]]))
    p = np.concatenate(pts) * (1.0 - INSET)
    return Shape(
        CYLINDER,
        np.array([r, hh, 0, 0.0]),
        p,
        np.zeros(len(p)),
        math.hypot(r, hh),
        min(2 * r, 2 * hh),
        n_static=len(ys) * ring,
    )


def capsule_shape(r: float, height: float) -> Shape:
    """Points along the axis segment with radius r (exact against convex SDFs at the ends)."""
    r = _pos(r, "capsule radius")
    hh = 0.5 * float(height)
    if not (np.isfinite(hh) and hh >= 0):
        raise ConfigError(f"capsule height must be >= 0, got {height}")
    n = max(int(math.ceil(2 * hh / (0.5 * r))), 1) + 1
    ys = np.linspace(-hh, hh, n)
    p = np.stack([np.zeros(n), ys, np.zeros(n)], 1)
    return Shape(CAPSULE, np.array([r, hh, 0, 0.0]), p, np.full(n, r), hh + r, 2 * r)


def mesh_shape(mesh, com, max_particles: int = 400, grid_cells: int = 40) -> Shape:
    """Grid SDF of a watertight mesh plus surface particles, both shifted to the COM frame."""
    from solvers.colliders import sdf_mesh

    lo, hi = mesh.bounds
    ext = hi - lo
    spacing = float(ext.max()) / grid_cells
    phi, origin, h = sdf_mesh(mesh, spacing)
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    if len(verts) > max_particles // 2:
        rng = np.random.default_rng(0)
        verts = verts[rng.choice(len(verts), max_particles // 2, replace=False)]
    import trimesh

    n_s = max(max_particles - len(verts), 0)
    samples = trimesh.sample.sample_surface_even(mesh, n_s, seed=0)[0] if n_s else np.zeros((0, 3))
    pts = np.concatenate([verts, samples]) - com
    bound = float(np.linalg.norm(np.asarray(mesh.vertices) - com, axis=1).max())
    return Shape(
        GRID,
        np.zeros(4),
        pts,
        np.zeros(len(pts)),
        bound,
        float(max(ext.min(), 2 * h)),
        (phi, np.asarray(origin, float) - com, float(h)),
    )


@dataclass(frozen=True)
class Body:
    """A rigid body: shape, mass properties, material and initial state.

    Build one with the classmethods (sphere, box, cylinder, capsule, from_mesh,
    from_particles, from_gaussians, from_mass_properties); `with_state` changes the
    initial pose/velocities. Orientation is (w, x, y, z); velocities are world-frame.
    """

    shape: Shape
    mass: MassProperties
    name: str = "body"
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    orientation: np.ndarray = field(default_factory=lambda: np.array([1.0, 0, 0, 0]))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    angular_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    restitution: float = 0.0
    friction: float = 0.5
    static_friction: float | None = None
    linear_damping: float = 0.0
    angular_damping: float = 0.0
    gravity_scale: float = 1.0
    fixed: bool = False
    can_sleep: bool = True

    def __post_init__(self) -> None:
        for f, n in (("position", 3), ("orientation", 4), ("velocity", 3), ("angular_velocity", 3)):
            a = np.asarray(getattr(self, f), dtype=np.float64).reshape(-1)
            if a.shape != (n,) or not np.isfinite(a).all():
                raise ConfigError(
                    f"body {self.name!r}: {f} must be {n} finite numbers, got {getattr(self, f)!r}"
                )
            if f == "orientation":
                nq = np.linalg.norm(a)
                if nq < 1e-12:
                    raise ConfigError(f"body {self.name!r}: orientation quaternion is zero")
                a = a / nq
            object.__setattr__(self, f, a)
        if not (0.0 <= self.restitution <= 1.0):
            raise ConfigError(
                f"body {self.name!r}: restitution must be in [0, 1], got {self.restitution}"
            )
        mus = self.friction if self.static_friction is None else self.static_friction
        if not (
            self.friction >= 0 and mus >= 0 and np.isfinite(self.friction) and np.isfinite(mus)
        ):
            raise ConfigError(
                f"body {self.name!r}: friction must be >= 0, got {self.friction}, {mus}"
            )
        if mus < self.friction:
            raise ConfigError(
                f"body {self.name!r}: static_friction {mus} < dynamic friction {self.friction}; "
                "static friction is at least the dynamic one"
            )
        object.__setattr__(self, "static_friction", float(mus))
        for f in ("linear_damping", "angular_damping"):
            if not (getattr(self, f) >= 0 and np.isfinite(getattr(self, f))):
                raise ConfigError(
                    f"body {self.name!r}: {f} must be >= 0 (1/s), got {getattr(self, f)}"
                )

    # -- construction -------------------------------------------------------------------
    @classmethod
    def sphere(cls, radius: float, density=None, mass=None, **kw) -> Body:
        return cls(sphere_shape(radius), _mass.mass_sphere(float(radius), density, mass), **kw)

    @classmethod
    def box(
        cls, half_extents, density=None, mass=None, edge_spacing: float | None = None, **kw
    ) -> Body:
        shape = box_shape(half_extents, edge_spacing)
        return cls(shape, _mass.mass_box(shape.params[:3], density, mass), **kw)

    @classmethod
    def cylinder(
        cls, radius: float, height: float, density=None, mass=None, ring: int = 32, **kw
    ) -> Body:
        """Axis along model y; `height` is the full height."""
        return cls(
            cylinder_shape(radius, height, ring),
            _mass.mass_cylinder(radius, height, density, mass),
            **kw,
        )

    @classmethod
    def capsule(cls, radius: float, height: float, density=None, mass=None, **kw) -> Body:
        """Axis along model y; `height` is the distance between the hemisphere centres."""
        return cls(
            capsule_shape(radius, height), _mass.mass_capsule(radius, height, density, mass), **kw
        )

    @classmethod
    def from_mesh(cls, mesh, density=None, mass=None, max_particles: int = 400, **kw) -> Body:
        """Exact mass properties of a watertight mesh; `position` is then the COM's position."""
        mp = _mass.mass_from_mesh(mesh, density, mass)
        return cls(mesh_shape(mesh, mp.com, max_particles), mp, **kw)

    @classmethod
    def from_particles(
        cls, points, masses=None, density=None, volumes=None, max_particles: int = 400, **kw
    ) -> Body:
        """The paper's Gaussian-particle body: mass/COM/inertia from the particle sums.

        masses (P,) or density * volumes (P,); the collision shape is the convex hull.
        """
        pts = np.asarray(points, dtype=np.float64)
        if masses is None:
            if density is None or volumes is None:
                raise ConfigError("from_particles needs masses, or density and volumes")
            masses = float(density) * np.broadcast_to(np.asarray(volumes, float), pts.shape[:1])
        mp = _mass.mass_from_particles(pts, masses)
        return cls(mesh_shape(_hull(pts), mp.com, max_particles), mp, **kw)

    @classmethod
    def from_gaussians(cls, means, covariances, masses, max_particles: int = 400, **kw) -> Body:
        """Like from_particles, adding each Gaussian's own second moment to the inertia."""
        mp = _mass.mass_from_gaussians(means, covariances, masses)
        return cls(mesh_shape(_hull(np.asarray(means, float)), mp.com, max_particles), mp, **kw)

    @classmethod
    def from_splats(
        cls,
        means,
        scales,
        rotations,
        density=None,
        mass=None,
        weights=None,
        inertia_from: str = "gaussians",
        max_particles: int = 400,
        **kw,
    ) -> Body:
        """A body from 3D Gaussian splats (means (P, 3), scales (P, 3), rotations (P, 4) wxyz).

        The mass is `mass`, or `density` times the volume of the splats' convex hull, shared
        over the Gaussians in proportion to `weights` (e.g. opacities; default equal).
        inertia_from="gaussians" is the paper's sum over the Gaussians (plus each one's own
        covariance); splats that only cover the surface make that a shell's inertia, so
        inertia_from="hull" takes the exact solid inertia of the convex hull instead. The
        collision shape is the hull either way.
        """
        x = np.asarray(means, dtype=np.float64)
        hull = _hull(x)
        M = _mass._density_or_mass(float(hull.volume), density, mass)
        w = np.ones(len(x)) if weights is None else np.asarray(weights, dtype=np.float64)
        if w.shape != (len(x),) or not (np.isfinite(w).all() and (w >= 0).all() and w.sum() > 0):
            raise ConfigError(f"splat weights must be (P,) = ({len(x)},), >= 0 with a positive sum")
        if inertia_from == "gaussians":
            cov = _mass.gaussian_covariances(scales, rotations)
            mp = _mass.mass_from_gaussians(x, cov, M * w / w.sum())
        elif inertia_from == "hull":
            mp = _mass.mass_from_mesh(hull, mass=M)
        else:
            raise ConfigError(f"inertia_from must be 'gaussians' or 'hull', got {inertia_from!r}")
        return cls(mesh_shape(hull, mp.com, max_particles), mp, **kw)

    @classmethod
    def from_mass_properties(cls, mass: MassProperties, shape: Shape, **kw) -> Body:
        """Explicit mass properties with any shape (the shape is taken as centred on the COM)."""
        return cls(shape, mass, **kw)

    def with_state(self, **kw) -> Body:
        return replace(self, **kw)


def body_sdf_grid(body: Body, spacing: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The body's SDF sampled in its COM frame, (phi, origin, spacing), for
    Colliders.add_sdf: MPM and PBD then see the same shape the rigid narrow phase uses, and a
    PoseTrack row (COM position, orientation) poses it directly."""
    from solvers import colliders as col

    sh = body.shape
    if sh.kind == SPHERE:
        return col.sdf_sphere(sh.params[0], spacing)
    if sh.kind == BOX:
        return col.sdf_box(sh.params[:3], spacing)
    if sh.kind == CYLINDER:
        return col.sdf_cylinder(sh.params[0], 2 * sh.params[1], spacing)
    if sh.kind == CAPSULE:
        return col.sdf_capsule(sh.params[0], 2 * sh.params[1], spacing)
    phi, origin, h = sh.grid
    if abs(h - spacing) > 1e-12 * h:
        raise ConfigError(
            f"body {body.name!r} is a grid SDF with spacing {h}; ask for that spacing or rebuild it"
        )
    return phi, origin, h


def _hull(points: np.ndarray):
    import trimesh

    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4:
        raise ConfigError(f"a particle body needs >= 4 points (P, 3), got shape {points.shape}")
    hull = trimesh.convex.convex_hull(points)
    if not hull.is_watertight or hull.volume <= 0:
        raise ConfigError(
            "the particles are degenerate (flat or collinear); their convex hull has no volume"
        )
    return hull
