"""Matplotlib (Agg) figures of gridded fields: strain panels and velocity / density maps.

Used by ``python -m pipeline.grid --plot DIR`` and reused by the report stage. All
functions take the datasets of the ``strain.nc`` / ``model.nc`` contracts (dims
``throw, z, x``; ``z`` is height above the model base, positive up) and write a PNG.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from pipeline.config import Scene

_LABELS = {
    "volumetric_strain": r"relative volumetric strain $\varepsilon_v$",
    "max_shear_strain": r"max shear strain $\gamma_{max}$",
    "vp": r"$V_p$ [m/s]",
    "vs": r"$V_s$ [m/s]",
    "rho": r"$\rho$ [kg/m$^3$]",
}


def _extent(ds: xr.Dataset) -> tuple[float, float, float, float]:
    x, z = ds["x"].values, ds["z"].values
    hx = (x[1] - x[0]) / 2 if x.size > 1 else 0.5
    hz = (z[1] - z[0]) / 2 if z.size > 1 else 0.5
    return (float(x[0] - hx), float(x[-1] + hx), float(z[0] - hz), float(z[-1] + hz))


def symmetric_limit(values: np.ndarray, quantile: float = 0.99) -> float:
    """Colour limit ``v`` for a symmetric scale ``[-v, v]``: a high quantile of ``|values|``.

    Parameters
    ----------
    values : ndarray
        Field values (NaN ignored).
    quantile : float
        Quantile of the absolute values.

    Returns
    -------
    float
        Positive limit (1e-6 when the field is zero or empty).
    """
    finite = np.abs(values[np.isfinite(values)])
    if finite.size == 0:
        return 1e-6
    return float(max(np.quantile(finite, quantile), 1e-6))


def draw_markers(ax: Axes, panel: xr.Dataset) -> None:
    """Draw the boundaries of the marker bands (``marker_layer``) as thin black lines.

    Parameters
    ----------
    ax : matplotlib Axes
        Target axes (the field is already drawn in data coordinates).
    panel : xarray.Dataset
        One throw of a ``strain.nc`` dataset (needs ``marker_layer``).
    """
    if "marker_layer" not in panel:
        return
    mk = panel["marker_layer"].values.astype(float)
    mk[mk < 0] = np.nan
    finite = mk[np.isfinite(mk)]
    if finite.size == 0 or finite.min() == finite.max():
        return
    levels = np.arange(finite.min(), finite.max()) + 0.5
    ax.contour(panel["x"].values, panel["z"].values, mk, levels=levels, colors="k", linewidths=0.5, alpha=0.7)


def strain_panels(
    ds: xr.Dataset,
    path: str | Path,
    field: str = "volumetric_strain",
    throws: Sequence[float] | None = None,
    scene: Scene | None = None,
    vlim: float | None = None,
    width_in: float = 10.0,
) -> Path:
    """One panel per throw of a strain field with the marker layering (paper figs 2/3).

    Parameters
    ----------
    ds : xarray.Dataset
        A ``strain.nc`` dataset.
    path : str or Path
        PNG to write (its folder is created).
    field : str
        ``volumetric_strain`` (diverging colours) or ``max_shear_strain``.
    throws : sequence of float, optional
        Throws to show (default: all but the reference throw 0).
    scene : Scene, optional
        Used for the title.
    vlim : float, optional
        Colour limit (default: the 99 % quantile of |field| over the panels).
    width_in : float
        Figure width in inches.

    Returns
    -------
    Path
        The written file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    all_throws = ds["throw"].values
    if throws is None:
        throws = [t for t in all_throws if t > 0] or list(all_throws)
    sub = ds.sel(throw=list(throws))
    values = sub[field].values
    diverging = field == "volumetric_strain"
    if vlim is None:
        vlim = symmetric_limit(values)
    cmap = plt.get_cmap("RdBu_r" if diverging else "magma_r").with_extremes(bad="0.85")
    x0, x1, z0, z1 = _extent(ds)
    aspect = (z1 - z0) / (x1 - x0)
    n = len(throws)
    fig, axes = plt.subplots(
        n, 1, figsize=(width_in, max(1.5, width_in * aspect + 0.6) * n), squeeze=False, constrained_layout=True
    )
    image = None
    for ax, t in zip(axes[:, 0], throws, strict=True):
        panel = sub.sel(throw=t)
        image = ax.imshow(
            panel[field].values,
            origin="lower",
            extent=(x0, x1, z0, z1),
            cmap=cmap,
            vmin=-vlim if diverging else 0.0,
            vmax=vlim,
            interpolation="nearest",
            aspect="equal",
        )
        draw_markers(ax, panel)
        if "free_surface" in panel:
            ax.plot(panel["x"].values, panel["free_surface"].values, "k-", lw=0.8)
        ax.set_title(f"throw {t:g} m", fontsize=9, loc="left")
        ax.set_ylabel("z [m]")
        ax.set_xlim(x0, x1)
        ax.set_ylim(z0, z1)
    axes[-1, 0].set_xlabel("x [m]")
    fig.colorbar(image, ax=axes[:, 0], shrink=0.5, label=_LABELS.get(field, field))
    if scene is not None:
        fig.suptitle(f"{scene.name}: {_LABELS.get(field, field)}", fontsize=10)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def field_map(
    ds: xr.Dataset,
    var: str,
    path: str | Path,
    throw: float | None = None,
    cmap: str = "viridis",
    vmin: float | None = None,
    vmax: float | None = None,
    ax: Axes | None = None,
) -> Path | Figure:
    """Map of one gridded field (``vp``, ``vs``, ``rho``, a strain ...) at one throw.

    Cells with ``rock_mask == 0`` are drawn grey.

    Parameters
    ----------
    ds : xarray.Dataset
        A ``model.nc`` or ``strain.nc`` dataset.
    var : str
        Variable to draw.
    path : str or Path
        PNG to write (ignored when ``ax`` is given).
    throw : float, optional
        Throw to draw (default: the largest).
    cmap : str
        Matplotlib colour map.
    vmin, vmax : float, optional
        Colour limits (default: the range over rock cells).
    ax : Axes, optional
        Draw into these axes instead of a new figure.

    Returns
    -------
    Path or Figure
        The written file, or the figure of ``ax`` when drawing into given axes.
    """
    panel = ds.isel(throw=-1) if throw is None else ds.sel(throw=throw)
    values = panel[var].values.astype(float)
    if "rock_mask" in panel:
        values = np.where(panel["rock_mask"].values == 1, values, np.nan)
    finite = values[np.isfinite(values)]
    if vmin is None:
        vmin = float(finite.min()) if finite.size else 0.0
    if vmax is None:
        vmax = float(finite.max()) if finite.size else 1.0
    colours = plt.get_cmap(cmap).with_extremes(bad="0.85")
    x0, x1, z0, z1 = _extent(ds)
    own = ax is None
    if own:
        aspect = (z1 - z0) / (x1 - x0)
        fig, ax = plt.subplots(figsize=(10, max(2.0, 10 * aspect + 1.0)), constrained_layout=True)
    else:
        fig = ax.figure
    image = ax.imshow(
        values,
        origin="lower",
        extent=(x0, x1, z0, z1),
        cmap=colours,
        vmin=vmin,
        vmax=vmax,
        interpolation="nearest",
        aspect="equal",
    )
    fig.colorbar(image, ax=ax, shrink=0.8, label=_LABELS.get(var, var))
    ax.set_title(f"{var}, throw {float(panel['throw']):g} m", fontsize=9, loc="left")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    if not own:
        return fig
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
