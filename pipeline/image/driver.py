"""Image stage: ``shots.nc`` + ``model.nc`` + scene -> ``image.nc`` (reverse-time migration).

Recipe: read the shots (pressure component, geometry, wavelet, dt) and the model at the
shots' throw; build the migration model on the seismic stage's FD grid (the undeformed
layers' vp0 and rho0, or the true model smoothed over ``image.smoothing_length``); mute the
direct wave; for every shot run the source wavefield forward (stored every few steps),
the data backwards, and add the zero-lag cross-correlation of the source wavefield with the time-differentiated data's
to the stack (:func:`phase_filter`); divide by the
stacked source illumination, optionally apply a Laplacian filter; write ``image.nc`` over
the region of interest with depth below the initial free surface as ``z``.

Wavefield strategy, chosen by memory before any work: the source wavefield's snapshots of
the whole record are stored when they fit ``image.memory_limit``; otherwise the record is
migrated in checkpointed segments (:func:`pipeline.image.solver.checkpoint_plan`: the fewest
segments that fit, one more forward run, the same image); a setup whose checkpoints do not fit either is refused with
both sizes. The choice and its parameters are attributes of ``image.nc``.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import xarray as xr

from pipeline.image.solver import Migrator, checkpoint_plan, snapshot_factor, storage_bytes
from pipeline.seismic.analytic import ricker_upper_frequency
from pipeline.seismic.driver import scene_vmax, select_model
from pipeline.seismic.model import FDModel, resample_selection
from pipeline.seismic.solver import GridLayout, choose_dt

log = logging.getLogger("pipeline.image")

__all__ = [
    "undeformed_model",
    "smoothed_model",
    "mute_direct_wave",
    "laplacian_filter",
    "migrate",
    "time_decimation",
    "select_shots",
    "phase_filter",
    "migrator_for",
    "read_shots",
    "image_dataset",
    "run",
    "main",
]

#: The direct wave is muted until ``distance / v + MUTE_PERIODS / f0`` (a Ricker peaking at
#: ``1/f0`` stays below 4 % of its peak after ``1.75/f0``), then tapered in over
#: ``MUTE_TAPER_PERIODS / f0``.
MUTE_PERIODS = 1.75
MUTE_TAPER_PERIODS = 0.5

_SHOTS_SPEC = {
    "traces": ("shot", "component", "receiver", "time"),
    "source_x": ("shot",),
    "source_depth": ("shot",),
    "receiver_x": ("receiver",),
    "receiver_depth": ("receiver",),
    "wavelet": ("time",),
}


def undeformed_model(scene, fdm: FDModel) -> FDModel:
    """The scene's layers before faulting (vp0 and rho0 of each layer) on ``fdm``'s nodes.

    Depth ``d`` is height ``domain.height - d``; a node belongs to the layer whose
    ``[bottom, top)`` holds its height (the top layer includes its top, nodes below the base
    the bottom layer). Above the initial surface: ``rockphys.fill_above_surface``.
    """
    height = scene.domain.height - fdm.depth  # (nz,)
    vp = np.zeros(height.shape)
    rho = np.zeros(height.shape)
    for layer in scene.layers:
        mat = scene.materials[layer.material]
        inside = (height >= layer.bottom) & (height < layer.top)
        vp[inside], rho[inside] = mat.vp0, mat.rho0
    bottom = scene.materials[scene.layers[0].material]
    vp[height < 0], rho[height < 0] = bottom.vp0, bottom.rho0
    top = scene.materials[scene.layers[-1].material]
    vp[np.isclose(height, scene.layers[-1].top)] = top.vp0
    rho[np.isclose(height, scene.layers[-1].top)] = top.rho0
    above = height > scene.layers[-1].top + 1e-9
    fill = scene.rockphys.fill_above_surface
    vp[above], rho[above] = {"air": (0.0, 0.0), "water": (1500.0, 1000.0), "rock": (top.vp0, top.rho0)}[fill]
    nx = fdm.vp.shape[0]
    vp2, rho2 = np.tile(vp, (nx, 1)), np.tile(rho, (nx, 1))
    return FDModel(vp2, vp2 / np.sqrt(3.0), rho2, fdm.x0, fdm.depth0, fdm.dx, fdm.model_spacing)


def smoothed_model(fdm: FDModel, length: float) -> FDModel:
    """The model smoothed by a Gaussian of standard deviation ``length`` [m] over rock nodes.

    Slowness and density are smoothed with normalized convolution (vacuum nodes carry no
    weight), so the surface and the air above it stay where they are.
    """
    from scipy.ndimage import gaussian_filter

    air = fdm.air
    rock = (~air).astype(float)
    sigma = length / fdm.dx
    weight = gaussian_filter(rock, sigma, mode="nearest")
    with np.errstate(divide="ignore", invalid="ignore"):
        slow = gaussian_filter(np.where(air, 0.0, 1.0 / np.where(air, 1.0, fdm.vp)), sigma, mode="nearest") / weight
        rho = gaussian_filter(np.where(air, 0.0, fdm.rho), sigma, mode="nearest") / weight
    vp = np.where(air, 0.0, 1.0 / np.where(air, 1.0, slow))
    rho = np.where(air, 0.0, rho)
    return FDModel(vp, vp / np.sqrt(3.0), rho, fdm.x0, fdm.depth0, fdm.dx, fdm.model_spacing)


def mute_direct_wave(
    traces: np.ndarray, time_axis: np.ndarray, distance: np.ndarray, velocity: float, f0: float
) -> np.ndarray:
    """Zero each trace until the direct wave has passed, then taper in (cosine).

    Parameters
    ----------
    traces : ndarray, shape (nrec, nt)
        One shot.
    time_axis : ndarray, shape (nt,)
        Sample times [s].
    distance : ndarray, shape (nrec,)
        Source-receiver distance [m].
    velocity : float
        Velocity at the source [m/s].
    f0 : float
        Ricker peak frequency [Hz].

    Returns
    -------
    ndarray
        Muted copy: weight 0 before ``distance / velocity + MUTE_PERIODS / f0``, 1 after a
        further ``MUTE_TAPER_PERIODS / f0``.
    """
    t_end = np.asarray(distance, dtype=float)[:, None] / velocity + MUTE_PERIODS / f0
    ramp = np.clip((time_axis[None, :] - t_end) / (MUTE_TAPER_PERIODS / f0), 0.0, 1.0)
    return np.asarray(traces, dtype=float) * 0.5 * (1.0 - np.cos(np.pi * ramp))


def phase_filter(traces: np.ndarray, dt: float, f0: float) -> np.ndarray:
    """``-(1 / (2 pi f0)) d/dt`` of the traces (spectral, zero-padded to twice the length).

    The zero-lag cross-correlation of the 2D wavefields images an impedance step with a
    90-degree phase rotation (antisymmetric about the step: measured in tests/test_image.py);
    the time derivative of the data turns it into a symmetric peak at the step with the sign
    of its reflection coefficient. The ``1 / (2 pi f0)`` keeps the data's scale at the peak
    frequency.
    """
    traces = np.asarray(traces, dtype=float)
    nt = traces.shape[-1]
    n = 2 * nt
    omega = 2.0 * np.pi * np.fft.rfftfreq(n, dt)
    spec = np.fft.rfft(traces, n=n, axis=-1) * (-1j * omega / (2.0 * np.pi * f0))
    return np.fft.irfft(spec, n=n, axis=-1)[..., :nt]


#: Standard deviation, in grid nodes, of the Gaussian applied before the Laplacian filter.
LAPLACIAN_SMOOTHING_NODES = 1.0


def laplacian_filter(image: np.ndarray, dx: float) -> np.ndarray:
    """``-laplacian`` of the image smoothed by a one-node Gaussian (Laplacian of Gaussian).

    The Laplacian multiplies a plane-wave component of wavenumber ``k`` by ``k^2``, so the
    smooth backscattering of sharp velocity contrasts is damped against reflectors; the
    Gaussian (``LAPLACIAN_SMOOTHING_NODES``) keeps it from amplifying grid-scale noise
    (a 5-point Laplacian alone boosts the grid Nyquist ``8 / dx^2``, 40x more than a
    reflector of 6 points per wavelength).
    """
    from scipy.ndimage import gaussian_filter

    smooth = gaussian_filter(np.asarray(image, dtype=float), LAPLACIAN_SMOOTHING_NODES, mode="constant")
    p = np.pad(smooth, 1)
    lap = p[2:, 1:-1] + p[:-2, 1:-1] + p[1:-1, 2:] + p[1:-1, :-2] - 4.0 * p[1:-1, 1:-1]
    return -lap / dx**2


def time_decimation(dt: float, dx: float, vmax: float, space_order: int, f0: float) -> int:
    """Every how many data samples the migration steps on a grid of spacing ``dx``.

    The largest ``k`` with ``k dt`` within the time step the seismic stage would choose on
    that grid (:func:`pipeline.seismic.solver.choose_dt`) and within ``1 / (4 f_max)`` (twice
    the Nyquist rate of the Ricker band, ``f_max = 2.5 f0``), so that taking every ``k``-th
    sample keeps the band; 1 on the data's own grid.
    """
    limit = min(choose_dt(dx, vmax, space_order), 1.0 / (4.0 * ricker_upper_frequency(f0)))
    return max(1, int(math.floor(limit / dt + 1e-9)))


def select_shots(available: int, wanted: int) -> list[int]:
    """``wanted`` shots evenly spread over ``available`` (0: all): ``floor((i + 1/2) n / wanted)``.

    Raises
    ------
    ValueError
        More shots wanted than there are.
    """
    if wanted == 0:
        return list(range(available))
    if wanted > available:
        raise ValueError(f"image.shots = {wanted} exceeds the {available} shots of the data")
    return [int(math.floor((i + 0.5) * available / wanted)) for i in range(wanted)]


def migrate(
    mig: FDModel,
    shots: xr.Dataset,
    layout: GridLayout,
    *,
    vmax: float,
    settings,
    nthreads: int = 1,
    shot_indices: Sequence[int] | None = None,
) -> dict:
    """Reverse-time migrate the pressure traces of ``shots`` in the migration model ``mig``.

    Parameters
    ----------
    mig : FDModel
        Migration model on the region-of-interest nodes of ``layout``.
    shots : xarray.Dataset
        ``shots.nc`` contents (pressure component used).
    layout : GridLayout
        The seismic stage's grid layout (absorbing width, top boundary, space order).
    vmax : float
        Velocity bound of the scene (stability, sponge).
    settings : pipeline.config.Image
        The scene's ``image`` section (duck-typed).
    nthreads : int
        OpenMP threads.
    shot_indices : sequence of int, optional
        Shots to migrate (default :func:`select_shots` of ``settings.shots``).

    Returns
    -------
    dict
        ``image`` and ``illumination`` (region of interest, ``(nx, nz)``), ``raw_image``
        (unnormalized stack) and ``settings``.

    Raises
    ------
    MemoryError
        Subclass :class:`StorageLimitError`: the stored wavefield would exceed the limit.
    """
    comps = [str(c) for c in shots["component"].values]
    if "pressure" not in comps:
        raise ValueError(f"component 'pressure' is missing (have {comps})")
    data_dt = float(shots.attrs["dt"])
    f0 = float(shots.attrs["peak_frequency"])
    so = int(shots.attrs["space_order"])
    step = time_decimation(data_dt, layout.dx, vmax, so, f0)
    traces = np.asarray(shots["traces"].values[:, comps.index("pressure"), :, ::step], dtype=float)
    t_axis = np.asarray(shots["time"].values, dtype=float)[::step]
    nt = t_axis.size
    dt = data_dt * step
    factor = snapshot_factor(dt, f0)
    need = storage_bytes(layout.shape, nt, factor)
    limit = float(settings.memory_limit) * 2**20
    plan = checkpoint_plan(layout.shape, nt, factor, limit)
    if need <= limit:
        segment, held = None, need
    elif plan.bytes <= limit:
        segment, held = plan.segment, plan.bytes
    else:
        raise StorageLimitError(
            f"storing the source wavefield needs {need / 2**20:.1f} MiB "
            f"({(nt - 1) // factor + 1} snapshots of {layout.shape[0]} x {layout.shape[1]} nodes) and "
            f"checkpointing it {plan.bytes / 2**20:.1f} MiB ({plan.checkpoints} checkpoints, "
            f"{plan.snapshots} snapshots per segment) > image.memory_limit = {settings.memory_limit:g} MiB; "
            f"raise the limit, coarsen acquisition.dx or shorten record_length"
        )
    sx = np.asarray(shots["source_x"].values, dtype=float)
    sd = np.asarray(shots["source_depth"].values, dtype=float)
    rec_xz = np.column_stack([shots["receiver_x"].values, shots["receiver_depth"].values]).astype(float)
    wavelet = np.asarray(shots["wavelet"].values, dtype=float)[::step]
    migrator = migrator_for(layout, so, dt, nt, vmax, rec_xz.shape[0], factor, nthreads, segment)
    migrator.set_model(layout.pad(mig.vp), layout.pad(mig.rho))
    migrator.reset_images()
    steps0 = migrator.steps
    indices = select_shots(sx.size, int(settings.shots)) if shot_indices is None else list(shot_indices)
    lay = layout
    migrator.operator("forward")  # built (or loaded from Devito's cache) before the clock starts
    migrator.operator("adjoint")
    t_start = time.perf_counter()
    muted = 0
    for k in indices:
        t0 = time.perf_counter()
        data = phase_filter(traces[k], dt, f0)
        if settings.direct_wave_mute:
            i = int(round((sx[k] - lay.origin[0]) / lay.dx))
            j = int(round((sd[k] - lay.origin[1]) / lay.dx))
            v_src = float(layout.pad(mig.vp)[i, j])
            dist = np.hypot(rec_xz[:, 0] - sx[k], rec_xz[:, 1] - sd[k])
            data = mute_direct_wave(data, t_axis, dist, v_src, f0)
            muted += 1
        src = (sx[k], sd[k])
        migrator.migrate_shot(src, migrator.point_source(src, wavelet), rec_xz, data)
        log.info("shot %d/%d at x = %.1f m migrated: %.2f s", k + 1, sx.size, sx[k], time.perf_counter() - t0)
    wall = time.perf_counter() - t_start
    raw = migrator.image
    illum = migrator.illumination
    filtered = laplacian_filter(raw, lay.dx) if settings.laplacian_filter else raw
    eps = float(settings.illumination_epsilon) * float(illum.max())
    if not eps > 0:
        eps = np.finfo(float).tiny
    image = filtered / (illum + eps)
    roi = lay.roi
    nx, nz = lay.shape
    run_settings = {
        "method": "acoustic reverse-time migration (variable density, second order in time)",
        "imaging_condition": "zero-lag cross-correlation of source and receiver wavefields, stacked over shots, "
        "divided by the stacked source illumination sum(u_s^2 dt) + epsilon * max",
        "migration_velocity": settings.migration_velocity,
        "smoothing_length": float(settings.smoothing_length),
        "laplacian_filter": int(bool(settings.laplacian_filter)),
        "laplacian_filter_order": "before the illumination division: -laplacian (5-point) of the image smoothed by a "
        f"{LAPLACIAN_SMOOTHING_NODES:g}-node Gaussian",
        "illumination_epsilon": float(settings.illumination_epsilon),
        "data_filter": "-(1 / (2 pi f0)) d/dt (the image of an impedance step peaks at the step)",
        "direct_wave_mute": int(bool(settings.direct_wave_mute)),
        "mute_rule": f"0 before distance / v_source + {MUTE_PERIODS:g} / f0, cosine taper over "
        f"{MUTE_TAPER_PERIODS:g} / f0",
        "shots_migrated": len(list(indices)),
        "shots_available": int(sx.size),
        "shot_indices": " ".join(str(k) for k in indices),
        "image_dx": lay.dx,
        "data_dx": float(shots.attrs.get("dx", lay.dx)),
        "data_dt": data_dt,
        "time_decimation": step,
        "shots_muted": muted,
        "wavefield_strategy": migrator.strategy,
        "wavefield_strategy_note": (
            "source wavefield snapshots of the whole record stored in memory (they fit memory_limit)"
            if segment is None
            else "checkpointed: the whole record's snapshots exceed memory_limit; the record is cut into "
            "segments, the forward run recomputed segment by segment from checkpoints of two time levels"
        ),
        "snapshot_factor": factor,
        "snapshots": (nt - 1) // factor + 1,
        "storage_mib": held / 2**20,
        "full_storage_mib": need / 2**20,
        "checkpoint_storage_mib": plan.bytes / 2**20,
        "checkpoint_segment_steps": plan.segment if segment is not None else 0,
        "checkpoints": plan.checkpoints if segment is not None else 0,
        "forward_runs_per_shot": 1 if segment is None else 2,
        "memory_limit_mib": float(settings.memory_limit),
        "absorbing": "sponge d0 (s/L)^2, d0 = 3 v_max ln(1/R) / (2 L)",
        "sponge_reflection": migrator.sponge_reflection,
        "absorbing_width": lay.npml * lay.dx,
        "top": lay.top,
        "free_surface_method": "image method" if lay.top == "free_surface" else "none",
        "space_order": so,
        "dx": lay.dx,
        "dt": dt,
        "nt": nt,
        "peak_frequency": f0,
        "grid_shape": f"{nx} {nz}",
        "migration_vp_min": float(mig.vp[~mig.air].min()),
        "migration_vp_max": float(mig.vp[~mig.air].max()),
        "operator_build_seconds": float(sum(migrator.build_seconds.values())),
        "wall_seconds": wall,
        "time_steps": migrator.steps - steps0,
        "grid_point_updates": float(nx * nz) * (migrator.steps - steps0),
    }
    return {
        "image": image[roi],
        "raw_image": raw[roi],
        "illumination": illum[roi],
        "x": mig.x,
        "depth": mig.depth,
        "migration_vp": mig.vp,
        "settings": run_settings,
    }


class StorageLimitError(MemoryError):
    """The stored source wavefield would exceed ``image.memory_limit``."""


_MIGRATORS: dict[tuple, Migrator] = {}


def migrator_for(
    layout: GridLayout,
    space_order: int,
    dt: float,
    nt: int,
    vmax: float,
    nrec: int,
    factor: int,
    nthreads: int = 1,
    segment: int | None = None,
) -> Migrator:
    """The process's :class:`Migrator` of one configuration (its Operators compile once)."""
    key = (layout, space_order, dt, nt, vmax, nrec, factor, nthreads, segment)
    if key not in _MIGRATORS:
        _MIGRATORS[key] = Migrator(layout, space_order, dt, nt, vmax, nrec, factor, nthreads, segment=segment)
    return _MIGRATORS[key]


