# The paper's multi-puck case: a striker puck slides into four resting pucks.
name: shuffleboard
description: a striking puck scatters four resting pucks on a tiled floor
duration: 1.5
fps: 30
ground: {height: 0.0, friction: 0.15, restitution: 0.2, texture: tiles, color: [0.8, 0.8, 0.75]}
objects:
  - name: striker
    shape: {cylinder: {radius: 0.05, height: 0.03}}
    position: [0, 0.015, 0.8]
    velocity: [0, 0, -2.5]
    color: [0.9, 0.1, 0.1]
    material: {kind: rigid, density: 1200, restitution: 0.6, friction: 0.15}
  - name: puck_a
    shape: {cylinder: {radius: 0.05, height: 0.03}}
    position: [0, 0.015, 0]
    color: [0.1, 0.3, 0.9]
    material: {kind: rigid, density: 1200, restitution: 0.6, friction: 0.15}
  - name: puck_b
    shape: {cylinder: {radius: 0.05, height: 0.03}}
    position: [-0.06, 0.015, -0.11]
    color: [0.1, 0.3, 0.9]
    material: {kind: rigid, density: 1200, restitution: 0.6, friction: 0.15}
  - name: puck_c
    shape: {cylinder: {radius: 0.05, height: 0.03}}
    position: [0.06, 0.015, -0.11]
    color: [0.1, 0.3, 0.9]
    material: {kind: rigid, density: 1200, restitution: 0.6, friction: 0.15}
  - name: puck_d
    shape: {cylinder: {radius: 0.05, height: 0.03}}
    position: [0, 0.015, -0.22]
    color: [0.95, 0.8, 0.1]
    material: {kind: rigid, density: 1200, restitution: 0.6, friction: 0.15}
cameras:
  reference: {position: [0, 1.2, 1.4], look_at: [0, 0, 0], fov_deg: 45, width: 256, height: 256}
  orbit: {frames: 36, elevation_deg: 35, kind: orbit-right}
