"""Shot-gather figure for the report stage (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

__all__ = ["plot_gather"]


def plot_gather(
    shots: str | Path | xr.Dataset,
    shot_index: int,
    png_path: str | Path,
    component: str | None = None,
    clip_percentile: float = 99.0,
) -> Path:
    """Draw one shot gather (receiver x against time) as a variable-density image.

    Parameters
    ----------
    shots : path or xarray.Dataset
        ``shots.nc`` of the seismic stage, or its dataset.
    shot_index : int
        Shot to draw.
    png_path : str or Path
        Output PNG.
    component : str, optional
        Component to draw (default the first recorded).
    clip_percentile : float
        Colour scale clipped at this percentile of |amplitude|.

    Returns
    -------
    Path
        The PNG written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ds = shots if isinstance(shots, xr.Dataset) else xr.load_dataset(shots)
    comp = component or str(ds["component"].values[0])
    data = ds["traces"].sel(component=comp).isel(shot=shot_index).values
    rx = ds["receiver_x"].values
    t = ds["time"].values
    clip = float(np.percentile(np.abs(data), clip_percentile)) or 1.0
    fig, ax = plt.subplots(figsize=(6.0, 4.5), dpi=120)
    half = 0.5 * (rx[1] - rx[0]) if rx.size > 1 else 1.0
    im = ax.imshow(
        data.T,
        aspect="auto",
        cmap="seismic",
        vmin=-clip,
        vmax=clip,
        extent=(rx[0] - half, rx[-1] + half, t[-1], t[0]),
        interpolation="nearest",
    )
    sx = float(ds["source_x"].values[shot_index])
    ax.axvline(sx, color="k", lw=0.6, ls="--")
    ax.set_xlabel("receiver x [m]")
    ax.set_ylabel("time [s]")
    units = (
        str(ds["component_units"].values[list(ds["component"].values).index(comp)]) if "component_units" in ds else ""
    )
    ax.set_title(
        f"shot {shot_index} at x = {sx:.0f} m, {comp} ({ds.attrs.get('physics', '')}"
        f", throw {ds.attrs.get('throw', '?')} m)",
        fontsize=9,
    )
    fig.colorbar(im, ax=ax, label=f"{comp} [{units}]")
    fig.tight_layout()
    png_path = Path(png_path)
    png_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png_path)
    plt.close(fig)
    return png_path
