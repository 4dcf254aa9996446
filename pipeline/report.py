"""Stage ``report``: a self-contained HTML report of a scene's ensemble, with matplotlib figures.

``python -m pipeline.report --scene S.yaml --input ensemble.nc --out report/ [FILES...]
[--compare OTHER_ENSEMBLE.nc ...]``

Writes ``report/index.html`` and PNG figures beside it; the page uses inline CSS only and
references nothing but those PNG files (no CDN, scripts, remote CSS or fonts), so the folder
can be copied or archived as it is. FILES are the per-realization strain.nc / model.nc /
shots.nc / dem.nc files (grouped by their ``stage`` and ``realization`` attributes like the
ensemble stage does); without FILES the paths recorded in ensemble.nc (``input_paths``) are
used where they exist. ``--compare`` adds the ensembles of other scenes (for example the
paper's mu_d = 0.1 and 0.3 scenes) to a dip-against-friction figure: the paper's claim that a
smaller dynamic friction gives a flatter fault is read there.

Figures (fixed names, so that Snakemake can register them with ``report()``; captions in
``workflow/report/<name>.rst``): see :data:`FIGURES`. A figure whose data is absent (no
shots.nc, no dem.nc, no ``--compare``) is not written and its section says so.

The output folder is built in a temporary folder beside ``--out`` and renamed into place
once complete; on bad input (exit 2) nothing is written. An existing ``--out`` is replaced
only if it holds nothing but ``index.html`` and PNG files (a previous report).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import html
import logging
import math
import os
import platform
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from pipeline import __version__, plotting  # noqa: E402
from pipeline.cli import stage_entry  # noqa: E402
from pipeline.config import Scene, load_scene  # noqa: E402
from pipeline.ensemble import Realization, collect_inputs  # noqa: E402
from pipeline.io import InputError, read_dataset, sha256_of  # noqa: E402

LOG = logging.getLogger("pipeline.report")
DPI = 110

#: Figure file stem -> (title, caption). The captions of workflow/report/<stem>.rst say the same.
FIGURES: dict[str, tuple[str, str]] = {
    "strain_panels": (
        "Volumetric strain at each saved throw (paper figures 2 and 3)",
        "Relative volumetric strain eps_v = det F - 1 of one realization at every saved throw, "
        "blue compaction, red dilation, with the boundaries of the artificial marker bands "
        "(initial-height layering, black lines) and the deformed free surface.",
    ),
    "shear_panels": (
        "Maximum shear strain at each saved throw",
        "Maximum shear strain of the same realization; the localised band is the fault the metrics are fitted to.",
    ),
    "vp_realizations": (
        "P-wave velocity of several realizations (paper figure 4)",
        "Vp at the largest throw for several statistical realizations, common colour scale; "
        "the fault zone lowers the velocity where it dilates.",
    ),
    "ensemble_maps": (
        "Ensemble mean and standard deviation",
        "Per-cell mean (left) and sample standard deviation (right) over the realizations at "
        "the largest throw, of volumetric strain, maximum shear strain and Vp, around the fault "
        "zone. Cells that are "
        "rock in only some realizations use those realizations only.",
    ),
    "fault_zone_probability": (
        "Fault-zone probability",
        "Fraction of realizations in which a cell is rock and exceeds the fault-zone threshold "
        "(max shear strain or absolute volumetric strain), at every saved throw, around the fault "
        "zone; lines: the "
        "fault fitted to each realization's shear band.",
    ),
    "metric_histograms": (
        "Fault metrics over the realizations",
        "Distributions at the largest throw of the main fault's dip, the fault-zone width "
        "(perpendicular to the band), the throw measured on the marker bands and the broken-bond "
        "count; dashed: the ensemble mean.",
    ),
    "metrics_vs_throw": (
        "Fault metrics against the imposed throw",
        "Each realization's metric (thin lines) and the ensemble mean with one standard deviation "
        "(band) at each saved throw; dashed in the dip panel: the basement fault's dip; dashed in "
        "the throw panel: the imposed throw.",
    ),
    "sem_decay": (
        "Convergence with the number of realizations",
        "Standard error of the ensemble mean computed from the first n realizations: left, the "
        "mean over cells of the per-cell SEM (normalised at n = 2) with the 1/sqrt(n) law; "
        "right, the SEM of the mean fault dip.",
    ),
    "shot_gathers": (
        "Shot gathers",
        "The first shot's gather for several realizations and the ensemble mean gather.",
    ),
    "shot_spread": (
        "Ensemble spread of the seismic response",
        "Trace-wise standard deviation over realizations of the first shot; RMS amplitude along "
        "the receiver line (mean and one standard deviation); mean zero-lag correlation between "
        "realizations per receiver; correlation of whole gathers between realizations.",
    ),
    "friction_strain_panels": (
        "Volumetric strain for each friction scene (paper figures 2 and 3 side by side)",
        "Relative volumetric strain of the first realization of each compared scene (columns, "
        "largest dynamic friction first) at every throw they share, with the marker-band "
        "boundaries and the fitted fault (dashed); the paper: the smaller mu_d, the flatter the fault.",
    ),
    "dip_vs_friction": (
        "Fault dip against dynamic friction",
        "Mean fault dip (with one standard deviation) at the largest throw against the smallest "
        "dynamic friction coefficient of each compared scene; the paper: the smaller mu_d, the "
        "flatter the fault.",
    ),
}


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------


def _extent(x: np.ndarray, z: np.ndarray) -> tuple[float, float, float, float]:
    hx = (x[1] - x[0]) / 2 if x.size > 1 else 0.5
    hz = (z[1] - z[0]) / 2 if z.size > 1 else 0.5
    return float(x[0] - hx), float(x[-1] + hx), float(z[0] - hz), float(z[-1] + hz)


def _map_figsize(x: np.ndarray, z: np.ndarray, rows: int, cols: int, width: float = 11.0) -> tuple[float, float]:
    x0, x1, z0, z1 = _extent(x, z)
    panel_h = max(1.4, (width / cols) * (z1 - z0) / (x1 - x0) + 0.7)
    return width, panel_h * rows + 0.4


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _fault_line(ax: plt.Axes, ens: xr.Dataset, r_i: int, t_i: int, **kw: object) -> None:
    dip = float(ens["fault_dip"].values[r_i, t_i])
    if not math.isfinite(dip):
        return
    xc = float(ens["fault_centre_x"].values[r_i, t_i])
    zc = float(ens["fault_centre_z"].values[r_i, t_i])
    rise = -1.0 if ens.attrs.get("fault_dip_direction", "right") == "right" else 1.0
    z = ens["z"].values
    zz = np.array([z[0], z[-1]])
    ax.plot(xc + rise * (zz - zc) / math.tan(math.radians(dip)), zz, **kw)


def fig_vp_realizations(models: dict[int, xr.Dataset], path: Path, limit: int = 4) -> Path | None:
    """Vp at the largest throw of up to ``limit`` realizations (paper figure 4).

    Parameters
    ----------
    models : dict of int to xarray.Dataset
        model.nc datasets by realization index.
    path : Path
        PNG to write.
    limit : int
        Most realizations shown.

    Returns
    -------
    Path or None
        The written PNG; None when no model is given.
    """
    keys = sorted(models)[:limit]
    if not keys:
        return None
    ref = models[keys[0]]
    vals = np.concatenate(
        [np.where(models[k]["rock_mask"].values[-1] == 1, models[k]["vp"].values[-1], np.nan).ravel() for k in keys]
    )
    vmin, vmax = float(np.nanmin(vals)), float(np.nanmax(vals))
    fig, axes = plt.subplots(
        len(keys),
        1,
        squeeze=False,
        constrained_layout=True,
        figsize=_map_figsize(ref["x"].values, ref["z"].values, len(keys), 1),
    )
    for ax, k in zip(axes[:, 0], keys, strict=True):
        plotting.field_map(models[k], "vp", path, cmap="viridis", vmin=vmin, vmax=vmax, ax=ax)
        seed = models[k].attrs.get("seed", "?")
        ax.set_title(
            f"realization {k} (seed {seed}): Vp, throw {float(models[k]['throw'][-1]):g} m", fontsize=9, loc="left"
        )
    return _save(fig, path)


def fault_region(ens: xr.Dataset, margin: float = 0.3) -> tuple[float, float]:
    """x range [m] around the cells with a non-zero fault-zone probability at any throw.

    The range is widened by ``margin`` times the window height on both sides and clipped
    to the grid; the whole grid when no cell is ever in the fault zone.

    Parameters
    ----------
    ens : xarray.Dataset
        The ensemble (contents of ensemble.nc).
    margin : float
        Widening, as a fraction of the window height.

    Returns
    -------
    tuple of float
        ``(x_min, x_max)`` [m].
    """
    x, z = ens["x"].values, ens["z"].values
    x0, x1, z0, z1 = _extent(x, z)
    cols = np.nonzero((ens["fault_zone_probability"].values > 0).any(axis=(0, 1)))[0]
    if cols.size == 0:
        return x0, x1
    pad = margin * (z1 - z0)
    return max(x0, float(x[cols[0]]) - pad), min(x1, float(x[cols[-1]]) + pad)


def fig_ensemble_maps(ens: xr.Dataset, path: Path) -> Path:
    """Mean and standard-deviation maps at the largest throw, around the fault zone.

    Parameters
    ----------
    ens : xarray.Dataset
        The ensemble (contents of ensemble.nc).
    path : Path
        PNG to write.

    Returns
    -------
    Path
        The written PNG.
    """
    fields = [f for f in ("volumetric_strain", "max_shear_strain", "vp") if f"{f}_mean" in ens]
    xlim = fault_region(ens)
    x = ens["x"].values
    x = x[(x >= xlim[0]) & (x <= xlim[1])]
    z = ens["z"].values
    fig, axes = plt.subplots(
        len(fields), 2, squeeze=False, constrained_layout=True, figsize=_map_figsize(x, z, len(fields), 2, width=13.0)
    )
    for row, f in zip(axes, fields, strict=True):
        mean = ens[f"{f}_mean"].isel(throw=-1)
        if f == "volumetric_strain":
            lim = plotting.symmetric_limit(mean.values)
            kw = {"cmap": "RdBu_r", "vmin": -lim, "vmax": lim}
        else:
            kw = {"cmap": "magma_r" if f == "max_shear_strain" else "viridis"}
        plotting.field_map(ens, f"{f}_mean", path, ax=row[0], **kw)
        plotting.field_map(ens, f"{f}_std", path, ax=row[1], cmap="cividis")
        for ax, what in ((row[0], "mean"), (row[1], "std")):
            ax.set_title(f"{f} {what}, throw {float(mean['throw']):g} m", fontsize=9, loc="left")
            ax.set_xlim(*xlim)
    return _save(fig, path)


def fig_fault_zone_probability(ens: xr.Dataset, path: Path) -> Path:
    """Fault-zone probability at every non-zero throw, with each realization's fitted fault.

    Parameters
    ----------
    ens : xarray.Dataset
        The ensemble (contents of ensemble.nc).
    path : Path
        PNG to write.

    Returns
    -------
    Path
        The written PNG.
    """
    throws = ens["throw"].values
    idx = [i for i, t in enumerate(throws) if t > 0] or list(range(throws.size))
    x, z = ens["x"].values, ens["z"].values
    xlim = fault_region(ens)
    shown = x[(x >= xlim[0]) & (x <= xlim[1])]
    aspect = (z[-1] - z[0]) / max(shown[-1] - shown[0], 1e-9) if shown.size > 1 else 1.0
    ncols = 1 if aspect < 0.4 else min(len(idx), 4 if aspect < 1.5 else 6)
    nrows = -(-len(idx) // ncols)
    fig, axes = plt.subplots(
        nrows, ncols, squeeze=False, constrained_layout=True, figsize=_map_figsize(shown, z, nrows, ncols, width=12.0)
    )
    for ax in axes.ravel()[len(idx) :]:
        ax.set_visible(False)
    image = None
    cmap = plt.get_cmap("Reds").with_extremes(bad="0.85")
    for ax, t_i in zip(axes.ravel(), idx, strict=False):
        p = ens["fault_zone_probability"].values[t_i]
        p = np.where(ens["rock_probability"].values[t_i] > 0, p, np.nan)
        image = ax.imshow(
            p, origin="lower", extent=_extent(x, z), cmap=cmap, vmin=0, vmax=1, interpolation="nearest", aspect="equal"
        )
        for r_i in range(ens.sizes["realization"]):
            _fault_line(ax, ens, r_i, t_i, color="k", lw=0.6, alpha=0.6)
        ax.set_xlim(*xlim)
        ax.set_ylim(*_extent(x, z)[2:])
        ax.set_title(f"throw {throws[t_i]:g} m", fontsize=9, loc="left")
        ax.set_ylabel("z [m]")
        ax.set_xlabel("x [m]")
    fig.colorbar(image, ax=axes, shrink=0.6, label="fault-zone probability")
    return _save(fig, path)


METRIC_PANELS = (
    ("fault_dip", "dip [deg]"),
    ("fault_zone_width", "zone width [m]"),
    ("fault_throw", "throw on markers [m]"),
    ("broken_bonds", "broken bonds"),
)


def fig_metric_histograms(ens: xr.Dataset, path: Path) -> Path:
    """Histograms of the fault metrics at the largest throw.

    Parameters
    ----------
    ens : xarray.Dataset
        The ensemble (contents of ensemble.nc).
    path : Path
        PNG to write.

    Returns
    -------
    Path
        The written PNG.
    """
    panels = [(m, label) for m, label in METRIC_PANELS if m in ens]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.0), squeeze=False, constrained_layout=True)
    n = ens.sizes["realization"]
    for ax, (m, label) in zip(axes[0], panels, strict=True):
        vals = ens[m].values[:, -1]
        vals = vals[np.isfinite(vals)]
        if vals.size:
            ax.hist(vals, bins=max(3, min(20, int(math.sqrt(n)) + 2)), color="0.55", edgecolor="k")
            ax.axvline(vals.mean(), color="C3", ls="--")
            spread = f" ± {vals.std(ddof=1):.3g}" if vals.size > 1 else ""
            ax.set_title(f"{vals.mean():.3g}{spread}  (n = {vals.size})", fontsize=9)
        else:
            ax.text(0.5, 0.5, "not measured", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel(label)
    axes[0, 0].set_ylabel("realizations")
    fig.suptitle(f"throw {float(ens['throw'][-1]):g} m", fontsize=9)
    return _save(fig, path)


def fig_metrics_vs_throw(ens: xr.Dataset, path: Path) -> Path:
    """Per-realization metrics against the imposed throw, with the ensemble mean and spread.

    Parameters
    ----------
    ens : xarray.Dataset
        The ensemble (contents of ensemble.nc).
    path : Path
        PNG to write.

    Returns
    -------
    Path
        The written PNG.
    """
    panels = [(m, label) for m, label in METRIC_PANELS if m in ens]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.3 * len(panels), 3.0), squeeze=False, constrained_layout=True)
    t = ens["throw"].values
    for ax, (m, label) in zip(axes[0], panels, strict=True):
        for r_i in range(ens.sizes["realization"]):
            ax.plot(t, ens[m].values[r_i], color="0.6", lw=0.7)
        mean, std = ens[f"{m}_mean"].values, ens[f"{m}_std"].values
        ax.plot(t, mean, color="C0", lw=1.8, label="mean")
        ax.fill_between(t, mean - np.nan_to_num(std), mean + np.nan_to_num(std), color="C0", alpha=0.25)
        if m == "fault_dip":
            ax.axhline(float(ens.attrs.get("fault_dip_imposed", np.nan)), color="k", ls="--", lw=0.8)
            if "fault_dip_upper_mean" in ens:
                ax.plot(t, ens["fault_dip_upper_mean"].values, color="C1", lw=1, label="upper half")
                ax.plot(t, ens["fault_dip_lower_mean"].values, color="C2", lw=1, label="lower half")
            ax.legend(fontsize=7)
        if m == "fault_throw":
            ax.plot(t, t, color="k", ls="--", lw=0.8)
        ax.set_xlabel("imposed throw [m]")
        ax.set_ylabel(label)
    return _save(fig, path)


def fig_sem_decay(ens: xr.Dataset, path: Path) -> Path:
    """Domain-mean SEM of the fields and SEM of the mean dip against the number of realizations.

    Parameters
    ----------
    ens : xarray.Dataset
        The ensemble (contents of ensemble.nc).
    path : Path
        PNG to write.

    Returns
    -------
    Path
        The written PNG.
    """
    n = ens["n_realizations"].values
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    ax = axes[0]
    for i, f in enumerate(("volumetric_strain", "max_shear_strain", "vp", "vs", "rho")):
        key = f"{f}_sem_domain_mean"
        if key not in ens:
            continue
        s = ens[key].values[:, -1]
        if n.size >= 2 and np.isfinite(s[1]) and s[1] > 0:
            ax.loglog(n[1:], s[1:] / s[1], "o-", color=f"C{i}", ms=3, label=f)
    if n.size >= 2:
        ax.loglog(n[1:], np.sqrt(2.0 / n[1:]), "k--", lw=0.8, label=r"$\sqrt{2/n}$")
    ax.set_xlabel("realizations n")
    ax.set_ylabel("domain-mean SEM / SEM(n=2)")
    plain = matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(plain)
        axis.set_minor_formatter(plain if n.size <= 10 else matplotlib.ticker.NullFormatter())
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "needs two or more realizations", ha="center", va="center", transform=ax.transAxes)
    ax = axes[1]
    if "fault_dip_sem_decay" in ens:
        s = ens["fault_dip_sem_decay"].values[:, -1]
        ax.plot(n, s, "o-", color="C3", ms=3, label="SEM of the mean dip")
        if n.size >= 2 and np.isfinite(s[-1]):
            ax.plot(n[1:], s[-1] * np.sqrt(n[-1] / n[1:]), "k--", lw=0.8, label=r"$\propto 1/\sqrt{n}$")
        ax.legend(fontsize=7)
    ax.set_xlabel("realizations n")
    ax.set_ylabel("SEM of mean dip [deg]")
    fig.suptitle(f"throw {float(ens['throw'][-1]):g} m", fontsize=9)
    return _save(fig, path)


def plot_gather(
    ax: plt.Axes,
    traces: np.ndarray,
    receiver_x: np.ndarray,
    time: np.ndarray,
    title: str = "",
    clip: float | None = None,
    cmap: str = "gray_r",
) -> float:
    """Draw one gather ``(receiver, time)`` as an image; returns the colour clip used.

    Parameters
    ----------
    ax : Axes
        Target.
    traces : ndarray, shape (receiver, time)
        Amplitudes.
    receiver_x, time : ndarray
        Receiver positions [m] and sample times [s].
    title : str
        Axes title.
    clip : float, optional
        Symmetric colour limit (default: the 98 % quantile of |traces|).
    cmap : str
        Colour map.

    Returns
    -------
    float
        The colour clip.
    """
    if clip is None:
        clip = plotting.symmetric_limit(traces, 0.98)
    dx = (receiver_x[1] - receiver_x[0]) / 2 if receiver_x.size > 1 else 1.0
    ax.imshow(
        traces.T,
        aspect="auto",
        cmap=cmap,
        vmin=-clip,
        vmax=clip,
        interpolation="bilinear",
        extent=(receiver_x[0] - dx, receiver_x[-1] + dx, time[-1], time[0]),
    )
    ax.set_xlabel("receiver x [m]")
    ax.set_ylabel("time [s]")
    ax.set_title(title, fontsize=9, loc="left")
    return clip


def fig_shot_gathers(shots: dict[int, xr.Dataset], ens: xr.Dataset, path: Path, limit: int = 3) -> Path:
    """First shot's gather for a few realizations and the ensemble mean (first component).

    Parameters
    ----------
    shots : dict of int to xarray.Dataset
        shots.nc datasets by realization index (each drawn on its own time axis).
    ens : xarray.Dataset
        The ensemble (contents of ensemble.nc).
    path : Path
        PNG to write.
    limit : int
        Most realizations shown.

    Returns
    -------
    Path
        The written PNG.
    """
    keys = sorted(shots)[:limit]
    rx, t = ens["receiver_x"].values, ens["time"].values
    mean = ens["traces_mean"].values[0, 0]
    clip = plotting.symmetric_limit(mean, 0.98)
    fig, axes = plt.subplots(
        1, len(keys) + 1, figsize=(3.4 * (len(keys) + 1), 4.0), squeeze=False, constrained_layout=True
    )
    for ax, k in zip(axes[0], keys, strict=False):
        own = shots[k]  # its own time axis (realizations may be sampled differently)
        plot_gather(
            ax, own["traces"].values[0, 0], own["receiver_x"].values, own["time"].values, f"realization {k}", clip
        )
    plot_gather(axes[0, -1], mean, rx, t, "ensemble mean", clip)
    comp = str(ens["component"].values[0])
    fig.suptitle(f"shot at x = {float(ens['source_x'][0]):g} m, component {comp}", fontsize=9)
    return _save(fig, path)


def fig_shot_spread(ens: xr.Dataset, path: Path) -> Path:
    """Std gather, RMS along the line, trace correlation along the line, gather correlations.

    Parameters
    ----------
    ens : xarray.Dataset
        The ensemble (contents of ensemble.nc).
    path : Path
        PNG to write.

    Returns
    -------
    Path
        The written PNG.
    """
    rx, t = ens["receiver_x"].values, ens["time"].values
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8), constrained_layout=True)
    std = np.nan_to_num(ens["traces_std"].values[0, 0])
    dx = (rx[1] - rx[0]) / 2 if rx.size > 1 else 1.0
    image = axes[0].imshow(
        std.T,
        aspect="auto",
        cmap="magma_r",
        vmin=0.0,
        vmax=plotting.symmetric_limit(std, 0.99),
        interpolation="bilinear",
        extent=(rx[0] - dx, rx[-1] + dx, t[-1], t[0]),
    )
    fig.colorbar(image, ax=axes[0], shrink=0.8)
    axes[0].set_xlabel("receiver x [m]")
    axes[0].set_ylabel("time [s]")
    axes[0].set_title("trace std over realizations (shot 0)", fontsize=9, loc="left")
    for s in range(ens.sizes["shot"]):
        m, sd = ens["rms_amplitude_mean"].values[s, 0], np.nan_to_num(ens["rms_amplitude_std"].values[s, 0])
        axes[1].plot(rx, m, color=f"C{s}", label=f"shot x = {float(ens['source_x'][s]):g} m")
        axes[1].fill_between(rx, m - sd, m + sd, color=f"C{s}", alpha=0.25)
        axes[2].plot(rx, ens["trace_correlation_mean"].values[s, 0], color=f"C{s}")
    axes[1].set_yscale("log")
    axes[1].set_xlabel("receiver x [m]")
    axes[1].set_ylabel("RMS amplitude")
    axes[1].legend(fontsize=7)
    axes[2].set_xlabel("receiver x [m]")
    axes[2].set_ylabel("mean correlation between realizations")
    axes[2].set_ylim(min(0.0, float(np.nanmin(ens["trace_correlation_mean"].values, initial=0.0))), 1.02)
    c = ens["gather_correlation"].values[:, :, 0, 0]
    image = axes[3].imshow(c, vmin=min(0.0, float(np.nanmin(c))), vmax=1, cmap="viridis")
    labels = [str(v) for v in ens["realization"].values]
    axes[3].set_xticks(range(len(labels)), labels, fontsize=7)
    axes[3].set_yticks(range(len(labels)), labels, fontsize=7)
    axes[3].set_xlabel("realization")
    axes[3].set_title("gather correlation (shot 0)", fontsize=9, loc="left")
    fig.colorbar(image, ax=axes[3], shrink=0.8)
    return _save(fig, path)


def friction_of(ens: xr.Dataset) -> float:
    """Smallest dynamic friction coefficient of the ensemble's scene (NaN if not recorded).

    Parameters
    ----------
    ens : xarray.Dataset
        The ensemble (contents of ensemble.nc).

    Returns
    -------
    float
        ``friction_dynamic_min`` of ensemble.nc.
    """
    return float(ens.attrs.get("friction_dynamic_min", np.nan))


def _first_strain(ens: xr.Dataset) -> xr.Dataset | None:
    """The strain.nc of the ensemble's first realization, from its recorded input paths."""
    paths = [Path(p) for p in str(ens.attrs.get("input_paths", "")).split("; ") if p]
    found = [p for p in paths if p.is_file()]
    if not found:
        return None
    groups = collect_inputs(found)
    return read_dataset(groups[0].files["strain"]) if groups else None


