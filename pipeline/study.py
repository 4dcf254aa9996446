"""Speed against accuracy: sweep the knobs of docs/design.md §6 and measure cost and error.

A study (``config/studies/*.yaml``, schema ``workflow/schemas/study.schema.yaml``) names a
base scene, the overrides that make its finest (reference) setting, several seeds, and
knobs, each a list of settings (dotted scene keys). Every setting is a scene variant whose
stages are Snakemake jobs (``snakemake --cores 2 study``, ``workflow/rules/study.smk``): a
job's folder, ``results/studies/runs/<stage>-<key>/``, is named by the digest of what its
result depends on (:func:`pipeline.stages.slice_key`), so settings that differ only
downstream share the upstream runs (a seismic knob reuses the DEM runs), across studies too.
:func:`plan_study` is the one place that says which job each setting needs; the workflow
registers those jobs and ``python -m pipeline.study`` reads their files back.

Cost: wall time and peak resident memory of the stage jobs (their Snakemake benchmark files),
particle-steps, grid-point updates. Error, against the reference's ensemble mean on the
reference grid: normalised L2 misfit of the ensemble-mean volumetric strain, maximum shear
strain and Vp fields; fault dip and zone-width error; trace misfit; with ``upto: image``,
the image misfit (:func:`image_misfit`) and the migration's own wall time and grid-point
updates, so that the imaging knobs (``image.dx``, ``image.shots``) are read as imaging
cost against image error. DEM is chaotic, so
particle paths are never compared; each error comes with the misfit that seed noise alone
would give (``*_noise``), so a reader can tell error from noise.
"""

from __future__ import annotations

import argparse
import csv
import logging
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
import yaml

from pipeline import stages
from pipeline.cli import stage_entry
from pipeline.config import SCHEMA_PATH, ConfigError, Scene, load_scene, read_validated_yaml
from pipeline.io import InputError, read_dataset, write_dataset

LOG = logging.getLogger("pipeline.study")
STUDY_SCHEMA = SCHEMA_PATH.with_name("study.schema.yaml")
#: Folder (relative to the working directory) of the study jobs, shared by all studies.
RUNS_DIR = Path("results/studies/runs")


@dataclass(frozen=True)
class Setting:
    """One point of a sweep: a knob's name, a label, and its scene overrides."""

    knob: str
    label: str
    overrides: dict[str, Any]
    scene: Scene | None = field(default=None, repr=False, compare=False)  # the variant, once built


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


def find_study_files(folders: Sequence[Path]) -> dict[str, Path]:
    """Study name -> file, the ``*.yaml`` of each existing folder in turn.

    Parameters
    ----------
    folders : sequence of Path
        Folders to search (a folder given twice, or missing, is skipped).

    Returns
    -------
    dict of str to Path
        Keyed by file stem, in the folders' order and sorted within each.

    Raises
    ------
    ConfigError
        Two different files name the same study.
    """
    found: dict[str, Path] = {}
    for folder in dict.fromkeys(Path(f) for f in folders):
        for path in sorted(folder.glob("*.yaml")) if folder.is_dir() else []:
            if path.stem in found and found[path.stem] != path:
                raise ConfigError(f"{path}: a study named '{path.stem}' exists already ({found[path.stem]})")
            found[path.stem] = path
    return found


def load_study(path: str | Path) -> Study:
    """Read and validate a study file; ConfigError names the key on refusal."""
    path = Path(path)
    raw = read_validated_yaml(path, STUDY_SCHEMA, "study")
    base = load_scene((path.parent / raw["scene"]).resolve())
    reference = dict(raw["reference"])
    upto = raw.get("upto", "model")
    settings = []
    for knob, spec in raw["knobs"].items():
        for i, overrides in enumerate(spec["settings"]):
            label = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in overrides.items())
            try:
                variant = _scene_for(base, reference, overrides, raw["seeds"], upto)
            except ConfigError as exc:
                raise ConfigError(f"{path}: knobs.{knob}.settings.{i}: {exc}") from None
            settings.append(Setting(knob, label, dict(overrides), variant))
    return Study(
        raw["name"],
        raw.get("description", ""),
        base,
        tuple(raw["seeds"]),
        upto,
        reference,
        tuple(settings),
        path,
    )


def last_stage(upto: str) -> str:
    """The last per-realization stage of a study's ``upto`` product (``model`` -> rockphys)."""
    return stages.of_product(upto).name


