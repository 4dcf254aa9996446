"""Grouping of a scene's realizations into seismic jobs (``acquisition.realizations_per_process``).

One ``python -m pipeline.seismic --batch`` process per group reads the scene and builds or
loads the solver once for all its realizations (:func:`pipeline.seismic.driver.run_batch`).
Groups are consecutive and of fixed size (the last one may be smaller), so a new seed joins
the last group and re-runs only that group's realizations. Read by the workflow when it
parses (no Devito import here).
"""

from __future__ import annotations

from pipeline.stages import consecutive_groups

__all__ = ["realization_batches", "realizations_per_process"]


def realizations_per_process(scene) -> int:
    """Realizations per seismic job (``acquisition.realizations_per_process``; 1 without an acquisition)."""
    acq = scene.acquisition
    return 1 if acq is None else int(acq.realizations_per_process)


def realization_batches(scene) -> list[list[int]]:
    """The realization indices of each seismic job: consecutive groups of :func:`realizations_per_process`."""
    return consecutive_groups(len(scene.realizations.seeds), realizations_per_process(scene))
