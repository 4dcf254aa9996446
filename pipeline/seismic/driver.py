"""Seismic stage: ``model.nc`` + scene -> ``shots.nc`` (and SEG-Y on request).

Recipe: read vp/vs/rho at one throw (default: the largest), resample onto the FD grid of the
scene's ``acquisition.dx`` over the region of interest (the model window), check dispersion
(points per minimum wavelength at 2.5 x the Ricker peak frequency) and fix dt from the
largest velocity, build one solver, run every shot with it, write ``shots.nc``.

Sources and receivers sit ``source_depth`` / ``receivers.depth`` below the *local* free
surface (the first non-air node of their column, where both solvers put the surface: the
acoustic ``p = 0`` node, the elastic free-surface node, like the flat surface row), so a
survey follows the fault scarp; where nothing has subsided that is the nominal depth below
the initial surface.

Cost: a solver is built once per configuration and process, and an on-disk operator cache
(:mod:`pipeline.seismic.opcache`) lets a later process load the built Operator instead of
lowering it again. ``--batch`` (:func:`run_batch`) runs several realizations in one process,
so that the imports, the scene read and the solver's load are paid once for all of them.
``shots.nc`` records Devito's operator time apart from the build, compile, cache-load and
stage times; the logged throughput uses the operator time.
"""

from __future__ import annotations

import argparse
import logging
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

# the engine that reads the models, which xarray would import at the first open (inside the
# stage's timed window; see pipeline.seismic.solver on SymPy's lazy import)
import netCDF4  # noqa: F401
import numpy as np
import xarray as xr

from pipeline import rockphys  # noqa: F401 - scene_vmax's law, imported with the stage
from pipeline.seismic.analytic import ricker, ricker_upper_frequency, zero_dc
from pipeline.seismic.model import FDModel, resample_selection
from pipeline.seismic.opcache import OperatorCache
from pipeline.seismic.solver import (
    DispersionError,
    GridLayout,
    Solver,
    check_dispersion,
    choose_dt,
    critical_dt,
)

log = logging.getLogger("pipeline.seismic")

__all__ = [
    "ModelInput",
    "check_model_values",
    "main",
    "read_model",
    "run",
    "run_batch",
    "scene_vmax",
    "select_model",
    "shots_dataset",
    "simulate",
]

_SOLVERS: dict[tuple, Solver] = {}


def scene_vmax(scene) -> float:
    """Upper bound of Vp over every realization of a scene [m/s].

    Asked of the rock-physics stage's own law and fill (:mod:`pipeline.rockphys`): the
    largest Vp of the P-velocity law over its strain range for every material (the paper's
    quadratic law: ``1.25 vp0`` at ``e = -1``) and the fill above the surface (water
    1500 m/s; rock: the top layer's vp0). dt is fixed from this bound, so all realizations
    of a scene share dt, the time axis and one compiled Operator.
    """
    from pipeline.rockphys import STRAIN_LIMITS, fill_values, vp_paper_quadratic

    strain = np.linspace(STRAIN_LIMITS[0], STRAIN_LIMITS[1], 2001)  # both ends included
    v = max(float(np.max(vp_paper_quadratic(strain, m.vp0))) for m in scene.materials.values())
    return float(max(v, fill_values(scene)[0]))


MODEL_SPEC = {"vp": ("m s-1",), "vs": ("m s-1",), "rho": ("kg m-3",)}


def select_model(path: str | Path, throw: float | None = None) -> tuple[xr.Dataset, float]:
    """Read ``model.nc`` and pick one throw.

    Parameters
    ----------
    path : str or Path
        The rockphys stage's file.
    throw : float, optional
        Throw to use [m]; default the largest in the file.

    Returns
    -------
    ds : xarray.Dataset
        ``vp``, ``vs``, ``rho`` as ``(z, x)`` at that throw.
    throw : float
        The throw used.

    Raises
    ------
    InputError
        Missing variables, wrong units/dims, NaN, or a throw the file does not hold.
    """
    from pipeline.io import InputError, VarSpec, read_dataset

    dims = ("throw", "z", "x")
    spec = {name: VarSpec(units, dims) for name, (units,) in MODEL_SPEC.items()}
    spec.update({"x": VarSpec("m"), "z": VarSpec("m"), "throw": VarSpec("m")})
    ds = read_dataset(path, spec)
    throws = np.asarray(ds["throw"].values, dtype=float)
    if throws.size == 0:
        raise InputError(f"{path}: variable 'throw' is empty")
    if throw is None:
        k = int(np.argmax(throws))
    else:
        k = int(np.argmin(np.abs(throws - throw)))
        if abs(throws[k] - throw) > 1e-6 * max(1.0, abs(throw)):
            raise InputError(f"{path}: variable 'throw' holds {throws.tolist()} m, not {throw:g} m")
    sel = ds.isel(throw=k)
    for name in MODEL_SPEC:
        vals = sel[name].values
        if (vals < 0).any():
            raise InputError(f"{path}: variable '{name}' holds negative values")
    return sel, float(throws[k])


