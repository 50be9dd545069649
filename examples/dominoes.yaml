# Ten dominoes; the first is tipped over and the chain falls in order.
name: dominoes
description: a chain of ten dominoes falling in order
duration: 2.0
fps: 60
ground: {height: 0.0, friction: 0.6, restitution: 0.0, texture: wood}
objects:
  - name: domino_0
    shape: {box: {extents: [0.02, 0.2, 0.1]}}
    position: [-0.45, 0.1, 0]
    angular_velocity: [0, 0, -3.0]
    color: [0.90, 0.85, 0.30]
    material: {kind: rigid, density: 700, restitution: 0.1, friction: 0.4}
  - name: domino_1
    shape: {box: {extents: [0.02, 0.2, 0.1]}}
    position: [-0.35, 0.1, 0]
    color: [0.84, 0.85, 0.35]
    material: {kind: rigid, density: 700, restitution: 0.1, friction: 0.4}
  - name: domino_2
    shape: {box: {extents: [0.02, 0.2, 0.1]}}
    position: [-0.25, 0.1, 0]
    color: [0.78, 0.85, 0.40]
    material: {kind: rigid, density: 700, restitution: 0.1, friction: 0.4}
  - name: domino_3
    shape: {box: {extents: [0.02, 0.2, 0.1]}}
    position: [-0.15, 0.1, 0]
    color: [0.72, 0.85, 0.45]
    material: {kind: rigid, density: 700, restitution: 0.1, friction: 0.4}
  - name: domino_4
    shape: {box: {extents: [0.02, 0.2, 0.1]}}
    position: [-0.05, 0.1, 0]
    color: [0.66, 0.85, 0.50]
    material: {kind: rigid, density: 700, restitution: 0.1, friction: 0.4}
  - name: domino_5
    shape: {box: {extents: [0.02, 0.2, 0.1]}}
    position: [0.05, 0.1, 0]
    color: [0.60, 0.85, 0.55]
    material: {kind: rigid, density: 700, restitution: 0.1, friction: 0.4}
  - name: domino_6
    shape: {box: {extents: [0.02, 0.2, 0.1]}}
    position: [0.15, 0.1, 0]
    color: [0.54, 0.85, 0.60]
    material: {kind: rigid, density: 700, restitution: 0.1, friction: 0.4}
  - name: domino_7
    shape: {box: {extents: [0.02, 0.2, 0.1]}}
    position: [0.25, 0.1, 0]
    color: [0.48, 0.85, 0.65]
    material: {kind: rigid, density: 700, restitution: 0.1, friction: 0.4}
  - name: domino_8
    shape: {box: {extents: [0.02, 0.2, 0.1]}}
    position: [0.35, 0.1, 0]
    color: [0.42, 0.85, 0.70]
    material: {kind: rigid, density: 700, restitution: 0.1, friction: 0.4}
  - name: domino_9
    shape: {box: {extents: [0.02, 0.2, 0.1]}}
    position: [0.45, 0.1, 0]
    color: [0.36, 0.85, 0.75]
    material: {kind: rigid, density: 700, restitution: 0.1, friction: 0.4}
cameras:
  reference: {position: [0.3, 0.7, 1.6], look_at: [0, 0.1, 0], fov_deg: 45, width: 256, height: 192}
  orbit: {frames: 48, elevation_deg: 20, kind: arc, degrees: 90}
