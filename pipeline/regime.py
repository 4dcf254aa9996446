"""Failure regimes of the cover: the regime map and the dynamic-friction test.

Whether a bonded-disc cover over a normal basement fault shear-faults, drops as a rigid
block behind an open crack, or hangs on the footwall as a cantilever is set by one number,
the bond strength over the lithostatic stress at the base::

    Pi = (K r0 / (2 R_mean)) / (rho_p g H)

with ``K`` the attractive normal stiffness of the cover's material (force per metre of
thickness per metre of stretch), ``r0`` the bond range (``dem.bond_range_factor R_min``),
``R_mean`` the mean disc radius, ``rho_p`` the particle density and ``H`` the cover's height.
``K r0 / (2 R_mean)`` is the tensile stress at which the bonds of a lattice of discs of
radius ``R_mean`` break (a bond carries at most ``K r0``, over a tributary width
``2 R_mean``): the lattice estimate of the tensile strength ``T``.

Classification (:func:`classify`), from measurements at the largest throw:

1. ``cantilever`` when the hanging wall does not follow its base: the median vertical
   displacement of the discs that start more than ``H`` into the hanging wall from the
   basement fault tip is less than :data:`MIN_SUBSIDENCE` (0.8) of the throw;
2. ``block_and_crack`` when it follows it but the cover opened: the open space inside the
   assembly (grid cells more than half open, :func:`pipeline.strain.opening_fraction`) is at
   least :data:`MAX_OPENING` (0.25) of the fault's horizontal extension
   ``throw H / tan(fault.dip)`` (an open crack takes all of the extension, a closed shear
   band none of it);
3. ``shear_fault`` when it follows and stays closed and the fault metric
   (:func:`pipeline.metrics.fit_fault_band`) finds a through-going band;
4. ``unclassified`` otherwise (followed, closed, no band: counted, never hidden).

Commands::

    python -m pipeline.regime map --study config/regime/regime_map_ramp.yaml --out docs/regime_map_ramp.csv
    python -m pipeline.regime figure --table docs/regime_map_ramp.csv --out docs/figures/regime_map_ramp.png
    python -m pipeline.regime friction --scene A.yaml --scene B.yaml --seeds 8 --out summary.json
    python -m pipeline.regime friction ... --seeds 8 --first-seed 9 --out more.json
    python -m pipeline.regime friction-pool summary.json more.json --out pooled.json

``map`` runs every (Pi, mu_d, seed) point through the stages pack, fault and grid (in this
process, cached per scene and seed under ``--workdir``, so an interrupted map resumes) and
writes one row per run. ``friction`` runs scenes over many seeds and compares their dips at
every snapshot throw (mean, standard error, Welch's t-test); ``friction-pool`` joins summaries
of the same scenes over other seeds into one, the statistics recomputed over every seed.
"""

from __future__ import annotations

import argparse
import csv
import io
import logging
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from pipeline import grid, metrics, pack
from pipeline.cli import stage_entry
from pipeline.config import SCHEMA_PATH, ConfigError, Scene, load_scene, read_validated_yaml
from pipeline.io import InputError, atomic_write_text, write_dataset

LOG = logging.getLogger("pipeline.regime")
MAP_SCHEMA = SCHEMA_PATH.with_name("regime_map.schema.yaml")

#: Regimes, in the order of the classification rule.
REGIMES = ("shear_fault", "block_and_crack", "cantilever", "unclassified")
#: A hanging wall that subsides less than this fraction of the throw hangs (cantilever).
MIN_SUBSIDENCE = metrics.MIN_SUBSIDENCE
#: Open space of at least this fraction of the horizontal extension is an open crack.
MAX_OPENING = 0.25
#: Largest Pi at which every run of the regime map shear-faulted (docs/regime_map_ramp.csv,
#: README "Failure regimes"); the shipped scenes stay below it.
SHEAR_FAULT_MAX_PI = 0.45


# ----------------------------------------------------------------- the dimensionless number


def cover_material(scene: Scene, material: str | None = None) -> str:
    """The material whose strength sets the regime (default: the top layer's)."""
    name = scene.layers[-1].material if material is None else material
    if name not in scene.materials:
        raise ConfigError(f"materials: no material '{name}' (have {', '.join(scene.materials)})")
    return name


