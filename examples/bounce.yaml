# A rigid ball dropped from 1 m onto a wooden floor: with e = 0.8 it bounces to 0.64 m, then 0.41 m.
name: bounce
description: rigid ball dropped from 1 m, restitution 0.8
duration: 2.0
fps: 30
gravity: [0, -9.81, 0]
ground: {height: 0.0, friction: 0.5, restitution: 0.8, texture: wood}
objects:
  - name: ball
    shape: {sphere: {radius: 0.1}}
    position: [0, 1.0, 0]
    color: [0.85, 0.15, 0.1]
    material: {kind: rigid, density: 1000, restitution: 0.8, friction: 0.5}
cameras:
  reference: {position: [0, 0.8, 3], look_at: [0, 0.5, 0], fov_deg: 45, width: 256, height: 256}
  orbit: {frames: 48, elevation_deg: 15, kind: orbit-left}
