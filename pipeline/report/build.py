"""The report's build: read the inputs, draw the figures, write the page, publish the folder."""

from __future__ import annotations

import argparse
import datetime as _dt
import html
import logging
import os
import platform
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np
import xarray as xr

from pipeline import __version__
from pipeline.cli import stage_entry
from pipeline.config import Scene, load_scene
from pipeline.ensemble import Realization, collect_inputs
from pipeline.io import InputError, read_dataset, sha256_of
from pipeline.report.figures import FIGURES, REALIZATIONS_SHOWN, ReportData
from pipeline.report.images import image_sections
from pipeline.report.page import fmt, metrics_tables, not_listed, page, section, table

LOG = logging.getLogger("pipeline.report")


def _versions() -> dict[str, str]:
    import netCDF4
    import scipy

    return {
        "pipeline": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "xarray": xr.__version__,
        "netCDF4": netCDF4.__version__,
        "matplotlib": matplotlib.__version__,
    }


def provenance_html(
    scene: Scene,
    ens: xr.Dataset,
    ens_path: Path,
    files: Sequence[Path],
    given: int | None = None,
    shown: int = REALIZATIONS_SHOWN,
) -> str:
    """Scene YAML, versions, seeds and input checksums as HTML.

    The per-realization tables list the first ``shown`` realizations (seeds) and their inputs;
    the page says how many rows are left out and where they are (ensemble.nc records them all).

    Parameters
    ----------
    scene : Scene
        The report's scene.
    ens : xarray.Dataset
        The ensemble (contents of ensemble.nc).
    ens_path : Path
        ensemble.nc (its own sha256 is listed).
    files : sequence of Path
        Per-realization files whose data the report read (listed with their sha256).
    given : int, optional
        Per-realization files given to the report, of which only ``files`` were read
        (the others were grouped by their attributes); default ``len(files)``.
    shown : int
        Most realizations listed.

    Returns
    -------
    str
        HTML fragment.
    """
    versions = _versions()
    rows = [[k, v] for k, v in versions.items()]
    rows.append(["pipeline (ensemble.nc)", str(ens.attrs.get("pipeline_version", "?"))])
    out = "<h3>Versions</h3>" + table(["package", "version"], rows, left=2)
    n = ens.sizes["realization"]
    shown = min(n, shown)
    seeds = zip(ens["realization"].values[:shown], ens["seed"].values[:shown], strict=True)
    out += "<h3>Realizations and seeds</h3>" + table(["realization", "seed"], [[str(k), str(v)] for k, v in seeds])
    out += not_listed(n, shown, "ensemble.nc (coordinate seed)")
    recorded = [item for item in str(ens.attrs.get("inputs", "")).split("; ") if " sha256:" in item]
    paths = [p for p in str(ens.attrs.get("input_paths", "")).split("; ") if p]
    names = paths if len(paths) == len(recorded) else [item.split(" sha256:")[0] for item in recorded]
    per_realization = max(1, -(-len(recorded) // max(n, 1)))  # inputs recorded per realization
    listed = min(len(recorded), shown * per_realization)
    rows = [[ens_path.name, sha256_of(ens_path)]]
    rows += [[name, item.split(" sha256:")[-1]] for name, item in zip(names[:listed], recorded[:listed], strict=True)]
    out += "<h3>Inputs (sha256)</h3>" + table(["file", "sha256"], rows, left=2)
    out += not_listed(len(recorded), listed, "ensemble.nc (global attributes inputs and input_paths)")
    if files:
        rows = [[str(p), sha256_of(p)] for p in files]
        given = len(files) if given is None else given
        others = f"; the other {given - len(files)} given were grouped by their attributes only" * (given > len(files))
        out += f"<p>Per-realization files whose data the report read{others}:</p>"
        out += table(["file", "sha256"], rows, left=2)
    out += (
        f"<h3>Scene '{html.escape(scene.name)}' (sha256 {html.escape(scene.sha256)})</h3>"
        f"<pre>{html.escape(str(ens.attrs.get('scene', scene.to_yaml())))}</pre>"
    )
    out += f"<h3>History</h3><pre>{html.escape(str(ens.attrs.get('history', '')))}</pre>"
    return out


#: Per-realization profiles of ensemble.nc that no figure or table of the report shows (not read).
NOT_DRAWN = ("fault_zone_width_profile", "rms_amplitude")


def read_ensemble(path: Path, shown: int = REALIZATIONS_SHOWN) -> tuple[xr.Dataset, xr.DataArray | None]:
    """ensemble.nc without its ``N x N`` variables (nor :data:`NOT_DRAWN`), and the first ``shown`` gather correlations.

    Parameters
    ----------
    path : Path
        ensemble.nc.
    shown : int
        Realizations of the gather-correlation block read.

    Returns
    -------
    tuple
        The dataset (in memory) and ``gather_correlation`` of realizations ``0:shown`` with each
        other (None if the ensemble has none).
    """
    try:
        with xr.open_dataset(path, engine="netcdf4", decode_times=False) as handle:
            pairs = [str(v) for v, var in handle.data_vars.items() if "realization_other" in var.dims]
            pairs += [v for v in NOT_DRAWN if v in handle.data_vars]
            corr = None
            if "gather_correlation" in handle:
                corr = handle["gather_correlation"].isel(realization=slice(shown), realization_other=slice(shown))
                corr = corr.load()
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable NetCDF file ({exc})") from None
    return read_dataset(path, drop_variables=pairs), corr


def _read_realization_files(realizations: Sequence[Realization], kind: str, limit: int) -> dict[int, xr.Dataset]:
    """The ``kind`` files of the first ``limit`` realizations that have one, by realization index."""
    out = {}
    for r in realizations:
        if kind in r.files and len(out) < limit:
            out[r.index] = read_dataset(r.files[kind])
    return out


def _read_stage_file(path: Path, stage: str, variable: str) -> xr.Dataset:
    """A file of ``stage`` holding ``variable``, in memory; else an InputError naming the file."""
    ds = read_dataset(path)
    if ds.attrs.get("stage") != stage or variable not in ds:
        article = "an" if stage[0] in "aeiou" else "a"
        raise InputError(f"{path}: not {article} {stage}.nc (stage {ds.attrs.get('stage')!r})")
    return ds


def regime_sections(tables: Sequence[Path], out_dir: Path) -> str:
    """HTML of the failure-regime maps (:func:`pipeline.regime.report_section`)."""
    from pipeline.regime import report_section

    return "".join(report_section(Path(t), out_dir) for t in tables)


def study_sections(studies: Sequence[tuple[Path, xr.Dataset]], out_dir: Path) -> str:
    """HTML of the speed-against-accuracy studies ((study.nc, its contents) each): table and
    one Pareto figure per knob."""
    from pipeline.report.page import figure_html
    from pipeline.study import plot_pareto, study_table_html

    parts = []
    for path, ds in studies:
        name = str(ds.attrs.get("study_name", Path(path).stem))
        figures = plot_pareto(ds, out_dir, prefix=f"study_{name}_")
        parts.append(
            f"<h3>{html.escape(name)}</h3><p>{html.escape(str(ds.attrs.get('study_description', '')))} "
            f"Seeds {html.escape(str(ds.attrs.get('study_seeds', '')))}; a misfit below its noise column is "
            "not distinguishable from seed-to-seed variation.</p>"
            + study_table_html(ds)
            + "".join(figure_html(f, f.stem) for f in figures)
        )
    return '<h2 id="study">Speed against accuracy</h2>' + "".join(parts) if parts else ""


def build_report(
    scene: Scene,
    ens_path: Path,
    out_dir: Path,
    files: Sequence[Path] = (),
    compare: Sequence[Path] = (),
    studies: Sequence[Path] = (),
    regime_maps: Sequence[Path] = (),
    image_ensemble: Path | None = None,
    shown: int = REALIZATIONS_SHOWN,
) -> Path:
    """Write ``index.html`` and its figures into ``out_dir`` (which must exist, empty).

    Parameters
    ----------
    scene : Scene
        The scene of the ensemble.
    ens_path : Path
        ensemble.nc.
    out_dir : Path
        Folder to write into.
    files : sequence of Path
        Per-realization files (strain, model, shots, dem).
    compare : sequence of Path
        ensemble.nc files of other scenes for the dip-against-friction figure.
    studies : sequence of Path
        study.nc files (:mod:`pipeline.study`): their tables and Pareto figures.
    regime_maps : sequence of Path
        Regime-map tables (:mod:`pipeline.regime`): their table and figure.
    image_ensemble : Path, optional
        image_ensemble.nc: the seismic-image section (:mod:`pipeline.report.images`).
    shown : int
        Most realizations drawn one by one or listed one per row; the page counts the others.

    Returns
    -------
    Path
        ``out_dir / "index.html"``.
    """
    ens, gather_correlation = read_ensemble(ens_path, shown)
    if ens.attrs.get("stage") != "ensemble":
        raise InputError(f"{ens_path}: stage is {ens.attrs.get('stage')!r}, not an ensemble.nc")
    for key in ("fault_zone_probability", "fault_dip", "volumetric_strain_mean"):
        if key not in ens:
            raise InputError(f"{ens_path}: required variable '{key}' is missing")
    if ens.attrs.get("scene_name", scene.name) != scene.name:
        raise InputError(f"{ens_path}: ensemble of scene '{ens.attrs.get('scene_name')}', not '{scene.name}'")
    others = {}
    for p in compare:
        e = _read_stage_file(p, "ensemble", "fault_dip_mean")
        others[str(e.attrs.get("scene_name", Path(p).stem))] = e
    # the study files too before any figure is drawn: a wrong one is refused before the work
    study_data = [(Path(p), _read_stage_file(p, "study", "knob")) for p in studies]
    if not files:
        recorded = [Path(p) for p in str(ens.attrs.get("input_paths", "")).split("; ") if p]
        files = [p for p in recorded if p.is_file()]
    realizations = collect_inputs(files) if files else []
    data = ReportData(
        scene,
        ens,
        strains=_read_realization_files(realizations, "strain", 1),
        models=_read_realization_files(realizations, "model", 4),
        shots=_read_realization_files(realizations, "shots", 3),
        others=others,
        gather_correlation=gather_correlation,
        limit=shown,
    )
    by_index = {r.index: r for r in realizations}
    read = [
        by_index[k].files[kind]
        for kind, held in (("strain", data.strains), ("model", data.models), ("shots", data.shots))
        for k in held
    ]
    written: dict[str, Path] = {}
    for name, figure in FIGURES.items():
        path = figure.draw(data, out_dir / f"{name}.png")
        if path is not None:
            written[name] = path
            LOG.info("figure %s", path.name)

    image_html, image_toc = image_sections(image_ensemble, out_dir) if image_ensemble else ("", [])
    n = ens.sizes["realization"]
    t_last = float(ens["throw"][-1])
    dip = ens["fault_dip_mean"].values[-1]
    dip_sd = ens["fault_dip_std"].values[-1]
    mu = ens.attrs.get("friction_dynamic", "")
    sections = []
    for name, figure in FIGURES.items():
        note = figure.note(data) if name in written else ""
        sections.append(section(name, figure.title, figure.caption, written.get(name), figure.missing, note))
        if name == "metrics_vs_throw":
            sections.append('<h2 id="metrics">Metric tables</h2>' + metrics_tables(ens, shown))
    parts = [
        f"<h1>Fault-zone ensemble report: {html.escape(scene.name)}</h1>",
        f"<p>{html.escape(scene.description)}</p>",
        "<p>"
        + html.escape(
            f"{n} realization(s); {scene.fault.dip:g}-degree {scene.fault.direction} basement fault "
            f"(hanging wall to the {scene.fault.dip_direction}), throws "
            f"{', '.join(f'{t:g}' for t in ens['throw'].values)} m; dynamic friction {mu}. "
            f"At {t_last:g} m throw the fitted fault dips {fmt(dip)} ± {fmt(dip_sd, 2)} degrees "
            f"(mean ± std over realizations). Fault-zone threshold: max shear strain > "
            f"{ens.attrs.get('threshold_max_shear_strain')} or |eps_v| > "
            f"{ens.attrs.get('threshold_volumetric_strain')}."
        )
        + "</p>",
        '<p class="note">' + html.escape(str(ens.attrs.get("masking", ""))) + ".</p>",
        "<ul>"
        + "".join(f'<li><a href="#{s}">{html.escape(FIGURES[s].title)}</a></li>' for s in FIGURES)
        + "".join(f'<li><a href="#{s}">{html.escape(t)}</a></li>' for s, t in image_toc)
        + '<li><a href="#metrics">Metric tables</a></li><li><a href="#provenance">Provenance</a></li></ul>',
        *sections,
        image_html,
        study_sections(study_data, out_dir),
        regime_sections(regime_maps, out_dir),
        '<h2 id="provenance">Provenance</h2>' + provenance_html(scene, ens, ens_path, read, len(files), shown),
        f"<p class='note'>Written {_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')} by "
        f"pipeline.report {html.escape(__version__)}.</p>",
    ]
    index = out_dir / "index.html"
    index.write_text(page(f"{scene.name}: fault-zone ensemble report", parts), encoding="utf-8")
    return index


def _run(args: argparse.Namespace) -> None:
    scene = load_scene(args.scene)
    ens_path = Path(args.input)
    files = [Path(p) for p in args.files]
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    if out.resolve() == Path.cwd().resolve() or not out.resolve().name:
        raise InputError(f"{out}: give a folder of its own for the report")
    if out.is_dir():
        foreign = [p.name for p in out.iterdir() if not (p.name == "index.html" or p.suffix == ".png")]
        if foreign:
            raise InputError(
                f"{out}: not a report folder (holds {', '.join(sorted(foreign)[:3])}); refusing to replace it"
            )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        build_report(
            scene,
            ens_path,
            tmp,
            files,
            [Path(p) for p in args.compare],
            [Path(p) for p in args.study],
            [Path(p) for p in args.regime_map],
            Path(args.image_ensemble) if args.image_ensemble else None,
        )
        os.chmod(tmp, 0o755)
        if out.exists():
            old = out.with_name(f".{out.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    LOG.info("wrote %s", out / "index.html")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m pipeline.report``; returns the exit code."""
    parser = argparse.ArgumentParser(prog="pipeline.report", description="A self-contained HTML report of an ensemble.")
    parser.add_argument("--scene", required=True, help="scene YAML file")
    parser.add_argument("--input", required=True, help="ensemble.nc of the scene")
    parser.add_argument("--out", required=True, help="output folder (index.html and PNG figures)")
    for flag, metavar, what in (
        ("--regime-map", "CSV", "regime-map table of pipeline.regime (docs/regime_map.csv): its table and figure"),
        ("--compare", "ENSEMBLE", "ensemble.nc of another scene for the dip-against-friction figure"),
        ("--study", "STUDY", "study.nc of pipeline.study: its table and Pareto figures"),
    ):
        parser.add_argument(flag, action="append", default=[], metavar=metavar, help=f"{what} (repeatable)")
    parser.add_argument("--image-ensemble", metavar="NC", help="image_ensemble.nc: the seismic-image section")
    parser.add_argument(
        "files", nargs="*", metavar="FILE", help="per-realization strain.nc, model.nc, shots.nc, dem.nc files"
    )
    return stage_entry(_run, parser, argv)


if __name__ == "__main__":
    raise SystemExit(main())
