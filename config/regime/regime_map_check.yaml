# A check of the regime map with the current engine (1 s loading ramp, the default scene's
# 0.5 m/s): four Pi values across the three regimes, mu_d 0.3, two seeds a point. Run:
# python -m pipeline.regime map --study config/regime/regime_map_check.yaml
#   --out docs/regime_map_check.csv --jobs 2
name: regime_map_check
description: The regime map's boundaries checked with the loading ramp at 0.5 m/s, two seeds a point.
scene: ../config.yaml
seeds: [1, 2]
pi: [0.3, 1.0, 2.3, 10.0]
friction_dynamic: [0.3]
