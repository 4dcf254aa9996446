"""Cost of reverse-time migration: grid-point updates, wall time, and (``--study``) image misfit.

Prints JSON. Cost: one Migrator on a square region of interest (``--size`` nodes, dx 2 m,
free surface, 30 m sponge) with ``--steps`` time steps: Operator build time (forward and
adjoint: lowering + JIT, cached or not as Devito's cache has it), the wall time of one
shot's forward and adjoint runs (best of 2), grid-point updates per shot (whole grid, both
runs) and the throughput; the same shot checkpointed (``checkpoint_plan``: its memory and
its wall time against storing).

Study (``--study``): the imaging knobs grid spacing and number of shots on the flat
reflector of tests/test_image.py (velocity step at 81 m): for each setting the image wall
time, grid-point updates, and the relative L2 misfit of the image (sampled on the 4 m
nodes of every setting, normalized by its largest value) against the finest setting
(smallest dx, most shots).

    python benchmarks/image_cost.py [--size 200] [--steps 500] [--threads 1] [--study]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def cost(size: int, steps: int, threads: int) -> dict:
    """Time one shot of migration on a ``size`` x ``size`` region of interest."""
    import numpy as np
    from devito import configuration

    configuration["log-level"] = "ERROR"
    from pipeline.image.solver import Migrator, checkpoint_plan, snapshot_factor, storage_bytes
    from pipeline.seismic.analytic import ricker
    from pipeline.seismic.solver import GridLayout, choose_dt

    dx, vp, f0, so = 2.0, 3000.0, 25.0, 4
    lay = GridLayout.build(size, size, dx, 0.0, 0.0, 30.0, "free_surface", so)
    dt = choose_dt(dx, vp, so)
    nt = steps + 1
    nrec = 100
    factor = snapshot_factor(dt, f0)
    mig = Migrator(lay, so, dt, nt, vp, nrec, factor, threads)
    mig.set_model(np.full(lay.shape, vp), np.full(lay.shape, 2300.0))
    t0 = time.perf_counter()
    mig.operator("forward")
    mig.operator("adjoint")
    build = time.perf_counter() - t0
    src = (size * dx / 2, 4.0)
    rec = np.column_stack([np.linspace(0.0, (size - 1) * dx, nrec), np.full(nrec, 4.0)])
    wavelet = ricker(dt * np.arange(nt), f0)
    data = np.random.default_rng(0).standard_normal((nrec, nt))
    fwd, adj = [], []
    for _ in range(2):
        t1 = time.perf_counter()
        mig.forward(src, mig.point_source(src, wavelet))
        t2 = time.perf_counter()
        mig.adjoint(rec, data)
        t3 = time.perf_counter()
        fwd.append(t2 - t1)
        adj.append(t3 - t2)
    nx, nz = lay.shape
    updates = 2.0 * nx * nz * nt
    plan = checkpoint_plan(lay.shape, nt, factor)  # the least memory: the most segments
    ckpt = Migrator(lay, so, dt, nt, vp, nrec, factor, threads, segment=plan.segment)
    ckpt.set_model(np.full(lay.shape, vp), np.full(lay.shape, 2300.0))
    ckpt.operator("forward")
    ckpt.operator("adjoint")
    shot_ckpt = []
    for _ in range(2):
        t1 = time.perf_counter()
        ckpt.migrate_shot(src, ckpt.point_source(src, wavelet), rec, data)
        shot_ckpt.append(time.perf_counter() - t1)
    return {
        "grid_shape": [nx, nz],
        "nt": nt,
        "snapshot_factor": factor,
        "storage_mib": storage_bytes(lay.shape, nt, factor) / 2**20,
        "threads": threads,
        "operator_build_seconds": build,
        "forward_seconds": min(fwd),
        "adjoint_seconds": min(adj),
        "shot_seconds": min(fwd) + min(adj),
        "grid_point_updates_per_shot": updates,
        "mpoints_per_second": updates / (min(fwd) + min(adj)) / 1e6,
        "checkpoint_storage_mib": plan.bytes / 2**20,
        "checkpoint_segment_steps": plan.segment,
        "checkpoints": plan.checkpoints,
        "checkpoint_shot_seconds": min(shot_ckpt),
        "checkpoint_time_ratio": min(shot_ckpt) / (min(fwd) + min(adj)),
    }


def study(threads: int) -> dict:
    """Image misfit of the flat reflector against the finest (dx, shots) setting."""
    import numpy as np
    from devito import configuration

    configuration["log-level"] = "ERROR"
    import xarray as xr

    from pipeline.image.driver import migrate, migrator_for
    from pipeline.image.solver import snapshot_factor
    from pipeline.seismic.analytic import ricker, zero_dc
    from pipeline.seismic.model import FDModel
    from pipeline.seismic.solver import GridLayout, choose_dt

    f0, v0, v1, so, record = 30.0, 2000.0, 2600.0, 4, 0.2
    settings = SimpleNamespace(
        migration_velocity="undeformed",
        smoothing_length=10.0,
        laplacian_filter=True,
        illumination_epsilon=0.01,
        direct_wave_mute=True,
        memory_limit=1024.0,
        dx=0.0,
        shots=0,
    )
    rows = []
    images = {}
    for dx in (2.0, 4.0):
        nx, nz = int(240 / dx) + 1, int(160 / dx) + 1
        lay = GridLayout.build(nx, nz, dx, 0.0, 0.0, 30.0, "free_surface", so)
        dt = choose_dt(dx, v1, so)
        nt = int(round(record / dt)) + 1
        rec_x = np.arange(2.0, 240.0, 4.0)
        nrec = rec_x.size
        mig = migrator_for(lay, so, dt, nt, v1, nrec, snapshot_factor(dt, f0), threads)
        depth = dx * np.arange(nz)
        true_vp = np.where(depth[None, :] > 81.0, v1, v0) * np.ones((nx, 1))
        rho = np.full((nx, nz), 2000.0)
        t = dt * np.arange(nt)
        wavelet = zero_dc(ricker(t, f0), dt, f0)
        for shots_x in ((120.0,), (80.0, 160.0), (60.0, 100.0, 140.0, 180.0)):
            mig.set_model(lay.pad(true_vp), lay.pad(rho))
            rec_xz = np.column_stack([rec_x, np.full(nrec, 4.0)])
            traces = np.zeros((len(shots_x), 1, nrec, nt), np.float32)
            for k, sx in enumerate(shots_x):
                traces[k, 0] = mig.forward((sx, 4.0), mig.point_source((sx, 4.0), wavelet), rec_xz)
            shots = xr.Dataset(
                {
                    "traces": (("shot", "component", "receiver", "time"), traces),
                    "source_x": (("shot",), np.asarray(shots_x)),
                    "source_depth": (("shot",), np.full(len(shots_x), 4.0)),
                    "receiver_x": (("receiver",), rec_x),
                    "receiver_depth": (("receiver",), np.full(nrec, 4.0)),
                    "wavelet": (("time",), wavelet),
                },
                coords={"time": ("time", t), "component": ("component", ["pressure"])},
                attrs={"dt": dt, "peak_frequency": f0, "space_order": so, "dx": dx},
            )
            background = FDModel(np.full((nx, nz), v0), np.full((nx, nz), v0 / 3**0.5), rho, 0.0, 0.0, dx, (dx, dx))
            res = migrate(background, shots, lay, vmax=v1, settings=settings, nthreads=threads)
            step = int(round(4.0 / dx))
            img = res["image"][::step, ::step]
            images[(dx, len(shots_x))] = img / np.abs(img).max()
            s = res["settings"]
            rows.append(
                {
                    "dx": dx,
                    "shots": len(shots_x),
                    "wall_seconds": s["wall_seconds"],
                    "grid_point_updates": s["grid_point_updates"],
                }
            )
    ref = images[(2.0, 4)]
    for row in rows:
        img = images[(row["dx"], row["shots"])]
        row["image_misfit"] = float(np.linalg.norm(img - ref) / np.linalg.norm(ref))
    return {"reference": {"dx": 2.0, "shots": 4}, "settings": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=200)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--study", action="store_true", help="also the dx / shots misfit study")
    args = parser.parse_args()
    out = {
        "machine": platform.node(),
        "cpus": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
        "cost": cost(args.size, args.steps, args.threads),
    }
    if args.study:
        out["study"] = study(args.threads)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
