"""Stage ``pack``: a dense random packing of polydisperse discs filling the scene's domain.

Recipe (kernels in :mod:`pipeline.packing_kernels`):

1. seed a NumPy ``Generator`` with the realization's seed (``scene.seed_of(k)``);
2. draw diameters uniformly in ``[diameter_min, diameter_max]`` until the discs cover
   :data:`TARGET_FRACTION` (0.82; less in boxes only a few discs high, see
   :func:`target_fraction`) of the box ``[0, width] x [0, height]``; every drawn disc is kept,
   so the realised size distribution is the drawn one;
3. scatter them over a jittered grid and remove every overlap by FIRE minimisation of the
   harmonic overlap energy (collective rearrangement), until no disc-disc or disc-wall overlap
   exceeds :data:`OVERLAP_TOLERANCE_FACTOR` ``* R_min`` (should a box jam, a few discs chosen
   at random, independently of size, are removed and the relaxation resumes);
4. give each disc the layer and material of its centre height (``z`` up, layer 0 at the
   bottom) and the mass ``rho_p * pi * R^2`` of its material (kg per metre of thickness);
5. measure the packing (solid fraction, coordination, radius histogram, largest overlap)
   and write ``packing.nc`` (docs/contracts.md).

Settling under gravity is not done here: the DEM stage settles the packing, then bonds it.

``python -m pipeline.pack --scene S.yaml --realization K --out packing.nc``
"""

from __future__ import annotations

import argparse
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from pipeline.cli import StageError, stage_entry, stage_parser
from pipeline.config import Scene, load_scene
from pipeline.io import VarSpec, write_dataset
from pipeline.packing_kernels import (
    RelaxStats,
    coordination_numbers,
    draw_radii,
    initial_positions,
    max_overlap,
    rectangle_solid_fraction,
    relax_overlaps,
    spatial_order,
)

log = logging.getLogger(__name__)

#: What packing.nc holds (docs/contracts.md): the one specification its readers check against.
FILE_SPEC = {
    "x": VarSpec("m", ("particle",)),
    "z": VarSpec("m", ("particle",)),
    "radius": VarSpec("m", ("particle",)),
    "mass": VarSpec("kg m-1", ("particle",)),
    "material": VarSpec(None, ("particle",)),
    "layer": VarSpec(None, ("particle",)),
}

#: Solid fraction of the box the drawn discs cover, at most.  Well below the jamming fraction
#: of the size ratio 2 polydisperse mixture in 2D (~0.84), so the overlap relaxation converges
#: fast; above the 0.80 the DEM stage needs.
TARGET_FRACTION = 0.82
#: Below this solid fraction the stage warns.
MIN_SOLID_FRACTION = 0.80
#: Largest solid fraction aimed at away from the walls.  Discs lined up against a flat wall
#: leave a deficit equivalent to an empty strip ``WALL_DEFICIT_FACTOR * mean radius`` wide
#: (measured on these packings); in small boxes the domain target is lowered so that the
#: interior stays at this fraction and does not jam.
BULK_FRACTION_MAX = 0.83
WALL_DEFICIT_FACTOR = 0.2
#: Largest accepted overlap (disc-disc and disc-wall) as a fraction of the smallest radius.
#: For the paper scene (R_min = 0.625 m) that is 6.25e-4 m, a quarter of the gravitational
#: overlap at 500 m depth (~2.5e-3 m, docs/design.md §4.1) that settling produces anyway.
OVERLAP_TOLERANCE_FACTOR = 1.0e-3
#: Contacts for the coordination number: surface gap below this fraction of R_min when the
#: scene gives no bond range (otherwise the scene's bond range r0 is used).
CONTACT_GAP_FACTOR = 0.05
#: Number of bins of the radius histogram over [R_min, R_max].
HISTOGRAM_BINS = 20
#: FIRE iterations of one relaxation attempt (the paper scene needs ~750, the demo ~1000-1500).
ATTEMPT_ITERATIONS = 5000
#: Attempts after the first: each removes THIN_FRACTION of the discs, chosen uniformly at random
#: (independently of size, so the size distribution is unchanged), then relaxes again.
MAX_THINNING = 10
THIN_FRACTION = 0.01


def target_fraction(width: float, height: float, diameter_min: float, diameter_max: float) -> float:
    """Domain solid fraction to aim at: :data:`TARGET_FRACTION`, lowered in small boxes.

    ``min(TARGET_FRACTION, BULK_FRACTION_MAX * (W - 2 l) (H - 2 l) / (W H))`` with the wall
    deficit width ``l = WALL_DEFICIT_FACTOR * mean radius``: the interior of a small box is
    then no denser than ``BULK_FRACTION_MAX``.

    Parameters
    ----------
    width, height : float
        Box [m].
    diameter_min, diameter_max : float
        Diameter bounds [m].

    Returns
    -------
    float
        Target solid fraction of the box.
    """
    strip = WALL_DEFICIT_FACTOR * 0.25 * (diameter_min + diameter_max)
    inner = max(width - 2.0 * strip, 0.0) * max(height - 2.0 * strip, 0.0)
    return min(TARGET_FRACTION, BULK_FRACTION_MAX * inner / (width * height))


