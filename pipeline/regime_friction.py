"""The dynamic-friction test: does a smaller mu_d give a flatter fault? (``pipeline.regime friction``)

Runs two or more scenes (the paper's homogeneous scenes differ only in mu_d) over the same
seeds through pack, fault and grid, measures every run (:func:`pipeline.regime.measure`) and
compares the fault dips at every snapshot throw: mean, standard error, and Welch's t-test
(unequal variances) between the first two scenes. Runs without a fault band (dip NaN) are
counted and left out of the statistics, never given a dip.

Optionally (``--layered``) a layered scene is run for a few seeds through rock physics, for
the paper's figure 4 Vp panels. ``--estimate`` prints the cost estimate (particles,
particle-steps, seconds at a stated particle-step rate) and runs nothing. ``friction-pool``
pools summaries of the same scenes over other seeds (runs made with ``--first-seed``) into one,
with the statistics and the test recomputed over every seed.

Runs are independent processes (``--jobs``; on a GPU they share the device) and cached under
``--workdir`` per scene and seed: a call cut off by a time limit resumes where it stopped.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from pipeline.config import ConfigError, Scene, load_scene
from pipeline.io import atomic_write_text

LOG = logging.getLogger("pipeline.regime")

#: Solid fraction of a dense packing of discs, for the particle-count estimate.
PACKED_FRACTION = 0.84
#: Settling time [s] measured on the 60 m default cover; scaled with sqrt(height).
SETTLE_TIME_60M = 0.42


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings (dotted scene keys; values read as YAML) to a dict."""
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set: expected KEY=VALUE, got '{item}'")
        out[key] = yaml.safe_load(value)
    return out


def scene_with(path: str | Path, overrides: dict[str, Any], seeds: list[int]) -> Scene:
    """The scene of ``path`` with ``overrides`` and ``seeds`` (ConfigError names the file)."""
    base = load_scene(path)
    try:
        return base.replace(**overrides, **{"realizations.seeds": list(seeds)})
    except ConfigError as exc:
        raise ConfigError(f"{path}: --set: {exc}") from None


def estimate_cost(scene: Scene) -> dict[str, float]:
    """Particles, time step and particle-steps of one realization, estimated before running.

    The particle count is ``PACKED_FRACTION W H / (pi <R^2>)`` (uniform diameters); the time
    step ``dt_safety sqrt(m_min / K_max)`` with ``m_min`` the lightest disc's mass (times
    the mass scaling); the faulting steps are the slip to the largest throw over
    ``rate tau``, plus ``ramp_time / (2 tau)`` for the loading ramp; settling is taken as
    :data:`SETTLE_TIME_60M` scaled with ``sqrt(H / 60 m)``.
    """
    p, d = scene.particles, scene.domain
    r1, r2 = p.radius_min, p.radius_max
    mean_r2 = (r1**2 + r1 * r2 + r2**2) / 3.0
    n = PACKED_FRACTION * d.width * d.height / (math.pi * mean_r2)
    rho = min(m.particle_density for m in scene.materials.values())
    k = max(
        max(m.stiffness_repulsion, m.stiffness_attraction, m.stiffness_tangential) for m in scene.materials.values()
    )
    m_min = rho * math.pi * r1**2 * scene.numerics.mass_scaling
    tau = scene.numerics.dt_safety * math.sqrt(m_min / k)
    slip = scene.fault.slip_for_throw(scene.fault.throw)
    fault_steps = slip / (scene.fault.rate * tau) + 0.5 * scene.fault.ramp_time / tau  # the ramp: half the rate
    settle_steps = SETTLE_TIME_60M * math.sqrt(d.height / 60.0) / tau
    return {
        "particles": n,
        "timestep": tau,
        "steps": fault_steps + settle_steps,
        "particle_steps": n * (fault_steps + settle_steps),
    }