def check_model_values(path: str | Path, sel: xr.Dataset, scene) -> None:
    """Refuse model values the solver cannot use, naming the file (before any compilation).

    The file must come from the scene's sections (:func:`pipeline.io.check_scene_sections`);
    a rock node (``vp > 0``) needs ``rho > 0`` (zero density there would silently become
    vacuum), ``vp`` at most :func:`scene_vmax` (the bound that fixes dt), and
    ``vs <= vp / sqrt(2)`` (non-negative Lame lambda).

    Raises
    ------
    InputError
        Naming the file, the variable and the count of bad nodes.
    """
    from pipeline.io import InputError, check_scene_sections

    check_scene_sections(path, sel, scene)
    vp, vs, rho = (np.asarray(sel[k].values, dtype=float) for k in ("vp", "vs", "rho"))
    bad = (vp > 0) & ~(rho > 0)
    if bad.any():
        raise InputError(f"{path}: variable 'rho' is zero or negative in {int(bad.sum())} rock cell(s) (vp > 0)")
    vmax = scene_vmax(scene)
    bad = vp > vmax * (1 + 1e-9)
    if bad.any():
        raise InputError(
            f"{path}: variable 'vp' exceeds {vmax:g} m/s (1.25 x the largest vp0 of the scene) "
            f"in {int(bad.sum())} cell(s) (max {vp.max():g} m/s)"
        )
    bad = vs > vp / np.sqrt(2.0) * (1 + 1e-9)
    if bad.any():
        raise InputError(f"{path}: variable 'vs' exceeds vp / sqrt(2) (negative lambda) in {int(bad.sum())} cell(s)")


