"""Speed against accuracy: sweep the knobs of docs/design.md §6 and measure cost and error.

A study (``config/studies/*.yaml``, schema ``workflow/schemas/study.schema.yaml``) names a
base scene, the overrides that make its finest (reference) setting, several seeds, and
knobs, each a list of settings (dotted scene keys). Every setting runs the chain for every
seed; results are cached per stage by the scene sections that stage depends on, so a grid
or seismic knob reuses the DEM runs.

Cost: wall time, peak resident memory (of the stage processes), particle-steps, grid-point
updates. Error, against the reference's ensemble mean on the reference grid: normalised
L2 misfit of the ensemble-mean volumetric strain, maximum shear strain and Vp fields;
fault dip and zone-width error; trace misfit. DEM is chaotic, so particle paths are never
compared; each error comes with the misfit that seed noise alone would give
(``*_noise``), so a reader can tell error from noise.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import math
import os
import subprocess
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import xarray as xr
import yaml

from pipeline.cli import StageError, stage_entry
from pipeline.config import SCHEMA_PATH, ConfigError, Scene, load_scene, read_yaml, read_yaml_file
from pipeline.io import read_dataset, write_dataset

LOG = logging.getLogger("pipeline.study")
STUDY_SCHEMA = SCHEMA_PATH.with_name("study.schema.yaml")

#: Chain stages in order, the file each writes, and the scene sections its result depends on.
STAGES: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("pack", "packing.nc", ("domain", "particles", "materials", "layers")),
    ("fault", "dem.nc", ("fault", "snapshots", "dem", "numerics")),
    ("grid", "strain.nc", ("grid",)),
    ("rockphys", "model.nc", ("rockphys",)),
    ("seismic", "shots.nc", ("acquisition",)),
)
UPTO = {"strain": "grid", "model": "rockphys", "shots": "seismic"}


@dataclass(frozen=True)
class Setting:
    """One point of a sweep: a knob's name, a label, and its scene overrides."""

    knob: str
    label: str
    overrides: dict[str, Any]


@dataclass(frozen=True)
class Study:
    """A validated study."""

    name: str
    description: str
    scene: Scene
    seeds: tuple[int, ...]
    upto: str
    reference: dict[str, Any]
    settings: tuple[Setting, ...]
    source: Path = field(repr=False)


def load_study(path: str | Path) -> Study:
    """Read and validate a study file; ConfigError names the key on refusal."""
    path = Path(path)
    raw = read_yaml_file(path, "study")
    schema = read_yaml(STUDY_SCHEMA)
    errors = sorted(jsonschema.Draft202012Validator(schema).iter_errors(raw), key=lambda e: list(e.path))
    if errors:
        where = ".".join(str(p) for p in errors[0].absolute_path) or "<study>"
        raise ConfigError(f"{path}: {where}: {errors[0].message}")
    base = load_scene((path.parent / raw["scene"]).resolve())
    reference = dict(raw["reference"])
    settings = []
    for knob, spec in raw["knobs"].items():
        for i, overrides in enumerate(spec["settings"]):
            label = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in overrides.items())
            settings.append(Setting(knob, label, dict(overrides)))
            try:
                _scene_for(base, reference, overrides, raw["seeds"])
            except ConfigError as exc:
                raise ConfigError(f"{path}: knobs.{knob}.settings.{i}: {exc}") from None
    return Study(
        raw["name"],
        raw.get("description", ""),
        base,
        tuple(raw["seeds"]),
        raw.get("upto", "model"),
        reference,
        tuple(settings),
        path,
    )


def _scene_for(base: Scene, reference: dict[str, Any], overrides: dict[str, Any], seeds: Sequence[int]) -> Scene:
    changes = {**reference, **overrides, "realizations.seeds": list(seeds)}
    if "acquisition" not in base.raw:
        changes["outputs"] = [p for p in base.outputs if p != "shots"]
    return base.replace(**changes)


