"""Which figures the report has, in page order, and which scenes draw them (no matplotlib here).

Read by the workflow when it parses (``workflow/rules/report.smk`` registers the figures the
report of a scene always writes), so that loading the workflow does not import the plotting
stack. The figures themselves (how each one is drawn, what the page says without it) are in
:data:`pipeline.report.figures.FIGURES`, which follows this catalog's names and order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pipeline.config import Scene

__all__ = ["FIGURE_SPECS", "FigureSpec", "workflow_figures"]


@dataclass(frozen=True)
class FigureSpec:
    """When one figure of the report is drawn.

    Parameters
    ----------
    name : str
        File stem (``<name>.png``) and caption file (``workflow/report/<name>.rst``).
    needs_shots : bool
        Drawn only for scenes with shots.
    needs_compare : bool
        Drawn only with other scenes' ensembles (``--compare``): not part of the workflow's report.
    """

    name: str
    needs_shots: bool = False
    needs_compare: bool = False


#: Every figure of the report, by name, in page order.
FIGURE_SPECS: dict[str, FigureSpec] = {
    s.name: s
    for s in (
        FigureSpec("strain_panels"),
        FigureSpec("shear_panels"),
        FigureSpec("vp_realizations"),
        FigureSpec("ensemble_maps"),
        FigureSpec("fault_zone_probability"),
        FigureSpec("metric_histograms"),
        FigureSpec("metrics_vs_throw"),
        FigureSpec("sem_decay"),
        FigureSpec("shot_gathers", needs_shots=True),
        FigureSpec("shot_spread", needs_shots=True),
        FigureSpec("friction_strain_panels", needs_compare=True),
        FigureSpec("dip_vs_friction", needs_compare=True),
    )
}


def workflow_figures(scene: Scene) -> list[str]:
    """Figures the workflow's report of ``scene`` always writes (registered with Snakemake).

    Parameters
    ----------
    scene : pipeline.config.Scene
        The validated scene.

    Returns
    -------
    list of str
        Figure names, in page order.
    """
    return [
        s.name for s in FIGURE_SPECS.values() if not s.needs_compare and (not s.needs_shots or scene.wants("shots"))
    ]
