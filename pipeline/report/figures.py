"""The report's figures: one registry, one signature ``draw(data, path) -> Path | None``.

Each :class:`Figure` draws from a :class:`ReportData` (the ensemble, a few realizations'
files, other scenes' ensembles) into one PNG, or returns None where its data is absent. Its
title and caption are read from ``workflow/report/<name>.rst``, which Snakemake's
``--report`` shows too: one text for both.

The ``fig_*`` functions share their arguments: ``ens`` is the ensemble (the contents of
ensemble.nc), ``path`` the PNG they write and return. What a figure draws does not grow with
the number of realizations ``N``: per-realization lines, panels and the gather-correlation
matrix are drawn for at most :data:`REALIZATIONS_SHOWN` of them (the first by index), each
figure is closed once written, and the page says how many realizations a figure leaves out
(:meth:`ReportData.not_drawn`); means, spreads, histograms and probabilities are over all ``N``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from pipeline import plotting  # noqa: E402
from pipeline.config import Scene  # noqa: E402
from pipeline.ensemble import collect_inputs  # noqa: E402
from pipeline.io import read_dataset  # noqa: E402
from pipeline.report.catalog import FIGURE_SPECS, workflow_figures  # noqa: E402, F401 (workflow_figures: re-exported)

DPI = 110
#: Most realizations drawn one by one in a figure or listed one per row in a table of the page.
REALIZATIONS_SHOWN = 50
CAPTIONS = Path(__file__).resolve().parent.parent.parent / "workflow" / "report"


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
    """Vp at the largest throw of up to ``limit`` realizations (model.nc by index; paper figure 4); None without."""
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
    """Mean and standard-deviation maps at the largest throw, around the fault zone."""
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


def fig_fault_zone_probability(ens: xr.Dataset, path: Path, limit: int = REALIZATIONS_SHOWN) -> Path:
    """Fault-zone probability at every non-zero throw, with the fitted faults of the first ``limit`` realizations."""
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
        for r_i in range(min(limit, ens.sizes["realization"])):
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
    """Histograms of the fault metrics of all realizations at the largest throw."""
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


def fig_metrics_vs_throw(ens: xr.Dataset, path: Path, limit: int = REALIZATIONS_SHOWN) -> Path:
    """The first ``limit`` realizations' metrics against the imposed throw, with the mean and spread of all."""
    panels = [(m, label) for m, label in METRIC_PANELS if m in ens]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.3 * len(panels), 3.0), squeeze=False, constrained_layout=True)
    t = ens["throw"].values
    for ax, (m, label) in zip(axes[0], panels, strict=True):
        for r_i in range(min(limit, ens.sizes["realization"])):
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
    """Domain-mean SEM of the fields and SEM of the mean dip against the number of realizations."""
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
    """First shot's gather of up to ``limit`` realizations (shots.nc by index, own time axes) and the mean."""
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


def fig_shot_spread(ens: xr.Dataset, path: Path, correlation: xr.DataArray | None = None) -> Path:
    """Std gather, RMS and trace correlation along the line, and the gather correlations of shot 0.

    ``correlation`` is ``gather_correlation`` of the first realizations (at most
    :data:`REALIZATIONS_SHOWN` of them, as :func:`pipeline.report.build.read_ensemble` reads it);
    by default the ensemble's own, which then must hold no more realizations than that.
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
    corr = ens["gather_correlation"] if correlation is None else correlation
    c = corr.values[:, :, 0, 0]
    image = axes[3].imshow(c, vmin=min(0.0, float(np.nanmin(c))), vmax=1, cmap="viridis", interpolation="nearest")
    labels = [str(v) for v in corr["realization"].values]
    if len(labels) <= 12:  # one tick per realization while they stay legible
        axes[3].set_xticks(range(len(labels)), labels, fontsize=7)
        axes[3].set_yticks(range(len(labels)), labels, fontsize=7)
    axes[3].set_xlabel("realization")
    n = ens.sizes["realization"]
    title = "gather correlation (shot 0)" if len(labels) == n else f"gather correlation, first {len(labels)} of {n}"
    if "gather_correlation_mean" in ens:
        title += f"\nmean over all {n * (n - 1) // 2} pairs {float(ens['gather_correlation_mean'].values[0, 0]):.3g}"
    axes[3].set_title(title, fontsize=9, loc="left")
    fig.colorbar(image, ax=axes[3], shrink=0.8)
    return _save(fig, path)


def friction_of(ens: xr.Dataset) -> float:
    """Smallest dynamic friction coefficient of the ensemble's scene, ``friction_dynamic_min`` (NaN if not recorded)."""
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
    """Mean dip at the largest throw (± std) against the scene's smallest mu_d, for the ensembles by scene name."""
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
# Registry
# ---------------------------------------------------------------------------------------------


@dataclass
class ReportData:
    """What the figures draw from.

    ``ens`` is the ensemble without its ``N x N`` gather correlation, of which
    ``gather_correlation`` holds the first realizations' block (None without shots); the
    per-realization files are those of a few realizations, by index.
    """

    scene: Scene
    ens: xr.Dataset
    strains: dict[int, xr.Dataset] = field(default_factory=dict)
    models: dict[int, xr.Dataset] = field(default_factory=dict)
    shots: dict[int, xr.Dataset] = field(default_factory=dict)
    others: dict[str, xr.Dataset] = field(default_factory=dict)
    gather_correlation: xr.DataArray | None = None
    limit: int = REALIZATIONS_SHOWN

    @property
    def shown(self) -> str:
        """Which realization the strain panels show."""
        if not self.strains:
            return ""
        k, s = next(iter(self.strains.items()))
        return f"realization {k} (seed {s.attrs.get('seed', '?')})"

    def not_drawn(self, what: str) -> str:
        """The page's note on a figure that draws ``what`` for the first ``limit`` realizations only ('' if all)."""
        n, limit = self.ens.sizes["realization"], self.limit
        if n <= limit:
            return ""
        return f"{what} of the first {limit} of {n} realizations; the other {n - limit} are counted in the statistics"