def fig_friction_strain_panels(scenes: dict[str, tuple[xr.Dataset, xr.Dataset]], path: Path) -> Path | None:
    """Volumetric strain of each scene's first realization at their common throws (figs 2/3).

    Parameters
    ----------
    scenes : dict
        Scene name -> (ensemble dataset, strain dataset of its first realization).
    path : Path
        PNG to write.

    Returns
    -------
    Path or None
        The written PNG; None with fewer than two scenes or no common throw.
    """
    order = sorted(scenes, key=lambda name: -friction_of(scenes[name][0]))
    common = None
    for name in order:
        t = {round(float(v), 6) for v in scenes[name][1]["throw"].values if v > 0}
        common = t if common is None else common & t
    throws = sorted(common or [])
    if len(order) < 2 or not throws:
        return None
    vlim = max(plotting.symmetric_limit(scenes[n][1]["volumetric_strain"].values) for n in order)
    lo = min(fault_region(scenes[n][0])[0] for n in order)
    hi = max(fault_region(scenes[n][0])[1] for n in order)
    ref = scenes[order[0]][1]
    x, z = ref["x"].values, ref["z"].values
    shown = x[(x >= lo) & (x <= hi)]
    fig, axes = plt.subplots(
        len(throws),
        len(order),
        squeeze=False,
        constrained_layout=True,
        figsize=_map_figsize(shown, z, len(throws), len(order), width=12.0),
    )
    cmap = plt.get_cmap("RdBu_r").with_extremes(bad="0.85")
    image = None
    for col, name in enumerate(order):
        ens, strain = scenes[name]
        for row, t in enumerate(throws):
            ax = axes[row, col]
            panel = strain.sel(throw=t, method="nearest")
            sx, sz = panel["x"].values, panel["z"].values
            image = ax.imshow(
                panel["volumetric_strain"].values,
                origin="lower",
                extent=_extent(sx, sz),
                cmap=cmap,
                vmin=-vlim,
                vmax=vlim,
                interpolation="nearest",
                aspect="equal",
            )
            plotting.draw_markers(ax, panel)
            t_i = int(np.argmin(np.abs(ens["throw"].values - t)))
            _fault_line(ax, ens, 0, t_i, color="k", lw=0.8, ls="--")
            ax.set_xlim(lo, hi)
            ax.set_ylim(*_extent(sx, sz)[2:])
            ax.set_title(f"{name} (mu_d {friction_of(ens):g}), throw {t:g} m", fontsize=8, loc="left")
    fig.colorbar(image, ax=axes, shrink=0.5, label=r"relative volumetric strain $\varepsilon_v$")
    return _save(fig, path)


