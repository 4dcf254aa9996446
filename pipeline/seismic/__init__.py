"""Seismic stage: 2D acoustic and elastic forward modelling with Devito.

Modules: :mod:`~pipeline.seismic.operators` (Devito equations),
:mod:`~pipeline.seismic.solver` (solver class with cached Operator, dt and dispersion
guards), :mod:`~pipeline.seismic.opcache` (on-disk cache of built Operators),
:mod:`~pipeline.seismic.model` (model.nc -> FD grid), :mod:`~pipeline.seismic.analytic`
(wavelet, analytic solutions), :mod:`~pipeline.seismic.segy`, :mod:`~pipeline.seismic.plot`,
:mod:`~pipeline.seismic.driver` (``main(argv)``; ``--batch``: several realizations in one
process), :mod:`~pipeline.seismic.batching` (the workflow's groups of realizations).
"""

__all__ = ["plot_gather"]


def __getattr__(name: str):
    # the figure module (matplotlib, xarray) loads only when asked for: the solvers run
    # where Devito is installed alone
    if name == "plot_gather":
        from pipeline.seismic.plot import plot_gather

        return plot_gather
    raise AttributeError(f"module 'pipeline.seismic' has no attribute {name!r}")