def simulate(
    fdm: FDModel,
    acq,
    *,
    nthreads: int = 1,
    allow_coarse: bool = False,
    shot_x: Sequence[float] | None = None,
    vmax: float | None = None,
    cache: OperatorCache | None = None,
    before_shots: Callable[[], object] | None = None,
) -> dict:
    """Run every shot of an acquisition on one FD model with one solver.

    Parameters
    ----------
    fdm : FDModel
        Model on the region-of-interest nodes.
    acq : pipeline.config.Acquisition
        Acquisition of the scene (duck-typed: the attributes of the dataclass).
    nthreads : int
        OpenMP threads of the Operator (1: plain C).
    allow_coarse : bool
        Run below ``min_points_per_wavelength`` (studies).
    shot_x : sequence of float, optional
        Override the shot positions.
    vmax : float, optional
        Velocity that fixes dt and the C-PML (default: the model's largest Vp); the driver
        passes :func:`scene_vmax` so that every realization uses the same dt. A model faster
        than it raises ValueError.
    cache : OperatorCache, optional
        On-disk Operator cache for a solver this process has not built yet.
    before_shots : callable, optional
        Called with no argument once the solver holds the model, before the first shot
        (:func:`run_batch` starts the previous realization's write there).

    Returns
    -------
    dict
        ``traces`` (shot, component, receiver, time), geometry, ``wavelet``, ``time`` and
        ``settings`` (solver parameters and timings: ``operator_seconds``, Devito's run time
        of the shots; ``wall_seconds``, from solver set-up to the last shot, with the
        build/compile/cache load of a new solver, recorded apart).

    Raises
    ------
    DispersionError
        Grid too coarse for the wavelet.
    ValueError
        Sources or receivers outside the region of interest.
    """
    physics = acq.physics
    so = int(acq.space_order)
    f0 = float(acq.peak_frequency)
    vmin = fdm.vmin(physics)
    ppw = check_dispersion(fdm.dx, vmin, f0, acq.min_points_per_wavelength, allow_coarse)
    model_vmax = fdm.vmax()
    vmax = model_vmax if vmax is None else float(vmax)
    if model_vmax > vmax * (1 + 1e-9):
        raise ValueError(f"model vp max {model_vmax:g} m/s exceeds the bound {vmax:g} m/s that fixes dt")
    dt = choose_dt(fdm.dx, vmax, so)
    nt = int(round(acq.record_length / dt)) + 1
    layout = GridLayout.build(
        fdm.vp.shape[0], fdm.vp.shape[1], fdm.dx, fdm.x0, fdm.depth0, acq.absorbing_width, acq.top, so
    )
    sx = np.asarray(acq.shot_x if shot_x is None else shot_x, dtype=float)
    rx = np.asarray(acq.receiver_x, dtype=float)
    s_depth = fdm.surface_depth(sx) + acq.source_depth
    r_depth = fdm.surface_depth(rx) + acq.receiver_depth
    comps = tuple(acq.components)
    key = (physics, layout, so, dt, nt, vmax, f0, rx.size, comps, nthreads)
    t_start = time.perf_counter()
    solver = _SOLVERS.get(key)
    reused = solver is not None
    if solver is None:  # one solver (one Operator) per configuration and process
        solver = _SOLVERS[key] = Solver(
            physics, layout, so, dt, nt, vmax, f0, rx.size, comps, nthreads=nthreads, cache=cache
        )
    op_before = solver.operator_seconds
    solver.set_model(layout.pad(fdm.vp), layout.pad(fdm.vs), layout.pad(fdm.rho))
    time_axis = dt * np.arange(nt)
    wavelet = zero_dc(ricker(time_axis, f0), dt, f0)
    traces = np.zeros((sx.size, len(comps), rx.size, nt), dtype=np.float32)
    rec_xz = np.column_stack([rx, r_depth])
    if before_shots is not None:
        before_shots()
    for k in range(sx.size):
        t0 = time.perf_counter()
        out = solver.shot((sx[k], s_depth[k]), rec_xz, wavelet)
        for c, comp in enumerate(comps):
            traces[k, c] = out[comp]
        log.info(
            "shot %d/%d at x = %.1f m: %.2f s (operator %.3f s)",
            k + 1,
            sx.size,
            sx[k],
            time.perf_counter() - t0,
            solver.last_operator_seconds,
        )
    wall = time.perf_counter() - t_start
    operator_seconds = solver.operator_seconds - op_before
    nx, nz = layout.shape
    settings = {
        "physics": physics,
        "space_order": so,
        "time_order": 2,
        "dx": fdm.dx,
        "dt": dt,
        "nt": nt,
        "courant": vmax * dt / fdm.dx,
        "critical_dt": critical_dt(fdm.dx, vmax, so),
        "vp_max": model_vmax,
        "dt_vmax": vmax,
        "v_min": vmin,
        "peak_frequency": f0,
        "upper_frequency": ricker_upper_frequency(f0),
        "points_per_wavelength": ppw,
        "min_points_per_wavelength": float(acq.min_points_per_wavelength),
        "allow_coarse": int(bool(allow_coarse)),
        "absorbing": "C-PML (Komatitsch & Martin 2007), kappa = 1, quadratic profile",
        "absorbing_width": layout.npml * fdm.dx,
        "absorbing_nodes": layout.npml,
        "pml_reflection": solver.pml_reflection,
        "top": acq.top,
        "free_surface_method": "image method (acoustic); stress imaging (elastic)"
        if acq.top == "free_surface"
        else "none",
        "air_treatment": "vacuum (zero buoyancy and moduli) in nodes with vp <= 0 or rho <= 0; the free "
        "surface on the rock nodes next to vacuum (acoustic: p = 0 there and the image method in "
        "columns open to the sky; elastic: free-surface nodes)",
        "buoyancy_averaging": "1/mean(rho) of the two nodes at each velocity node",
        "source_type": solver.source,
        "grid_shape": f"{nx} {nz}",
        "region_of_interest": f"x {layout.x0:g} to {layout.x0 + (layout.nx_roi - 1) * fdm.dx:g} m, "
        f"depth {layout.depth0:g} to {layout.depth0 + (layout.nz_roi - 1) * fdm.dx:g} m",
        "model_spacing": f"{fdm.model_spacing[0]:g} {fdm.model_spacing[1]:g}",
        "resampled": int(not np.allclose(fdm.model_spacing, fdm.dx)),
        "nthreads": nthreads,
        # the solver's one-off costs are paid by the first model that uses it in a process
        "operator_source": "in-process" if reused else solver.operator_source,
        "operator_build_seconds": 0.0 if reused else solver.build_seconds,
        "operator_compile_seconds": 0.0 if reused else solver.compile_seconds,
        "operator_cache_load_seconds": 0.0 if reused else solver.cache_load_seconds,
        "operator_seconds": operator_seconds,
        "wall_seconds": wall,
        "grid_point_updates": float(nx * nz) * nt * sx.size,
        "source_depth_nominal": float(acq.source_depth),
        "receiver_depth_nominal": float(acq.receiver_depth),
    }
    return {
        "traces": traces,
        "components": comps,
        "source_x": sx,
        "source_depth": s_depth,
        "receiver_x": rx,
        "receiver_depth": r_depth,
        "time": time_axis,
        "wavelet": wavelet,
        "settings": settings,
    }


