"""Stage ``report``: a self-contained HTML report of a scene's ensemble, with matplotlib figures.

``python -m pipeline.report --scene S.yaml --input ensemble.nc --out report/ [FILES...]
[--compare OTHER_ENSEMBLE.nc ...] [--study STUDY.nc ...]``

Writes ``report/index.html`` and PNG figures beside it; the page uses inline CSS only and
references nothing but those PNG files (no CDN, scripts, remote CSS or fonts), so the folder
can be copied or archived as it is. FILES are the per-realization strain.nc / model.nc /
shots.nc / dem.nc files (grouped by their ``stage`` and ``realization`` attributes like the
ensemble stage does); without FILES the paths recorded in ensemble.nc (``input_paths``) are
used where they exist. ``--compare`` adds the ensembles of other scenes (for example the
paper's mu_d = 0.1 and 0.3 scenes) to a dip-against-friction figure: the paper's claim that a
smaller dynamic friction gives a flatter fault is read there.

Modules: :mod:`~pipeline.report.figures` (the figure registry: every figure one function
``draw(data, path)``, its title and caption read from ``workflow/report/<name>.rst``, the
same text Snakemake's ``--report`` shows), :mod:`~pipeline.report.page` (HTML page pieces,
also used by the study's own page) and :mod:`~pipeline.report.build` (inputs, the page,
publishing the folder, ``main``). A figure whose data is absent (no shots.nc, no dem.nc, no
``--compare``) is not written and its section says so.

The output folder is built in a temporary folder beside ``--out`` and renamed into place
once complete; on bad input (exit 2) nothing is written. An existing ``--out`` is replaced
only if it holds nothing but ``index.html`` and PNG files (a previous report).
"""

__all__ = ["FIGURES", "build_report", "main"]


def __getattr__(name: str):
    # the stage and its figures (matplotlib, xarray) load only when asked for: the workflow
    # reads the figure catalog (pipeline.report.catalog) when it parses
    if name in ("build_report", "main"):
        from pipeline.report import build

        return getattr(build, name)
    if name == "FIGURES":
        from pipeline.report.figures import FIGURES

        return FIGURES
    raise AttributeError(f"module 'pipeline.report' has no attribute {name!r}")
