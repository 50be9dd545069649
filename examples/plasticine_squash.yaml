# A plasticine cylinder thrown at the floor deforms permanently (von Mises plasticity).
name: plasticine_squash
description: plasticine cylinder squashed against the floor
duration: 1.0
fps: 30
ground: {height: 0.0, friction: 0.8, texture: wood}
objects:
  - name: plasticine
    shape: {cylinder: {radius: 0.07, height: 0.16}}
    position: [0, 0.25, 0]
    velocity: [0, -3.0, 0]
    color: [0.9, 0.55, 0.15]
    material: {kind: plastic, E: 2.0e5, nu: 0.35, density: 1500, yield_stress: 3.0e3, hardening: 0.5}
cameras:
  reference: {position: [0, 0.4, 1.2], look_at: [0, 0.1, 0], fov_deg: 45, width: 256, height: 256}
  orbit: {frames: 36, elevation_deg: 20, kind: orbit-left}