def _scene_for(
    base: Scene, reference: dict[str, Any], overrides: dict[str, Any], seeds: Sequence[int], upto: str
) -> Scene:
    """The scene variant of one setting: its chain up to ``upto``, then the ensemble."""
    chain = stages.chain_to(last_stage(upto))
    changes = {
        **reference,
        **overrides,
        "realizations.seeds": list(seeds),
        "outputs": [stages.stage(n).product for n in chain] + ["ensemble"],
    }
    return base.replace(**changes)


@dataclass(frozen=True)
class StudyJob:
    """One stage job a study needs: its folder (named by its slice key) and scene variant."""

    stage: str
    folder: Path
    scene: Scene
    realization: int | None
    inputs: dict[str, Any]

    @property
    def output(self) -> Path:
        return self.folder / stages.stage(self.stage).filename

    @property
    def scene_file(self) -> Path:
        return self.folder / "scene.yaml"

    @property
    def benchmark(self) -> Path:
        return self.folder / "benchmark" / f"{self.stage}.tsv"


@dataclass(frozen=True)
class SettingPlan:
    """The jobs of one setting: per seed, stage -> job; and its ensemble job."""

    setting: Setting
    scene: Scene
    chains: tuple[dict[str, StudyJob], ...]
    ensemble: StudyJob

    def files(self) -> list[dict[str, Path]]:
        """Per seed, stage -> output file."""
        return [{name: job.output for name, job in chain.items()} for chain in self.chains]


@dataclass(frozen=True)
class StudyPlan:
    """Every setting's jobs (the reference first) and the distinct jobs they share."""

    study: Study
    settings: tuple[SettingPlan, ...]
    jobs: dict[Path, StudyJob]

    def outputs(self) -> list[Path]:
        """Every file the study reads: each setting's per-seed files and ensemble."""
        out = []
        for plan in self.settings:
            out += [job.output for chain in plan.chains for job in chain.values()] + [plan.ensemble.output]
        return list(dict.fromkeys(out))


def plan_study(study: Study, runs: Path = RUNS_DIR) -> StudyPlan:
    """The jobs each setting of ``study`` needs, in folders ``runs/<stage>-<key>``.

    Two settings whose scenes agree on what a stage depends on (:func:`pipeline.stages.slice_of`)
    get the same job for it.
    """
    jobs: dict[Path, StudyJob] = {}

    def job(scene: Scene, name: str, realization: int | None, inputs: dict[str, Any]) -> StudyJob:
        folder = Path(runs) / f"{name}-{stages.slice_key(scene, name, realization)}"
        planned = StudyJob(name, folder, scene, realization, inputs)
        return jobs.setdefault(planned.output, planned)

    chain = stages.chain_to(last_stage(study.upto))
    plans = []
    for setting in (Setting("reference", "reference", {}), *study.settings):
        scene = setting.scene or _scene_for(study.scene, study.reference, setting.overrides, study.seeds, study.upto)
        chains = []
        for k in range(len(study.seeds)):
            by_stage: dict[str, StudyJob] = {}
            for name in chain:
                inputs = {stages.stage(u).product: str(by_stage[u].output) for u in stages.stage(name).upstream}
                by_stage[name] = job(scene, name, k, inputs)
            chains.append(by_stage)
        ens_inputs = {
            stages.stage(u).product: [str(c[u].output) for c in chains] for u in stages.inputs_of("ensemble", scene)
        }
        plans.append(SettingPlan(setting, scene, tuple(chains), job(scene, "ensemble", None, ens_inputs)))
    return StudyPlan(study, tuple(plans), jobs)


@dataclass
class RunCost:
    """Cost of one chain run (one setting, one seed)."""

    wall_time: float = 0.0
    peak_memory: float = 0.0
    particle_steps: float = 0.0
    grid_point_updates: float = 0.0
    image_grid_point_updates: float = 0.0
    stage_wall: dict[str, float] = field(default_factory=dict)


def read_benchmark(path: Path) -> tuple[float, float]:
    """(wall seconds, peak RSS bytes) of a Snakemake benchmark file; NaN where not measured.

    Snakemake samples memory once a second: a job shorter than that has no RSS (NA).
    """
    try:
        with open(path, newline="") as fh:
            row = next(csv.DictReader(fh, delimiter="\t"))
    except (FileNotFoundError, StopIteration):
        LOG.warning("%s: no benchmark record; cost not known", path)
        return float("nan"), float("nan")

    def number(key: str) -> float:
        try:
            return float(row.get(key, "NA"))
        except ValueError:
            return float("nan")

    return number("s"), number("max_rss") * 1024.0**2  # Snakemake records MiB


