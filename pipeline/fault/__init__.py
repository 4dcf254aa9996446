"""DEM faulting stage on Warp: bonded discs, Coulomb friction with history, fault kinematics.

Modules: :mod:`~pipeline.fault.kernels` (Warp kernels), :mod:`~pipeline.fault.engine`
(device state and stepping), :mod:`~pipeline.fault.boundaries` (rigid moving segments),
:mod:`~pipeline.fault.lattice` (regular packings for tests and benchmarks) and
:mod:`~pipeline.fault.driver` (the stage: settle, bond, fault, write dem.nc).
"""