def image_dataset(result: dict, throw: float) -> xr.Dataset:
    """Package :func:`migrate`'s result as the ``image.nc`` dataset."""
    dims = ("throw", "z", "x")

    def cube(a: np.ndarray) -> np.ndarray:
        return np.asarray(a, dtype=np.float32).T[None]

    ds = xr.Dataset(
        {
            "image": (
                dims,
                cube(result["image"]),
                {
                    "units": "1",
                    "long_name": "reverse-time migrated image (illumination-compensated stack)",
                    "comment": "zero-lag cross-correlation imaging condition; relative amplitude",
                },
            ),
            "raw_image": (
                dims,
                cube(result["raw_image"]),
                {
                    "units": "1",
                    "long_name": "stacked cross-correlation image before filtering and compensation",
                    "comment": "scale set by the adjoint source convention; use relative values",
                },
            ),
            "illumination": (
                dims,
                cube(result["illumination"]),
                {"units": "s", "long_name": "stacked source illumination sum over shots of integral u_s^2 dt"},
            ),
            "migration_vp": (
                dims,
                cube(result["migration_vp"]),
                {"units": "m s-1", "long_name": "P-wave velocity of the migration model (0: vacuum)"},
            ),
        },
        coords={
            "throw": ("throw", [float(throw)], {"units": "m", "long_name": "fault throw of the migrated shots"}),
            "z": (
                "z",
                np.asarray(result["depth"], dtype=float),
                {
                    "units": "m",
                    "long_name": "depth below the initial free surface",
                    "standard_name": "depth",
                    "positive": "down",
                    "axis": "Z",
                },
            ),
            "x": (
                "x",
                np.asarray(result["x"], dtype=float),
                {
                    "units": "m",
                    "long_name": "horizontal position",
                    "standard_name": "projection_x_coordinate",
                    "axis": "X",
                },
            ),
        },
    )
    ds.attrs.update({k: (v if isinstance(v, (int, float, str)) else str(v)) for k, v in result["settings"].items()})
    ds.attrs["depth_convention"] = (
        "z is the depth below the initial free surface (domain.height - height), positive down"
    )
    return ds


