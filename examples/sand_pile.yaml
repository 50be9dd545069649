# A column of sand collapses into a pile (Drucker-Prager, friction angle 30 degrees).
name: sand_pile
description: a sand column collapsing into a pile
duration: 1.5
fps: 30
ground: {height: 0.0, friction: 0.7, texture: sand}
objects:
  - name: sand
    shape: {box: {extents: [0.16, 0.3, 0.16]}}
    position: [0, 0.15, 0]
    material: {kind: granular, E: 1.0e5, nu: 0.3, density: 1600, friction_angle: 30}
cameras:
  reference: {position: [0, 0.6, 1.4], look_at: [0, 0.1, 0], fov_deg: 45, width: 256, height: 256}
  orbit: {frames: 36, elevation_deg: 25, kind: orbit-left}