def mean_radius(scene: Scene) -> float:
    """Mean disc radius [m] of the scene's size distribution (uniform in diameter)."""
    p = scene.particles
    if p.distribution != "uniform":
        raise ConfigError(f"particles.distribution: no mean radius for '{p.distribution}'")
    return 0.25 * (p.diameter_min + p.diameter_max)


def lattice_tensile_strength(scene: Scene, material: str | None = None) -> float:
    """Lattice estimate of the tensile strength ``K r0 / (2 R_mean)`` [Pa] of a material."""
    mat = scene.materials[cover_material(scene, material)]
    return mat.stiffness_attraction * scene.bond_range / (2.0 * mean_radius(scene))


def lithostatic_stress(scene: Scene, material: str | None = None) -> float:
    """``rho_p g H`` [Pa]: the particle density times gravity times the domain height."""
    mat = scene.materials[cover_material(scene, material)]
    g = scene.dem.gravity or 9.81
    return mat.particle_density * g * scene.domain.height


def pi_number(scene: Scene, material: str | None = None) -> float:
    """``Pi``: lattice tensile strength over the lithostatic stress at the base."""
    return lattice_tensile_strength(scene, material) / lithostatic_stress(scene, material)


def bond_range_factor_for(scene: Scene, pi: float, material: str | None = None) -> float:
    """The ``dem.bond_range_factor`` that gives ``scene`` the number ``pi`` (K unchanged)."""
    return scene.dem.bond_range_factor * pi / pi_number(scene, material)


def with_pi(scene: Scene, pi: float, friction_dynamic: float | None = None, material: str | None = None) -> Scene:
    """A copy of ``scene`` at ``Pi = pi`` (through the bond range) and, optionally, another mu_d."""
    name = cover_material(scene, material)
    changes: dict[str, Any] = {"dem.bond_range_factor": float(bond_range_factor_for(scene, pi, name))}
    if friction_dynamic is not None:
        changes[f"materials.{name}.friction_dynamic"] = float(friction_dynamic)
    return scene.replace(**changes)


# ----------------------------------------------------------------------- one run, measured


@dataclass
class RunMeasure:
    """What one run (one scene, one seed) did, measured at every snapshot throw.

    Attributes
    ----------
    pi, friction_dynamic : float
        The cover's number and dynamic friction.
    seed : int
    tensile_strength : float
        Lattice estimate ``K r0 / (2 R_mean)`` [Pa].
    lithostatic_stress : float
        ``rho_p g H`` [Pa].
    throws : list of float
        Snapshot throws [m] (without the reference throw 0).
    subsidence : list of float
        Median vertical displacement of the hanging wall over the throw, per throw.
    broken_fraction : list of float
        Bonds broken over bonds formed, per throw.
    opening : list of float
        Open area inside the assembly over the fault's horizontal extension, per throw.
    dip, dip_lower, dip_upper, width : list of float
        Fault metrics per throw (NaN where no band was found).
    flag : list of int
        Fault-metric flag per throw (:data:`pipeline.metrics.FLAG_MEANINGS`).
    regime : str
        Classification at the largest throw (:func:`classify`).
    particles, steps : int
        Particle count and DEM time steps of the run.
    loading_rate : float
        ``fault.rate`` of the run [m/s].
    dem_wall_time : float
        Wall time of the DEM stage [s] (0 when reused from the cache).
    """

    pi: float
    friction_dynamic: float
    seed: int
    tensile_strength: float
    lithostatic_stress: float
    throws: list[float] = field(default_factory=list)
    subsidence: list[float] = field(default_factory=list)
    broken_fraction: list[float] = field(default_factory=list)
    opening: list[float] = field(default_factory=list)
    dip: list[float] = field(default_factory=list)
    dip_lower: list[float] = field(default_factory=list)
    dip_upper: list[float] = field(default_factory=list)
    width: list[float] = field(default_factory=list)
    flag: list[int] = field(default_factory=list)
    regime: str = "unclassified"
    particles: int = 0
    steps: int = 0
    dem_wall_time: float = 0.0
    loading_rate: float = math.nan


