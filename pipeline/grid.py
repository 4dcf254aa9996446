"""Stage ``grid``: per-particle finite strain of ``dem.nc`` gridded into ``strain.nc``.

Recipe (docs/design.md §4.2)::

    python -m pipeline.grid --scene S.yaml --input dem.nc --out strain.nc [--plot DIR]

1. Reference neighbourhoods in the throw-0 (settled) positions: neighbours ``j`` of ``i``
   with ``|X_j - X_i| <= 1.2 (R_i + R_j)`` (:func:`pipeline.strain.reference_neighbourhood`).
2. For every saved throw, the best-fit deformation gradient ``F`` of each particle
   (least squares on relative positions, O'Sullivan et al. 2003), ``eps_v = det F - 1`` and
   the maximum Green-Lagrange shear strain; degenerate neighbourhoods give NaN
   (:func:`pipeline.strain.particle_strain`).
3. Area-weighted averaging onto the scene's grid (``grid.spacing``, ``grid.window``; cell
   centres), with the *exact* area of each disc inside each cell
   (:func:`pipeline.strain.disc_cell_weights`): a cell value is
   ``sum_p a_pc v_p / sum_p a_pc`` over the particles with a valid strain; the solid
   fraction is ``sum_p a_pc / h^2`` over all particles (overlapping discs count twice, so it
   integrates exactly to the total disc area inside the window).
4. Rock mask: a cell is rock when its centre lies between the lowest and the highest disc
   point of its column (the deformed free surface, :func:`pipeline.strain.column_extent`)
   and at most half of it is open. Open space is what lies farther than
   ``OPENING_GAP_FACTOR R_min`` (half the smallest radius) from every disc inside the
   assembly (:func:`pipeline.strain.opening_fraction`): the pores of a dense packing are
   smaller, a crack that particles have opened is wider. A mostly open cell inside the
   assembly (an open crack, a gap the hanging wall has left) is no rock: its strains are
   NaN, and the rock-physics stage gives it the scene's fill (``rockphys.fill_above_surface``,
   air or water) like the space above the surface; ``open_fraction`` and ``open_cells`` record
   it per throw. The strain of the rock cells along the walls of an opening is the strain of
   the particles there, whose reference neighbourhoods straddle it: their best-fit
   deformation gradient includes the opening as dilation, so the walls carry a large
   positive ``eps_v`` over about one neighbourhood (two to three radii).
   Rock cells without any valid-strain particle area take the value of the nearest cell
   that has one (counted per throw in ``filled_cells``).
5. Dominant material and marker band per cell by overlapped area. Marker bands are the
   paper's artificial layering: ``floor(z_initial / (domain.height / n_bands))``,
   ``n_bands = 10`` by default (``--marker-bands``).
"""

from __future__ import annotations

import argparse
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr
from numpy.typing import NDArray
from scipy import ndimage

from pipeline import strain as sk
from pipeline.config import Scene, load_scene
from pipeline.io import InputError, VarSpec, material_flags, read_dataset, write_dataset

log = logging.getLogger("pipeline.grid")

DEFAULT_MARKER_BANDS = 10
#: corner evaluations per chunk of particles in the overlap kernel (bounds memory)
_CHUNK_CORNERS = 4_000_000
#: A cell inside the assembly that is more open than this is an opening, not rock.
MAX_OPEN_FRACTION = 0.5

DEM_REQUIRED = {
    "throw": VarSpec("m", ("throw",)),
    "x": VarSpec("m", ("throw", "particle")),
    "z": VarSpec("m", ("throw", "particle")),
    "radius": VarSpec("m", ("particle",)),
    "material": VarSpec(None, ("particle",)),
}


