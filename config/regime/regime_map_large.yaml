# The regime map on a twice larger geometry (480 m x 120 m cover, 24 m throw, the same discs,
# so four times as many): do the regime boundaries of docs/regime_map_ramp.csv hold when the
# cover is twice as thick? Pi is set through r0 as there (K, the time step and the loading,
# 0.5 m/s with the 1 s ramp, unchanged). Run (2-core CPU, about 15 minutes):
# python -m pipeline.regime map --study config/regime/regime_map_large.yaml
#   --out docs/regime_map_large.csv --figure docs/figures/regime_map_large.png --jobs 2
name: regime_map_large
description: The failure-regime map on a twice larger cover (480 x 120 m), two seeds a point.
scene: ../config.yaml
seeds: [1, 2]
pi: [0.3, 0.45, 1.0, 5.0, 10.0]
friction_dynamic: [0.3]
overrides:
  domain.width: 480.0
  domain.height: 120.0
  layers: [{material: rock, top: 120.0}]
  fault.x0: 180.0
  fault.throw: 24.0
  snapshots.throws: [6.0, 12.0, 18.0, 24.0]
  grid.window: {x_min: 0.0, x_max: 480.0, z_min: 0.0, z_max: 120.0}