@cache
def caption_of(name: str) -> tuple[str, str]:
    """(title, caption) of figure ``name`` from ``workflow/report/<name>.rst``.

    The file holds a bold first line (the title) and the caption paragraphs after it.
    """
    text = (CAPTIONS / f"{name}.rst").read_text().strip()
    first, _, rest = text.partition("\n")
    title = first.strip().strip("*").strip()
    return title, " ".join(rest.split())


@dataclass(frozen=True)
class Figure:
    """One figure of the report.

    Parameters
    ----------
    name : str
        File stem (``<name>.png``) and caption file (``workflow/report/<name>.rst``).
    draw : callable
        ``draw(data, path)``: writes the PNG and returns its path, or None without data.
    missing : str
        What the page says when the figure is absent.
    note : callable, optional
        ``note(data)``: what the figure shows of the realizations, said after its caption
        (which realization, how many are not drawn); '' for nothing.

    Which scenes draw it (``needs_shots``, ``needs_compare``) is the catalog's
    (:data:`pipeline.report.catalog.FIGURE_SPECS`).
    """

    name: str
    draw: Callable[[ReportData, Path], Path | None]
    missing: str = "no data"
    note: Callable[[ReportData], str] = lambda data: ""

    @property
    def needs_shots(self) -> bool:
        """Drawn only for scenes with shots."""
        return FIGURE_SPECS[self.name].needs_shots

    @property
    def needs_compare(self) -> bool:
        """Drawn only with other scenes' ensembles (``--compare``): not part of the workflow's report."""
        return FIGURE_SPECS[self.name].needs_compare

    @property
    def title(self) -> str:
        return caption_of(self.name)[0]

    @property
    def caption(self) -> str:
        return caption_of(self.name)[1]


def _strain(field_name: str) -> Callable[[ReportData, Path], Path | None]:
    def draw(data: ReportData, path: Path) -> Path | None:
        if not data.strains:
            return None
        first = next(iter(data.strains.values()))
        return plotting.strain_panels(first, path, field=field_name, scene=data.scene)

    return draw


def _with_traces(draw: Callable[[ReportData, Path], Path | None]) -> Callable[[ReportData, Path], Path | None]:
    return lambda data, path: draw(data, path) if "traces_mean" in data.ens else None


def _friction_panels(data: ReportData, path: Path) -> Path | None:
    if not data.others:
        return None
    panels = {}
    for name, e in {data.scene.name: data.ens, **data.others}.items():
        first = next(iter(data.strains.values())) if name == data.scene.name and data.strains else _first_strain(e)
        if first is not None:
            panels[name] = (e, first)
    return fig_friction_strain_panels(panels, path)


NO_FILES = "no per-realization files given"

_DRAWN = {
    f.name: f
    for f in (
        Figure("strain_panels", _strain("volumetric_strain"), NO_FILES, note=lambda d: d.shown),
        Figure("shear_panels", _strain("max_shear_strain"), NO_FILES, note=lambda d: d.shown),
        Figure("vp_realizations", lambda d, p: fig_vp_realizations(d.models, p), NO_FILES + " (model.nc)"),
        Figure("ensemble_maps", lambda d, p: fig_ensemble_maps(d.ens, p)),
        Figure(
            "fault_zone_probability",
            lambda d, p: fig_fault_zone_probability(d.ens, p, d.limit),
            note=lambda d: d.not_drawn("fitted faults"),
        ),
        Figure("metric_histograms", lambda d, p: fig_metric_histograms(d.ens, p)),
        Figure(
            "metrics_vs_throw",
            lambda d, p: fig_metrics_vs_throw(d.ens, p, d.limit),
            note=lambda d: d.not_drawn("thin lines"),
        ),
        Figure("sem_decay", lambda d, p: fig_sem_decay(d.ens, p)),
        Figure(
            "shot_gathers",
            _with_traces(lambda d, p: fig_shot_gathers(d.shots, d.ens, p) if d.shots else None),
            "no shots in this scene or no shots.nc given",
        ),
        Figure(
            "shot_spread",
            _with_traces(lambda d, p: fig_shot_spread(d.ens, p, d.gather_correlation)),
            "no shots in this scene",
            note=lambda d: d.not_drawn("gather correlations"),
        ),
        Figure(
            "friction_strain_panels",
            _friction_panels,
            "no other scene given (--compare), or its strain.nc files are not where its ensemble.nc recorded them",
        ),
        Figure(
            "dip_vs_friction",
            lambda d, p: fig_dip_vs_friction({d.scene.name: d.ens, **d.others}, p) if d.others else None,
            "no other scene given (--compare)",
        ),
    )
}

if set(_DRAWN) != set(FIGURE_SPECS):
    raise RuntimeError(f"figures drawn {sorted(_DRAWN)} differ from the catalog's {sorted(FIGURE_SPECS)}")
#: Every figure, in page order (the catalog's).
FIGURES: dict[str, Figure] = {name: _DRAWN[name] for name in FIGURE_SPECS}
