"""Report panels of the image stage: one image per realization, the mean and the std image."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from pipeline.plotting import symmetric_limit  # noqa: E402

__all__ = ["fig_image_realizations", "fig_image_mean_std"]


def _extent(ds: xr.Dataset) -> tuple[float, float, float, float]:
    x, z = ds["x"].values, ds["z"].values
    h = float(x[1] - x[0]) if x.size > 1 else 1.0
    return (x[0] - h / 2, x[-1] + h / 2, z[-1] + h / 2, z[0] - h / 2)


def _panel(ax, ds: xr.Dataset, values: np.ndarray, title: str, cmap: str = "gray", symmetric: bool = True):
    if symmetric:
        lim = symmetric_limit(values) or 1.0
        im = ax.imshow(values, extent=_extent(ds), cmap=cmap, vmin=-lim, vmax=lim, aspect="equal")
    else:
        im = ax.imshow(values, extent=_extent(ds), cmap=cmap, vmin=0.0, aspect="equal")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("depth [m]")
    return im


def fig_image_realizations(images: Sequence[xr.Dataset], path: str | Path, limit: int = 4) -> Path:
    """One migrated image per realization (up to ``limit``), as the paper's Vp panels."""
    shown = list(images)[:limit]
    fig, axes = plt.subplots(len(shown), 1, figsize=(9, 2.6 * len(shown)), squeeze=False)
    for ax, ds in zip(axes[:, 0], shown, strict=True):
        seed = ds.attrs.get("seed", "?")
        throw = float(ds["throw"].values[0])
        im = _panel(ax, ds, ds["image"].isel(throw=0).values, f"image, seed {seed}, throw {throw:g} m")
        fig.colorbar(im, ax=ax, shrink=0.8, label="relative amplitude")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_image_mean_std(ens: xr.Dataset, path: str | Path) -> Path:
    """The mean image and the standard-deviation image over realizations."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.4))
    n = int(ens.attrs.get("n_realizations", 0))
    im = _panel(axes[0], ens, ens["image_mean"].isel(throw=0).values, f"mean image ({n} realizations)")
    fig.colorbar(im, ax=axes[0], shrink=0.8, label="relative amplitude")
    im = _panel(axes[1], ens, ens["image_std"].isel(throw=0).values, "standard deviation", "magma", False)
    fig.colorbar(im, ax=axes[1], shrink=0.8, label="relative amplitude")
    for ax in axes:
        for xd, xi in zip(ens["fault_x_dem"].values, ens["fault_x_image"].values, strict=True):
            zc = float(ens["z"].values.mean())
            ax.plot([xd], [zc], "c+", ms=8)
            ax.plot([xi], [zc], "rx", ms=6)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
