"""Stage ``rockphys``: P and S velocity and density from gridded volumetric strain.

Recipe (docs/design.md §4.3, the paper's quadratic law)::

    python -m pipeline.rockphys --scene S.yaml --input strain.nc --out model.nc

1. ``e = volumetric_strain`` of every rock cell is clamped to ``[-1, 1]``, the range of the
   paper's law; cells outside it are counted per throw (``volumetric_strain_clamped_count``,
   split into below / above in ``clamped_low_count`` / ``clamped_high_count``) and in total
   (global attributes ``clamped_cells``, ``clamped_cells_low``, ``clamped_cells_high``).
2. ``Vp = Vp0 (-0.25 e^2 - 0.5 e + 1)`` for ``-1 <= e < 0`` and ``Vp0 (0.25 e^2 - 0.5 e + 1)``
   for ``0 <= e <= 1`` with ``Vp0`` of the cell's dominant material
   (:func:`vp_paper_quadratic`): continuous with slope ``-0.5 Vp0`` at 0 from both sides,
   ``1.25 Vp0`` at ``e = -1`` and ``0.75 Vp0`` at ``e = 1``. ``Vs = Vp / sqrt(3)``.
3. Density, ``rockphys.density_law``:

   * ``mass_conservation`` (default): ``rho = rho0 / (1 + e)``. At ``e = -1`` the volume
     vanishes and the density is infinite, so the volume ratio ``J = 1 + e`` is capped
     below at ``MIN_VOLUME_RATIO = 0.5`` (``rho <= 2 rho0``; a granular rock cannot lose
     half its volume, so any such cell is an artefact); capped cells are counted per throw
     (``density_capped_count``) and in total (attribute ``density_capped_cells``).
   * ``gardner``: ``rho [g/cm3] = a Vp[m/s]^b`` (``rockphys.gardner.a``, ``.b``), written in
     kg/m3 (x 1000).
4. Cells without rock (``rock_mask == 0``) above the rock of their column (above the free
   surface) and in columns without rock are filled per ``rockphys.fill_above_surface``:
   ``air`` -> vp = vs = rho = 0; ``water`` -> vp 1500 m/s, vs 0, rho 1000 kg/m3; ``rock`` ->
   the undeformed top-layer material (vp0, vp0 / sqrt(3), and rho0, or Gardner's density of
   vp0 under ``gardner``). Cells without rock *below* the lowest rock cell of a column
   (a grid window reaching under the particles) take that lowest cell's values (a half-space
   below, never a hole of air), counted in ``extended_below_count``. ``rock_mask`` is copied
   unchanged: masked cells stay masked.

A rock cell with a NaN strain is refused (the grid stage fills rock cells); NaN strain
outside rock is ignored.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike, NDArray

from pipeline.config import ConfigError, Scene, load_scene
from pipeline.io import InputError, VarSpec, material_flags, read_dataset, write_dataset

log = logging.getLogger("pipeline.rockphys")

#: Smallest volume ratio 1 + e used by the mass-conservation density (rho <= rho0 / 0.5).
MIN_VOLUME_RATIO = 0.5
#: Fill values above the free surface: (vp [m/s], vs [m/s], rho [kg/m3]).
WATER = (1500.0, 0.0, 1000.0)
AIR = (0.0, 0.0, 0.0)
STRAIN_LIMITS = (-1.0, 1.0)

STRAIN_REQUIRED = {
    "throw": VarSpec("m", ("throw",)),
    "x": VarSpec("m", ("x",)),
    "z": VarSpec("m", ("z",)),
    "volumetric_strain": VarSpec("1", ("throw", "z", "x"), allow_nan=True),
    "material": VarSpec(None, ("throw", "z", "x")),
    "rock_mask": VarSpec(None, ("throw", "z", "x")),
}


def vp_paper_quadratic(e: ArrayLike, vp0: ArrayLike) -> NDArray[np.float64]:
    """The paper's quadratic P velocity law.

    Parameters
    ----------
    e : array_like
        Relative volumetric strain, within ``[-1, 1]`` (clamp first: see :func:`clamp_strain`).
    vp0 : array_like
        Reference P velocity of the undeformed material [m/s] (broadcast with ``e``).

    Returns
    -------
    ndarray
        ``vp0 (-0.25 e^2 - 0.5 e + 1)`` for ``e < 0``, ``vp0 (0.25 e^2 - 0.5 e + 1)`` for
        ``e >= 0`` [m/s]; NaN where ``e`` is NaN.

    Raises
    ------
    ValueError
        If a finite ``e`` lies outside ``[-1, 1]``.
    """
    e = np.asarray(e, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        if ((e < -1.0) | (e > 1.0)).any():
            raise ValueError("strain outside [-1, 1]: clamp it first")
    quad = np.where(e < 0.0, -0.25, 0.25) * e * e
    return np.asarray(vp0, dtype=np.float64) * (quad - 0.5 * e + 1.0)


def vs_from_vp(vp: ArrayLike) -> NDArray[np.float64]:
    """Shear velocity ``Vs = Vp / sqrt(3)`` (Poisson ratio 1/4) [m/s]."""
    return np.asarray(vp, dtype=np.float64) / np.sqrt(3.0)


def clamp_strain(e: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
    """Clamp strain to the law's range ``[-1, 1]``.

    Parameters
    ----------
    e : array_like
        Volumetric strain (NaN passes through).

    Returns
    -------
    clamped : ndarray
        ``clip(e, -1, 1)``.
    low, high : ndarray of bool
        Where ``e < -1`` and where ``e > 1``.
    """
    e = np.asarray(e, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        low = e < STRAIN_LIMITS[0]
        high = e > STRAIN_LIMITS[1]
    return np.clip(e, *STRAIN_LIMITS), low, high


def density_mass_conservation(
    e: ArrayLike, rho0: ArrayLike, min_volume_ratio: float = MIN_VOLUME_RATIO
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Density of a deformed cell of fixed mass: ``rho0 / max(1 + e, min_volume_ratio)``.

    Parameters
    ----------
    e : array_like
        Volumetric strain.
    rho0 : array_like
        Undeformed bulk density [kg/m3].
    min_volume_ratio : float
        Cap of the volume ratio ``J = 1 + e`` from below (guards ``e -> -1``).

    Returns
    -------
    rho : ndarray
        Density [kg/m3].
    capped : ndarray of bool
        Where ``1 + e < min_volume_ratio`` (the cap applied).
    """
    if not 0.0 < min_volume_ratio <= 1.0:
        raise ValueError(f"min_volume_ratio must be in (0, 1], got {min_volume_ratio}")
    j = 1.0 + np.asarray(e, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        capped = j < min_volume_ratio
    return np.asarray(rho0, dtype=np.float64) / np.where(capped, min_volume_ratio, j), capped


def density_gardner(vp: ArrayLike, a: float, b: float) -> NDArray[np.float64]:
    """Gardner's law ``rho [g/cm3] = a Vp[m/s]^b``, returned in kg/m3.

    Parameters
    ----------
    vp : array_like
        P velocity [m/s].
    a, b : float
        Gardner coefficients (0.31 and 0.25 for Vp in m/s).

    Returns
    -------
    ndarray
        Density [kg/m3].
    """
    return 1000.0 * a * np.power(np.asarray(vp, dtype=np.float64), b)


@dataclass
class ModelFields:
    """Velocity and density of one or more throws (arrays shaped like the strain)."""

    vp: NDArray[np.float64]
    vs: NDArray[np.float64]
    rho: NDArray[np.float64]
    clamped_low: NDArray[np.bool_]
    clamped_high: NDArray[np.bool_]
    density_capped: NDArray[np.bool_]
    extended_below: NDArray[np.bool_]


def fill_values(scene: Scene) -> tuple[float, float, float]:
    """(vp, vs, rho) filled into cells without rock, per ``rockphys.fill_above_surface``."""
    mode = scene.rockphys.fill_above_surface
    if mode == "air":
        return AIR
    if mode == "water":
        return WATER
    if mode == "rock":
        top = scene.materials[scene.layers[-1].material]
        vp = top.vp0
        rho = top.rho0
        if scene.rockphys.density_law == "gardner":
            rho = float(density_gardner(vp, scene.rockphys.gardner_a, scene.rockphys.gardner_b))
        return (vp, float(vs_from_vp(vp)), rho)
    raise ConfigError(f"rockphys.fill_above_surface: unknown fill '{mode}'")


def rock_properties(
    strain: NDArray[np.float64],
    material: NDArray[np.integer],
    rock_mask: NDArray[np.integer],
    scene: Scene,
) -> ModelFields:
    """Vp, Vs and density of gridded cells (the stage's physics, arrays in and out).

    Parameters
    ----------
    strain : ndarray
        Volumetric strain per cell (NaN allowed only where ``rock_mask == 0``).
    material : ndarray of int
        Dominant material index per cell (ignored where ``rock_mask == 0``).
    rock_mask : ndarray of int
        1 rock, 0 no rock.
    scene : Scene
        Materials (vp0, rho0) and the ``rockphys`` choices.

    Returns
    -------
    ModelFields
        Fields and the boolean maps of clamped and density-capped rock cells.

    Raises
    ------
    ValueError
        A rock cell has a NaN strain or a material index outside the scene's materials.
    """
    rp = scene.rockphys
    if rp.vp_law != "paper_quadratic":
        raise ConfigError(f"rockphys.vp_law: unknown law '{rp.vp_law}'")
    rock = np.asarray(rock_mask) == 1
    mats = list(scene.materials.values())
    mat = np.where(rock, material, 0).astype(np.int64)
    if rock.any() and (mat[rock].min() < 0 or mat[rock].max() >= len(mats)):
        raise ValueError(f"material index outside 0..{len(mats) - 1} in a rock cell")
    if np.isnan(np.asarray(strain)[rock]).any():
        raise ValueError(f"{int(np.isnan(strain[rock]).sum())} rock cell(s) have a NaN strain")
    e = np.where(rock, strain, 0.0)
    e_c, low, high = clamp_strain(e)
    vp0 = np.array([m.vp0 for m in mats])[mat]
    rho0 = np.array([m.rho0 for m in mats])[mat]
    vp = vp_paper_quadratic(e_c, vp0)
    vs = vs_from_vp(vp)
    if rp.density_law == "mass_conservation":
        rho, capped = density_mass_conservation(e_c, rho0, rp.min_volume_ratio)
    elif rp.density_law == "gardner":
        rho, capped = density_gardner(vp, rp.gardner_a, rp.gardner_b), np.zeros(e.shape, bool)
    else:
        raise ConfigError(f"rockphys.density_law: unknown law '{rp.density_law}'")
    fvp, fvs, frho = fill_values(scene)
    below, lowest = below_rock(rock)
    out = []
    for field, fill in ((vp, fvp), (vs, fvs), (rho, frho)):
        field = np.where(rock, field, fill)
        base = np.take_along_axis(field, lowest, axis=-2)  # the lowest rock cell of each column
        out.append(np.where(below, base, field))
    return ModelFields(*out, low & rock, high & rock, capped & rock, below)


def below_rock(rock: NDArray[np.bool_]) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
    """Cells below the lowest rock cell of their column (``z`` is the second-last axis).

    Parameters
    ----------
    rock : ndarray of bool, shape (..., nz, nx)
        Rock cells; ``z`` increases with the index along axis -2.

    Returns
    -------
    below : ndarray of bool, shape (..., nz, nx)
        Non-rock cells under the lowest rock cell of a column that has rock.
    lowest : ndarray of int64, shape (..., 1, nx)
        Index of each column's lowest rock cell (0 where a column has none).
    """
    rock = np.asarray(rock, dtype=bool)
    lowest = np.argmax(rock, axis=-2)[..., None, :]
    has = rock.any(axis=-2)[..., None, :]
    iz = np.arange(rock.shape[-2]).reshape((rock.shape[-2], 1))
    return has & (iz < lowest), lowest


def compute_model(strain: xr.Dataset, scene: Scene, source: str = "strain.nc") -> xr.Dataset:
    """The ``model.nc`` dataset of a ``strain.nc`` dataset (the stage, in memory).

    Parameters
    ----------
    strain : xarray.Dataset
        Follows the ``strain.nc`` contract.
    scene : Scene
        Materials and ``rockphys`` choices.
    source : str
        Name of the input for error messages.

    Returns
    -------
    xarray.Dataset
        ``vp``, ``vs``, ``rho``, ``rock_mask``, ``material`` and the clamping / capping counts.

    Raises
    ------
    InputError
        Material names differ from the scene's, or a rock cell has a NaN strain.
    """
    names = " ".join(scene.material_names)
    if strain.attrs.get("material_names", names) != names:
        raise InputError(
            f"{source}: material_names '{strain.attrs.get('material_names')}' differ from the scene's '{names}'"
        )
    try:
        f = rock_properties(
            strain["volumetric_strain"].values, strain["material"].values, strain["rock_mask"].values, scene
        )
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise InputError(f"{source}: variable 'volumetric_strain'/'material': {exc}") from None
    count = {
        "low": f.clamped_low.sum(axis=(1, 2)).astype(np.int64),
        "high": f.clamped_high.sum(axis=(1, 2)).astype(np.int64),
        "capped": f.density_capped.sum(axis=(1, 2)).astype(np.int64),
        "below": f.extended_below.sum(axis=(1, 2)).astype(np.int64),
    }
    clamped = count["low"] + count["high"]
    rock_cells = (np.asarray(strain["rock_mask"].values) == 1).sum(axis=(1, 2)).astype(np.int64)
    with np.errstate(invalid="ignore", divide="ignore"):
        clamped_fraction = np.where(rock_cells > 0, clamped / np.maximum(rock_cells, 1), np.nan)
    dims = ("throw", "z", "x")
    rp = scene.rockphys
    fill = rp.fill_above_surface
    rho_name = (
        "density by mass conservation rho0/(1+e)"
        if rp.density_law == "mass_conservation"
        else "density by Gardner's law"
    )
    ds = xr.Dataset(
        {
            "vp": (
                dims,
                f.vp,
                {
                    "units": "m s-1",
                    "long_name": "P-wave velocity (paper quadratic law of eps_v)",
                    "comment": f"cells without rock above the surface: {fill}; below the rock: lowest rock cell",
                },
            ),
            "vs": (
                dims,
                f.vs,
                {
                    "units": "m s-1",
                    "long_name": "S-wave velocity Vp/sqrt(3)",
                    "comment": f"cells without rock above the surface: {fill}; below the rock: lowest rock cell",
                },
            ),
            "rho": (
                dims,
                f.rho,
                {
                    "units": "kg m-3",
                    "long_name": rho_name,
                    "comment": f"cells without rock above the surface: {fill}; below the rock: lowest rock cell",
                },
            ),
            "rock_mask": (
                dims,
                strain["rock_mask"].values.astype(np.int8),
                {
                    "units": "1",
                    "long_name": "rock mask (1 rock, 0 no rock), copied from strain.nc",
                    "flag_values": np.array([0, 1], dtype=np.int8),
                    "flag_meanings": "no_rock rock",
                },
            ),
            "material": (
                dims,
                strain["material"].values.astype(np.int32),
                {
                    "units": "1",
                    "long_name": "dominant material index (-1 outside rock)",
                    **material_flags(scene.material_names, outside_rock=True),
                },
            ),
            "volumetric_strain_clamped_count": (
                ("throw",),
                clamped,
                {
                    "units": "count",
                    "long_name": "rock cells with volumetric strain outside [-1, 1], clamped",
                },
            ),
            "volumetric_strain_clamped_fraction": (
                ("throw",),
                clamped_fraction,
                {
                    "units": "1",
                    "long_name": "fraction of the rock cells whose volumetric strain is outside [-1, 1], clamped",
                },
            ),
            "clamped_low_count": (
                ("throw",),
                count["low"],
                {
                    "units": "count",
                    "long_name": "rock cells with volumetric strain below -1, clamped",
                },
            ),
            "clamped_high_count": (
                ("throw",),
                count["high"],
                {
                    "units": "count",
                    "long_name": "rock cells with volumetric strain above 1, clamped",
                },
            ),
            "density_capped_count": (
                ("throw",),
                count["capped"],
                {
                    "units": "count",
                    "long_name": f"rock cells with 1 + eps_v below {rp.min_volume_ratio}, density capped",
                },
            ),
            "extended_below_count": (
                ("throw",),
                count["below"],
                {
                    "units": "count",
                    "long_name": "cells without rock below a column's rock, given its lowest rock cell's values",
                },
            ),
        },
        coords={name: (name, strain[name].values, dict(strain[name].attrs)) for name in ("throw", "z", "x")},
        attrs={
            "material_names": names,
            "vp_law": rp.vp_law,
            "density_law": rp.density_law,
            "fill_above_surface": fill,
            "clamped_cells": int(clamped.sum()),
            "clamped_cells_low": int(count["low"].sum()),
            "clamped_cells_high": int(count["high"].sum()),
            "density_capped_cells": int(count["capped"].sum()),
            "min_volume_ratio": rp.min_volume_ratio,
        },
    )
    if rp.density_law == "gardner":
        ds.attrs["gardner_a"] = rp.gardner_a
        ds.attrs["gardner_b"] = rp.gardner_b
    return ds


def run(args: argparse.Namespace) -> Path:
    """Do the stage for parsed command-line arguments.

    Parameters
    ----------
    args : argparse.Namespace
        ``scene``, ``input`` and ``out``.

    Returns
    -------
    Path
        The written ``model.nc``.
    """
    scene = load_scene(args.scene)
    strain = read_dataset(args.input, STRAIN_REQUIRED, scene=scene)
    ds = compute_model(strain, scene, source=str(args.input))
    if ds.attrs["clamped_cells"] or ds.attrs["density_capped_cells"]:
        log.warning(
            "%d cell(s) clamped to [-1, 1], %d density-capped",
            ds.attrs["clamped_cells"],
            ds.attrs["density_capped_cells"],
        )
    realization = strain.attrs.get("realization")
    return write_dataset(
        ds,
        args.out,
        stage="rockphys",
        scene=scene,
        realization=int(realization) if realization is not None else None,
        seed=int(strain.attrs["seed"]) if "seed" in strain.attrs else None,
        inputs=[args.input],
    )


def build_parser() -> argparse.ArgumentParser:
    """Command-line parser of the stage."""
    from pipeline.cli import stage_parser

    parser = stage_parser("rockphys", "Vp, Vs and density from the gridded strain of strain.nc.")
    parser.add_argument("--input", required=True, help="strain.nc from the grid stage")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: ``python -m pipeline.rockphys --scene S.yaml --input strain.nc --out model.nc``.

    Parameters
    ----------
    argv : sequence of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 on success, 2 on bad input (one line on stderr, nothing written).
    """
    from pipeline.cli import stage_entry

    return stage_entry(run, build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