@dataclass(frozen=True)
class DiscPacking:
    """Discs packed in a box, with the numbers that describe the packing.

    Attributes
    ----------
    x, z : numpy.ndarray
        Centres [m] (``z`` is height above the base).
    radius : numpy.ndarray
        Radii [m].
    width, height : float
        The box [m].
    tolerance : float
        Overlap tolerance the packing was relaxed to [m].
    relax : RelaxStats
        Iterations (all attempts), rebuilds and final overlap of the relaxation.
    seconds : float
        Wall time of the packing [s].
    target_fraction : float
        Solid fraction the drawn discs covered.
    removed : int
        Discs removed at random by thinning attempts (0 unless the first relaxation failed).
    """

    x: np.ndarray
    z: np.ndarray
    radius: np.ndarray
    width: float
    height: float
    tolerance: float
    relax: RelaxStats
    seconds: float
    target_fraction: float
    removed: int


def pack_discs(
    width: float,
    height: float,
    diameter_min: float,
    diameter_max: float,
    seed: int,
    *,
    fraction: float | None = None,
    tolerance: float | None = None,
    max_iterations: int = ATTEMPT_ITERATIONS,
    max_thinning: int = MAX_THINNING,
) -> DiscPacking:
    """Pack discs with diameters uniform in ``[diameter_min, diameter_max]`` into a box.

    Parameters
    ----------
    width, height : float
        The box ``[0, width] x [0, height]`` [m].
    diameter_min, diameter_max : float
        Diameter bounds [m].
    seed : int
        Seed of the NumPy generator; the same seed gives identical arrays.
    fraction : float, optional
        Target solid fraction (area of the drawn discs over the box area); default
        :func:`target_fraction`.
    tolerance : float, optional
        Largest accepted overlap [m]; default ``OVERLAP_TOLERANCE_FACTOR * R_min``.
    max_iterations : int, optional
        FIRE iterations of one attempt.
    max_thinning : int, optional
        Further attempts, each after removing ``THIN_FRACTION`` of the discs at random.

    Returns
    -------
    DiscPacking
        Discs ordered row by row (bottom first, rows one largest diameter high), left to right.

    Raises
    ------
    StageError
        No attempt brought every overlap below the tolerance.
    ValueError
        Inconsistent sizes (the largest disc does not fit the box, ``d_min > d_max`` ...).
    """
    start = time.perf_counter()
    if not (diameter_max < min(width, height)):
        raise ValueError(f"discs of diameter {diameter_max} m do not fit a {width} x {height} m box")
    r_min = 0.5 * diameter_min
    tol = OVERLAP_TOLERANCE_FACTOR * r_min if tolerance is None else float(tolerance)
    goal = target_fraction(width, height, diameter_min, diameter_max) if fraction is None else float(fraction)
    rng = np.random.default_rng(seed)
    radius = draw_radii(rng, width * height, goal, diameter_min, diameter_max)
    x, z = initial_positions(rng, radius, width, height)
    order = spatial_order(x, z, diameter_max)
    x, z, radius = x[order], z[order], radius[order]
    n_drawn = radius.size
    iterations = rebuilds = 0
    last_overlap = math.inf
    for attempt in range(max_thinning + 1):
        if attempt:
            drop = rng.choice(radius.size, size=max(1, math.ceil(THIN_FRACTION * radius.size)), replace=False)
            keep = np.ones(radius.size, dtype=bool)
            keep[drop] = False
            x, z, radius = x[keep], z[keep], radius[keep]
            log.info("relaxation stalled (largest overlap %.3g m): removed %d discs at random", last_overlap, drop.size)
        x, z, stats = relax_overlaps(x, z, radius, width, height, tolerance=0.9 * tol, max_iterations=max_iterations)
        iterations += stats.iterations
        rebuilds += stats.rebuilds
        last_overlap = stats.max_overlap
        if stats.converged:
            break
    else:
        raise StageError(
            f"packing did not converge: largest overlap {last_overlap:.3g} m after {iterations} "
            f"iterations and {max_thinning} thinnings exceeds the tolerance {tol:.3g} m "
            f"(fraction {goal:.3f} is above jamming for this box)"
        )
    order = spatial_order(x, z, diameter_max)
    return DiscPacking(
        x=x[order],
        z=z[order],
        radius=radius[order],
        width=float(width),
        height=float(height),
        tolerance=tol,
        relax=RelaxStats(iterations, rebuilds, last_overlap, True),
        seconds=time.perf_counter() - start,
        target_fraction=goal,
        removed=n_drawn - radius.size,
    )