def classify(subsidence: float, opening: float, dip: float) -> str:
    """The regime of a run from its measurements at the largest throw (see the module docstring).

    Parameters
    ----------
    subsidence : float
        Hanging-wall subsidence over the throw.
    opening : float
        Open area over the fault's horizontal extension.
    dip : float
        Dip of the fault band [degrees]; NaN where none was found.

    Returns
    -------
    str
        One of :data:`REGIMES`.
    """
    if not subsidence >= MIN_SUBSIDENCE:
        return "cantilever"
    if opening >= MAX_OPENING:
        return "block_and_crack"
    if math.isfinite(dip):
        return "shear_fault"
    return "unclassified"


def hanging_wall_subsidence(dem: xr.Dataset, scene: Scene) -> np.ndarray:
    """Median downward displacement over the throw of the discs deep in the hanging wall, per throw.

    The discs are those that start more than ``domain.height`` from the basement fault tip
    on the hanging-wall side (whatever way the fault propagates, they are off it).
    """
    f, h = scene.fault, scene.domain.height
    side = 1.0 if f.dip_direction == "right" else -1.0
    sign = 1.0 if f.direction == "normal" else -1.0
    x0, z0 = dem["x"].values[0], dem["z"].values[0]
    throws = dem["throw"].values[1:]
    return np.array(
        [
            sign * metrics.hanging_wall_subsidence(x0, z0, dem["z"].values[k + 1], t, f.x0, h, side)
            for k, t in enumerate(throws)
        ]
    )


def measure(dem: xr.Dataset, strain: xr.Dataset, scene: Scene, material: str | None = None) -> RunMeasure:
    """Measure one run from its ``dem.nc`` and ``strain.nc`` datasets."""
    f = scene.fault
    name = cover_material(scene, material)
    m = RunMeasure(
        pi=pi_number(scene, name),
        friction_dynamic=scene.materials[name].friction_dynamic,
        seed=int(dem.attrs.get("seed", -1)),
        tensile_strength=lattice_tensile_strength(scene, name),
        lithostatic_stress=lithostatic_stress(scene, name),
        particles=int(dem.sizes["particle"]),
        steps=int(dem.attrs.get("steps_total", 0)),
        loading_rate=scene.fault.rate,
    )
    throws = dem["throw"].values[1:].astype(float)
    m.throws = [float(t) for t in throws]
    m.subsidence = [float(v) for v in hanging_wall_subsidence(dem, scene)]
    bonds = float(dem.attrs.get("n_bonds_initial", 0))
    broken = dem["broken_bonds"].values[1:].sum(axis=1) / 2.0  # each bond counts on both discs
    m.broken_fraction = [float(b / bonds) if bonds > 0 else math.nan for b in broken]
    x, z = strain["x"].values, strain["z"].values
    cell = float(strain.attrs.get("grid_spacing", np.median(np.diff(x)))) ** 2
    thr = scene.ensemble.threshold_max_shear_strain
    for k, throw in enumerate(throws):
        s = strain.sel(throw=throw)
        extension = throw * scene.domain.height / math.tan(math.radians(f.dip))
        opened = float(s["open_cells"]) if "open_cells" in s else math.nan
        m.opening.append(opened * cell / extension)
        fit = metrics.fit_fault_band(x, z, s["max_shear_strain"].values, thr, f.dip_direction)
        fit = metrics.no_fault_where_hanging(fit, m.subsidence[k])
        width, _ = metrics.band_width(x, z, s["max_shear_strain"].values, thr, fit)
        m.dip.append(fit.dip)
        m.dip_lower.append(fit.dip_lower)
        m.dip_upper.append(fit.dip_upper)
        m.width.append(width)
        m.flag.append(int(fit.flag))
    m.regime = classify(m.subsidence[-1], m.opening[-1], m.dip[-1])
    return m


