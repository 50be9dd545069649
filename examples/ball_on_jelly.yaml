# Mixed: a heavy rigid ball falls onto an elastic jelly block and indents it without passing through.
name: ball_on_jelly
description: rigid ball falling onto a jelly block (rigid-MPM coupling)
duration: 1.0
fps: 30
ground: {height: 0.0, friction: 0.5, texture: checker}
objects:
  - name: jelly
    shape: {box: {extents: [0.2, 0.2, 0.2]}}
    position: [0, 0.1, 0]
    color: [0.25, 0.8, 0.4]
    material: {kind: elastic, E: 4.0e4, nu: 0.3, density: 1000}
  - name: ball
    shape: {sphere: {radius: 0.05}}
    position: [0, 0.4, 0]
    color: [0.8, 0.1, 0.1]
    material: {kind: rigid, density: 3000, restitution: 0.2, friction: 0.5}
cameras:
  reference: {position: [0, 0.5, 1.3], look_at: [0, 0.15, 0], fov_deg: 45, width: 256, height: 256}
  orbit: {frames: 36, elevation_deg: 20, kind: orbit-left}