def chain_cost(chain: dict[str, StudyJob]) -> RunCost:
    """The cost of one realization's chain, from its jobs' benchmarks and files."""
    cost = RunCost()
    rss = []
    for name, job in chain.items():
        wall, peak = read_benchmark(job.benchmark)
        cost.stage_wall[name] = wall
        cost.wall_time += wall
        rss.append(peak)
    finite = [r for r in rss if math.isfinite(r)]
    cost.peak_memory = max(finite) if finite else float("nan")
    with xr.open_dataset(chain["fault"].output) as dem:
        cost.particle_steps = float(dem.attrs.get("steps_total", 0)) * dem.sizes["particle"]
    if "seismic" in chain:
        with xr.open_dataset(chain["seismic"].output) as shots:
            cost.grid_point_updates = float(shots.attrs.get("grid_point_updates", 0))
    if "image" in chain:
        with xr.open_dataset(chain["image"].output) as image:
            cost.image_grid_point_updates = float(image.attrs.get("grid_point_updates", 0))
    return cost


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


def _images(files: list[dict[str, Path]]) -> list[xr.DataArray]:
    """The ``(z, x)`` image of every realization that has one."""
    out = []
    for chain in files:
        if "image" in chain:
            with xr.open_dataset(chain["image"]) as ds:
                out.append(ds["image"].isel(throw=0).load())
    return out


def _unit_rms(image: xr.DataArray) -> xr.DataArray:
    """The image divided by its RMS (NaN-aware); an all-zero image stays zero."""
    rms = float(np.sqrt(np.nanmean(np.square(image.values)))) if image.size else 0.0
    return image / rms if rms > 0 else image


def image_misfit(images: list[xr.DataArray], reference: list[xr.DataArray]) -> float:
    """Normalised L2 misfit of the ensemble-mean image against the reference's, on its grid.

    Each ensemble mean is divided by its RMS first (an image carries relative amplitude:
    the scale of the illumination-compensated stack depends on the grid spacing and on the
    number of shots), then :func:`relative_misfit` (linear interpolation onto the reference
    grid where the grids differ, over the common region).
    """
    if not images or not reference:
        return float("nan")
    return relative_misfit(_unit_rms(_mean(images)), _unit_rms(_mean(reference)))


def image_noise(reference: list[xr.DataArray], n_setting: int) -> float:
    """:func:`noise_floor` of the reference's RMS-normalised images."""
    return noise_floor([_unit_rms(r) for r in reference], n_setting) if reference else float("nan")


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