def chain_paths(scene: Scene, realization: int, workdir: Path) -> tuple[Path, Path]:
    """Where :func:`run_chain` keeps one realization's ``dem.nc`` and ``strain.nc``."""
    folder = Path(workdir) / scene.sha256[:16] / f"seed{scene.seed_of(realization)}"
    return folder / "dem.nc", folder / "strain.nc"


def run_chain(scene: Scene, realization: int, workdir: Path, device: str = "cpu") -> tuple[Path, Path, float]:
    """Pack, fault and grid one realization of ``scene`` (reused from ``workdir`` when done).

    Returns the ``dem.nc`` and ``strain.nc`` paths and the DEM wall time (0 when cached).
    """
    from pipeline.fault import driver

    seed = scene.seed_of(realization)
    dem_path, strain_path = chain_paths(scene, realization, workdir)
    folder = dem_path.parent
    folder.mkdir(parents=True, exist_ok=True)
    scene_path, packing_path = folder / "scene.yaml", folder / "packing.nc"
    if not scene_path.exists():
        scene_path.write_text(scene.to_yaml())
    if not packing_path.exists():
        d, p = scene.domain, scene.particles
        discs = pack.pack_discs(d.width, d.height, p.diameter_min, p.diameter_max, seed)
        ds = pack.packing_dataset(scene, discs)
        write_dataset(ds, packing_path, stage="pack", scene=scene, realization=realization, seed=seed)
    wall = 0.0
    if not dem_path.exists():
        t0 = time.perf_counter()
        driver.run_fault(scene_path, packing_path, dem_path, device=device, resume=True)
        wall = time.perf_counter() - t0
    if not strain_path.exists():
        dem = grid.read_dem(dem_path)
        ds = grid.compute_strain(dem, scene, source=str(dem_path))
        write_dataset(ds, strain_path, stage="grid", scene=scene, realization=realization, seed=seed, inputs=[dem_path])
    return dem_path, strain_path, wall


def run_and_measure(
    scene: Scene, realization: int, workdir: Path, device: str = "cpu", material: str | None = None
) -> RunMeasure:
    """:func:`run_chain` then :func:`measure`."""
    dem_path, strain_path, wall = run_chain(scene, realization, workdir, device)
    with xr.open_dataset(dem_path) as dem, xr.open_dataset(strain_path) as strain:
        m = measure(dem.load(), strain.load(), scene, material)
    m.dem_wall_time = wall
    return m


# --------------------------------------------------------------------------------- the map


@dataclass(frozen=True)
class RegimeMap:
    """A validated regime-map study (``config/regime/regime_map.yaml``)."""

    name: str
    description: str
    scene: Scene
    material: str | None
    seeds: tuple[int, ...]
    pi: tuple[float, ...]
    friction_dynamic: tuple[float, ...]
    overrides: dict[str, Any]
    source: Path


def load_map(path: str | Path) -> RegimeMap:
    """Read and validate a regime-map study; ConfigError names the key on refusal."""
    path = Path(path)
    raw = read_validated_yaml(path, MAP_SCHEMA, "regime map")
    overrides = dict(raw.get("overrides", {}))
    base = load_scene((path.parent / raw["scene"]).resolve())
    try:
        base = base.replace(**overrides, **{"realizations.seeds": list(raw["seeds"])})
        material = raw.get("material")
        cover_material(base, material)
    except ConfigError as exc:
        raise ConfigError(f"{path}: overrides: {exc}") from None
    return RegimeMap(
        raw["name"],
        raw.get("description", ""),
        base,
        material,
        tuple(raw["seeds"]),
        tuple(float(v) for v in raw["pi"]),
        tuple(float(v) for v in raw["friction_dynamic"]),
        overrides,
        path,
    )


TABLE_FIELDS = (
    "pi",
    "friction_dynamic",
    "seed",
    "loading_rate",
    "tensile_strength",
    "lithostatic_stress",
    "regime",
    "throw",
    "subsidence",
    "broken_fraction",
    "opening",
    "dip",
    "dip_lower",
    "dip_upper",
    "width",
    "flag",
    "particles",
    "steps",
    "dem_wall_time",
)


