# Example dataset of the engine's example pipeline (nodes/examples.py): 2-D heat
# diffusion of one sine mode, compared with the analytic decay. Real numeric work,
# small enough for a laptop: `cp4d build datasets/heat/dataset.yaml`.
name: heat
defaults:
  grid: {n: 48, length: 1.0}
  heat: {t_end: 0.5, frames: 20, amplitude: 1.0}
  render: {fps: 10}
scenes:
  - scenes/heat-a.yaml
  - scenes/heat-b.yaml
  - scenes/heat-c.yaml
  - scenes/heat-d.yaml
  - {file: scenes/heat-a.yaml, overrides: {name: heat-a-fine, grid: {n: 96}}}
  - {file: scenes/heat-b.yaml, overrides: {name: heat-b-noisy, init: {noise: 0.05}}}