@dataclass(frozen=True)
class GridSpec:
    """A regular grid of square cells.

    Attributes
    ----------
    x_min, z_min : float
        Lower-left corner [m].
    spacing : float
        Cell size [m].
    nx, nz : int
        Number of cells along x and z.
    """

    x_min: float
    z_min: float
    spacing: float
    nx: int
    nz: int

    @classmethod
    def from_scene(cls, scene: Scene) -> GridSpec:
        """The scene's grid: ``grid.window`` covered by cells of ``grid.spacing``.

        The cells start at ``(x_min, z_min)``; their number along each axis is
        ``ceil(extent / spacing)`` (to 1e-6 of a cell), so a window that is not a whole number
        of cells is extended by less than one cell at ``x_max`` / ``z_max``.
        """
        w, h = scene.grid.window, scene.grid.spacing
        counts = []
        for lo, hi in ((w.x_min, w.x_max), (w.z_min, w.z_max)):
            counts.append(max(1, int(np.ceil((hi - lo) / h - 1e-6))))
        return cls(float(w.x_min), float(w.z_min), float(h), counts[0], counts[1])

    @property
    def x(self) -> NDArray[np.float64]:
        """Cell-centre x coordinates [m]."""
        return self.x_min + (np.arange(self.nx) + 0.5) * self.spacing

    @property
    def z(self) -> NDArray[np.float64]:
        """Cell-centre z coordinates [m] (height above the model base)."""
        return self.z_min + (np.arange(self.nz) + 0.5) * self.spacing


@dataclass(frozen=True)
class StrainOptions:
    """Numerical choices of the strain stage (documented defaults).

    Attributes
    ----------
    neighbour_factor : float
        Reference neighbours satisfy ``|dX| <= factor (R_i + R_j)``.
    min_neighbours : int
        Fewer neighbours flag the particle (NaN strain).
    min_isotropy : float
        ``lambda_min / lambda_max`` of the neighbourhood tensor below this flags it.
    marker_bands : int
        Number of equal initial-height marker bands over ``domain.height``.
    """

    neighbour_factor: float = sk.DEFAULT_NEIGHBOUR_FACTOR
    min_neighbours: int = sk.DEFAULT_MIN_NEIGHBOURS
    min_isotropy: float = sk.DEFAULT_MIN_ISOTROPY
    marker_bands: int = DEFAULT_MARKER_BANDS


@dataclass
class GriddedThrow:
    """Gridded fields of one throw.

    Attributes
    ----------
    volumetric_strain, max_shear_strain : ndarray, shape (nz, nx)
        Area-weighted strains (NaN outside rock).
    solid_fraction : ndarray, shape (nz, nx)
        Disc area in the cell over the cell area.
    material, marker_layer : ndarray of int32, shape (nz, nx)
        Dominant material and marker band by area (-1 outside rock).
    rock_mask : ndarray of int8, shape (nz, nx)
        1 rock, 0 no rock.
    free_surface : ndarray, shape (nx,)
        Highest disc point per column [m] (NaN where no disc).
    filled_cells : int
        Rock cells given the nearest valid cell's strain.
    open_fraction : ndarray, shape (nz, nx)
        Fraction of the cell that is open space inside the assembly.
    open_cells : int
        Cells inside the assembly that are more than half open (not rock).
    """

    volumetric_strain: NDArray[np.float64]
    max_shear_strain: NDArray[np.float64]
    solid_fraction: NDArray[np.float64]
    material: NDArray[np.int32]
    marker_layer: NDArray[np.int32]
    rock_mask: NDArray[np.int8]
    free_surface: NDArray[np.float64]  # (nx,)
    filled_cells: int
    open_fraction: NDArray[np.float64]
    open_cells: int


def marker_band(z_initial: NDArray[np.float64], height: float, bands: int) -> NDArray[np.int32]:
    """Index of the initial-height marker band of each particle.

    Parameters
    ----------
    z_initial : ndarray
        Height of each particle in the settled reference [m].
    height : float
        Domain height [m]; the bands are ``height / bands`` thick, band 0 at the base.
    bands : int
        Number of bands (>= 1).

    Returns
    -------
    ndarray of int32
        Band index in ``[0, bands - 1]``.
    """
    if bands < 1:
        raise ValueError(f"marker bands must be >= 1, got {bands}")
    idx = np.floor(np.asarray(z_initial) / (height / bands)).astype(np.int64)
    return np.clip(idx, 0, bands - 1).astype(np.int32)