def table_rows(runs: Iterable[RunMeasure]) -> list[dict[str, Any]]:
    """One row per run and snapshot throw (the regime is the run's, at the largest throw)."""
    rows = []
    for m in runs:
        d = asdict(m)
        for k, throw in enumerate(m.throws):
            row = {key: d[key] for key in TABLE_FIELDS if key in d and not isinstance(d[key], list)}
            row["throw"] = throw
            for key in ("subsidence", "broken_fraction", "opening", "dip", "dip_lower", "dip_upper", "width", "flag"):
                row[key] = d[key][k]
            rows.append(row)
    return rows


def write_csv(rows: Sequence[dict[str, Any]], out: Path) -> Path:
    """Write rows atomically (temporary file then rename)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=list(TABLE_FIELDS))
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    return atomic_write_text(out, text.getvalue())


def read_csv(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a table written by :func:`write_csv` (numbers as floats, regime as str)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return [{k: (v if k == "regime" else float(v)) for k, v in row.items()} for row in rows]


def scene_from_yaml(text: str, source: str) -> Scene:
    """A scene sent to a worker process as its YAML text, validated again there."""
    import yaml

    from pipeline.config import scene_from_dict

    return scene_from_dict(yaml.safe_load(text), source=source)


def run_in_workers(
    fn: Callable[..., Any],
    tasks: Sequence[tuple[Any, ...]],
    jobs: int,
    on_done: Callable[[int, Any], None] | None = None,
) -> list[Any]:
    """``fn(*task)`` for every task, ``jobs`` at a time in spawned worker processes.

    With ``jobs <= 1`` the tasks run here, one after the other. The results come back in the
    order of ``tasks`` whatever ``jobs`` is; ``on_done(i, result)`` is called as task ``i``
    finishes. ``fn`` must be a module-level function and its arguments picklable (a scene
    travels as its YAML, :func:`scene_from_yaml`). The workers are spawned, not forked: a
    CUDA context does not survive a fork, and on a GPU the workers share the device.
    """
    results: list[Any] = [None] * len(tasks)
    if jobs <= 1:
        for i, task in enumerate(tasks):
            results[i] = fn(*task)
            if on_done is not None:
                on_done(i, results[i])
        return results
    import concurrent.futures
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        futures = {pool.submit(fn, *task): i for i, task in enumerate(tasks)}
        for fut in concurrent.futures.as_completed(futures):
            i = futures[fut]
            results[i] = fut.result()
            if on_done is not None:
                on_done(i, results[i])
    return results


def _measure_in_worker(
    scene_yaml: str, realization: int, workdir: str, device: str, material: str | None
) -> RunMeasure:
    """:func:`run_and_measure` in a worker process."""
    return run_and_measure(scene_from_yaml(scene_yaml, "regime map"), realization, Path(workdir), device, material)


def run_map(study: RegimeMap, workdir: Path, device: str = "cpu", jobs: int = 1) -> list[RunMeasure]:
    """Run and measure every (Pi, mu_d, seed) point of ``study``, ``jobs`` runs at a time.

    The runs come back in the study's order (Pi, then mu_d, then seed) whatever ``jobs`` is;
    on a GPU the worker processes share the device.
    """
    points = [
        (pi, mu, with_pi(study.scene, pi, mu, study.material)) for pi in study.pi for mu in study.friction_dynamic
    ]
    tasks = [(pi, mu, scene, k) for pi, mu, scene in points for k in range(len(study.seeds))]
    runs = run_in_workers(
        _measure_in_worker,
        [(scene.to_yaml(), k, str(workdir), device, study.material) for _, _, scene, k in tasks],
        jobs,
    )
    for (pi, mu, _, _), m in zip(tasks, runs, strict=True):
        LOG.info(
            "Pi %.3g mu_d %.2f seed %d: %s (subsidence %.2f, opening %.2f, dip %.1f)",
            pi,
            mu,
            m.seed,
            m.regime,
            m.subsidence[-1],
            m.opening[-1],
            m.dip[-1],
        )
    return runs


def summary(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (Pi, mu_d) point at the largest throw: regime counts and mean +- SE of the measures."""
    last = max(r["throw"] for r in rows)
    points: dict[tuple[float, float], list[dict[str, Any]]] = {}
    for r in rows:
        if r["throw"] == last:
            points.setdefault((r["pi"], r["friction_dynamic"]), []).append(r)
    out = []
    for (pi, mu), runs in sorted(points.items()):
        entry: dict[str, Any] = {
            "pi": pi,
            "friction_dynamic": mu,
            "runs": len(runs),
            "tensile_strength": runs[0]["tensile_strength"],
        }
        counts = {reg: sum(r["regime"] == reg for r in runs) for reg in REGIMES}
        entry["regime"] = max(counts, key=lambda k: counts[k])
        entry.update({f"n_{k}": v for k, v in counts.items()})
        for key in ("subsidence", "broken_fraction", "opening", "dip", "width"):
            mean, se, n = mean_se([r[key] for r in runs])
            entry[key], entry[f"{key}_se"], entry[f"{key}_n"] = mean, se, n
        out.append(entry)
    return out