def shots_dataset(result: dict, throw: float | None = None) -> xr.Dataset:
    """Package :func:`simulate`'s result as the ``shots.nc`` dataset (contract: docs/contracts.md)."""
    comps = list(result["components"])
    units = {"pressure": "1", "vx": "m s-1", "vz": "m s-1"}
    depth_note = "depth below the initial free surface (domain.height - z), positive down"
    traces_units = units[comps[0]] if len({units[c] for c in comps}) == 1 else "1"
    ds = xr.Dataset(
        {
            "traces": (
                ("shot", "component", "receiver", "time"),
                result["traces"],
                {
                    "units": traces_units,
                    "long_name": "recorded wavefield per unit source (pressure: acoustic pressure or "
                    "-(sxx+szz)/2; vx, vz: particle velocity)",
                },
            ),
            "component_units": (
                ("component",),
                [units[c] for c in comps],
                {"units": "1", "long_name": "units of each component's traces per unit source"},
            ),
            "source_x": (("shot",), result["source_x"], {"units": "m", "long_name": "source x"}),
            "source_depth": (
                ("shot",),
                result["source_depth"],
                {"units": "m", "long_name": "source depth", "positive": "down", "comment": depth_note},
            ),
            "receiver_x": (("receiver",), result["receiver_x"], {"units": "m", "long_name": "receiver x"}),
            "receiver_depth": (
                ("receiver",),
                result["receiver_depth"],
                {"units": "m", "long_name": "receiver depth", "positive": "down", "comment": depth_note},
            ),
            "wavelet": (
                ("time",),
                result["wavelet"],
                {"units": "1", "long_name": "Ricker source wavelet w(t), peak at 1/f0, zero net area"},
            ),
        },
        coords={
            "shot": (
                "shot",
                np.arange(len(result["source_x"]), dtype=np.int32),
                {"units": "1", "long_name": "shot index"},
            ),
            "component": ("component", comps, {"units": "1", "long_name": "recorded component"}),
            "receiver": (
                "receiver",
                np.arange(len(result["receiver_x"]), dtype=np.int32),
                {"units": "1", "long_name": "receiver index"},
            ),
            "time": ("time", result["time"], {"units": "s", "long_name": "time after source start"}),
        },
    )
    attrs = dict(result["settings"])
    if throw is not None:
        attrs["throw"] = throw
    attrs["depth_convention"] = depth_note
    ds.attrs.update({k: (v if isinstance(v, (int, float, str)) else str(v)) for k, v in attrs.items()})
    return ds


@dataclass(frozen=True)
class ModelInput:
    """One realization's model, read and checked: the FD model and its provenance."""

    path: Path
    fdm: FDModel
    throw: float
    realization: int | None
    seed: int | None


def read_model(path: str | Path, scene, throw: float | None = None, realization: int | None = None) -> ModelInput:
    """Read, check and resample one ``model.nc`` for the scene's acquisition.

    The provenance (realization, seed) comes from the file's attributes; ``realization``
    overrides the file's index (its seed is then kept only if the file is that realization's).

    Raises
    ------
    InputError
        Bad variables or values, naming the file.
    """
    from pipeline.io import InputError

    sel, throw = select_model(path, throw)
    check_model_values(path, sel, scene)
    try:
        fdm = resample_selection(sel, scene.domain.height, scene.acquisition.dx)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}") from None
    attrs, seed = sel.attrs, None
    if realization is None and "realization" in attrs:
        realization = int(attrs["realization"])
    if "seed" in attrs and realization == attrs.get("realization"):
        seed = int(attrs["seed"])
    return ModelInput(Path(path), fdm, throw, realization, seed)


def scene_for_seismic(scene_path: str | Path):
    """The scene of ``--scene``, refused in one line when it has no ``acquisition``."""
    from pipeline.config import ConfigError, load_scene

    scene = load_scene(scene_path)
    if scene.acquisition is None:
        raise ConfigError(f"{scene_path}: acquisition: required by the seismic stage")
    return scene


