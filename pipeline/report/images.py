"""The report's seismic-image section: panels and metrics of ``image_ensemble.nc``.

Drawn when the scene's ``outputs`` include ``image`` (the workflow then makes the image
ensemble and passes it with ``--image-ensemble``): one migrated image per realization (up to
:data:`REALIZATIONS_SHOWN`, as the paper's figure 4 shows Vp), the mean image and the
standard-deviation image over realizations, each with the DEM fault line (from the strain
grid) and the apparent fault line picked in the image, and a table of the image-domain fault
metrics (apparent fault position and dip against the DEM fault, marker-reflector dimming).
"""

from __future__ import annotations

import html
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from pipeline.plotting import symmetric_limit  # noqa: E402
from pipeline.report.page import fmt, section, table  # noqa: E402

__all__ = [
    "REALIZATIONS_SHOWN",
    "PANELS",
    "read_image_ensemble",
    "fig_image_realizations",
    "fig_image_mean",
    "fig_image_std",
    "image_metrics_table",
    "image_sections",
]

#: Realizations drawn one panel each (the first ones).
REALIZATIONS_SHOWN = 4

#: Section id -> (title, caption) of the panels, in page order.
PANELS = {
    "image_realizations": (
        "Migrated image of each realization",
        "Reverse-time migrated image (illumination-compensated, relative amplitude, symmetric grey scale) "
        "of each realization at its throw, as the paper's figure 4 shows Vp. Cyan dashed: the DEM fault "
        "line fitted to the strain grid's fault zone; red: the apparent fault line picked in the image.",
    ),
    "image_mean": (
        "Mean image over realizations",
        "Per-cell mean of the realizations' images: what stays of the fault zone's image when the unknown "
        "details of the zone are averaged out. Lines as above, of every realization.",
    ),
    "image_std": (
        "Standard deviation of the image over realizations",
        "Per-cell standard deviation (ddof 1) of the realizations' images: where the image of the fault "
        "zone depends on the realization.",
    ),
}

_REQUIRED = ("image", "image_mean", "image_std", "fault_x_dem", "fault_x_image", "dimming")


def read_image_ensemble(path: str | Path) -> xr.Dataset:
    """Read ``image_ensemble.nc``; InputError naming the file unless it is one."""
    from pipeline.io import InputError, read_dataset

    ds = read_dataset(path)
    if ds.attrs.get("stage") != "image_ensemble":
        raise InputError(f"{path}: stage is {ds.attrs.get('stage')!r}, not an image_ensemble.nc")
    missing = [v for v in _REQUIRED if v not in ds]
    if missing:
        raise InputError(f"{path}: variable '{missing[0]}' is missing")
    return ds


def _extent(ds: xr.Dataset) -> tuple[float, float, float, float]:
    x, z = ds["x"].values, ds["z"].values
    h = float(x[1] - x[0]) if x.size > 1 else 1.0
    return (x[0] - h / 2, x[-1] + h / 2, z[-1] + h / 2, z[0] - h / 2)


def _fault_lines(ax, ens: xr.Dataset, realizations) -> None:
    """The DEM and the apparent fault lines of ``realizations`` over the depth of the DEM zone."""
    z = ens["z"].values
    for k in realizations:
        zm = float(ens["fault_depth"].values[k]) if "fault_depth" in ens else float(z.mean())
        span = np.array([z[0], z[-1]])
        for name, slope, style in (("dem", "fault_slope_dem", "c--"), ("image", "fault_slope_image", "r-")):
            x0 = float(ens[f"fault_x_{name}"].values[k])
            b = float(ens[slope].values[k]) if slope in ens else math.nan
            if math.isfinite(x0) and math.isfinite(b) and math.isfinite(zm):
                ax.plot(x0 + b * (span - zm), span, style, lw=0.9)
    ax.set_xlim(*_extent(ens)[:2])
    ax.set_ylim(_extent(ens)[2], _extent(ens)[3])


def _panel(ax, ens: xr.Dataset, values: np.ndarray, title: str, symmetric: bool = True):
    if symmetric:
        lim = symmetric_limit(values) or 1.0
        im = ax.imshow(values, extent=_extent(ens), cmap="gray", vmin=-lim, vmax=lim, aspect="equal")
    else:
        top = float(np.nanquantile(values, 0.99)) if np.isfinite(values).any() else 1.0
        im = ax.imshow(values, extent=_extent(ens), cmap="magma", vmin=0.0, vmax=top or 1.0, aspect="equal")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("depth [m]")
    return im


def _save(fig, path: str | Path) -> Path:
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_image_realizations(ens: xr.Dataset, path: str | Path, limit: int = REALIZATIONS_SHOWN) -> Path:
    """One migrated image per realization (the first ``limit``), with the fault lines."""
    shown = list(range(min(limit, ens.sizes["realization"])))
    fig, axes = plt.subplots(len(shown), 1, figsize=(9, 2.8 * len(shown)), squeeze=False)
    throw = float(ens["throw"].values[0])
    for ax, k in zip(axes[:, 0], shown, strict=True):
        seed = int(ens["seed"].values[k]) if "seed" in ens else k
        im = _panel(ax, ens, ens["image"].isel(realization=k, throw=0).values, f"seed {seed}, throw {throw:g} m")
        _fault_lines(ax, ens, [k])
        fig.colorbar(im, ax=ax, shrink=0.8, label="relative amplitude")
    return _save(fig, path)