def _stage_key(scene: Scene, stage: str, seed: int) -> str:
    sections: list[str] = []
    for name, _, deps in STAGES:
        sections += deps
        if name == stage:
            break
    subset = {s: scene.raw.get(s) for s in sections}
    text = yaml.safe_dump({"sections": subset, "seed": seed}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass
class RunCost:
    """Cost of one chain run (one setting, one seed)."""

    wall_time: float = 0.0
    peak_memory: float = 0.0
    particle_steps: float = 0.0
    grid_point_updates: float = 0.0
    stage_wall: dict[str, float] = field(default_factory=dict)


def _run_stage(cmd: list[str], log_path: Path) -> tuple[float, float]:
    """Run one stage process; return (wall seconds, peak RSS bytes). StageError on failure."""
    start = time.perf_counter()
    with open(log_path, "w") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    code = os.waitstatus_to_exitcode(status)
    proc.returncode = code
    if code != 0:
        tail = log_path.read_text().strip().splitlines()[-3:]
        raise StageError(f"{' '.join(cmd[2:4])} failed (exit {code}): {' | '.join(tail)}")
    return wall, usage.ru_maxrss * 1024.0


def run_chain(scene: Scene, realization: int, cache: Path, upto: str, device: str = "cpu") -> tuple[dict, RunCost]:
    """Run (or reuse from ``cache``) the chain of one realization up to stage ``upto``.

    Returns the path of each stage's file and the cost of the stages actually run (a
    cached stage costs what it cost when it ran, read back from its ``.cost`` file).
    """
    seed = scene.seed_of(realization)
    files: dict[str, Path] = {}
    cost = RunCost()
    previous: Path | None = None
    for stage, filename, _ in STAGES:
        key = _stage_key(scene, stage, seed)
        folder = cache / stage / key
        folder.mkdir(parents=True, exist_ok=True)
        out = folder / filename
        cost_file = folder / "cost.yaml"
        if not (out.exists() and cost_file.exists()):
            scene_file = folder / "scene.yaml"
            scene_file.write_text(scene.to_yaml())
            cmd = [sys.executable, "-m", f"pipeline.{stage}", "--scene", str(scene_file), "--out", str(out)]
            if stage == "pack":
                cmd += ["--realization", str(realization)]
            else:
                cmd += ["--input", str(previous)]
            if stage == "fault":
                cmd += ["--device", device]
            if stage == "seismic":  # coarse settings are the point of a dx/space-order sweep
                cmd += ["--threads", "1", "--allow-coarse"]
            LOG.info("%s seed %d: running %s", scene.name, seed, stage)
            wall, rss = _run_stage(cmd, folder / f"{stage}.log")
            cost_file.write_text(yaml.safe_dump({"wall_time": wall, "peak_memory": rss}))
        measured = yaml.safe_load(cost_file.read_text())
        cost.stage_wall[stage] = measured["wall_time"]
        cost.wall_time += measured["wall_time"]
        cost.peak_memory = max(cost.peak_memory, measured["peak_memory"])
        files[stage] = out
        previous = out
        if stage == UPTO[upto]:
            break
    with xr.open_dataset(files["fault"]) as dem:
        steps = float(dem.attrs.get("steps_total", 0))
        cost.particle_steps = steps * dem.sizes["particle"]
    if "seismic" in files:
        with xr.open_dataset(files["seismic"]) as shots:
            cost.grid_point_updates = float(shots.attrs.get("grid_point_updates", 0))
    return files, cost


def _final(ds: xr.Dataset, name: str) -> xr.DataArray:
    return ds[name].isel(throw=-1) if "throw" in ds[name].dims else ds[name]


def ensemble_fields(files: list[dict[str, Path]], names: Sequence[tuple[str, str]]) -> dict[str, list[xr.DataArray]]:
    """Per-realization fields at the final throw: ``names`` lists (stage, variable)."""
    out: dict[str, list[xr.DataArray]] = {var: [] for _, var in names}
    for chain in files:
        for stage, var in names:
            if stage in chain:
                with xr.open_dataset(chain[stage]) as ds:
                    field_ = _final(ds, var).load()
                    if "rock_mask" in ds:  # the air/water fill above the surface is not rock
                        field_ = field_.where(_final(ds, "rock_mask").load() == 1)
                out[var].append(field_)
    return {k: v for k, v in out.items() if v}


def relative_misfit(field_: xr.DataArray, reference: xr.DataArray) -> float:
    """Normalised L2 misfit ||f - r|| / ||r|| over cells valid in both, on the reference grid.

    ``field_`` is linearly interpolated onto the reference grid where the grids differ.
    """
    if field_.shape != reference.shape or not all(
        np.array_equal(field_[d].values, reference[d].values) for d in reference.dims if d in field_.coords
    ):
        field_ = field_.interp({d: reference[d] for d in reference.dims if d in field_.dims})
    f, r = field_.values, reference.values
    valid = np.isfinite(f) & np.isfinite(r)
    norm = math.sqrt(float(np.sum(r[valid] ** 2)))
    if not valid.any() or norm == 0.0:
        return float("nan")
    return math.sqrt(float(np.sum((f[valid] - r[valid]) ** 2))) / norm


def _mean(fields: list[xr.DataArray]) -> xr.DataArray:
    """NaN-aware mean over realizations (a cell that is rock in none stays NaN)."""
    stacked = xr.concat(fields, dim="realization")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)  # all-NaN cells
        return stacked.mean("realization", skipna=True)