def model_shots(
    model: ModelInput,
    scene,
    *,
    nthreads: int,
    allow_coarse: bool,
    cache: OperatorCache | None,
    started: float,
    before_shots: Callable[[], object] | None = None,
) -> xr.Dataset:
    """Every shot of the scene's acquisition on one model, as the ``shots.nc`` dataset.

    ``started`` (a :func:`time.perf_counter` value) starts the ``stage_seconds`` it records;
    ``before_shots`` is :func:`simulate`'s.
    """
    from pipeline.config import ConfigError

    try:
        result = simulate(
            model.fdm,
            scene.acquisition,
            nthreads=nthreads,
            allow_coarse=allow_coarse,
            vmax=scene_vmax(scene),
            cache=cache,
            before_shots=before_shots,
        )
    except DispersionError as exc:
        raise ConfigError(f"acquisition.dx: {exc}") from None
    except ValueError as exc:
        raise ConfigError(f"acquisition: {exc}") from None
    # everything of this stage but writing the file (import of the stage's modules included)
    result["settings"]["stage_seconds"] = time.perf_counter() - started
    return shots_dataset(result, model.throw)


def write_shots(ds: xr.Dataset, model: ModelInput, scene, out: str | Path) -> Path:
    """Write one realization's ``shots.nc`` with its provenance and log its figures."""
    from pipeline.io import write_dataset

    out = write_dataset(
        ds,
        out,
        stage="seismic",
        scene=scene,
        realization=model.realization,
        seed=model.seed,
        inputs=[model.path],
    )
    s = ds.attrs
    log.info(
        "%s so%d dx=%g m dt=%.3g s nt=%d, %d shots: operator %.2f s (%.3g Mpt/s, %d thread(s)), "
        "operator %s (build %.2f s, compile %.2f s, cache load %.2f s), stage %.2f s -> %s",
        s["physics"],
        s["space_order"],
        s["dx"],
        s["dt"],
        s["nt"],
        ds.sizes["shot"],
        s["operator_seconds"],
        s["grid_point_updates"] / max(s["operator_seconds"], 1e-9) / 1e6,
        s["nthreads"],
        s["operator_source"],
        s["operator_build_seconds"],
        s["operator_compile_seconds"],
        s["operator_cache_load_seconds"],
        s["stage_seconds"],
        out,
    )
    return out


def _quiet_devito() -> None:
    from devito import configuration

    configuration["log-level"] = "WARNING"


def thread_count(threads: int) -> int:
    """OpenMP threads of the Operator: ``--threads``, else ``OMP_NUM_THREADS``, else 1."""
    return threads or int(os.environ.get("OMP_NUM_THREADS", "1") or 1)


def run(args: argparse.Namespace) -> Path:
    """Do the stage's work for parsed arguments (see :func:`main`)."""
    stage_start = time.perf_counter()
    _quiet_devito()
    scene = scene_for_seismic(args.scene)
    model = read_model(args.input, scene, args.throw, getattr(args, "realization", None))
    ds = model_shots(
        model,
        scene,
        nthreads=thread_count(args.threads),
        allow_coarse=args.allow_coarse,
        cache=OperatorCache.default(),
        started=stage_start,
    )
    out = write_shots(ds, model, scene, args.out)
    if args.segy:
        from pipeline.seismic.segy import write_segy

        write_segy(ds, args.segy)
    return out


