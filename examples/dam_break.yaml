# A water column released in a glass-walled tank (Martin & Moyce's dam break), PBD fluid.
# The walls are 0.7 m tall: the surge up the far wall reaches ~0.6 m and went over 0.5 m ones.
name: dam_break
description: water column collapsing in a tank
duration: 1.5
fps: 30
ground: {height: 0.0, friction: 0.1, texture: tiles}
objects:
  - name: water
    shape: {box: {extents: [0.2, 0.4, 0.2]}}
    position: [-0.29, 0.2, 0]
    color: [0.45, 0.68, 0.9]     # what 10 cm of this water transmits (deeper reads darker)
    material: {kind: fluid, rest_density: 1000, viscosity: 0.01}
  - {name: wall_left, shape: {box: {extents: [0.02, 0.7, 0.24]}}, position: [-0.4, 0.35, 0], color: [0.7, 0.8, 0.85], material: {kind: static, friction: 0.0}}
  - {name: wall_right, shape: {box: {extents: [0.02, 0.7, 0.24]}}, position: [0.4, 0.35, 0], color: [0.7, 0.8, 0.85], material: {kind: static, friction: 0.0}}
  - {name: wall_back, shape: {box: {extents: [0.82, 0.7, 0.02]}}, position: [0, 0.35, -0.11], color: [0.7, 0.8, 0.85], material: {kind: static, friction: 0.0}}
  - {name: wall_front, shape: {box: {extents: [0.82, 0.7, 0.02]}}, position: [0, 0.35, 0.11], color: [0.8, 0.9, 0.95], opacity: 0.15, material: {kind: static, friction: 0.0}}
cameras:
  reference: {position: [0, 0.7, 1.4], look_at: [0, 0.15, 0], fov_deg: 45, width: 256, height: 192}
  orbit: {frames: 36, elevation_deg: 30, kind: arc, degrees: 80}