def evaluate_study(plan: StudyPlan) -> xr.Dataset:
    """Cost and error of every setting of a planned study whose jobs have all run."""
    study = plan.study
    missing = [str(p) for p in plan.outputs() if not Path(p).is_file()]
    if missing:
        raise InputError(f"{missing[0]}: no such file ({len(missing)} of the study's files missing; run the workflow)")
    ref = plan.settings[0]
    ref_files = ref.files()
    ref_fields = ensemble_fields(ref_files, FIELDS)
    ref_means = {k: _mean(v) for k, v in ref_fields.items()}
    ref_traces = _traces(ref_files)
    ref_images = _images(ref_files)
    ref_ens = read_dataset(ref.ensemble.output)
    ref_dip, _ = _nan_stats(_final_metric(ref_ens, "fault_dip"))
    ref_width, _ = _nan_stats(_final_metric(ref_ens, "fault_zone_width"))

    rows: list[dict[str, Any]] = []
    for setting_plan in plan.settings:
        files = setting_plan.files()
        costs = [chain_cost(chain) for chain in setting_plan.chains]
        fields = ensemble_fields(files, FIELDS)
        ens = read_dataset(setting_plan.ensemble.output)
        dip, dip_spread = _nan_stats(_final_metric(ens, "fault_dip"))
        width, width_spread = _nan_stats(_final_metric(ens, "fault_zone_width"))
        row: dict[str, Any] = {
            "knob": setting_plan.setting.knob,
            "setting": setting_plan.setting.label,
            "wall_time": float(np.mean([c.wall_time for c in costs])),
            "dem_wall_time": float(np.mean([c.stage_wall.get("fault", 0.0) for c in costs])),
            "seismic_wall_time": float(np.mean([c.stage_wall.get("seismic", 0.0) for c in costs])),
            "peak_memory": float(np.nanmax([c.peak_memory for c in costs]))
            if any(math.isfinite(c.peak_memory) for c in costs)
            else float("nan"),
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
        if ref_images:
            row["image_wall_time"] = float(np.mean([c.stage_wall.get("image", 0.0) for c in costs]))
            row["image_grid_point_updates"] = float(np.mean([c.image_grid_point_updates for c in costs]))
            row["image_misfit"] = image_misfit(_images(files), ref_images)
            row["image_noise"] = image_noise(ref_images, len(study.seeds))
        for var, ref_mean in ref_means.items():
            row[f"{var}_misfit"] = relative_misfit(_mean(fields[var]), ref_mean) if var in fields else float("nan")
            row[f"{var}_noise"] = noise_floor(ref_fields[var], len(study.seeds))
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
    "image_wall_time": ("s", "mean wall time of the image stage"),
    "image_grid_point_updates": ("1", "migration grid points times time steps per realization (all runs)"),
    "image_misfit": ("1", "normalised L2 misfit of the RMS-normalised ensemble-mean image against the reference"),
    "image_noise": ("1", "image misfit expected from seed noise alone"),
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
        if name.endswith("_misfit") and name not in UNITS:
            long_name = f"normalised L2 misfit of the ensemble-mean {name[:-7]} against the reference"
        if name.endswith("_noise") and name not in UNITS:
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
    the traces is a seismic knob: it is shown as seismic cost against trace misfit; one that
    leaves the traces untouched too but changes the image is an imaging knob: migration
    grid-point updates against image misfit.
    """
    field_untouched = error in sub and np.allclose(np.nan_to_num(sub[error].values), 0.0)
    traces_untouched = "trace_misfit" not in sub or np.allclose(np.nan_to_num(sub["trace_misfit"].values), 0.0)
    if field_untouched and traces_untouched and "image_misfit" in sub and np.isfinite(sub["image_misfit"].values).any():
        return "image_grid_point_updates", "image_misfit", "image_noise"
    if field_untouched and "trace_misfit" in sub and np.isfinite(sub["trace_misfit"].values).any():
        cost = "grid_point_updates" if "grid_point_updates" in sub else "wall_time"
        return cost, "trace_misfit", None
    return "wall_time", error, error.replace("_misfit", "_noise")


COST_LABELS = {
    "wall_time": "wall time per realization [s]",
    "grid_point_updates": "seismic grid-point updates",
    "image_grid_point_updates": "migration grid-point updates",
}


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
        if cost in ("grid_point_updates", "image_grid_point_updates"):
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
    ("image_wall_time", "image [s]", "{:.3g}"),
    ("image_grid_point_updates", "migration updates", "{:.3g}"),
    ("image_misfit", "image misfit", "{:.3g}"),
    ("image_noise", "image noise", "{:.3g}"),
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
    """A self-contained ``index.html`` beside the figures: the table of cost and error.

    Built with the scene report's page code (:mod:`pipeline.report.page`).
    """
    import html

    from pipeline.report.page import figure_html, page

    name = html.escape(ds.attrs.get("study_name", ""))
    parts = [
        f"<h1>Speed against accuracy: {name}</h1>",
        f"<p>{html.escape(ds.attrs.get('study_description', ''))} Seeds: "
        f"{html.escape(ds.attrs.get('study_seeds', ''))}. Each setting against the reference (finest) "
        "setting; a misfit below its <em>noise</em> column is not distinguishable from seed-to-seed "
        "variation with this many seeds.</p>",
        f"<pre>reference: {html.escape(ds.attrs.get('study_reference', ''))}</pre>",
        study_table_html(ds),
        "".join(figure_html(f, Path(f).stem) for f in figures),
    ]
    out = Path(out_dir) / "index.html"
    out.write_text(page(f"study {ds.attrs.get('study_name', '')}", parts), encoding="utf-8")
    return out


def _run(args: argparse.Namespace) -> None:
    study = load_study(args.study)
    plan = plan_study(study, Path(args.runs))
    ds = evaluate_study(plan)
    write_dataset(ds, args.out, stage="study", scene=study.scene, inputs=[study.source])
    if args.plot:
        written = read_dataset(args.out)
        write_study_report(written, plot_pareto(written, Path(args.plot)), Path(args.plot))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: ``python -m pipeline.study --study STUDY.yaml --out study.nc`` (after the workflow ran its jobs)."""
    parser = argparse.ArgumentParser(prog="pipeline.study", description=__doc__.splitlines()[0])
    parser.add_argument("--study", required=True, help="study YAML file")
    parser.add_argument("--out", required=True, help="output study.nc")
    parser.add_argument("--runs", default=str(RUNS_DIR), help=f"folder of the study jobs (default {RUNS_DIR})")
    parser.add_argument("--plot", help="folder for the cost-against-error figures and the HTML page")
    return stage_entry(_run, parser, argv)


if __name__ == "__main__":
    raise SystemExit(main())