def run_batch(
    scene_path: str | Path,
    input_paths: Sequence[str | Path],
    out_paths: Sequence[str | Path],
    *,
    realizations: Sequence[int] | None = None,
    throw: float | None = None,
    threads: int = 0,
    allow_coarse: bool = False,
) -> list[Path]:
    """The seismic stage for several realizations of one scene in one process.

    The scene is read, and the solver built (or loaded from the operator cache), once; each
    realization's ``shots.nc`` holds the same data, bit for bit, as its run alone
    (:func:`run`). Every model is read and checked before the first shot, so bad input
    fails before any work; the files are written one by one, each complete when it appears.

    Each file is written in a thread while the next realization's shots run: its write
    starts when the next realization's model is loaded into the solver, just before its
    first shot, so that the writer's Python work meets the Operator's C code, which runs
    without the interpreter lock, and not the main thread's own Python work (the model's
    coefficients, the shots' set-up), which it would slow down. Its
    ``stage_seconds`` is the batch's time from the end of the previous realization's shots
    (the first: from the batch's start) to the end of its own, so the files' values sum to
    the batch's stage time up to the last file's write (a single run's ``stage_seconds``
    leaves its write out too); ``seismic_batch_size`` records the number of realizations.

    Parameters
    ----------
    scene_path : path
        Scene YAML (the same for every realization).
    input_paths, out_paths : sequence of path
        One ``model.nc`` and one ``shots.nc`` per realization, in the same order.
    realizations : sequence of int, optional
        Realization indices (provenance); default the files' own.
    throw, threads, allow_coarse
        As the single run's ``--throw``, ``--threads``, ``--allow-coarse``.

    Returns
    -------
    list of Path
        The written files.
    """
    from pipeline.cli import check_batch_files
    from pipeline.config import ConfigError

    started = time.perf_counter()
    _quiet_devito()
    check_batch_files(input_paths, out_paths, "model files")
    if realizations is not None and len(realizations) != len(input_paths):
        raise ConfigError(f"--realization names {len(realizations)} indices but --input {len(input_paths)} files")
    scene = scene_for_seismic(scene_path)
    indices = list(realizations) if realizations is not None else [None] * len(input_paths)
    models = [read_model(p, scene, throw, k) for p, k in zip(input_paths, indices, strict=True)]
    nthreads, cache = thread_count(threads), OperatorCache.default()
    written: list[Path] = []
    # a file is written in a thread while the next realization's shots run (Devito's C code
    # runs without the interpreter lock); the main thread does no NetCDF I/O meanwhile
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="shots-writer") as writer:
        pending = None  # the write under way
        finished: tuple[xr.Dataset, ModelInput, str | Path] | None = None  # written once the next shots start

        def start_write() -> None:
            nonlocal pending, finished
            if finished is not None:
                ds, model, out = finished
                finished = None
                pending = writer.submit(write_shots, ds, model, scene, out)

        try:
            for model, out in zip(models, out_paths, strict=True):
                ds = model_shots(
                    model,
                    scene,
                    nthreads=nthreads,
                    allow_coarse=allow_coarse,
                    cache=cache,
                    started=started,
                    before_shots=start_write,
                )
                ds.attrs["seismic_batch_size"] = len(models)
                started = time.perf_counter()
                if pending is not None:
                    written.append(pending.result())  # raises the writer's error, if any
                    pending = None
                finished = (ds, model, out)
        finally:
            start_write()  # the last file, or the finished ones' before an error propagates
        if pending is not None:
            written.append(pending.result())
    return written


def build_parser() -> argparse.ArgumentParser:
    """The stage's argument parser."""
    from pipeline.cli import stage_parser

    parser = stage_parser("seismic", "Forward seismic modelling (Devito) of a model.nc: shots.nc, SEG-Y.")
    parser.add_argument("--input", required=True, help="model.nc of the rockphys stage")
    parser.add_argument("--segy", metavar="DIR", help="also write one SEG-Y file per shot and component")
    _common_options(parser)
    parser.add_argument("--realization", type=int, help="realization index (provenance)")
    return parser


def _common_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--throw", type=float, help="throw to model [m] (default: the largest)")
    parser.add_argument("--allow-coarse", action="store_true", help="run below min_points_per_wavelength")
    parser.add_argument("--threads", type=int, default=0, help="OpenMP threads (default OMP_NUM_THREADS or 1)")


def build_batch_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m pipeline.seismic --batch``."""
    from pipeline.cli import batch_parser

    description = "Forward seismic modelling of several model.nc files of one scene in one process."
    parser = batch_parser("seismic", description, "model.nc", "shots.nc")
    parser.add_argument("--realization", type=int, nargs="+", help="realization indices (provenance)")
    _common_options(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: ``python -m pipeline.seismic --scene S --input model.nc --out shots.nc``.

    With ``--batch`` (anywhere), several ``--input`` and ``--out`` files are run in one
    process (:func:`run_batch`).
    """
    import sys

    from pipeline.cli import stage_entry

    args_list = list(sys.argv[1:] if argv is None else argv)
    if "--batch" in args_list:

        def batch(args: argparse.Namespace) -> list[Path]:
            return run_batch(
                args.scene,
                args.input,
                args.out,
                realizations=args.realization,
                throw=args.throw,
                threads=args.threads,
                allow_coarse=args.allow_coarse,
            )

        return stage_entry(batch, build_batch_parser(), [a for a in args_list if a != "--batch"])
    return stage_entry(run, build_parser(), args_list)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
