# Gridding and seismic knobs on the default scene (the DEM runs once per seed and is reused).
name: demo_grid_seismic
description: Strain grid spacing, seismic grid spacing and finite-difference space order.
scene: ../config.yaml
seeds: [101, 102]
upto: shots
reference:
  grid.spacing: 1.0
  acquisition.dx: 0.5
  acquisition.space_order: 8
knobs:
  grid_spacing:
    settings:
      - {grid.spacing: 2.0}
      - {grid.spacing: 4.0}
  seismic_dx:
    settings:
      - {acquisition.dx: 1.0}
      - {acquisition.dx: 2.0}
  space_order:
    settings:
      - {acquisition.space_order: 4}
