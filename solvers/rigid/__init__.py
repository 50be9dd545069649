"""Numba rigid-body solver (paper Appendix "Rigid collision simulation", extended).

High-level API (see docs/rigid.md):

    from solvers.rigid import Body, World
    from solvers.colliders import Colliders

    ground = Colliders(); ground.add_plane((0, 0, 0), (0, 1, 0), friction=0.5)
    world = World(colliders=ground)
    world.add(Body.sphere(0.1, density=1000, restitution=0.8, position=(0, 1.1, 0)))
    run = world.run(n_frames=120, fps=60)     # RigidRun: per-frame arrays, frame 0 = initial
    run.position, run.orientation, run.velocity, run.angular_velocity, run.contact_count
    run.kinetic_energy, run.potential_energy, run.linear_momentum, run.angular_momentum
    run.max_penetration

Bodies: Body.sphere/box/cylinder/capsule (closed-form mass properties), Body.from_mesh
(exact volume integrals, grid SDF), Body.from_particles / Body.from_gaussians (the paper's
particle sums, convex-hull shape), Body.from_mass_properties. Lockstep coupling:
World.choose_substep, World.substep, World.apply_impulse, World.set_force, World.state;
one-way coupling: World.run(..., record_track=True).track is a solvers.colliders.PoseTrack,
and World.export_colliders(colliders, spacing) adds each body's SDF to a Colliders set so
that the PoseTrack rows pose them (Colliders.set_poses).
"""

from solvers.rigid.bodies import (
    Body,
    Shape,
    body_sdf_grid,
    box_shape,
    capsule_shape,
    cylinder_shape,
    sphere_shape,
)
from solvers.rigid.mass import (
    MassProperties,
    agreement,
    gaussian_covariances,
    mass_box,
    mass_capsule,
    mass_cylinder,
    mass_from_gaussians,
    mass_from_mesh,
    mass_from_particles,
    mass_sphere,
)
from solvers.rigid.world import RigidRun, World

__all__ = [
    "Body",
    "MassProperties",
    "RigidRun",
    "Shape",
    "World",
    "agreement",
    "body_sdf_grid",
    "gaussian_covariances",
    "box_shape",
    "capsule_shape",
    "cylinder_shape",
    "mass_box",
    "mass_capsule",
    "mass_cylinder",
    "mass_from_gaussians",
    "mass_from_mesh",
    "mass_from_particles",
    "mass_sphere",
    "sphere_shape",
]