def _run_one(scene_yaml: str, realization: int, workdir: str, device: str, with_model: bool) -> dict[str, Any]:
    """One realization in a worker process: chain, measures (and model.nc when asked)."""
    from dataclasses import asdict

    from pipeline import regime

    scene = regime.scene_from_yaml(scene_yaml, "friction test")
    t0 = time.perf_counter()
    m = regime.run_and_measure(scene, realization, Path(workdir), device)
    _, strain_path = regime.chain_paths(scene, realization, Path(workdir))
    out = asdict(m)
    out["strain"] = str(strain_path)
    if with_model:
        from pipeline import rockphys
        from pipeline.io import write_dataset

        model_path = strain_path.with_name("model.nc")
        if not model_path.exists():
            with xr.open_dataset(strain_path) as strain:
                ds = rockphys.compute_model(strain.load(), scene, source=str(strain_path))
            write_dataset(ds, model_path, stage="rockphys", scene=scene, realization=realization, inputs=[strain_path])
        out["model"] = str(model_path)
    out["wall_time"] = time.perf_counter() - t0
    return out


def run_scenes(
    scenes: list[Scene], workdir: Path, device: str, jobs: int, with_model: list[bool]
) -> list[list[dict[str, Any]]]:
    """Every realization of every scene, ``jobs`` at a time; results per scene, in seed order."""
    from pipeline.regime import run_in_workers

    # seed by seed, alternating scenes: a run cut short still has every scene's first seeds
    most = max(len(s.realizations.seeds) for s in scenes)
    tasks = [(i, k) for k in range(most) for i, s in enumerate(scenes) if k < len(s.realizations.seeds)]

    def done(t: int, _: dict[str, Any]) -> None:
        i, k = tasks[t]
        LOG.info("%s seed %d done", scenes[i].name, scenes[i].seed_of(k))

    runs = run_in_workers(
        _run_one, [(scenes[i].to_yaml(), k, str(workdir), device, with_model[i]) for i, k in tasks], jobs, done
    )
    results: list[list[dict[str, Any] | None]] = [[None] * len(s.realizations.seeds) for s in scenes]
    for (i, k), run in zip(tasks, runs, strict=True):
        results[i][k] = run
    return [[r for r in per if r is not None] for per in results]


