# An elastic jelly cube dropped onto the floor: it squashes, wobbles and bounces (MPM).
name: jelly_drop
description: elastic jelly cube dropped from 0.5 m
duration: 1.5
fps: 30
ground: {height: 0.0, friction: 0.4, restitution: 0.0, texture: checker}
objects:
  - name: jelly
    shape: {box: {extents: [0.2, 0.2, 0.2]}}
    position: [0, 0.5, 0]
    orientation: [0.9659258, 0.0, 0.0, 0.2588190]   # 30 degrees about z: lands on an edge
    color: [0.2, 0.8, 0.35]
    material: {kind: elastic, E: 5.0e4, nu: 0.3, density: 1000, model: fixed_corotated}
cameras:
  reference: {position: [0, 0.6, 1.6], look_at: [0, 0.2, 0], fov_deg: 45, width: 256, height: 256}
  orbit: {frames: 36, elevation_deg: 15, kind: orbit-left}
