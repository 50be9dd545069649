# A rubber ball rolls and bounces down a static 20-degree ramp (MPM against a static collider).
name: rubber_ball_ramp
description: elastic rubber ball on a static ramp
duration: 1.5
fps: 30
ground: {height: 0.0, friction: 0.5, texture: concrete}
objects:
  - name: ramp
    shape: {box: {extents: [1.0, 0.04, 0.4]}}
    position: [0, 0.18, 0]
    orientation: [0.9848078, 0.0, 0.0, 0.1736482]   # 20 degrees about z, high end at +x
    color: [0.55, 0.4, 0.3]
    material: {kind: static, friction: 0.6}
  - name: ball
    shape: {sphere: {radius: 0.08}}
    position: [0.29, 0.42, 0]
    color: [0.9, 0.3, 0.1]
    material: {kind: elastic, E: 2.0e5, nu: 0.4, density: 1100, model: neo_hookean}
cameras:
  reference: {position: [0, 0.5, 1.8], look_at: [0, 0.2, 0], fov_deg: 45, width: 256, height: 256}
  orbit: {frames: 36, elevation_deg: 20, kind: orbit-left}
