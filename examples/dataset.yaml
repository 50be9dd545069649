# All example scenes as one dataset: `cp4d build examples/dataset.yaml --store out.zarr`.
# `defaults` lie under each scene file's own values (a scene that names a preset keeps it).
name: examples
defaults:
  preset: draft
scenes:
  - bounce.yaml
  - shuffleboard.yaml
  - dominoes.yaml
  - jelly_drop.yaml
  - rubber_ball_ramp.yaml
  - plasticine_squash.yaml
  - sand_pile.yaml
  - snowball.yaml
  - dam_break.yaml
  - pour.yaml
  - ball_on_jelly.yaml
