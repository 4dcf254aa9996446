"""Ensemble of images: per-cell statistics and image-domain fault metrics over realizations.

``python -m pipeline.image.ensemble --scene S --images r0/image.nc r1/image.nc ...
--strains r0/strain.nc r1/strain.nc ... --out image_ensemble.nc``

Holds every realization's image (the report's one panel per realization,
:mod:`pipeline.report.images`), their per-cell mean and standard deviation, and these metrics
per realization, at the images' throw:

- DEM fault: in every row of the strain grid, the x of the largest max shear strain among
  the rock cells above ``ensemble.fault_zone_threshold.max_shear_strain``; a straight line
  ``x = a + b depth`` fitted to them gives the fault position (x at the mid-depth of the
  fitted rows) and dip ``atan(1 / |b|)``.
- Image fault: in every image row over the same depths, the x of the strongest lateral
  change of the image envelope (``|d/dx|`` of ``|image|`` smoothed over two nodes) within
  ``search_width`` of the DEM fault line; the same line fit (weighted by the change) gives the
  apparent position and dip. Reflector terminations and the reflections off the fault zone
  both mark it.
- Dimming of each marker reflector (an interface between layers of different impedance):
  ``1 - A_zone / A_outside``, ``A`` the mean envelope along the interface (footwall depth and
  the hanging wall's, shifted by the throw) inside the DEM fault zone (cells above the
  threshold) and outside it within ``search_width``. A single-layer scene has no marker
  reflector: the interface dimension is empty (recorded).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence

import numpy as np
import xarray as xr

__all__ = ["fit_line", "dem_fault", "image_fault", "dimming", "build_image_ensemble", "main"]

#: Half-width of the search around the DEM fault for the image fault and the dimming [m].
SEARCH_WIDTH = 30.0


def fit_line(depth: np.ndarray, x: np.ndarray, weight: np.ndarray | None = None) -> tuple[float, float, float]:
    """Fit ``x = a + b depth``; return (x at the mean depth, dip [deg] in (0, 90], b).

    NaN for fewer than 3 points.
    """
    depth = np.asarray(depth, dtype=float)
    x = np.asarray(x, dtype=float)
    if depth.size < 3:
        return math.nan, math.nan, math.nan
    w = None if weight is None else np.sqrt(np.asarray(weight, dtype=float))
    b, a = np.polyfit(depth, x, 1, w=w)
    zm = float(np.average(depth, weights=None if weight is None else weight))
    dip = math.degrees(math.atan2(1.0, abs(b)))
    return float(a + b * zm), dip, float(b)


def dem_fault(strain: xr.Dataset, throw: float, height: float, threshold: float) -> dict:
    """The DEM fault line from ``strain.nc`` at ``throw`` (see the module docstring)."""
    k = int(np.argmin(np.abs(strain["throw"].values - throw)))
    if abs(float(strain["throw"].values[k]) - throw) > 1e-6 * max(1.0, throw):
        raise ValueError(f"strain grid holds throws {strain['throw'].values.tolist()}, not {throw:g} m")
    shear = np.asarray(strain["max_shear_strain"].isel(throw=k).values, dtype=float)  # (z, x)
    xs = np.asarray(strain["x"].values, dtype=float)
    depth = height - np.asarray(strain["z"].values, dtype=float)
    zone = np.nan_to_num(shear, nan=0.0) > threshold
    rows = np.where(zone.any(axis=1))[0]
    px = np.array([xs[np.argmax(np.where(zone[r], shear[r], -np.inf))] for r in rows])
    pos, dip, slope = fit_line(depth[rows], px)
    return {"x": pos, "dip": dip, "slope": slope, "depth": depth, "x_axis": xs, "zone": zone, "rows": rows}


def _envelope(image: np.ndarray) -> np.ndarray:
    from scipy.ndimage import gaussian_filter

    return gaussian_filter(np.abs(image), 2.0)


def image_fault(image: xr.DataArray, dem: dict, search_width: float = SEARCH_WIDTH) -> dict:
    """The apparent fault in an image ``(z, x)`` near the DEM fault line."""
    img = np.asarray(image.values, dtype=float)
    zs = np.asarray(image["z"].values, dtype=float)
    xs = np.asarray(image["x"].values, dtype=float)
    env = _envelope(img)
    change = np.abs(np.gradient(env, xs, axis=1))
    depth_lo = float(dem["depth"][dem["rows"]].min()) if dem["rows"].size else math.inf
    depth_hi = float(dem["depth"][dem["rows"]].max()) if dem["rows"].size else -math.inf
    zm = float(np.mean(dem["depth"][dem["rows"]])) if dem["rows"].size else math.nan
    pz, px, pw = [], [], []
    for r in np.where((zs >= depth_lo) & (zs <= depth_hi))[0]:
        x_dem = dem["x"] + dem["slope"] * (zs[r] - zm)
        window = np.abs(xs - x_dem) <= search_width
        if not window.any():
            continue
        i = int(np.argmax(np.where(window, change[r], -np.inf)))
        pz.append(zs[r])
        px.append(xs[i])
        pw.append(change[r, i])
    pos, dip, slope = fit_line(np.array(pz), np.array(px), np.array(pw) if pw and np.sum(pw) > 0 else None)
    if math.isfinite(slope) and math.isfinite(dem["slope"]) and np.array(pz).size:
        # position at the DEM fault's mid-depth, for a like-for-like comparison
        pos = pos + slope * (zm - float(np.average(pz, weights=pw if np.sum(pw) > 0 else None)))
    return {"x": pos, "dip": dip, "slope": slope, "rows": len(pz)}


def marker_interfaces(scene) -> list[float]:
    """Depths below the initial surface of the interfaces between layers of different impedance."""
    out = []
    for lower, upper in zip(scene.layers[:-1], scene.layers[1:], strict=True):
        a, b = scene.materials[lower.material], scene.materials[upper.material]
        if not math.isclose(a.vp0 * a.rho0, b.vp0 * b.rho0):
            out.append(scene.domain.height - lower.top)
    return out


def dimming(image: xr.DataArray, dem: dict, strain_depth_zone, interfaces: Sequence[float], throw: float, scene):
    """Dimming ``1 - A_zone / A_outside`` of each marker interface (see the module docstring)."""
    img = np.asarray(image.values, dtype=float)
    zs = np.asarray(image["z"].values, dtype=float)
    xs = np.asarray(image["x"].values, dtype=float)
    env = _envelope(img)
    zone_depth, zone_x, zone = strain_depth_zone
    zm = float(np.mean(dem["depth"][dem["rows"]])) if dem["rows"].size else math.nan
    side = 1.0 if scene.fault.dip_direction == "right" else -1.0
    sense = 1.0 if scene.fault.direction == "normal" else -1.0
    out = []
    for depth in interfaces:
        vals_in, vals_out = [], []
        for i, x in enumerate(xs):
            x_dem = dem["x"] + dem["slope"] * (depth - zm)
            hanging = side * (x - x_dem) > 0
            d = depth + (sense * throw if hanging else 0.0)
            r = int(np.argmin(np.abs(zs - d)))
            if abs(zs[r] - d) > (zs[1] - zs[0]):
                continue
            # the strain-grid cell under this image node
            zr = int(np.argmin(np.abs(zone_depth - d)))
            zc = int(np.argmin(np.abs(zone_x - x)))
            band = slice(max(r - 2, 0), r + 3)
            amp = float(env[band, i].max())
            if zone[zr, zc]:
                vals_in.append(amp)
            elif abs(x - x_dem) <= SEARCH_WIDTH:
                vals_out.append(amp)
        if vals_in and vals_out and np.mean(vals_out) > 0:
            out.append(1.0 - float(np.mean(vals_in)) / float(np.mean(vals_out)))
        else:
            out.append(math.nan)
    return out


def build_image_ensemble(scene, images: Sequence[xr.Dataset], strains: Sequence[xr.Dataset]) -> xr.Dataset:
    """Statistics and fault metrics of the images of an ensemble (one image per realization).

    Raises
    ------
    ValueError
        Images on different grids or throws, or a strain grid without the images' throw.
    """
    ref = images[0]
    for k, ds in enumerate(images[1:], start=1):
        for coord in ("throw", "z", "x"):
            if ds[coord].shape != ref[coord].shape or not np.allclose(ds[coord].values, ref[coord].values):
                raise ValueError(f"image {k}: coordinate '{coord}' differs from image 0's")
    stack = np.stack([np.asarray(ds["image"].values, dtype=float) for ds in images])  # (r, throw, z, x)
    n = stack.shape[0]
    mean = stack.mean(axis=0)
    std = stack.std(axis=0, ddof=1) if n > 1 else np.zeros_like(mean)
    throw = float(ref["throw"].values[0])
    height = scene.domain.height
    threshold = scene.ensemble.threshold_max_shear_strain
    interfaces = marker_interfaces(scene)
    metrics = {k: [] for k in ("x_dem", "dip_dem", "x_image", "dip_image", "rows", "slope_dem", "slope_image", "zm")}
    dims_list = []
    for ds, strain in zip(images, strains, strict=True):
        dem = dem_fault(strain, throw, height, threshold)
        img = ds["image"].isel(throw=0)
        app = image_fault(img, dem)
        metrics["x_dem"].append(dem["x"])
        metrics["dip_dem"].append(dem["dip"])
        metrics["x_image"].append(app["x"])
        metrics["dip_image"].append(app["dip"])
        metrics["rows"].append(app["rows"])
        metrics["slope_dem"].append(dem["slope"])
        metrics["slope_image"].append(app["slope"])
        metrics["zm"].append(float(np.mean(dem["depth"][dem["rows"]])) if dem["rows"].size else math.nan)
        dims_list.append(dimming(img, dem, (dem["depth"], dem["x_axis"], dem["zone"]), interfaces, throw, scene))
    real = np.arange(n, dtype=np.int32)
    seeds = [int(ds.attrs.get("seed", -1)) for ds in images]
    cube = ("throw", "z", "x")

    def a(units: str, long_name: str, **kw) -> dict:
        return {"units": units, "long_name": long_name, **kw}

    out = xr.Dataset(
        {
            "image": (
                ("realization", *cube),
                stack.astype(np.float32),
                a("1", "reverse-time migrated image of each realization (image.nc)"),
            ),
            "image_mean": (
                cube,
                mean.astype(np.float32),
                a("1", "mean image over realizations", cell_methods="realization: mean"),
            ),
            "image_std": (
                cube,
                std.astype(np.float32),
                a(
                    "1",
                    "standard deviation of the image over realizations (ddof = 1; 0 for one realization)",
                    cell_methods="realization: standard_deviation",
                ),
            ),
            "fault_x_dem": (
                ("realization",),
                np.array(metrics["x_dem"]),
                a("m", "DEM fault x at the mid-depth of the fault zone (strain grid)"),
            ),
            "fault_dip_dem": (
                ("realization",),
                np.array(metrics["dip_dem"]),
                a("degree", "DEM fault dip (strain grid)"),
            ),
            "fault_x_image": (
                ("realization",),
                np.array(metrics["x_image"]),
                a("m", "apparent fault x in the image at the same depth"),
            ),
            "fault_dip_image": (
                ("realization",),
                np.array(metrics["dip_image"]),
                a("degree", "apparent fault dip in the image"),
            ),
            "fault_x_error": (
                ("realization",),
                np.array(metrics["x_image"]) - np.array(metrics["x_dem"]),
                a("m", "apparent minus DEM fault x"),
            ),
            "fault_dip_error": (
                ("realization",),
                np.array(metrics["dip_image"]) - np.array(metrics["dip_dem"]),
                a("degree", "apparent minus DEM fault dip"),
            ),
            "fault_depth": (
                ("realization",),
                np.array(metrics["zm"]),
                a("m", "mid-depth of the DEM fault zone, where the fault x are taken", positive="down"),
            ),
            "fault_slope_dem": (
                ("realization",),
                np.array(metrics["slope_dem"]),
                a("1", "dx / d(depth) of the DEM fault line"),
            ),
            "fault_slope_image": (
                ("realization",),
                np.array(metrics["slope_image"]),
                a("1", "dx / d(depth) of the apparent fault line in the image"),
            ),
            "fault_rows_picked": (
                ("realization",),
                np.array(metrics["rows"], dtype=np.int32),
                a("count", "image rows that located the apparent fault"),
            ),
            "dimming": (
                ("realization", "interface"),
                np.array(dims_list, dtype=float).reshape(n, len(interfaces)),
                a("1", "amplitude dimming of a marker reflector in the fault zone: 1 - A_zone / A_outside"),
            ),
            "seed": (("realization",), np.array(seeds, dtype=np.int64), a("1", "random seed of the realization")),
        },
        coords={
            "realization": ("realization", real, a("1", "realization index")),
            "interface": ("interface", np.arange(len(interfaces), dtype=np.int32), a("1", "marker reflector index")),
            "interface_depth": (
                "interface",
                np.array(interfaces, dtype=float),
                a("m", "footwall depth of the marker reflector", positive="down"),
            ),
            "throw": ref["throw"],
            "z": ref["z"],
            "x": ref["x"],
        },
    )
    out.attrs.update(
        {
            "n_realizations": n,
            "fault_metric_method": "DEM: line fit to the row-wise max shear strain above the threshold; image: "
            "line fit to the row-wise strongest lateral change of the image envelope within search_width",
            "search_width": SEARCH_WIDTH,
            "max_shear_strain_threshold": threshold,
            "marker_reflectors": len(interfaces),
            "marker_reflectors_note": "interfaces between layers of different vp0 * rho0"
            + ("; none in this scene" if not interfaces else ""),
        }
    )
    return out


def _run(args: argparse.Namespace) -> None:
    from pipeline.config import ConfigError, load_scene
    from pipeline.io import InputError, VarSpec, read_dataset, write_dataset

    scene = load_scene(args.scene)
    if len(args.images) != len(args.strains):
        raise ConfigError(f"--images gives {len(args.images)} files, --strains {len(args.strains)}")
    images = [read_dataset(p, {"image": VarSpec("1", ("throw", "z", "x"))}) for p in args.images]
    strains = [
        read_dataset(p, {"max_shear_strain": VarSpec("1", ("throw", "z", "x"), allow_nan=True)}) for p in args.strains
    ]
    try:
        ds = build_image_ensemble(scene, images, strains)
    except ValueError as exc:
        raise InputError(f"{args.images[0]}: {exc}") from None
    write_dataset(ds, args.out, stage="image_ensemble", scene=scene, inputs=[*args.images, *args.strains])


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m pipeline.image.ensemble``."""
    from pipeline.cli import stage_entry

    parser = argparse.ArgumentParser(prog="pipeline.image.ensemble", description=__doc__.splitlines()[0])
    parser.add_argument("--scene", required=True, help="scene YAML file")
    parser.add_argument("--images", nargs="+", required=True, help="image.nc of every realization")
    parser.add_argument("--strains", nargs="+", required=True, help="strain.nc of every realization, same order")
    parser.add_argument("--out", required=True, help="image_ensemble.nc")
    return stage_entry(_run, parser, argv)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
