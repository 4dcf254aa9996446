"""Aggregate DEM throughput of batches of realizations on one device (many realizations per GPU).

Packs distinct realizations of a scene (default: the default scene, config/config.yaml, about
1.7k discs each; the pack stage's own code, seeds 1, 2, ...), builds each one's engine as the
faulting stage does (contact law, boundaries, time step of its packing), forms the bonds,
then for each batch size B stacks the first B engines into a
:class:`pipeline.fault.batch.BatchEngine` and times faulting steps (moving boundaries,
every realization active). Prints one JSON object per batch size::

    python benchmarks/dem_batch.py --device cpu --batch-sizes 1 2 --steps 500
    python benchmarks/dem_batch.py --device cuda --batch-sizes 1 4 16 64 256

Fields: batch_size, particles (all realizations), steps, seconds,
aggregate particle_steps_per_second, speedup over batch size 1 on the same device (the
baseline is always measured first, in the same process), fault_steps_per_realization and
seconds_per_realization (the scene's whole faulting phase at this rate, per realization),
the device name, Warp version, and whether the batch's first realization ended in the same
bits as that realization run alone for the same steps (``matches_alone``), as it must.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.config import load_scene  # noqa: E402
from pipeline.devices import init_warp_quietly  # noqa: E402
from pipeline.fault.batch import BatchEngine  # noqa: E402
from pipeline.fault.driver import build_engine  # noqa: E402
from pipeline.pack import pack_discs, packing_dataset  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _pack(args: tuple[str, int]):
    scene_path, seed = args
    scene = load_scene(scene_path)
    d, p = scene.domain, scene.particles
    return packing_dataset(scene, pack_discs(d.width, d.height, p.diameter_min, p.diameter_max, seed))


def packings(scene_path: str, count: int, workers: int) -> list:
    """``count`` packings of the scene (seeds 1..count), packed in parallel on the CPUs."""
    jobs = [(scene_path, seed) for seed in range(1, count + 1)]
    if workers <= 1:
        return [_pack(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(_pack, jobs))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default=str(ROOT / "config" / "config.yaml"))
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 4, 16, 64])
    parser.add_argument("--steps", type=int, default=None, help="timed steps (default: 5000 on CUDA, 500 on CPU)")
    parser.add_argument(
        "--packings",
        type=int,
        default=None,
        help="distinct packings (default: the largest batch size); larger batches reuse them cyclically",
    )
    parser.add_argument("--workers", type=int, default=min(os.cpu_count() or 1, 16), help="packing processes")
    parser.add_argument("--fast-graphs", type=int, choices=(0, 1), default=0)
    args = parser.parse_args(argv)

    init_warp_quietly()  # stdout carries only the JSON lines
    scene = load_scene(args.scene)
    is_cuda = wp.get_device(args.device).is_cuda
    steps = args.steps if args.steps is not None else (5000 if is_cuda else 500)
    largest = max(args.batch_sizes)
    n_pack = min(args.packings or largest, largest)
    t0 = time.perf_counter()
    pks = packings(args.scene, n_pack, args.workers)
    pack_seconds = time.perf_counter() - t0

    def engine(r: int):
        eng = build_engine(scene, pks[r % n_pack], args.device)
        eng.fast_graphs = bool(args.fast_graphs)
        eng.form_bonds()
        eng.evaluate()
        eng.set_damping(scene.dem.damping)
        return eng

    t0 = time.perf_counter()
    engines = [engine(r) for r in range(largest)]
    build_seconds = time.perf_counter() - t0
    throws = scene.snapshots.throws
    baseline = None
    for size in sorted(args.batch_sizes):
        batch = BatchEngine(engines[:size])
        batch.run(500, moving=True)  # warm-up: compilation, graph capture
        wp.synchronize_device(batch.device)
        t0 = time.perf_counter()
        batch.run(steps, moving=True)
        wp.synchronize_device(batch.device)
        dt = time.perf_counter() - t0
        rate = batch.n * steps / dt
        if baseline is None:
            baseline = rate
        # realization 0 alone for the same steps, from the same start state (bitwise check)
        alone = engine(0)
        alone.run(500 + steps, moving=True)
        probe = engine(0)
        batch.unstack(0, probe)
        matches = bool(
            np.array_equal(alone.positions(), probe.positions())
            and np.array_equal(alone.velocities(), probe.velocities())
            and np.array_equal(alone.broken_bonds(), probe.broken_bonds())
        )
        fault_steps = [
            int(math.ceil(scene.fault.slip_for_throw(max(throws)) / (scene.fault.rate * t) - 1e-9)) for t in batch.taus
        ]
        dev = batch.device
        print(
            json.dumps(
                {
                    "device": str(dev),
                    "device_name": dev.name if is_cuda else "cpu",
                    "warp": wp.__version__,
                    "scene": args.scene,
                    "batch_size": size,
                    "distinct_packings": min(size, n_pack),
                    "particles": int(batch.n),
                    "particles_per_realization": float(batch.n / size),
                    "steps": steps,
                    "seconds": dt,
                    "particle_steps_per_second": rate,
                    "speedup_over_batch_1": rate / baseline,
                    "fault_steps_per_realization": float(np.mean(fault_steps)),
                    "seconds_per_realization": float(np.mean(fault_steps)) * batch.n / rate / size,
                    "fast_graphs": bool(args.fast_graphs),
                    "rollbacks": batch.rollbacks,
                    "matches_alone": matches,
                    "pack_seconds": pack_seconds,
                    "build_seconds": build_seconds,
                }
            ),
            flush=True,
        )
        del batch
    return 0


if __name__ == "__main__":
    sys.exit(main())