def fig_dip_vs_friction(ensembles: dict[str, xr.Dataset], path: Path) -> Path:
    """Mean dip at the largest throw (± std) against the scene's smallest mu_d.

    Parameters
    ----------
    ensembles : dict of str to xarray.Dataset
        Ensembles by scene name.
    path : Path
        PNG to write.

    Returns
    -------
    Path
        The written PNG.
    """
    fig, ax = plt.subplots(figsize=(5.0, 3.6), constrained_layout=True)
    for i, (name, e) in enumerate(ensembles.items()):
        mu = friction_of(e)
        mean, std = float(e["fault_dip_mean"].values[-1]), float(e["fault_dip_std"].values[-1])
        ax.errorbar(
            [mu],
            [mean],
            yerr=[0.0 if not math.isfinite(std) else std],
            fmt="o",
            color=f"C{i}",
            capsize=3,
            label=f"{name} (n = {e.sizes['realization']})",
        )
        ax.plot(np.full(e.sizes["realization"], mu), e["fault_dip"].values[:, -1], ".", color=f"C{i}", alpha=0.5)
    ax.set_xlabel(r"dynamic friction $\mu_d$ (smallest of the scene)")
    ax.set_ylabel("fault dip at the largest throw [deg]")
    ax.legend(fontsize=7)
    return _save(fig, path)


