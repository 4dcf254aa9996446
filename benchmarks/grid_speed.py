"""Throughput of the strain stage on a paper-size synthetic particle set; prints JSON.

A jittered hexagonal packing of ~290k discs in 2000 x 500 m (the paper's scene size) is
deformed at ``n_throws - 1`` throws by a 60-degree normal fault (rigid hanging-wall slip),
a mild hanging-wall compaction and a small random non-affine jitter, then gridded with the
paper scene's grid (4 m). Everything runs on one CPU core (cKDTree ``workers=1``, numpy
without threads). Usage::

    python benchmarks/grid_speed.py [--particles 290000] [--throws 8] [--write out.nc]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pipeline import grid as gm  # noqa: E402
from pipeline import strain as sk  # noqa: E402
from pipeline.config import load_scene  # noqa: E402


def synthetic_dem(n_target: int, n_throws: int, seed: int = 0):
    """Paper-size synthetic ``dem.nc`` dataset and the scene to grid it with."""
    scene = load_scene(ROOT / "config" / "scenes" / "paper_homogeneous_mu03.yaml")
    width, height = scene.domain.width, scene.domain.height
    spacing = float(np.sqrt(width * height / (n_target * np.sqrt(3.0) / 2.0)))
    x, z, r = sk.hexagonal_packing(width, height, spacing, 0.4 * spacing, 0.5 * spacing, seed=seed)
    f = scene.fault
    rng = np.random.default_rng(seed + 1)
    throws = np.linspace(0.0, f.throw, n_throws)
    xs, zs = [x], [z]
    for t in throws[1:]:
        xn, zn = sk.fault_displacement(x, z, f.x0, f.dip, t)
        hanging = sk.fault_signed_distance(x, z, f.x0, f.dip) > 0
        zn = np.where(hanging, zn - 1e-4 * t * zn, zn)  # compaction of the hanging wall
        xs.append(xn + rng.normal(0.0, 0.01, x.size))
        zs.append(zn + rng.normal(0.0, 0.01, x.size))
    dem = gm.dem_dataset(throws, np.array(xs), np.array(zs), r, np.zeros(x.size, dtype=np.int32))
    return dem, scene


def benchmark(n_target: int = 290_000, n_throws: int = 8, write: str | None = None) -> dict:
    """Time :func:`pipeline.grid.compute_strain` (and optionally the write) on a synthetic set."""
    t0 = time.perf_counter()
    dem, scene = synthetic_dem(n_target, n_throws)
    t_make = time.perf_counter() - t0
    cpu0 = time.process_time()
    t0 = time.perf_counter()
    ds = gm.compute_strain(dem, scene)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    stat = gm.fault_band_statistic(ds, scene)
    res = {
        "benchmark": "grid_speed",
        "n_particles": int(dem.sizes["particle"]),
        "n_throws": int(dem.sizes["throw"]),
        "grid": [int(ds.sizes["z"]), int(ds.sizes["x"])],
        "grid_spacing_m": scene.grid.spacing,
        "wall_s": round(wall, 3),
        "cpu_s": round(cpu, 3),
        "particle_throws_per_s": round(dem.sizes["particle"] * dem.sizes["throw"] / wall),
        "synthetic_setup_s": round(t_make, 3),
        "mean_neighbours": round(float(ds.attrs["mean_neighbours"]), 3),
        "flagged_particles_last_throw": int(ds["flagged_particles"].values[-1]),
        "band_ratio_shear": stat["ratio_shear"],
        "band_ratio_volumetric": stat["ratio_volumetric"],
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    if write:
        from pipeline.io import write_dataset

        t0 = time.perf_counter()
        write_dataset(ds, write, stage="grid", scene=scene)
        res["write_s"] = round(time.perf_counter() - t0, 3)
    return res


def main(argv: list[str] | None = None) -> int:
    """Command line: print the benchmark's JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=290_000)
    parser.add_argument("--throws", type=int, default=8, help="snapshots including the reference")
    parser.add_argument("--write", default=None, help="also time writing strain.nc here")
    args = parser.parse_args(argv)
    print(json.dumps(benchmark(args.particles, args.throws, args.write), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