def read_shots(path: str | Path) -> xr.Dataset:
    """Read ``shots.nc`` with the variables and attributes the image stage needs."""
    from pipeline.io import InputError, VarSpec, read_dataset

    spec = {name: VarSpec(None, dims) for name, dims in _SHOTS_SPEC.items()}
    spec["time"] = VarSpec("s")
    ds = read_dataset(path, spec)
    for attr in ("dt", "peak_frequency", "space_order", "dx"):
        if attr not in ds.attrs:
            raise InputError(f"{path}: global attribute '{attr}' is missing")
    comps = [str(c) for c in ds["component"].values]
    if "pressure" not in comps:
        raise InputError(f"{path}: variable 'traces' has no 'pressure' component (have {comps})")
    t = np.asarray(ds["time"].values, dtype=float)
    dt = float(ds.attrs["dt"])
    if t.size < 2 or not np.allclose(np.diff(t), dt, rtol=1e-6, atol=1e-12):
        raise InputError(f"{path}: variable 'time' is not sampled at the attribute dt = {dt:g} s")
    return ds


def run(args: argparse.Namespace) -> Path:
    """Do the stage's work for parsed arguments (see :func:`main`)."""
    from devito import configuration

    from pipeline.config import ConfigError, load_scene
    from pipeline.io import InputError, write_dataset

    configuration["log-level"] = "WARNING"
    scene = load_scene(args.scene)
    acq = scene.acquisition
    if acq is None:
        raise ConfigError(f"{args.scene}: acquisition: required by the image stage")
    shots = read_shots(args.input)
    throw = float(shots.attrs["throw"]) if "throw" in shots.attrs else None
    sel, throw = select_model(args.model, throw)
    settings = scene.image
    dx = float(settings.dx) if settings.dx > 0 else float(shots.attrs["dx"])
    if settings.shots > shots.sizes["shot"]:
        raise ConfigError(
            f"{args.scene}: image.shots: {settings.shots} > the {shots.sizes['shot']} shots of {args.input}"
        )
    try:
        fdm = resample_selection(sel, scene.domain.height, dx)
    except ValueError as exc:
        raise InputError(f"{args.model}: {exc}") from None
    if settings.migration_velocity == "undeformed":
        mig = undeformed_model(scene, fdm)
    else:
        mig = smoothed_model(fdm, settings.smoothing_length)
    so = int(shots.attrs["space_order"])
    layout = GridLayout.build(
        fdm.vp.shape[0], fdm.vp.shape[1], dx, fdm.x0, fdm.depth0, acq.absorbing_width, acq.top, so
    )
    nthreads = args.threads or int(os.environ.get("OMP_NUM_THREADS", "1") or 1)
    vmax = max(scene_vmax(scene), float(mig.vp.max()))
    try:
        result = migrate(mig, shots, layout, vmax=vmax, settings=settings, nthreads=nthreads)
    except StorageLimitError as exc:
        raise ConfigError(f"{args.scene}: image.memory_limit: {exc}") from None
    except ValueError as exc:
        raise InputError(f"{args.input}: {exc}") from None
    result["settings"]["physics_of_shots"] = str(shots.attrs.get("physics", "unknown"))
    ds = image_dataset(result, throw)
    realization = shots.attrs.get("realization")
    seed = shots.attrs.get("seed")
    out = write_dataset(
        ds,
        args.out,
        stage="image",
        scene=scene,
        realization=None if realization is None else int(realization),
        seed=None if seed is None else int(seed),
        inputs=[args.input, args.model],
    )
    s = result["settings"]
    log.info(
        "%d shots, %s migration model, factor %d, %s (%.1f MiB held), %.1f s, %.3g Mpt/s -> %s",
        s["shots_migrated"],
        s["migration_velocity"],
        s["snapshot_factor"],
        s["wavefield_strategy"],
        s["storage_mib"],
        s["wall_seconds"],
        s["grid_point_updates"] / max(s["wall_seconds"], 1e-9) / 1e6,
        out,
    )
    return out


def build_parser() -> argparse.ArgumentParser:
    """The stage's argument parser."""
    from pipeline.cli import stage_parser

    parser = stage_parser("image", "Reverse-time migration (Devito) of shots.nc in a migration model: image.nc.")
    parser.add_argument("--input", required=True, help="shots.nc of the seismic stage")
    parser.add_argument("--model", required=True, help="model.nc of the rockphys stage (migration model)")
    parser.add_argument("--threads", type=int, default=0, help="OpenMP threads (default OMP_NUM_THREADS or 1)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: ``python -m pipeline.image --scene S --input shots.nc --model model.nc --out image.nc``."""
    from pipeline.cli import stage_entry

    return stage_entry(run, build_parser(), argv)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
