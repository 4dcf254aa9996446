"""The numerical rock laboratory: macro-properties of the DEM material, and its calibration.

``python -m pipeline.calibrate --scene S.yaml --out calibration.nc`` cuts specimens from the
scene's size distribution and materials and tests them with the faulting stage's engine
(:mod:`pipeline.calibrate.lab`, :mod:`pipeline.calibrate.analysis`); materials stated as rock
properties get their micro-parameters from :mod:`pipeline.calibrate.inversion`.
"""
