"""Seismic stage: 2D acoustic and elastic forward modelling with Devito.

Modules: :mod:`~pipeline.seismic.operators` (Devito equations),
:mod:`~pipeline.seismic.solver` (solver class with cached Operator, dt and dispersion
guards), :mod:`~pipeline.seismic.model` (model.nc -> FD grid), :mod:`~pipeline.seismic.analytic`
(wavelet, analytic solutions), :mod:`~pipeline.seismic.segy`, :mod:`~pipeline.seismic.plot`,
:mod:`~pipeline.seismic.driver` (``main(argv)``).
"""

from pipeline.seismic.plot import plot_gather

__all__ = ["plot_gather"]