def noise_floor(reference_fields: list[xr.DataArray], n_setting: int) -> float:
    """Misfit two independent ensembles (n_setting and n_ref seeds) would show from seed noise alone.

    sigma_rel^2 = sum_k ||r_k - mean||^2 / ((n_ref - 1) ||mean||^2) estimates the per-seed
    variance relative to the field; the misfit of two ensemble means is then about
    sigma_rel * sqrt(1/n_setting + 1/n_ref).
    """
    n_ref = len(reference_fields)
    if n_ref < 2:
        return float("nan")
    mean = _mean(reference_fields)
    r = mean.values
    norm2 = float(np.nansum(r**2))
    deviations = []
    for f in reference_fields:
        d = f.values - r
        deviations.append(float(np.nansum(np.where(np.isfinite(d), d, 0.0) ** 2)))
    sigma_rel = math.sqrt(sum(deviations) / ((n_ref - 1) * norm2)) if norm2 > 0 else float("nan")
    return sigma_rel * math.sqrt(1.0 / n_setting + 1.0 / n_ref)


FIELDS = (("grid", "volumetric_strain"), ("grid", "max_shear_strain"), ("rockphys", "vp"))


def _traces(files: list[dict[str, Path]]) -> list[tuple[np.ndarray, np.ndarray]]:
    """(time axis, traces) of every realization that has shots."""
    out = []
    for chain in files:
        if "seismic" in chain:
            ds = read_dataset(chain["seismic"])  # time in seconds (xarray alone decodes the CF time)
            out.append((ds["time"].values.astype(float), ds["traces"].values.astype(float)))
    return out