def mean_se(values: Iterable[float]) -> tuple[float, float, int]:
    """Mean, standard error and count of the finite values (NaN where too few)."""
    v = np.asarray([x for x in values if math.isfinite(x)], float)
    if v.size == 0:
        return math.nan, math.nan, 0
    se = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan
    return float(v.mean()), se, int(v.size)


def markdown_table(points: Sequence[dict[str, Any]], stress: float) -> str:
    """The regime map as a Markdown table (README and report)."""
    lines = [
        "| Pi | T [MPa] | T / rho g H | mu_d | runs | regime (counts sf/bc/ca/un) | subsidence / throw | "
        "broken bonds | opening | dip [deg] | width [m] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in points:

        def fmt(key: str, digits: int, p: dict[str, Any] = p) -> str:
            if not math.isfinite(p[key]):
                return "-"
            se = p[f"{key}_se"]
            return f"{p[key]:.{digits}f} ± {se:.{digits}f}" if math.isfinite(se) else f"{p[key]:.{digits}f}"

        counts = "/".join(str(p[f"n_{k}"]) for k in REGIMES)
        lines.append(
            f"| {p['pi']:.3g} | {p['tensile_strength'] / 1e6:.3g} | {p['tensile_strength'] / stress:.3g} "
            f"| {p['friction_dynamic']:.2f} | {p['runs']} | {p['regime']} ({counts}) | {fmt('subsidence', 2)} "
            f"| {fmt('broken_fraction', 3)} | {fmt('opening', 2)} | {fmt('dip', 1)} ({p['dip_n']}) "
            f"| {fmt('width', 1)} |"
        )
    return "\n".join(lines)


REGIME_STYLE = {
    "shear_fault": ("o", "tab:blue"),
    "block_and_crack": ("s", "tab:orange"),
    "cantilever": ("^", "tab:red"),
    "unclassified": ("x", "0.5"),
}


def plot_map(rows: Sequence[dict[str, Any]], out: Path) -> Path:
    """The regime map: subsidence and dip against Pi, one marker per run, coloured by regime."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    last = max(r["throw"] for r in rows)
    final = [r for r in rows if r["throw"] == last]
    mus = sorted({r["friction_dynamic"] for r in final})
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8))
    offsets = {mu: (i - (len(mus) - 1) / 2) * 0.04 for i, mu in enumerate(mus)}
    for r in final:
        marker, colour = REGIME_STYLE[r["regime"]]
        x = r["pi"] * 10 ** offsets[r["friction_dynamic"]]
        face = colour if r["friction_dynamic"] == mus[-1] else "none"
        for ax, key in zip(axes, ("subsidence", "dip", "broken_fraction"), strict=True):
            ax.plot(x, r[key], marker, mec=colour, mfc=face, ms=6)
    for ax, label in zip(
        axes, ("hanging-wall subsidence / throw", "fault dip [deg]", "broken bonds / bonds"), strict=True
    ):
        ax.set_xscale("log")
        ax.set_xlabel("Pi = (K r0 / 2 R_mean) / (rho_p g H)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].axhline(MIN_SUBSIDENCE, color="0.6", ls="--", lw=0.8)
    handles = [
        plt.Line2D([], [], ls="", marker=m, mec=c, mfc=c, label=reg.replace("_", " "))
        for reg, (m, c) in REGIME_STYLE.items()
    ]
    handles += [
        plt.Line2D([], [], ls="", marker="o", mec="k", mfc="none" if mu != mus[-1] else "k", label=f"mu_d = {mu:g}")
        for mu in mus
    ]
    axes[2].legend(handles=handles, fontsize=7, loc="best")
    fig.suptitle(f"Failure regimes at {last:g} m throw (filled: mu_d = {mus[-1]:g})", fontsize=10)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def report_section(table: Path, out_dir: Path) -> str:
    """HTML section of a regime-map table for the report: the rule, the table and the figure."""
    import html

    rows = read_csv(table)
    if not rows:
        raise InputError(f"{table}: no rows")
    figure = plot_map(rows, Path(out_dir) / f"regime_map_{Path(table).stem}.png")
    points = summary(rows)
    stress = rows[0]["lithostatic_stress"]
    head = [
        "Pi",
        "T [MPa]",
        "T / rho g H",
        "mu_d",
        "runs",
        "regime (counts sf/bc/ca/un)",
        "subsidence / throw",
        "broken bonds",
        "opening",
        "dip [deg] (n)",
        "width [m]",
    ]
    body = []
    for line in markdown_table(points, stress).splitlines()[2:]:
        cells = [html.escape(c.strip()) for c in line.strip("|").split("|")]
        body.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    return (
        '<h2 id="regimes">Failure regimes</h2><p>'
        + html.escape(
            f"Classification at the largest throw: cantilever if the hanging wall subsides less than "
            f"{MIN_SUBSIDENCE} of the throw; block and crack if open space is at least {MAX_OPENING} of the "
            "fault's horizontal extension; shear fault if a through-going band is found; unclassified "
            "otherwise. T is the lattice tensile strength K r0 / (2 R_mean); mean ± standard error over seeds."
        )
        + "</p><table><tr>"
        + "".join(f"<th>{html.escape(h)}</th>" for h in head)
        + "</tr>"
        + "".join(body)
        + f'</table><figure><img src="{html.escape(figure.name)}" alt="regime map"></figure>'
    )


# ------------------------------------------------------------------------ command line


def _map(args: argparse.Namespace) -> None:
    study = load_map(args.study)
    workdir = Path(args.workdir or Path(args.out).with_suffix("").as_posix() + "_work")
    runs = run_map(study, workdir, args.device, args.jobs)
    rows = table_rows(runs)
    write_csv(rows, Path(args.out))
    if args.figure:
        plot_map(rows, Path(args.figure))
    print(markdown_table(summary(rows), 1.0 if not runs else runs[0].lithostatic_stress))


def _figure(args: argparse.Namespace) -> None:
    rows = read_csv(args.table)
    plot_map(rows, Path(args.out))
    print(markdown_table(summary(rows), rows[0]["lithostatic_stress"]))


def build_parser() -> argparse.ArgumentParser:
    """Command-line parser (subcommands ``map``, ``figure``, ``friction``, ``friction-pool``)."""
    parser = argparse.ArgumentParser(prog="pipeline.regime", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("map", help="run the regime map and write its table")
    p.add_argument("--study", required=True, help="regime-map study YAML")
    p.add_argument("--out", required=True, help="output table (CSV, one row per run and throw)")
    p.add_argument("--workdir", help="cache of the runs (default: beside --out)")
    p.add_argument("--device", default="cpu", help="device of the DEM stage")
    p.add_argument("--figure", help="also write the map figure (PNG)")
    p.add_argument("--jobs", type=int, default=1, help="runs at once (processes; on a GPU they share it)")
    p.set_defaults(func=_map)
    p = sub.add_parser("figure", help="the map figure and table of a written table")
    p.add_argument("--table", required=True, help="table written by 'map'")
    p.add_argument("--out", required=True, help="output PNG")
    p.set_defaults(func=_figure)
    from pipeline.regime_friction import add_friction_parser

    add_friction_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: ``python -m pipeline.regime {map,figure,friction,friction-pool} ...``."""
    return stage_entry(lambda args: args.func(args), build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