def dip_statistics(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-throw dip and subsidence statistics of one scene's runs."""
    throws = runs[0]["throws"]
    out: dict[str, Any] = {"throws": throws, "seeds": [r["seed"] for r in runs]}
    for key in MEASURED:
        out[key] = value_statistics([r[key] for r in runs], len(throws))
    out["no_fault"] = no_fault_counts(out["dip"]["values"], len(throws))
    out["regimes"] = {reg: sum(r["regime"] == reg for r in runs) for reg in {r["regime"] for r in runs}}
    return out


#: The per-throw measures of a run that a summary gives per seed and as mean +- standard error.
MEASURED = ("dip", "dip_lower", "dip_upper", "width", "subsidence", "broken_fraction", "opening")


def value_statistics(rows: list[list[float | None]], n_throws: int) -> dict[str, list]:
    """One measure's values (run, throw; None or NaN where none) with mean, se and n per throw."""
    from pipeline.regime import mean_se

    values = np.array([[math.nan if v is None else v for v in row] for row in rows], float).reshape(-1, n_throws)
    stats = [mean_se(values[:, t]) for t in range(n_throws)]
    return {
        "values": [[None if not math.isfinite(v) else v for v in row] for row in values.tolist()],
        "mean": [s[0] for s in stats],
        "se": [s[1] for s in stats],
        "n": [s[2] for s in stats],
    }


def no_fault_counts(dips: list[list[float | None]], n_throws: int) -> list[int]:
    """Runs without a fault band (no dip) at each throw."""
    return [int(sum(row[t] is None or not math.isfinite(row[t]) for row in dips)) for t in range(n_throws)]


#: What every pooled summary of one scene must agree on (the same experiment).
_SAME_EXPERIMENT = ("friction_dynamic", "pi", "tensile_strength", "throws")
#: Figures of a summary's first run (they differ from packing to packing): kept per summary.
_FIRST_RUN = ("particles", "steps")


def _pool_scene(name: str, parts: list[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    first_path, first = parts[0]
    for path, part in parts[1:]:
        for key in _SAME_EXPERIMENT:
            if key in first and part.get(key) != first[key]:
                raise ConfigError(f"{path}: scenes.{name}.{key} is {part.get(key)!r}, {first_path} has {first[key]!r}")
    seeds = [seed for _, part in parts for seed in part["seeds"]]
    repeated = sorted({seed for seed in seeds if seeds.count(seed) > 1})
    if repeated:
        raise ConfigError(f"scenes.{name}: seeds {repeated} are in more than one summary (counted once only)")
    n_throws = len(first["throws"])
    out: dict[str, Any] = {key: first[key] for key in _SAME_EXPERIMENT if key in first}
    for key in _FIRST_RUN:
        if key in first:
            out[key] = first[key]
            out[f"{key}_by_summary"] = [part.get(key) for _, part in parts]
    out["seeds"] = seeds
    if all("dem_wall_time" in part for _, part in parts):
        out["dem_wall_time"] = [t for _, part in parts for t in part["dem_wall_time"]]
    for key in MEASURED:
        out[key] = value_statistics([row for _, part in parts for row in part[key]["values"]], n_throws)
    out["no_fault"] = no_fault_counts(out["dip"]["values"], n_throws)
    regimes: dict[str, int] = {}
    for _, part in parts:
        for reg, count in part["regimes"].items():
            regimes[reg] = regimes.get(reg, 0) + count
    out["regimes"] = regimes
    return out


def pool_summaries(summaries: list[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """One summary of the runs of several ``friction`` summaries of the same experiment.

    The same scenes, overrides and throws, other seeds (``--first-seed``): the statistics and
    Welch's test are recomputed over every seed, as one call over all of them would give.

    Parameters
    ----------
    summaries : list of (str, dict)
        Each summary's file name (for errors) and content.

    Raises
    ------
    ConfigError
        Summaries of different experiments, or a seed in two of them; naming the file.
    """
    if len(summaries) < 2:
        raise ConfigError("friction-pool: give two or more summaries")
    first_path, first = summaries[0]
    for path, summary in summaries[1:]:
        for key in ("overrides", "welch"):
            a, b = summary[key], first[key]
            if key == "welch":
                a, b = (a["a"], a["b"]), (b["a"], b["b"])
            if a != b:
                raise ConfigError(f"{path}: {key} {a!r} differs from {first_path}'s {b!r}")
        if set(summary["scenes"]) != set(first["scenes"]):
            raise ConfigError(f"{path}: scenes {sorted(summary['scenes'])}, {first_path} has {sorted(first['scenes'])}")
    pooled: dict[str, Any] = {
        "device": ", ".join(sorted({s["device"] for _, s in summaries})),
        "overrides": first["overrides"],
        "wall_time": sum(s["wall_time"] for _, s in summaries),
        "pooled_from": [path for path, _ in summaries],
        "plan": [s["plan"] for _, s in summaries],
        "scenes": {
            name: _pool_scene(name, [(path, s["scenes"][name]) for path, s in summaries]) for name in first["scenes"]
        },
    }
    a, b = first["welch"]["a"], first["welch"]["b"]
    pooled["welch"] = {"a": a, "b": b, "by_throw": compare(pooled["scenes"][a], pooled["scenes"][b])}
    layered = [(path, s["layered"]) for path, s in summaries if "layered" in s]
    if layered:
        pooled["layered"] = {"name": layered[0][1]["name"], **_pool_scene(layered[0][1]["name"], layered)}
    return pooled


def welch(a: list[float | None], b: list[float | None]) -> dict[str, float]:
    """Welch's t-test of two samples (None/NaN dropped): difference of means, t, p."""
    from scipy import stats

    x = np.array([v for v in a if v is not None and math.isfinite(v)], float)
    y = np.array([v for v in b if v is not None and math.isfinite(v)], float)
    if x.size < 2 or y.size < 2:
        return {"difference": math.nan, "t": math.nan, "p": math.nan, "n_a": int(x.size), "n_b": int(y.size)}
    res = stats.ttest_ind(x, y, equal_var=False)
    return {
        "difference": float(x.mean() - y.mean()),
        "t": float(res.statistic),
        "p": float(res.pvalue),
        "n_a": int(x.size),
        "n_b": int(y.size),
    }


def compare(stats_a: dict[str, Any], stats_b: dict[str, Any]) -> list[dict[str, float]]:
    """Welch's test of the dips of two scenes at every common throw (dip of a minus dip of b)."""
    out = []
    for t, throw in enumerate(stats_a["throws"]):
        if throw not in stats_b["throws"]:
            continue
        u = stats_b["throws"].index(throw)
        a = [row[t] for row in stats_a["dip"]["values"]]
        b = [row[u] for row in stats_b["dip"]["values"]]
        out.append({"throw": throw, **welch(a, b)})
    return out


def _nan_to_none(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_nan_to_none(v) for v in obj]
    return obj


def write_json(obj: Any, out: Path) -> Path:
    """Write ``obj`` as JSON atomically (NaN as null)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_text(out, json.dumps(_nan_to_none(obj), indent=1))


def vp_panels(models: list[Path], path: Path, title: str) -> Path:
    """Vp at the largest throw of several realizations, one panel each (the paper's figure 4)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(models)
    fig, axes = plt.subplots(n, 1, figsize=(10, 2.6 * n), squeeze=False)
    for ax, model in zip(axes[:, 0], models, strict=True):
        with xr.open_dataset(model) as ds:
            last = ds.isel(throw=-1)
            vp = np.where(last["rock_mask"].values == 1, last["vp"].values, np.nan)
            x, z = ds["x"].values, ds["z"].values
            h = float(np.median(np.diff(x)))
            im = ax.imshow(
                vp,
                origin="lower",
                extent=(x[0] - h / 2, x[-1] + h / 2, z[0] - h / 2, z[-1] + h / 2),
                cmap="viridis",
                aspect="equal",
            )
            ax.set_title(f"seed {ds.attrs.get('seed', '?')}, throw {float(last['throw']):g} m", fontsize=8)
            ax.set_ylabel("z [m]")
            fig.colorbar(im, ax=ax, label="Vp [m/s]", shrink=0.8)
    axes[-1, 0].set_xlabel("x [m]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _friction(args: argparse.Namespace) -> None:
    overrides = parse_overrides(args.set or [])
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    scenes = [scene_with(p, overrides, seeds) for p in args.scene]
    if len(scenes) < 2:
        raise ConfigError("--scene: give at least two scenes to compare")
    layered = scene_with(args.layered, overrides, seeds[: args.layered_seeds]) if args.layered else None
    everything = scenes + ([layered] if layered is not None else [])
    estimate = {s.name: estimate_cost(s) for s in everything}
    total = sum(estimate[s.name]["particle_steps"] * len(s.realizations.seeds) for s in everything)
    plan = {
        "scenes": {s.name: {"seeds": list(s.realizations.seeds), **estimate[s.name]} for s in everything},
        "particle_steps_total": total,
        "seconds_at_rate": total / args.rate_estimate,
        "rate_estimate": args.rate_estimate,
    }
    print(json.dumps(plan, indent=1))
    if args.estimate:
        return
    from pipeline import plotting
    from pipeline.regime import pi_number

    workdir = Path(args.workdir or Path(args.out).with_suffix("").as_posix() + "_work")
    t0 = time.perf_counter()
    results = run_scenes(everything, workdir, args.device, args.jobs, [False] * len(scenes) + [True])
    wall = time.perf_counter() - t0
    summary: dict[str, Any] = {
        "device": args.device,
        "overrides": overrides,
        "wall_time": wall,
        "plan": plan,
        "scenes": {},
    }
    for s, runs in zip(scenes, results, strict=False):
        summary["scenes"][s.name] = {
            "friction_dynamic": runs[0]["friction_dynamic"],
            "pi": pi_number(s),
            "tensile_strength": runs[0]["tensile_strength"],
            "particles": runs[0]["particles"],
            "steps": runs[0]["steps"],
            "dem_wall_time": [r["dem_wall_time"] for r in runs],
            **dip_statistics(runs),
        }
    a, b = (summary["scenes"][s.name] for s in scenes[:2])
    summary["welch"] = {"a": scenes[0].name, "b": scenes[1].name, "by_throw": compare(a, b)}
    out = Path(args.out)
    if args.figures:
        fig_dir = Path(args.figures)
        for s, runs in zip(scenes, results, strict=False):
            with xr.open_dataset(runs[0]["strain"]) as strain:
                strain = strain.load()
            for field in ("volumetric_strain", "max_shear_strain"):
                plotting.strain_panels(strain, fig_dir / f"{s.name}_{field}.png", field=field, scene=s)
        if layered is not None:
            vp_panels(
                [Path(r["model"]) for r in results[-1]],
                fig_dir / f"{layered.name}_vp.png",
                f"{layered.name}: Vp of {len(results[-1])} realizations",
            )
    if layered is not None:
        summary["layered"] = {"name": layered.name, **dip_statistics(results[-1])}
    write_json(summary, out)
    print_welch(summary)


def print_welch(summary: dict[str, Any]) -> None:
    """The summary's dip comparison, one line per throw."""
    for row in summary["welch"]["by_throw"]:
        print(
            f"throw {row['throw']:g} m: dip({summary['welch']['a']}) - dip({summary['welch']['b']}) = "
            f"{row['difference']:.2f} deg, p = {row['p']:.3g} (n = {row['n_a']}, {row['n_b']})"
        )


def _friction_pool(args: argparse.Namespace) -> None:
    summaries = []
    for path in args.summaries:
        try:
            summaries.append((path, json.loads(Path(path).read_text(encoding="utf-8"))))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{path}: cannot read a friction summary: {exc}") from None
        if not all(key in summaries[-1][1] for key in ("scenes", "welch", "overrides")):
            raise ConfigError(f"{path}: not a friction summary (no scenes, welch or overrides)")
    pooled = pool_summaries(summaries)
    write_json(pooled, Path(args.out))
    print_welch(pooled)


def add_friction_parser(sub: argparse._SubParsersAction) -> None:
    """The ``friction`` subcommand of ``python -m pipeline.regime``."""
    p = sub.add_parser("friction", help="compare fault dips of scenes over many seeds (Welch's t-test)")
    p.add_argument("--scene", action="append", required=True, help="scene YAML (twice or more; first two compared)")
    p.add_argument("--seeds", type=int, default=8, help="realizations per scene (default 8)")
    p.add_argument("--first-seed", type=int, default=1, help="seeds are first-seed, first-seed + 1, ...")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="scene override for every scene")
    p.add_argument("--layered", help="layered scene run through rock physics for Vp panels")
    p.add_argument("--layered-seeds", type=int, default=3, help="realizations of the layered scene")
    p.add_argument("--device", default="cpu", help="device of the DEM stage (cpu, cuda)")
    p.add_argument("--jobs", type=int, default=1, help="realizations run at once (processes)")
    p.add_argument("--workdir", help="cache of the runs (default: beside --out)")
    p.add_argument("--out", required=True, help="JSON summary")
    p.add_argument("--figures", help="folder for the strain and Vp panels")
    p.add_argument("--estimate", action="store_true", help="print the cost estimate only")
    p.add_argument(
        "--rate-estimate", type=float, default=3.5e9, help="particle-steps per second assumed by the estimate"
    )
    p.set_defaults(func=_friction)
    p = sub.add_parser(
        "friction-pool", help="pool friction summaries of the same scenes over other seeds (--first-seed)"
    )
    p.add_argument("summaries", nargs="+", help="JSON summaries of `friction` (two or more)")
    p.add_argument("--out", required=True, help="pooled JSON summary")
    p.set_defaults(func=_friction_pool)
