# A snowball thrown at the floor splats and fractures (Stomakhin 2013 snow plasticity).
name: snowball
description: snowball impact with hardening snow
duration: 1.0
fps: 30
ground: {height: 0.0, friction: 0.6, texture: grass}
objects:
  - name: snowball
    shape: {sphere: {radius: 0.1}}
    position: [-0.2, 0.3, 0]
    velocity: [2.0, -3.0, 0]
    material: {kind: snow, E: 1.4e5, nu: 0.2, density: 400, theta_c: 0.025, theta_s: 0.0075, hardening: 10}
cameras:
  reference: {position: [0, 0.5, 1.4], look_at: [0, 0.1, 0], fov_deg: 45, width: 256, height: 256}
  orbit: {frames: 36, elevation_deg: 20, kind: orbit-left}
