# The regime map with the current engine (Luding's tangential cap, the 1 s loading ramp, the
# default scene's 0.5 m/s): seven Pi values across the three regimes, mu_d 0.1 and 0.3,
# three seeds a point. Run (2-core CPU, about an hour):
# python -m pipeline.regime map --study config/regime/regime_map_ramp.yaml
#   --out docs/regime_map_ramp.csv --figure docs/figures/regime_map_ramp.png --jobs 2
name: regime_map_ramp
description: The failure-regime map with the loading ramp at 0.5 m/s, three seeds a point.
scene: ../config.yaml
seeds: [1, 2, 3]
pi: [0.1, 0.3, 0.45, 1.0, 2.3, 5.0, 10.0]
friction_dynamic: [0.1, 0.3]
