"""Speed and quality of the pack stage on one CPU core.

Packs a box with the given disc sizes (default: the paper scene, 2000 x 500 m, diameters
1.25-2.5 m, ~290k discs) and prints one JSON object per seed::

    python benchmarks/pack_speed.py                       # paper scene, seed 1
    python benchmarks/pack_speed.py --scene config/scenes/paper_layered.yaml --seeds 1 2
    python benchmarks/pack_speed.py --width 500 --height 250 --seeds 1 2 3

Fields: particles, seconds (whole packing: draw, start, relaxation), seconds_metrics (solid
fractions, coordination, overlap check), iterations and neighbour rebuilds of the FIRE
relaxation, microseconds_per_particle_iteration, solid_fraction (domain),
solid_fraction_interior (box inset by one largest diameter), mean_coordination (gap below
0.05 R_min, walls excluded), max_overlap and overlap_tolerance [m], and the load average of
the machine at the start (the figures are wall times: a busy machine slows them).

BLAS threads are pinned to one before NumPy loads, so the figure is a one-core figure.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline import pack  # noqa: E402


def measure(width: float, height: float, d_min: float, d_max: float, seed: int) -> dict[str, float]:
    """Pack one box and return the figures (see the module docstring).

    Parameters
    ----------
    width, height : float
        Box [m].
    d_min, d_max : float
        Diameter bounds [m].
    seed : int
        Generator seed.

    Returns
    -------
    dict of str to float
        The benchmark record.
    """
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    packing = pack.pack_discs(width, height, d_min, d_max, seed)
    t0 = time.perf_counter()
    metrics = pack.packing_metrics(packing, pack.CONTACT_GAP_FACTOR * 0.5 * d_min)
    t_metrics = time.perf_counter() - t0
    n = int(packing.radius.size)
    return {
        "width": width,
        "height": height,
        "diameter_min": d_min,
        "diameter_max": d_max,
        "seed": seed,
        "particles": n,
        "seconds": round(packing.seconds, 3),
        "seconds_metrics": round(t_metrics, 3),
        "iterations": packing.relax.iterations,
        "rebuilds": packing.relax.rebuilds,
        "microseconds_per_particle_iteration": round(1e6 * packing.seconds / (n * max(packing.relax.iterations, 1)), 4),
        "solid_fraction": round(metrics["solid_fraction"], 5),
        "solid_fraction_interior": round(metrics["solid_fraction_interior"], 5),
        "mean_coordination": round(metrics["mean_coordination"], 3),
        "mean_coordination_interior": round(metrics["mean_coordination_interior"], 3),
        "max_overlap": metrics["max_overlap"],
        "overlap_tolerance": packing.tolerance,
        "load_average_1min": load,
    }


def main(argv: list[str] | None = None) -> int:
    """Parse options, run the measurements and print one JSON line per seed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", help="take domain and disc sizes from this scene YAML")
    parser.add_argument("--width", type=float, default=2000.0)
    parser.add_argument("--height", type=float, default=500.0)
    parser.add_argument("--diameter-min", type=float, default=1.25)
    parser.add_argument("--diameter-max", type=float, default=2.5)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1])
    args = parser.parse_args(argv)
    w, h, dmin, dmax = args.width, args.height, args.diameter_min, args.diameter_max
    if args.scene:
        from pipeline.config import load_scene

        scene = load_scene(args.scene)
        w, h = scene.domain.width, scene.domain.height
        dmin, dmax = scene.particles.diameter_min, scene.particles.diameter_max
    for seed in args.seeds:
        print(json.dumps(measure(w, h, dmin, dmax, seed)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