def trace_misfit(traces: list[tuple[np.ndarray, np.ndarray]], reference: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """Normalised L2 misfit of ensemble-mean traces, on the reference's time axis.

    dt follows dx, so a seismic dx setting has its own time axis: its mean traces are
    linearly interpolated onto the reference's samples (within the common record).
    """
    if not traces or not reference:
        return float("nan")
    t_ref = reference[0][0]
    ref_mean = np.mean([tr for _, tr in reference], axis=0)
    resampled = []
    for t, tr in traces:
        if tr.shape[:-1] != ref_mean.shape[:-1]:
            return float("nan")  # another acquisition: not comparable
        flat = tr.reshape(-1, tr.shape[-1])
        resampled.append(
            np.array([np.interp(t_ref, t, row, right=np.nan) for row in flat]).reshape(*tr.shape[:-1], t_ref.size)
        )
    mean = np.mean(resampled, axis=0)
    valid = np.isfinite(mean)
    return float(np.linalg.norm((mean - ref_mean)[valid]) / np.linalg.norm(ref_mean[valid]))


def ensemble_of(files: list[dict[str, Path]], scene: Scene) -> xr.Dataset:
    """The ensemble statistics and fault metrics of one setting (:mod:`pipeline.ensemble`)."""
    from pipeline.ensemble import build_ensemble, collect_inputs

    paths = [chain[stage] for chain in files for stage in ("fault", "grid", "rockphys", "seismic") if stage in chain]
    # cached upstream files were written under scenes differing only downstream (see _stage_key)
    return build_ensemble(scene, collect_inputs(paths, same_scene=False))


def _final_metric(ens: xr.Dataset, name: str) -> np.ndarray:
    """Per-realization values of metric ``name`` at the final throw (NaN where not fitted)."""
    if name not in ens:
        return np.full(ens.sizes.get("realization", 1), np.nan)
    return np.asarray(ens[name].isel(throw=-1).values, dtype=float)


def _nan_stats(values: np.ndarray) -> tuple[float, float]:
    """NaN-aware mean and sample standard deviation (NaN where too few values)."""
    finite = values[np.isfinite(values)]
    mean = float(finite.mean()) if finite.size else float("nan")
    std = float(finite.std(ddof=1)) if finite.size > 1 else float("nan")
    return mean, std


def run_study(study: Study, workdir: Path, device: str = "cpu") -> xr.Dataset:
    """Run every setting of ``study`` (and the reference) and return the study dataset."""
    cache = workdir / "cache"
    seeds = study.seeds

    def chains(overrides: dict[str, Any]) -> tuple[list[dict[str, Path]], list[RunCost]]:
        scene = _scene_for(study.scene, study.reference, overrides, seeds)
        results = [run_chain(scene, k, cache, study.upto, device) for k in range(len(seeds))]
        return [r[0] for r in results], [r[1] for r in results]

    ref_files, ref_costs = chains({})
    ref_fields = ensemble_fields(ref_files, FIELDS)
    ref_means = {k: _mean(v) for k, v in ref_fields.items()}
    ref_traces = _traces(ref_files)
    ref_ens = ensemble_of(ref_files, study.scene)
    ref_dip, _ = _nan_stats(_final_metric(ref_ens, "fault_dip"))
    ref_width, _ = _nan_stats(_final_metric(ref_ens, "fault_zone_width"))

    rows: list[dict[str, Any]] = []
    for setting in (Setting("reference", "reference", {}), *study.settings):
        files, costs = (ref_files, ref_costs) if setting.knob == "reference" else chains(setting.overrides)
        fields = ensemble_fields(files, FIELDS)
        ens = ref_ens if setting.knob == "reference" else ensemble_of(files, study.scene)
        dip, dip_spread = _nan_stats(_final_metric(ens, "fault_dip"))
        width, width_spread = _nan_stats(_final_metric(ens, "fault_zone_width"))
        row: dict[str, Any] = {
            "knob": setting.knob,
            "setting": setting.label,
            "wall_time": float(np.mean([c.wall_time for c in costs])),
            "dem_wall_time": float(np.mean([c.stage_wall.get("fault", 0.0) for c in costs])),
            "seismic_wall_time": float(np.mean([c.stage_wall.get("seismic", 0.0) for c in costs])),
            "peak_memory": float(max(c.peak_memory for c in costs)),
            "particle_steps": float(np.mean([c.particle_steps for c in costs])),
            "grid_point_updates": float(np.mean([c.grid_point_updates for c in costs])),
            "dip": dip,
            "dip_error": abs(dip - ref_dip),
            "dip_spread": dip_spread,
            "fault_found": float(np.isfinite(_final_metric(ens, "fault_dip")).mean()),
            "width_error": abs(width - ref_width),
            "width_spread": width_spread,
            "trace_misfit": trace_misfit(_traces(files), ref_traces),
        }
        for var, ref_mean in ref_means.items():
            row[f"{var}_misfit"] = relative_misfit(_mean(fields[var]), ref_mean) if var in fields else float("nan")
            row[f"{var}_noise"] = noise_floor(ref_fields[var], len(seeds))
        rows.append(row)
    return _to_dataset(study, rows)


UNITS = {
    "wall_time": ("s", "mean wall time of one realization's chain"),
    "dem_wall_time": ("s", "mean wall time of the DEM stage"),
    "seismic_wall_time": ("s", "mean wall time of the seismic stage (0 where not run)"),
    "peak_memory": ("byte", "peak resident memory of the stage processes"),
    "particle_steps": ("1", "particles times DEM time steps per realization"),
    "grid_point_updates": ("1", "seismic grid points times time steps per realization"),
    "dip": ("degree", "ensemble-mean dip of the main fault"),
    "dip_error": ("degree", "|ensemble-mean dip - reference ensemble-mean dip|"),
    "dip_spread": ("degree", "seed-to-seed standard deviation of the dip"),
    "fault_found": ("1", "fraction of realizations whose main fault was fitted at the final throw"),
    "width_error": ("m", "|ensemble-mean fault-zone width - reference|"),
    "width_spread": ("m", "seed-to-seed standard deviation of the fault-zone width"),
    "trace_misfit": ("1", "normalised L2 misfit of ensemble-mean traces against the reference"),
}


def _to_dataset(study: Study, rows: list[dict[str, Any]]) -> xr.Dataset:
    ds = xr.Dataset(coords={"setting": ("setting", np.arange(len(rows)), {"units": "1", "long_name": "setting index"})})
    ds["knob"] = (
        "setting",
        np.array([r["knob"] for r in rows], dtype=object),
        {"units": "1", "long_name": "knob swept by this setting"},
    )
    ds["label"] = (
        "setting",
        np.array([r["setting"] for r in rows], dtype=object),
        {"units": "1", "long_name": "scene overrides of this setting"},
    )
    for name in rows[0]:
        if name in ("knob", "setting"):
            continue
        units, long_name = UNITS.get(name, ("1", ""))
        if name.endswith("_misfit") and name != "trace_misfit":
            long_name = f"normalised L2 misfit of the ensemble-mean {name[:-7]} against the reference"
        if name.endswith("_noise"):
            long_name = f"misfit of the ensemble-mean {name[:-6]} expected from seed noise alone"
        ds[name] = ("setting", np.array([r[name] for r in rows], dtype=float), {"units": units, "long_name": long_name})
    ds.attrs.update(
        study_name=study.name,
        study_description=study.description,
        study_seeds=" ".join(map(str, study.seeds)),
        study_reference=yaml.safe_dump(study.reference).strip(),
        study_file=Path(study.source).read_text(),
    )
    return ds


def _axes_for(sub: xr.Dataset, error: str) -> tuple[str, str, str | None]:
    """(cost, error, noise) variables for one knob's settings.

    A knob that leaves the strain field untouched (all its ``error`` values 0) but changes
    the traces is a seismic knob: it is shown as seismic cost against trace misfit.
    """
    field_untouched = error in sub and np.allclose(np.nan_to_num(sub[error].values), 0.0)
    if field_untouched and "trace_misfit" in sub and np.isfinite(sub["trace_misfit"].values).any():
        cost = "grid_point_updates" if "grid_point_updates" in sub else "wall_time"
        return cost, "trace_misfit", None
    return "wall_time", error, error.replace("_misfit", "_noise")


COST_LABELS = {"wall_time": "wall time per realization [s]", "grid_point_updates": "seismic grid-point updates"}


def plot_pareto(ds: xr.Dataset, out_dir: Path, error: str = "volumetric_strain_misfit", prefix: str = "") -> list[Path]:
    """One cost-against-error PNG per knob, the seed-noise band shaded.

    DEM and grid knobs: wall time against ``error``; seismic knobs (those that leave the
    strain field as it is): grid-point updates against the trace misfit. Files are
    ``<prefix>pareto_<knob>.png`` in ``out_dir``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    knobs = [k for k in dict.fromkeys(ds["knob"].values) if k != "reference"]
    for knob in knobs:
        sel = (ds["knob"] == knob) | (ds["knob"] == "reference")
        sub = ds.isel(setting=np.flatnonzero(sel.values))
        cost, err, noise = _axes_for(sub.isel(setting=np.flatnonzero(sub["knob"].values == knob)), error)
        fig, ax = plt.subplots(figsize=(5, 3.6))
        ax.plot(sub[cost], sub[err], "o-")
        for x, y, label in zip(sub[cost].values, sub[err].values, sub["label"].values, strict=True):
            ax.annotate(str(label), (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
        if noise is not None and noise in sub:
            ax.axhspan(0, float(np.nanmax(sub[noise].values)), color="0.85", label="seed noise")
            ax.legend(fontsize=7)
        if cost == "grid_point_updates":
            ax.set_xscale("log")
        ax.set_xlabel(COST_LABELS[cost])
        ax.set_ylabel(err.replace("_", " "))
        ax.set_title(f"{ds.attrs.get('study_name', '')}: {knob}")
        fig.tight_layout()
        path = out_dir / f"{prefix}pareto_{knob}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


TABLE_COLUMNS = (
    ("wall_time", "wall time [s]", "{:.3g}"),
    ("dem_wall_time", "DEM [s]", "{:.3g}"),
    ("seismic_wall_time", "seismic [s]", "{:.3g}"),
    ("particle_steps", "particle-steps", "{:.3g}"),
    ("grid_point_updates", "grid-point updates", "{:.3g}"),
    ("volumetric_strain_misfit", "eps_v misfit", "{:.3g}"),
    ("volumetric_strain_noise", "eps_v noise", "{:.3g}"),
    ("vp_misfit", "Vp misfit", "{:.3g}"),
    ("vp_noise", "Vp noise", "{:.3g}"),
    ("dip", "dip [deg]", "{:.1f}"),
    ("dip_error", "dip error [deg]", "{:.1f}"),
    ("dip_spread", "dip spread [deg]", "{:.1f}"),
    ("fault_found", "fault fitted", "{:.2f}"),
    ("trace_misfit", "trace misfit", "{:.3g}"),
)


def study_table_html(ds: xr.Dataset) -> str:
    """The cost and error of every setting as an HTML table (also used by the report stage)."""
    import html

    rows = []
    for i in range(ds.sizes["setting"]):
        cells = "".join(
            f"<td>{fmt.format(float(ds[name].values[i]))}</td>" for name, _, fmt in TABLE_COLUMNS if name in ds
        )
        rows.append(
            f"<tr><td>{html.escape(str(ds['knob'].values[i]))}</td>"
            f"<td>{html.escape(str(ds['label'].values[i]))}</td>{cells}</tr>"
        )
    head = "".join(f"<th>{label}</th>" for name, label, _ in TABLE_COLUMNS if name in ds)
    return f"<table><tr><th>knob</th><th>setting</th>{head}</tr>{''.join(rows)}</table>"


def write_study_report(ds: xr.Dataset, figures: Sequence[Path], out_dir: Path) -> Path:
    """A self-contained ``index.html`` beside the figures: the table of cost and error."""
    import html

    figs = "".join(f'<figure><img src="{Path(f).name}" alt="{Path(f).stem}"></figure>' for f in figures)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>study {html.escape(ds.attrs.get("study_name", ""))}</title>
<style>body{{font-family:sans-serif;margin:2em}} table{{border-collapse:collapse;font-size:0.85em}}
td,th{{border:1px solid #999;padding:2px 6px;text-align:right}} figure{{display:inline-block;margin:0.5em}}</style>
</head><body>
<h1>Speed against accuracy: {html.escape(ds.attrs.get("study_name", ""))}</h1>
<p>{html.escape(ds.attrs.get("study_description", ""))} Seeds: {html.escape(ds.attrs.get("study_seeds", ""))}.
Each setting against the reference (finest) setting; a misfit below its <em>noise</em> column is not
distinguishable from seed-to-seed variation with this many seeds.</p>
<pre>reference: {html.escape(ds.attrs.get("study_reference", ""))}</pre>
{study_table_html(ds)}
{figs}
</body></html>
"""
    out = Path(out_dir) / "index.html"
    out.write_text(page)
    return out


def _run(args: argparse.Namespace) -> None:
    study = load_study(args.study)
    workdir = Path(args.workdir or Path(args.out).with_suffix("").as_posix() + "_work")
    ds = run_study(study, workdir, device=args.device)
    write_dataset(ds, args.out, stage="study", scene=study.scene, inputs=[study.source])
    if args.plot:
        written = read_dataset(args.out)
        write_study_report(written, plot_pareto(written, Path(args.plot)), Path(args.plot))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: ``python -m pipeline.study --study STUDY.yaml --out study.nc``."""
    parser = argparse.ArgumentParser(prog="pipeline.study", description=__doc__.splitlines()[0])
    parser.add_argument("--study", required=True, help="study YAML file")
    parser.add_argument("--out", required=True, help="output study.nc")
    parser.add_argument("--workdir", help="cache of the chain runs (default: beside --out)")
    parser.add_argument("--device", default="cpu", help="device of the DEM stage")
    parser.add_argument("--plot", help="folder for the cost-against-error figures")
    return stage_entry(_run, parser, argv)


if __name__ == "__main__":
    raise SystemExit(main())