def assign_layers(z: np.ndarray, tops: Sequence[float], material_index: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Layer and material of each disc from its centre height.

    Layer ``k`` holds the heights ``bottom_k <= z < top_k`` with ``bottom_0 = 0`` and
    ``bottom_k = top_{k-1}``; a centre exactly on an interface belongs to the upper layer, and
    the top layer also takes anything above its top.

    Parameters
    ----------
    z : numpy.ndarray
        Centre heights [m].
    tops : sequence of float
        Layer tops [m], bottom to top, increasing.
    material_index : sequence of int
        Material index of each layer.

    Returns
    -------
    layer, material : numpy.ndarray
        int32 arrays, shape of ``z``.
    """
    tops_arr = np.asarray(tops, dtype=np.float64)
    layer = np.searchsorted(tops_arr, z, side="right").clip(0, tops_arr.size - 1).astype(np.int32)
    material = np.asarray(material_index, dtype=np.int32)[layer]
    return layer, material


def packing_metrics(packing: DiscPacking, contact_gap: float) -> dict[str, float]:
    """Solid fractions, coordination and largest overlap of a packing.

    ``solid_fraction`` is the disc area inside the box over the box area (discs cut by a wall
    would be clipped exactly; with overlaps within tolerance there are none to speak of).
    ``solid_fraction_interior`` does the same on the box inset by one largest diameter from
    every wall, clipping the discs cut by that rectangle: it leaves out the less dense layer of
    discs lined up against the flat walls.  The coordination counts disc-disc contacts with a
    surface gap below ``contact_gap`` (walls not counted); ``mean_coordination_interior``
    averages over the discs whose centre lies in the inset box.

    Parameters
    ----------
    packing : DiscPacking
        The packing.
    contact_gap : float
        Gap below which two discs count as in contact [m].

    Returns
    -------
    dict of str to float
        ``solid_fraction``, ``solid_fraction_interior``, ``mean_coordination``,
        ``mean_coordination_interior``, ``max_overlap`` [m].
    """
    x, z, r, w, h = packing.x, packing.z, packing.radius, packing.width, packing.height
    inset = 2.0 * float(r.max())
    interior_box = (inset, w - inset, inset, h - inset) if (w > 2 * inset and h > 2 * inset) else (0.0, w, 0.0, h)
    coord = coordination_numbers(x, z, r, contact_gap)
    x0, x1, z0, z1 = interior_box
    inner = (x >= x0) & (x <= x1) & (z >= z0) & (z <= z1)
    return {
        "solid_fraction": rectangle_solid_fraction(x, z, r, 0.0, w, 0.0, h),
        "solid_fraction_interior": rectangle_solid_fraction(x, z, r, *interior_box),
        "mean_coordination": float(coord.mean()),
        "mean_coordination_interior": float(coord[inner].mean()) if inner.any() else float(coord.mean()),
        "max_overlap": max_overlap(x, z, r, w, h),
    }


def radius_histogram(
    radius: np.ndarray, r_min: float, r_max: float, bins: int = HISTOGRAM_BINS
) -> tuple[np.ndarray, np.ndarray]:
    """Counts of radii in ``bins`` equal bins over ``[r_min, r_max]``.

    Parameters
    ----------
    radius : numpy.ndarray
        Radii [m].
    r_min, r_max : float
        Range of the scene's distribution [m]; equal bounds give one narrow bin around them.
    bins : int
        Number of bins.

    Returns
    -------
    counts : numpy.ndarray
        int64, shape ``(bins,)``.
    edges : numpy.ndarray
        Bin edges [m], shape ``(bins + 1,)``.
    """
    if r_max > r_min:
        edges = np.linspace(r_min, r_max, bins + 1)
    else:
        edges = np.array([r_min * (1 - 1e-9), r_max * (1 + 1e-9)])
    counts, _ = np.histogram(radius, bins=edges)
    return counts.astype(np.int64), edges


def packing_dataset(scene: Scene, packing: DiscPacking) -> xr.Dataset:
    """The ``packing.nc`` dataset (docs/contracts.md) of a packing of ``scene``'s domain.

    Parameters
    ----------
    scene : Scene
        Gives layers, materials (densities, names) and the size distribution.
    packing : DiscPacking
        The discs.

    Returns
    -------
    xarray.Dataset
        Particle variables, radius histogram and the packing metrics as global attributes.
    """
    names = scene.material_names
    tops = [layer.top for layer in scene.layers]
    layer, material = assign_layers(packing.z, tops, [layer.material_index for layer in scene.layers])
    density = np.array([scene.materials[n].particle_density for n in names])[material]
    mass = density * math.pi * packing.radius**2
    gap = scene.bond_range if scene.bond_range > 0 else CONTACT_GAP_FACTOR * scene.particles.radius_min
    metrics = packing_metrics(packing, gap)
    counts, edges = radius_histogram(packing.radius, scene.particles.radius_min, scene.particles.radius_max)
    mat_attrs = {
        "units": "1",
        "long_name": "material index",
        "flag_values": np.arange(len(names), dtype=np.int32),
        "flag_meanings": " ".join(names),
    }
    ds = xr.Dataset(
        {
            "x": ("particle", packing.x, {"units": "m", "long_name": "disc centre x"}),
            "z": (
                "particle",
                packing.z,
                {"units": "m", "long_name": "disc centre height above the model base", "positive": "up"},
            ),
            "radius": ("particle", packing.radius, {"units": "m", "long_name": "disc radius"}),
            "mass": ("particle", mass, {"units": "kg m-1", "long_name": "disc mass per metre of thickness"}),
            "material": ("particle", material, mat_attrs),
            "layer": ("particle", layer, {"units": "1", "long_name": "layer index (bottom = 0)"}),
            "radius_histogram": (
                "radius_bin",
                counts,
                {"units": "count", "long_name": "number of discs per radius bin"},
            ),
        },
        coords={
            "radius_bin_edges": (
                "radius_bin_edge",
                edges,
                {"units": "m", "long_name": "radius histogram bin edges"},
            ),
        },
        attrs={
            "title": f"disc packing of scene {scene.name}",
            "material_names": " ".join(names),
            "n_particles": int(packing.radius.size),
            "domain_width": packing.width,
            "domain_height": packing.height,
            "solid_fraction": metrics["solid_fraction"],
            "solid_fraction_definition": "disc area inside [0, width] x [0, height] over its area",
            "solid_fraction_interior": metrics["solid_fraction_interior"],
            "solid_fraction_interior_definition": (
                "disc area (cut discs clipped) inside the box inset by one largest diameter from each wall"
            ),
            "mean_coordination": metrics["mean_coordination"],
            "mean_coordination_interior": metrics["mean_coordination_interior"],
            "coordination_definition": "disc-disc contacts with surface gap below contact_gap, walls excluded",
            "contact_gap": gap,
            "max_overlap": metrics["max_overlap"],
            "overlap_tolerance": packing.tolerance,
            "target_solid_fraction": packing.target_fraction,
            "packing_discs_removed": packing.removed,
            "packing_algorithm": (
                "jittered-grid start + FIRE relaxation of harmonic overlaps (collective rearrangement)"
            ),
            "packing_iterations": packing.relax.iterations,
            "packing_neighbour_rebuilds": packing.relax.rebuilds,
            "packing_wall_time": packing.seconds,
            "settled": 0,
        },
    )
    return ds


def run(args: argparse.Namespace) -> Path:
    """Pack the scene's domain for one realization and write ``packing.nc``.

    Parameters
    ----------
    args : argparse.Namespace
        ``scene`` (path), ``realization`` (int), ``out`` (path).

    Returns
    -------
    Path
        The written file.
    """
    scene = load_scene(args.scene)
    seed = scene.seed_of(args.realization)
    d = scene.domain
    p = scene.particles
    packing = pack_discs(d.width, d.height, p.diameter_min, p.diameter_max, seed)
    ds = packing_dataset(scene, packing)
    if ds.attrs["solid_fraction"] < MIN_SOLID_FRACTION:
        # boxes only a few discs across cannot be packed as densely next to their flat walls
        log.warning(
            "solid fraction %.3f is below %.2f: the box is only %.1f mean diameters high; the value is "
            "recorded in %s (attribute solid_fraction)",
            ds.attrs["solid_fraction"],
            MIN_SOLID_FRACTION,
            d.height / (0.5 * (p.diameter_min + p.diameter_max)),
            args.out,
        )
    log.info(
        "%d discs, solid fraction %.4f (interior %.4f), mean coordination %.2f, max overlap %.3g m, %.1f s",
        ds.attrs["n_particles"],
        ds.attrs["solid_fraction"],
        ds.attrs["solid_fraction_interior"],
        ds.attrs["mean_coordination"],
        ds.attrs["max_overlap"],
        packing.seconds,
    )
    return write_dataset(ds, args.out, stage="pack", scene=scene, realization=args.realization, seed=seed)


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of the stage."""
    parser = stage_parser("pack", "Dense random packing of polydisperse discs in the scene's domain (packing.nc).")
    parser.add_argument("--realization", type=int, required=True, help="realization index k (0-based)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: ``python -m pipeline.pack --scene S.yaml --realization K --out packing.nc``."""
    return stage_entry(run, build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
