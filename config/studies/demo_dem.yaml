# DEM knobs on the default scene: each setting against the finest one, three seeds each.
name: demo_dem
description: Time-step safety, loading rate, mass scaling, neighbour skin, precision and particle size.
scene: ../config.yaml
seeds: [101, 102, 103]
upto: model
reference:
  numerics.dt_safety: 0.05
  fault.rate: 1.0
knobs:
  dt_safety:
    settings:
      - {numerics.dt_safety: 0.1}
      - {numerics.dt_safety: 0.2}
      - {numerics.dt_safety: 0.3}
  loading_rate:
    settings:
      - {fault.rate: 2.0}
      - {fault.rate: 4.0}
  mass_scaling:
    settings:
      - {numerics.mass_scaling: 4.0}
      - {numerics.mass_scaling: 16.0}
  skin:
    settings:
      - {numerics.skin: 0.05}
      - {numerics.skin: 0.5}
  precision:
    settings:
      - {numerics.precision: float32}
  particle_size:
    settings:
      - {particles.diameter_min: 3.0, particles.diameter_max: 6.0}
  budget:                        # the README's three budgets; the reference is "publication"
    settings:
      - {numerics.dt_safety: 0.1, fault.rate: 2.0}                      # default (the shipped scene)
      - {numerics.dt_safety: 0.2, fault.rate: 4.0}                      # quick look