def grid_particles(
    x: NDArray[np.float64],
    z: NDArray[np.float64],
    radius: NDArray[np.float64],
    material: NDArray[np.integer],
    marker: NDArray[np.integer],
    eps_v: NDArray[np.float64],
    gamma: NDArray[np.float64],
    grid: GridSpec,
    n_materials: int,
    n_markers: int,
    opening_gap: float | None = None,
) -> GriddedThrow:
    """Area-weighted averages of particle fields on the grid, with the rock mask.

    Parameters
    ----------
    x, z, radius : ndarray, shape (n,)
        Current disc centres and radii [m].
    material, marker : ndarray of int, shape (n,)
        Material index and marker band of each particle.
    eps_v, gamma : ndarray, shape (n,)
        Per-particle volumetric and maximum shear strain (NaN: no valid strain).
    grid : GridSpec
        Target grid.
    n_materials, n_markers : int
        Number of material indices and marker bands.
    opening_gap : float, optional
        Open space is farther than this from every disc [m] (default
        ``OPENING_GAP_FACTOR`` times the smallest radius); cells more than half open are no rock.

    Returns
    -------
    GriddedThrow
        Gridded fields; strains NaN and material / marker -1 outside rock.
    """
    ncell = grid.nx * grid.nz
    area_all = np.zeros(ncell)
    area_valid = np.zeros(ncell)
    sum_eps = np.zeros(ncell)
    sum_gam = np.zeros(ncell)
    area_mat = np.zeros(n_materials * ncell)
    area_mark = np.zeros(n_markers * ncell)
    k = int(np.ceil(2.0 * float(radius.max()) / grid.spacing)) + 1
    chunk = max(1, _CHUNK_CORNERS // (k + 1) ** 2)
    valid = np.isfinite(eps_v) & np.isfinite(gamma)
    eps0 = np.where(valid, eps_v, 0.0)
    gam0 = np.where(valid, gamma, 0.0)
    for start in range(0, x.size, chunk):
        sl = slice(start, start + chunk)
        cell, area = sk.disc_cell_weights(
            x[sl], z[sl], radius[sl], grid.x_min, grid.z_min, grid.spacing, grid.nx, grid.nz
        )
        keep = cell >= 0
        c = cell[keep]
        a = area[keep]
        rows = np.broadcast_to(np.arange(sl.start, sl.start + cell.shape[0])[:, None], cell.shape)[keep]
        area_all += np.bincount(c, a, ncell)
        av = a * valid[rows]
        area_valid += np.bincount(c, av, ncell)
        sum_eps += np.bincount(c, av * eps0[rows], ncell)
        sum_gam += np.bincount(c, av * gam0[rows], ncell)
        area_mat += np.bincount(material[rows].astype(np.int64) * ncell + c, a, n_materials * ncell)
        area_mark += np.bincount(marker[rows].astype(np.int64) * ncell + c, a, n_markers * ncell)

    shape = (grid.nz, grid.nx)
    with np.errstate(invalid="ignore", divide="ignore"):
        eps_cell = (sum_eps / area_valid).reshape(shape)
        gam_cell = (sum_gam / area_valid).reshape(shape)
    has_valid = (area_valid > 0).reshape(shape)
    has_area = (area_all > 0).reshape(shape)
    mat_cell = area_mat.reshape(n_materials, ncell).argmax(axis=0).reshape(shape).astype(np.int32)
    mark_cell = area_mark.reshape(n_markers, ncell).argmax(axis=0).reshape(shape).astype(np.int32)

    top, bottom = sk.column_extent(x, z, radius, grid.x_min, grid.spacing, grid.nx)
    zc = grid.z[:, None]
    gap = sk.OPENING_GAP_FACTOR * float(radius.min()) if opening_gap is None else float(opening_gap)
    open_fraction = sk.opening_fraction(x, z, radius, grid.x_min, grid.z_min, grid.spacing, grid.nx, grid.nz, gap)
    with np.errstate(invalid="ignore"):
        inside = (zc <= top[None, :]) & (zc >= bottom[None, :])
    opening = inside & (open_fraction > MAX_OPEN_FRACTION)
    rock = inside & ~opening

    filled = 0
    need = rock & ~has_valid
    if need.any() and has_valid.any():
        idx = ndimage.distance_transform_edt(~has_valid, return_distances=False, return_indices=True)
        eps_cell[need] = eps_cell[idx[0][need], idx[1][need]]
        gam_cell[need] = gam_cell[idx[0][need], idx[1][need]]
        filled = int(need.sum())
    need_area = rock & ~has_area
    if need_area.any() and has_area.any():
        idx = ndimage.distance_transform_edt(~has_area, return_distances=False, return_indices=True)
        mat_cell[need_area] = mat_cell[idx[0][need_area], idx[1][need_area]]
        mark_cell[need_area] = mark_cell[idx[0][need_area], idx[1][need_area]]

    eps_cell[~rock] = np.nan
    gam_cell[~rock] = np.nan
    mat_cell[~rock] = -1
    mark_cell[~rock] = -1
    return GriddedThrow(
        volumetric_strain=eps_cell,
        max_shear_strain=gam_cell,
        solid_fraction=(area_all / grid.spacing**2).reshape(shape),
        material=mat_cell,
        marker_layer=mark_cell,
        rock_mask=rock.astype(np.int8),
        free_surface=top,
        filled_cells=filled,
        open_fraction=open_fraction,
        open_cells=int(opening.sum()),
    )


def compute_strain(
    dem: xr.Dataset,
    scene: Scene,
    options: StrainOptions | None = None,
    source: str = "dem.nc",
) -> xr.Dataset:
    """Strain fields of every saved throw of a ``dem.nc`` dataset (the stage, in memory).

    Parameters
    ----------
    dem : xarray.Dataset
        Follows the ``dem.nc`` contract: ``throw`` (first 0), ``x``, ``z`` (throw, particle),
        ``radius``, ``material`` (particle), optionally ``z_initial``.
    scene : Scene
        Supplies the grid, domain height and material names.
    options : StrainOptions, optional
        Numerical choices (defaults documented in :class:`StrainOptions`).
    source : str
        Name of the input for error messages.

    Returns
    -------
    xarray.Dataset
        The ``strain.nc`` content (without provenance attributes).
    """
    opt = options or StrainOptions()
    grid = GridSpec.from_scene(scene)
    throws = np.asarray(dem["throw"].values, dtype=np.float64)
    if throws.size == 0 or throws[0] != 0.0:
        raise InputError(f"{source}: variable 'throw' must start with the reference throw 0")
    x_all = np.asarray(dem["x"].values, dtype=np.float64)
    z_all = np.asarray(dem["z"].values, dtype=np.float64)
    radius = np.asarray(dem["radius"].values, dtype=np.float64)
    material = np.asarray(dem["material"].values).astype(np.int64)
    names = scene.material_names
    if material.min() < 0 or material.max() >= len(names):
        raise InputError(f"{source}: variable 'material' holds indices outside 0..{len(names) - 1}")
    if (radius <= 0).any():
        raise InputError(f"{source}: variable 'radius' holds non-positive radii")
    z_init = np.asarray(dem["z_initial"].values) if "z_initial" in dem else z_all[0]
    marker = marker_band(z_init, scene.domain.height, opt.marker_bands)

    t0 = time.perf_counter()
    nb = sk.reference_neighbourhood(
        x_all[0], z_all[0], radius, opt.neighbour_factor, opt.min_neighbours, opt.min_isotropy
    )
    log.info(
        "neighbourhoods: %d particles, mean %.2f neighbours, %d flagged (%.2f s)",
        radius.size,
        nb.count.mean(),
        int((nb.flag != 0).sum()),
        time.perf_counter() - t0,
    )

    nt = throws.size
    shape3 = (nt, grid.nz, grid.nx)
    out = {
        "volumetric_strain": np.empty(shape3),
        "max_shear_strain": np.empty(shape3),
        "solid_fraction": np.empty(shape3),
        "material": np.empty(shape3, dtype=np.int32),
        "marker_layer": np.empty(shape3, dtype=np.int32),
        "rock_mask": np.empty(shape3, dtype=np.int8),
        "open_fraction": np.empty(shape3),
    }
    free_surface = np.empty((nt, grid.nx))
    flagged = np.empty(nt, dtype=np.int64)
    filled = np.empty(nt, dtype=np.int64)
    opened = np.empty(nt, dtype=np.int64)
    for t in range(nt):
        t1 = time.perf_counter()
        eps_p, gam_p, flag = sk.particle_strain(nb, x_all[0], z_all[0], x_all[t], z_all[t])
        g = grid_particles(
            x_all[t], z_all[t], radius, material, marker, eps_p, gam_p, grid, len(names), opt.marker_bands
        )
        for key in out:
            out[key][t] = getattr(g, key)
        free_surface[t] = g.free_surface
        flagged[t] = int((flag != sk.FLAG_OK).sum())
        filled[t] = g.filled_cells
        opened[t] = g.open_cells
        log.info(
            "throw %g m: %d flagged particles, %d filled cells (%.2f s)",
            throws[t],
            flagged[t],
            filled[t],
            time.perf_counter() - t1,
        )

    ds = build_strain_dataset(out, free_surface, flagged, filled, throws, grid, scene, opt, nb)
    ds["open_cells"] = (
        ("throw",),
        opened,
        {
            "units": "count",
            "long_name": "cells inside the particle assembly more than half open (cracks, gaps): not rock",
        },
    )
    ds.attrs["opening_gap"] = sk.OPENING_GAP_FACTOR * float(radius.min())
    ds.attrs["max_open_fraction"] = MAX_OPEN_FRACTION
    return ds


def build_strain_dataset(
    fields: dict[str, np.ndarray],
    free_surface: np.ndarray,
    flagged: np.ndarray,
    filled: np.ndarray,
    throws: np.ndarray,
    grid: GridSpec,
    scene: Scene,
    opt: StrainOptions,
    nb: sk.Neighbourhood | None = None,
) -> xr.Dataset:
    """Assemble the ``strain.nc`` dataset with CF attributes on every variable.

    Parameters
    ----------
    fields : dict of ndarray, shape (throw, z, x)
        ``volumetric_strain``, ``max_shear_strain``, ``solid_fraction``, ``material``,
        ``marker_layer``, ``rock_mask``.
    free_surface : ndarray, shape (throw, x)
        Free-surface height per column [m].
    flagged, filled : ndarray of int, shape (throw,)
        Particles without valid strain; rock cells filled from the nearest valid cell.
    throws : ndarray
        Throw coordinate [m].
    grid : GridSpec
        The grid.
    scene : Scene
        For the material names.
    opt : StrainOptions
        Recorded as attributes.
    nb : Neighbourhood, optional
        Recorded neighbourhood statistics.

    Returns
    -------
    xarray.Dataset
        Dataset ready for :func:`pipeline.io.write_dataset`.
    """
    names = scene.material_names
    dims3 = ("throw", "z", "x")
    mat_attrs = {
        "units": "1",
        "long_name": "dominant material index by area (-1 outside rock)",
        **material_flags(names, outside_rock=True),
        "comment": "-1 marks cells without rock",
    }
    ds = xr.Dataset(
        {
            "volumetric_strain": (
                dims3,
                fields["volumetric_strain"],
                {
                    "units": "1",
                    "long_name": "relative volumetric strain det(F) - 1, area-weighted (NaN outside rock)",
                },
            ),
            "max_shear_strain": (
                dims3,
                fields["max_shear_strain"],
                {
                    "units": "1",
                    "long_name": "maximum Green-Lagrange shear strain sqrt(((Exx-Ezz)/2)^2+Exz^2), "
                    "area-weighted (NaN outside rock)",
                },
            ),
            "solid_fraction": (
                dims3,
                fields["solid_fraction"],
                {
                    "units": "1",
                    "long_name": "area of discs in the cell over the cell area (exact disc-cell overlap)",
                },
            ),
            "material": (dims3, fields["material"], mat_attrs),
            **(
                {
                    "open_fraction": (
                        dims3,
                        fields["open_fraction"],
                        {
                            "units": "1",
                            "long_name": "fraction of the cell farther than opening_gap from every disc, "
                            "inside the particle assembly",
                        },
                    )
                }
                if "open_fraction" in fields
                else {}
            ),
            "marker_layer": (
                dims3,
                fields["marker_layer"],
                {
                    "units": "1",
                    "long_name": "initial-height marker band index by area (-1 outside rock)",
                    "band_thickness": scene.domain.height / opt.marker_bands,
                    "comment": "band = floor(z_initial / band_thickness), 0 at the base",
                },
            ),
            "rock_mask": (
                dims3,
                fields["rock_mask"],
                {
                    "units": "1",
                    "long_name": "rock mask (1 rock, 0 above the free surface, outside the particles or open)",
                    "flag_values": np.array([0, 1], dtype=np.int8),
                    "flag_meanings": "no_rock rock",
                },
            ),
            "free_surface": (
                ("throw", "x"),
                free_surface,
                {
                    "units": "m",
                    "long_name": "height of the deformed free surface (highest disc point in the column)",
                    "positive": "up",
                },
            ),
            "flagged_particles": (
                ("throw",),
                flagged,
                {
                    "units": "count",
                    "long_name": "particles without a valid strain (degenerate or inverted neighbourhood)",
                },
            ),
            "filled_cells": (
                ("throw",),
                filled,
                {
                    "units": "count",
                    "long_name": "rock cells without valid-strain particle area, filled from the nearest cell",
                },
            ),
        },
        coords={
            "throw": ("throw", throws, {"units": "m", "long_name": "vertical fault throw"}),
            "z": (
                "z",
                grid.z,
                {
                    "units": "m",
                    "long_name": "height above the model base (cell centre)",
                    "positive": "up",
                    "axis": "Z",
                },
            ),
            "x": (
                "x",
                grid.x,
                {
                    "units": "m",
                    "long_name": "horizontal position (cell centre)",
                    "axis": "X",
                },
            ),
        },
        attrs={
            "material_names": " ".join(names),
            "grid_spacing": grid.spacing,
            "strain_method": "best-fit deformation gradient over reference neighbours "
            "(O'Sullivan et al. 2003); eps_v = det F - 1",
            "neighbour_factor": opt.neighbour_factor,
            "min_neighbours": opt.min_neighbours,
            "min_isotropy": opt.min_isotropy,
            "marker_bands": opt.marker_bands,
            "overlap_method": "exact disc-cell overlap area (closed form)",
        },
    )
    if nb is not None:
        ds.attrs["mean_neighbours"] = float(nb.count.mean())
    return ds


def dem_dataset(
    throws: Sequence[float] | np.ndarray,
    x: np.ndarray,
    z: np.ndarray,
    radius: np.ndarray,
    material: np.ndarray,
    z_initial: np.ndarray | None = None,
) -> xr.Dataset:
    """A minimal dataset following the ``dem.nc`` contract (synthetic inputs, tests, benchmarks).

    Parameters
    ----------
    throws : sequence of float
        Throw coordinate [m], starting with 0.
    x, z : ndarray, shape (throw, particle)
        Centres [m].
    radius : ndarray, shape (particle,)
        Radii [m].
    material : ndarray of int, shape (particle,)
        Material indices.
    z_initial : ndarray, shape (particle,), optional
        Reference heights [m] (default ``z[0]``).

    Returns
    -------
    xarray.Dataset
        With ``throw``, ``x``, ``z``, ``radius``, ``material``, ``z_initial`` and CF attributes.
    """
    z = np.asarray(z, dtype=np.float64)
    z_initial = z[0] if z_initial is None else np.asarray(z_initial, dtype=np.float64)
    pos = {"units": "m", "positive": "up"}
    return xr.Dataset(
        {
            "x": (("throw", "particle"), np.asarray(x, dtype=np.float64), {"units": "m", "long_name": "disc centre x"}),
            "z": (("throw", "particle"), z, {**pos, "long_name": "disc centre height"}),
            "radius": (("particle",), np.asarray(radius, dtype=np.float64), {"units": "m", "long_name": "disc radius"}),
            "material": (
                ("particle",),
                np.asarray(material, dtype=np.int32),
                {"units": "1", "long_name": "material index"},
            ),
            "z_initial": (
                ("particle",),
                z_initial,
                {**pos, "long_name": "disc centre height in the settled reference"},
            ),
        },
        coords={
            "throw": (
                "throw",
                np.asarray(throws, dtype=np.float64),
                {"units": "m", "long_name": "vertical fault throw"},
            )
        },
    )


def read_dem(path: str | Path, scene: Scene | None = None) -> xr.Dataset:
    """Read ``dem.nc`` with the checks the strain stage needs (``z_initial`` optional, in m).

    Given the ``scene``, the file must come from the same scene sections (the fault stage
    has checked the discs against the scene).
    """
    ds = read_dataset(path, DEM_REQUIRED, scene=scene)
    if "z_initial" in ds:
        units = ds["z_initial"].attrs.get("units")
        if units != "m" or ds["z_initial"].dims != ("particle",):
            raise InputError(
                f"{path}: variable 'z_initial' must be (particle,) in 'm', got {ds['z_initial'].dims} in '{units}'"
            )
        if not np.isfinite(ds["z_initial"].values).all():
            raise InputError(f"{path}: variable 'z_initial' holds NaN values, none allowed")
    return ds


# ------------------------------------------------------------------ fault band statistic


def fault_band_statistic(
    strain: xr.Dataset,
    scene: Scene,
    throw: float | None = None,
    half_width: float | None = None,
) -> dict[str, float]:
    """Strain inside against away from the fault band (the default-scene chain test).

    The band is the set of rock cells within ``half_width`` of the basement fault plane
    projected upward (through ``(fault.x0, 0)`` at ``fault.dip``); "away" is the rock cells
    farther than ``2 half_width`` from it.

    Parameters
    ----------
    strain : xarray.Dataset
        A ``strain.nc`` dataset.
    scene : Scene
        Supplies the fault geometry.
    throw : float, optional
        Throw to evaluate [m] (default: the largest).
    half_width : float, optional
        Band half-width [m] (default ``max(2 grid.spacing, 3 diameter_max)``).

    Returns
    -------
    dict
        ``band_abs_volumetric``, ``away_abs_volumetric``, ``band_shear``, ``away_shear``
        (mean |eps_v| and mean shear), their ratios ``ratio_volumetric``, ``ratio_shear``
        (inf when the away value is 0), cell counts and the throw and half-width used.
    """
    if half_width is None:
        half_width = max(2.0 * scene.grid.spacing, 3.0 * scene.particles.diameter_max)
    sel = strain.isel(throw=-1) if throw is None else strain.sel(throw=throw)
    f = scene.fault
    side = 1.0 if f.dip_direction == "right" else -1.0
    xx, zz = np.meshgrid(strain["x"].values, strain["z"].values)
    dist = np.abs(sk.fault_signed_distance(xx, zz, f.x0, f.dip, side))
    rock = sel["rock_mask"].values == 1
    band = rock & (dist <= half_width)
    away = rock & (dist > 2.0 * half_width)
    eps = np.abs(sel["volumetric_strain"].values)
    gam = sel["max_shear_strain"].values

    def ratio(a: float, b: float) -> float:
        if not (np.isfinite(a) and np.isfinite(b)):
            return float("nan")
        return float(a / b) if b > 0 else float("inf")

    def mean(values: np.ndarray) -> float:
        values = values[np.isfinite(values)]
        return float(values.mean()) if values.size else float("nan")

    res = {
        "throw": float(sel["throw"]),
        "half_width": float(half_width),
        "band_cells": int(band.sum()),
        "away_cells": int(away.sum()),
        "band_abs_volumetric": mean(eps[band]),
        "away_abs_volumetric": mean(eps[away]),
        "band_shear": mean(gam[band]),
        "away_shear": mean(gam[away]),
    }
    res["ratio_volumetric"] = ratio(res["band_abs_volumetric"], res["away_abs_volumetric"])
    res["ratio_shear"] = ratio(res["band_shear"], res["away_shear"])
    return res


def fault_band_statistic_from_dem(
    dem_path: str | Path,
    scene: Scene,
    throw: float | None = None,
    half_width: float | None = None,
) -> dict[str, float]:
    """Grid a ``dem.nc`` file and return :func:`fault_band_statistic` of the result."""
    strain = compute_strain(read_dem(dem_path), scene, source=str(dem_path))
    return fault_band_statistic(strain, scene, throw, half_width)


# ------------------------------------------------------------------------------ entry


def run(args: argparse.Namespace) -> Path:
    """Do the stage for parsed command-line arguments.

    Parameters
    ----------
    args : argparse.Namespace
        ``scene``, ``input``, ``out``, ``plot`` and the numerical options of :func:`build_parser`.

    Returns
    -------
    Path
        The written ``strain.nc``.
    """
    scene = load_scene(args.scene)
    dem = read_dem(args.input, scene)
    g = scene.grid
    opt = StrainOptions(  # the command line overrides the scene
        neighbour_factor=g.neighbour_factor if args.neighbour_factor is None else args.neighbour_factor,
        min_neighbours=g.min_neighbours if args.min_neighbours is None else args.min_neighbours,
        min_isotropy=g.min_isotropy if args.min_isotropy is None else args.min_isotropy,
        marker_bands=g.marker_bands if args.marker_bands is None else args.marker_bands,
    )
    t0 = time.perf_counter()
    ds = compute_strain(dem, scene, opt, source=str(args.input))
    ds.attrs["grid_wall_time_s"] = time.perf_counter() - t0
    realization = dem.attrs.get("realization")
    path = write_dataset(
        ds,
        args.out,
        stage="grid",
        scene=scene,
        realization=int(realization) if realization is not None else None,
        seed=int(dem.attrs["seed"]) if "seed" in dem.attrs else None,
        inputs=[args.input],
    )
    if args.plot:
        from pipeline import plotting

        plotting.strain_panels(ds, Path(args.plot) / "volumetric_strain.png", scene=scene)
        plotting.strain_panels(ds, Path(args.plot) / "max_shear_strain.png", field="max_shear_strain", scene=scene)
    return path


def build_parser() -> argparse.ArgumentParser:
    """Command-line parser of the stage."""
    from pipeline.cli import stage_parser

    parser = stage_parser("grid", "Per-particle finite strain of dem.nc gridded into strain.nc.")
    parser.add_argument("--input", required=True, help="dem.nc from the fault stage")
    parser.add_argument("--plot", default=None, metavar="DIR", help="also render strain panels (PNG) into DIR")
    parser.add_argument(
        "--marker-bands",
        type=int,
        default=None,
        help="number of initial-height marker bands (default: scene grid.marker_bands)",
    )
    parser.add_argument(
        "--neighbour-factor",
        type=float,
        default=None,
        help="neighbours within factor*(Ri+Rj) of the reference (default: scene grid.neighbour_factor)",
    )
    parser.add_argument(
        "--min-neighbours",
        type=int,
        default=None,
        help="fewer neighbours flag a particle (default: scene grid.min_neighbours)",
    )
    parser.add_argument(
        "--min-isotropy",
        type=float,
        default=None,
        help="neighbourhood eigenvalue ratio below this flags it (default: scene grid.min_isotropy)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: ``python -m pipeline.grid --scene S.yaml --input dem.nc --out strain.nc``.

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
