# Water poured from a nozzle into a container (PBD emitter, static mesh collider).
name: pour
description: pouring water into a container
duration: 1.5
fps: 30
ground: {height: 0.0, friction: 0.3, texture: wood}
objects:
  - name: container
    shape: {mesh: {path: assets/container.obj}}
    position: [0, 0.1155016, 0]   # the mesh is centred on its centre of mass
    color: [0.75, 0.75, 0.8]
    material: {kind: static, friction: 0.1}
  - name: water
    position: [0, 0.6, 0]
    color: [0.45, 0.68, 0.9]     # what 10 cm of this water transmits
    material:
      kind: fluid
      rest_density: 1000
      viscosity: 0.02
      emitter: {rate: 4.0e-4, velocity: [0, -1.0, 0], radius: 0.03, start: 0.0, stop: 1.0}
cameras:
  reference: {position: [0, 0.8, 1.3], look_at: [0, 0.25, 0], fov_deg: 45, width: 192, height: 256}
  orbit: {frames: 36, elevation_deg: 35, kind: orbit-left}