# ---------------------------------------------------------------------------------------------
# Page
# ---------------------------------------------------------------------------------------------

CSS = """
body { font-family: sans-serif; max-width: 1200px; margin: 1em auto; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; border-bottom: 1px solid #ccc; margin-top: 1.6em; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #444; max-width: 60em; }
table { border-collapse: collapse; font-size: 0.9em; margin: 0.5em 0; }
td, th { border: 1px solid #ccc; padding: 2px 8px; text-align: right; }
th { background: #f2f2f2; } td.l, th.l { text-align: left; }
pre { background: #f7f7f7; padding: 0.6em; font-size: 0.8em; overflow-x: auto; max-height: 30em; }
.note { color: #885; font-style: italic; }
"""


def _fmt(v: float, digits: int = 3) -> str:
    return "–" if v is None or not math.isfinite(float(v)) else f"{float(v):.{digits}g}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], left: int = 0) -> str:
    head = "".join(f'<th class="{"l" if i < left else ""}">{html.escape(h)}</th>' for i, h in enumerate(header))
    body = "".join(
        "<tr>"
        + "".join(f'<td class="{"l" if i < left else ""}">{html.escape(c)}</td>' for i, c in enumerate(r))
        + "</tr>"
        for r in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"


def metrics_tables(ens: xr.Dataset) -> str:
    """HTML tables: metric mean ± std per throw, and every realization's metrics at the last throw.

    Parameters
    ----------
    ens : xarray.Dataset
        The ensemble (contents of ensemble.nc).

    Returns
    -------
    str
        HTML fragment.
    """
    names = [
        m
        for m in (
            "fault_dip",
            "fault_dip_lower",
            "fault_dip_upper",
            "fault_zone_width",
            "fault_throw",
            "surface_throw",
            "broken_bonds",
            "broken_bond_fraction",
            "clamped_fraction",
        )
        if m in ens
    ]
    rows = []
    for t_i, t in enumerate(ens["throw"].values):
        row = [f"{t:g}"]
        for m in names:
            mean, std = ens[f"{m}_mean"].values[t_i], ens[f"{m}_std"].values[t_i]
            row.append(f"{_fmt(mean)} ± {_fmt(std, 2)}")
        rows.append(row)
    out = "<p>Ensemble mean ± standard deviation per throw.</p>" + _table(["throw [m]", *names], rows)
    seeds = ens["seed"].values
    rows = [
        [str(k), str(seeds[i]), *[_fmt(ens[m].values[i, -1], 4) for m in names]]
        for i, k in enumerate(ens["realization"].values)
    ]
    out += f"<p>Per realization at the largest throw ({float(ens['throw'][-1]):g} m).</p>" + _table(
        ["realization", "seed", *names], rows
    )
    return out


def _section(stem: str, written: dict[str, Path], missing: str = "", note: str = "") -> str:
    title, caption = FIGURES[stem]
    out = f'<h2 id="{stem}">{html.escape(title)}</h2>'
    if note:
        caption = f"{caption} Shown: {note}."
    if stem in written:
        out += (
            f'<figure><img src="{html.escape(written[stem].name)}" alt="{html.escape(title)}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
    else:
        out += f'<p class="note">Not available: {html.escape(missing or "no data")}.</p>'
    return out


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


def provenance_html(scene: Scene, ens: xr.Dataset, ens_path: Path, files: Sequence[Path]) -> str:
    """Scene YAML, versions, seeds and input checksums as HTML.

    Parameters
    ----------
    scene : Scene
        The report's scene.
    ens : xarray.Dataset
        The ensemble (contents of ensemble.nc).
    ens_path : Path
        ensemble.nc (its own sha256 is listed).
    files : sequence of Path
        Per-realization files the report read (listed with their sha256).

    Returns
    -------
    str
        HTML fragment.
    """
    versions = _versions()
    rows = [[k, v] for k, v in versions.items()]
    rows.append(["pipeline (ensemble.nc)", str(ens.attrs.get("pipeline_version", "?"))])
    out = "<h3>Versions</h3>" + _table(["package", "version"], rows, left=2)
    rows = [[str(k), str(s)] for k, s in zip(ens["realization"].values, ens["seed"].values, strict=True)]
    out += "<h3>Realizations and seeds</h3>" + _table(["realization", "seed"], rows)
    rows = [[ens_path.name, sha256_of(ens_path)]]
    recorded = [item for item in str(ens.attrs.get("inputs", "")).split("; ") if " sha256:" in item]
    paths = [p for p in str(ens.attrs.get("input_paths", "")).split("; ") if p]
    names = paths if len(paths) == len(recorded) else [item.split(" sha256:")[0] for item in recorded]
    rows += [[name, item.split(" sha256:")[-1]] for name, item in zip(names, recorded, strict=True)]
    out += "<h3>Inputs (sha256)</h3>" + _table(["file", "sha256"], rows, left=2)
    if files:
        rows = [[str(p), sha256_of(p)] for p in files]
        out += "<p>Per-realization files read by the report:</p>" + _table(["file", "sha256"], rows, left=2)
    out += (
        f"<h3>Scene '{html.escape(scene.name)}' (sha256 {html.escape(scene.sha256)})</h3>"
        f"<pre>{html.escape(str(ens.attrs.get('scene', scene.to_yaml())))}</pre>"
    )
    out += f"<h3>History</h3><pre>{html.escape(str(ens.attrs.get('history', '')))}</pre>"
    return out


def _read_realization_files(realizations: Sequence[Realization], kind: str, limit: int) -> dict[int, xr.Dataset]:
    out = {}
    for r in realizations:
        if kind in r.files and len(out) < limit:
            out[r.index] = read_dataset(r.files[kind])
    return out


def study_sections(studies: Sequence[Path], out_dir: Path) -> str:
    """HTML of the speed-against-accuracy studies: table and one Pareto figure per knob."""
    from pipeline.study import plot_pareto, study_table_html

    parts = []
    for path in studies:
        ds = read_dataset(path)
        if ds.attrs.get("stage") != "study" or "knob" not in ds:
            raise InputError(f"{path}: not a study.nc (stage {ds.attrs.get('stage')!r})")
        name = str(ds.attrs.get("study_name", Path(path).stem))
        figures = plot_pareto(ds, out_dir, prefix=f"study_{name}_")
        parts.append(
            f"<h3>{html.escape(name)}</h3><p>{html.escape(str(ds.attrs.get('study_description', '')))} "
            f"Seeds {html.escape(str(ds.attrs.get('study_seeds', '')))}; a misfit below its noise column is "
            "not distinguishable from seed-to-seed variation.</p>"
            + study_table_html(ds)
            + "".join(
                f'<figure><img src="{html.escape(f.name)}" alt="{html.escape(f.stem)}"></figure>' for f in figures
            )
        )
    return '<h2 id="study">Speed against accuracy</h2>' + "".join(parts) if parts else ""


def regime_sections(tables: Sequence[Path], out_dir: Path) -> str:
    """HTML of the failure-regime maps (:func:`pipeline.regime.report_section`)."""
    from pipeline.regime import report_section

    return "".join(report_section(Path(t), out_dir) for t in tables)


def build_report(
    scene: Scene,
    ens_path: Path,
    out_dir: Path,
    files: Sequence[Path] = (),
    compare: Sequence[Path] = (),
    studies: Sequence[Path] = (),
    regime_maps: Sequence[Path] = (),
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

    Returns
    -------
    Path
        ``out_dir / "index.html"``.
    """
    ens = read_dataset(ens_path)
    if ens.attrs.get("stage") != "ensemble":
        raise InputError(f"{ens_path}: stage is {ens.attrs.get('stage')!r}, not an ensemble.nc")
    for key in ("fault_zone_probability", "fault_dip", "volumetric_strain_mean"):
        if key not in ens:
            raise InputError(f"{ens_path}: required variable '{key}' is missing")
    if ens.attrs.get("scene_name", scene.name) != scene.name:
        raise InputError(f"{ens_path}: ensemble of scene '{ens.attrs.get('scene_name')}', not '{scene.name}'")
    others = {}
    for p in compare:
        e = read_dataset(p)
        if e.attrs.get("stage") != "ensemble" or "fault_dip_mean" not in e:
            raise InputError(f"{p}: not an ensemble.nc (stage {e.attrs.get('stage')!r})")
        others[str(e.attrs.get("scene_name", Path(p).stem))] = e
    if not files:
        recorded = [Path(p) for p in str(ens.attrs.get("input_paths", "")).split("; ") if p]
        files = [p for p in recorded if p.is_file()]
    realizations = collect_inputs(files) if files else []
    strains = _read_realization_files(realizations, "strain", 1)
    shown = ""
    models = _read_realization_files(realizations, "model", 4)
    shots = _read_realization_files(realizations, "shots", 3)

    written: dict[str, Path] = {}

    def put(stem: str, path: Path | None) -> None:
        if path is not None:
            written[stem] = path
            LOG.info("figure %s", path.name)

    png = {stem: out_dir / f"{stem}.png" for stem in FIGURES}
    if strains:
        k, s = next(iter(strains.items()))
        put("strain_panels", plotting.strain_panels(s, png["strain_panels"], scene=scene))
        put("shear_panels", plotting.strain_panels(s, png["shear_panels"], field="max_shear_strain", scene=scene))
        shown = f"realization {k} (seed {s.attrs.get('seed', '?')})"
    put("vp_realizations", fig_vp_realizations(models, png["vp_realizations"]))
    put("ensemble_maps", fig_ensemble_maps(ens, png["ensemble_maps"]))
    put("fault_zone_probability", fig_fault_zone_probability(ens, png["fault_zone_probability"]))
    put("metric_histograms", fig_metric_histograms(ens, png["metric_histograms"]))
    put("metrics_vs_throw", fig_metrics_vs_throw(ens, png["metrics_vs_throw"]))
    put("sem_decay", fig_sem_decay(ens, png["sem_decay"]))
    if "traces_mean" in ens:
        if shots:
            put("shot_gathers", fig_shot_gathers(shots, ens, png["shot_gathers"]))
        put("shot_spread", fig_shot_spread(ens, png["shot_spread"]))
    if others:
        put("dip_vs_friction", fig_dip_vs_friction({scene.name: ens, **others}, png["dip_vs_friction"]))
        panels = {}
        for name, e in {scene.name: ens, **others}.items():
            first = next(iter(strains.values())) if name == scene.name and strains else _first_strain(e)
            if first is not None:
                panels[name] = (e, first)
        put("friction_strain_panels", fig_friction_strain_panels(panels, png["friction_strain_panels"]))

    n = ens.sizes["realization"]
    t_last = float(ens["throw"][-1])
    dip = ens["fault_dip_mean"].values[-1]
    dip_sd = ens["fault_dip_std"].values[-1]
    mu = ens.attrs.get("friction_dynamic", "")
    no_files = "no per-realization files given"
    parts = [
        f"<h1>Fault-zone ensemble report: {html.escape(scene.name)}</h1>",
        f"<p>{html.escape(scene.description)}</p>",
        "<p>"
        + html.escape(
            f"{n} realization(s); {scene.fault.dip:g}-degree {scene.fault.direction} basement fault "
            f"(hanging wall to the {scene.fault.dip_direction}), throws "
            f"{', '.join(f'{t:g}' for t in ens['throw'].values)} m; dynamic friction {mu}. "
            f"At {t_last:g} m throw the fitted fault dips {_fmt(dip)} ± {_fmt(dip_sd, 2)} degrees "
            f"(mean ± std over realizations). Fault-zone threshold: max shear strain > "
            f"{ens.attrs.get('threshold_max_shear_strain')} or |eps_v| > "
            f"{ens.attrs.get('threshold_volumetric_strain')}."
        )
        + "</p>",
        '<p class="note">' + html.escape(str(ens.attrs.get("masking", ""))) + ".</p>",
        "<ul>"
        + "".join(f'<li><a href="#{s}">{html.escape(FIGURES[s][0])}</a></li>' for s in FIGURES)
        + '<li><a href="#metrics">Metric tables</a></li><li><a href="#provenance">Provenance</a></li></ul>',
        _section("strain_panels", written, no_files, shown),
        _section("shear_panels", written, no_files, shown),
        _section("vp_realizations", written, no_files + " (model.nc)"),
        _section("ensemble_maps", written),
        _section("fault_zone_probability", written),
        _section("metric_histograms", written),
        _section("metrics_vs_throw", written),
        '<h2 id="metrics">Metric tables</h2>' + metrics_tables(ens),
        _section("sem_decay", written),
        _section("shot_gathers", written, "no shots in this scene or no shots.nc given"),
        _section("shot_spread", written, "no shots in this scene"),
        _section(
            "friction_strain_panels",
            written,
            "no other scene given (--compare), or its strain.nc files are not where its ensemble.nc recorded them",
        ),
        _section("dip_vs_friction", written, "no other scene given (--compare)"),
        study_sections(studies, out_dir),
        regime_sections(regime_maps, out_dir),
        '<h2 id="provenance">Provenance</h2>' + provenance_html(scene, ens, ens_path, files),
        f"<p class='note'>Written {_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')} by "
        f"pipeline.report {html.escape(__version__)}.</p>",
    ]
    page = (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(scene.name)}: fault-zone ensemble report</title>"
        f"<style>{CSS}</style></head><body>\n" + "\n".join(parts) + "\n</body></html>\n"
    )
    index = out_dir / "index.html"
    index.write_text(page, encoding="utf-8")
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
    parser = argparse.ArgumentParser(prog="pipeline.report", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", required=True, help="scene YAML file")
    parser.add_argument("--input", required=True, help="ensemble.nc of the scene")
    parser.add_argument("--out", required=True, help="output folder (index.html and PNG figures)")
    parser.add_argument(
        "--compare",
        action="append",
        default=[],
        metavar="ENSEMBLE",
        help="ensemble.nc of another scene for the dip-against-friction figure (repeatable)",
    )
    parser.add_argument(
        "--study",
        action="append",
        default=[],
        metavar="STUDY",
        help="study.nc of pipeline.study: its table and Pareto figures (repeatable)",
    )
    parser.add_argument(
        "--regime-map",
        action="append",
        default=[],
        metavar="CSV",
        help="regime-map table of pipeline.regime (docs/regime_map.csv): its table and figure (repeatable)",
    )
    parser.add_argument(
        "files", nargs="*", metavar="FILE", help="per-realization strain.nc, model.nc, shots.nc, dem.nc files"
    )
    return stage_entry(_run, parser, argv)


if __name__ == "__main__":
    raise SystemExit(main())