def fig_image_mean(ens: xr.Dataset, path: str | Path) -> Path:
    """The mean image over realizations, with every realization's fault lines."""
    fig, ax = plt.subplots(figsize=(9, 3.0))
    n = ens.sizes["realization"]
    im = _panel(ax, ens, ens["image_mean"].isel(throw=0).values, f"mean image ({n} realizations)")
    _fault_lines(ax, ens, range(n))
    fig.colorbar(im, ax=ax, shrink=0.8, label="relative amplitude")
    return _save(fig, path)


def fig_image_std(ens: xr.Dataset, path: str | Path) -> Path:
    """The standard-deviation image over realizations, with every realization's fault lines."""
    fig, ax = plt.subplots(figsize=(9, 3.0))
    n = ens.sizes["realization"]
    values = ens["image_std"].isel(throw=0).values
    im = _panel(ax, ens, values, f"standard deviation ({n} realizations)", symmetric=False)
    _fault_lines(ax, ens, range(n))
    fig.colorbar(im, ax=ax, shrink=0.8, label="relative amplitude")
    return _save(fig, path)


def image_metrics_table(ens: xr.Dataset) -> str:
    """HTML: per realization the DEM and apparent fault x and dip, their errors and the dimming;
    then mean ± std over realizations."""
    depths = [f"{d:g}" for d in ens["interface_depth"].values] if "interface_depth" in ens else []
    header = [
        "realization",
        "seed",
        "x DEM [m]",
        "x image [m]",
        "x error [m]",
        "dip DEM [deg]",
        "dip image [deg]",
        "dip error [deg]",
        *[f"dimming at {d} m" for d in depths],
    ]
    names = ("fault_x_dem", "fault_x_image", "fault_x_error", "fault_dip_dem", "fault_dip_image", "fault_dip_error")
    dim = np.asarray(ens["dimming"].values, dtype=float).reshape(ens.sizes["realization"], len(depths))
    rows = []
    for k in range(ens.sizes["realization"]):
        seed = str(int(ens["seed"].values[k])) if "seed" in ens else "?"
        rows.append([str(k), seed, *[fmt(ens[v].values[k], 4) for v in names], *[fmt(d, 3) for d in dim[k]]])

    def mean_std(values: np.ndarray) -> str:
        values = np.asarray(values, dtype=float)
        values = values[np.isfinite(values)]
        if values.size == 0:
            return "–"
        sd = float(values.std(ddof=1)) if values.size > 1 else 0.0
        return f"{fmt(float(values.mean()), 4)} ± {fmt(sd, 2)}"

    rows.append(
        [
            "mean ± std",
            "",
            *[mean_std(ens[v].values) for v in names],
            *[mean_std(dim[:, j]) for j in range(len(depths))],
        ]
    )
    note = (
        "<p>Image-domain fault metrics at the images' throw: fault x at the mid-depth of the DEM fault zone, "
        "dip of the fitted line (degrees from horizontal); dimming 1 - A_zone / A_outside of each marker "
        "reflector's envelope inside the DEM fault zone against outside it. "
        + html.escape(str(ens.attrs.get("fault_metric_method", "")))
        + ("" if depths else "; this scene has no marker reflector (layers of equal impedance)")
        + ".</p>"
    )
    return note + table(header, rows)


def image_sections(path: str | Path, out_dir: Path) -> tuple[str, list[tuple[str, str]]]:
    """The report's image section from ``image_ensemble.nc``: its figures written into ``out_dir``.

    Parameters
    ----------
    path : str or Path
        image_ensemble.nc.
    out_dir : Path
        The report folder (the PNG files go there).

    Returns
    -------
    html, toc : str, list of (id, title)
        The HTML of the sections and their entries for the page's table of contents.
    """
    ens = read_image_ensemble(path)
    drawers = {"image_realizations": fig_image_realizations, "image_mean": fig_image_mean, "image_std": fig_image_std}
    parts = []
    for name, (title, caption) in PANELS.items():
        note = ""
        if name == "image_realizations":
            shown = min(REALIZATIONS_SHOWN, ens.sizes["realization"])
            note = f"realizations 0 to {shown - 1} of {ens.sizes['realization']}"
        parts.append(section(name, title, caption, drawers[name](ens, out_dir / f"{name}.png"), note=note))
    parts.append('<h2 id="image_metrics">Image-domain fault metrics</h2>' + image_metrics_table(ens))
    toc = [(name, title) for name, (title, _) in PANELS.items()] + [("image_metrics", "Image-domain fault metrics")]
    return "".join(parts), toc
