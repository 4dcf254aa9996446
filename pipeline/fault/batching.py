"""Grouping of a scene's realizations into batched DEM jobs (``numerics.realizations_per_gpu``).

One ``python -m pipeline.fault --batch`` job per group faults its realizations in shared
launches (:mod:`pipeline.fault.batch_run`). Groups are consecutive and of fixed size (the last
one may be smaller). Read by the workflow when it parses (no Warp import here).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pipeline.stages import consecutive_groups

if TYPE_CHECKING:
    from pipeline.config import Scene

__all__ = ["AUTO_BATCH_PARTICLES", "estimated_discs", "realization_batches", "realizations_per_job"]

#: discs per batched job that ``numerics.realizations_per_gpu: auto`` aims at: the rate of one
#: assembly on a GPU grows about sevenfold from 1e4 to 1e5 discs and by a third beyond
#: (H200, Warp 1.5.1: 4.7e8, 3.19e9 and 4.27e9 particle-steps/s at 9.8k, 99k and 1e6 discs)
AUTO_BATCH_PARTICLES = 100_000


def estimated_discs(scene: Scene) -> float:
    """Discs of one packing of the scene: the pack stage's target solid fraction of the box
    over the mean disc area (diameters uniform in [d_min, d_max])."""
    # the pack stage (NumPy, Warp) is imported only here: `auto` needs its target fraction
    from pipeline.pack import target_fraction

    d, p = scene.domain, scene.particles
    lo, hi = p.diameter_min, p.diameter_max
    mean_d2 = lo * lo if hi == lo else (hi**3 - lo**3) / (3.0 * (hi - lo))
    return target_fraction(d.width, d.height, lo, hi) * d.width * d.height / (0.25 * math.pi * mean_d2)


def realizations_per_job(scene: Scene) -> int:
    """Realizations per batched faulting job on a GPU (``numerics.realizations_per_gpu``).

    An integer is taken as it is; ``auto`` gives enough realizations for about
    :data:`AUTO_BATCH_PARTICLES` discs per job, at most all of the scene's realizations.
    """
    value = scene.numerics.realizations_per_gpu
    count = len(scene.realizations.seeds)
    if value == "auto":
        return max(1, min(count, math.ceil(AUTO_BATCH_PARTICLES / estimated_discs(scene))))
    return int(value)


def realization_batches(scene: Scene) -> list[list[int]]:
    """The realization indices of each batched faulting job: consecutive groups of
    :func:`realizations_per_job` (the last one may be smaller)."""
    return consecutive_groups(len(scene.realizations.seeds), realizations_per_job(scene))
