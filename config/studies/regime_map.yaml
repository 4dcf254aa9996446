# The failure-regime map on the default geometry (240 m x 60 m cover, 12 m throw): the bond
# strength over the lithostatic stress, Pi = (K r0 / 2 R_mean) / (rho_p g H), swept through
# the bond range r0 (K, and so K / rho g H and the time step, unchanged), against the
# dynamic friction. Run: python -m pipeline.regime map --study config/studies/regime_map.yaml
#   --out docs/regime_map.csv --figure docs/figures/regime_map.png
# Loading at 2 m/s (the rate these numbers were measured at; the default scene now loads at
# 0.5 m/s): below Pi ~0.5 that rate breaks bonds through the whole hanging wall, so the
# low-Pi points show a partly disaggregated hanging wall (README "Failure regimes").
name: regime_map
description: Failure regime of the default cover against Pi and mu_d, three seeds a point.
scene: ../config.yaml
seeds: [1, 2, 3]
pi: [0.1, 0.3, 0.45, 1.0, 2.3, 5.0, 10.0]
friction_dynamic: [0.1, 0.3]
overrides:
  fault.rate: 2.0
