"""DEM throughput of the faulting engine: particle-steps per second on CPU or CUDA.

Builds a bonded hexagonal lattice of N discs (the paper's material: K = 7.8 GPa, mu_s 0.8,
mu_d 0.3, rho 2500, gravity, damping, bonds, friction) in a box with the fault boundaries,
settles it briefly, then times faulting steps (moving boundaries). Prints one JSON object
per particle count::

    python benchmarks/dem_throughput.py --device cpu --particles 10000 100000
    python benchmarks/dem_throughput.py --device cuda --particles 1e4 1e5 3e5 1e6
    python benchmarks/dem_throughput.py --device cuda --particles 1e4 1e5 3e5 1e6 --fast-graphs 0 1 --reorder 0 1

Fields: particles, steps, seconds, particle_steps_per_second, seconds_per_realization (the
paper scene, 290k discs and 100 m throw at 1 m/s, extrapolated at this rate),
bytes_per_particle_step (estimated DRAM traffic of one step: what the kernels read and
write per particle, neighbours' data counted once), measured copy bandwidth of the device
(a Warp copy kernel) and the fraction of it this run reaches, the process CPU time, and a
SHA-256 of the final state; on a CPU also the seconds per step of each kernel group
(``cpu_kernel_seconds_per_step``: integrate, rebuild, forces) over as many further steps.
After each particle count a summary line says whether all
variants (fused steps on/off, fast graphs on/off, reordering on/off, block sizes) ended in the bitwise same
state, as they must.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.fault.boundaries import fault_boundaries  # noqa: E402
from pipeline.fault.engine import REBUILD_BLOCKS, ContactMaterial, DEMEngine  # noqa: E402
from pipeline.fault.lattice import hex_lattice  # noqa: E402

PAPER = {
    "particles": 290_000,
    "throw": 100.0,
    "dip": 60.0,
    "rate": 1.0,
    "r_min": 0.625,
    "density": 2500.0,
    "k": 7.8e9,
    "dt_safety": 0.1,
}


def paper_steps() -> int:
    """Time steps of one paper-scene realization (faulting only)."""
    m_min = PAPER["density"] * math.pi * PAPER["r_min"] ** 2
    tau = PAPER["dt_safety"] * math.sqrt(m_min / PAPER["k"])
    slip = PAPER["throw"] / math.sin(math.radians(PAPER["dip"]))
    return int(math.ceil(slip / (PAPER["rate"] * tau)))


def copy_bandwidth(device: str, n: int) -> float:
    """Measured device memory bandwidth [B/s] of a vec2d copy kernel (read + write)."""

    @wp.kernel
    def copy(src: wp.array(dtype=wp.vec2d), dst: wp.array(dtype=wp.vec2d)):
        i = wp.tid()
        dst[i] = src[i]

    src = wp.zeros(n, dtype=wp.vec2d, device=device)
    dst = wp.zeros(n, dtype=wp.vec2d, device=device)
    wp.launch(copy, dim=n, inputs=[src, dst], device=device)
    wp.synchronize_device(device)
    reps = 20 if wp.get_device(device).is_cuda else 5
    t0 = time.perf_counter()
    for _ in range(reps):
        wp.launch(copy, dim=n, inputs=[src, dst], device=device)
    wp.synchronize_device(device)
    dt = time.perf_counter() - t0
    return 2 * 16 * n * reps / dt


def build(
    n_target: int,
    device: str,
    radius: float = 1.0,
    block_dim: int = 256,
    rebuild_blocks: int = REBUILD_BLOCKS,
    fast_graphs: bool = False,
    fused_steps: bool | None = None,
) -> DEMEngine:
    """A bonded lattice of about ``n_target`` discs in a 4:1 box with fault boundaries."""
    cell = 2 * math.sqrt(3.0) * radius * radius
    height = math.sqrt(n_target * cell / 4.0)
    width = 4.0 * height
    x, z = hex_lattice(width, height, radius)
    n = x.size
    rad = np.full(n, radius)
    mass = PAPER["density"] * math.pi * rad**2
    mat = ContactMaterial(PAPER["k"], PAPER["k"], PAPER["k"], 0.8, 0.3)
    bnd = fault_boundaries(
        width, height, 0.4 * width, 60.0, "right", "normal", rate=1.0, friction=0.3, wall_height=2 * height
    )
    eng = DEMEngine(
        x,
        z,
        rad,
        mass,
        np.zeros(n, np.int32),
        [mat],
        bnd,
        gravity=9.81,
        damping=100.0,
        bond_range=0.05 * radius,
        dt_safety=0.1,
        skin=0.2 * radius,
        neighbour_capacity=16,
        max_slip=10.0,
        device=device,
        batch=500,
        block_dim=block_dim,
        rebuild_blocks=rebuild_blocks,
        fast_graphs=fast_graphs,
        fused_steps=fused_steps,
    )
    return eng


def bytes_per_particle_step(eng: DEMEngine, slots: float, real_bytes: int) -> float:
    """Estimated DRAM bytes per particle and step (see module docstring)."""
    v2 = 2 * real_bytes
    integrate = real_bytes + v2 + 2 * v2  # read inv_mass x_ref, write x v
    own = 2 * v2 + 2 * real_bytes + 4 + 4 + 4  # x v radius weight material count mask
    own += 4  # the first kernel's mask read (its segment contacts: a few boundary discs)
    if not eng.fused_steps:  # separate kernels: the force is written, then read with x and v again
        integrate += 3 * v2 + v2
    neighbours = 2 * v2 + real_bytes + 4  # x_j v_j r_j mat_j (once per particle)
    per_slot = 4 + 4 + 1 + 4 + 1  # nbr, hist, bond read; hist, bond write
    return integrate + own + neighbours + slots * per_slot


def bench(
    n_target: int,
    device: str,
    steps: int | None,
    bandwidth: float,
    block_dim: int = 256,
    rebuild_blocks: int = REBUILD_BLOCKS,
    fast_graphs: bool = False,
    reorder: bool = False,
    fused: bool | None = None,
) -> dict:
    eng = build(
        n_target,
        device,
        block_dim=block_dim,
        rebuild_blocks=rebuild_blocks,
        fast_graphs=fast_graphs,
        fused_steps=fused,
    )
    eng.run(500, moving=False)
    eng.form_bonds()
    is_cuda = eng.device.is_cuda
    if steps is None:
        steps = 5000 if is_cuda else max(500, int(2e7 / eng.n) // 500 * 500)
    eng.run(500, moving=True)  # warm-up: graph capture, caches
    wp.synchronize_device(eng.device)
    reorder_seconds = 0.0
    if reorder:  # Morton order of the current cells (the constructor's order is row-major cells)
        t0 = time.perf_counter()
        eng.reorder()
        wp.synchronize_device(eng.device)
        reorder_seconds = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    eng.run(steps, moving=True)
    wp.synchronize_device(eng.device)
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    rate = eng.n * steps / dt
    digest = state_digest(eng)  # of the timed steps, before the breakdown advances the state
    breakdown = {} if is_cuda else cpu_kernel_breakdown(eng, steps)
    slots = float(eng._a["nbr_count"].numpy().mean())
    bpps = bytes_per_particle_step(eng, slots, 8 if eng.precision == "float64" else 4)
    full = paper_steps()
    return {
        "device": str(eng.device),
        "device_name": eng.device.name if is_cuda else "cpu",
        "particles": int(eng.n),
        "steps": int(steps),
        "seconds": dt,
        "particle_steps_per_second": rate,
        "cpu_seconds": cpu,  # process CPU time: on a shared CPU, the rate per CPU second is the fairer figure
        "particle_steps_per_cpu_second": eng.n * steps / cpu if cpu > 0 else 0.0,
        "mean_neighbour_slots": slots,
        "paper_scene_steps": full,
        "seconds_per_realization": PAPER["particles"] * full / rate,
        "bytes_per_particle_step": bpps,
        "device_bandwidth_bytes_per_second": bandwidth,
        "bandwidth_fraction": bpps * rate / bandwidth,
        "warp": wp.__version__,
        "block_dim": block_dim,
        "rebuild_blocks": rebuild_blocks,
        "fast_graphs": bool(fast_graphs),
        "fused_steps": eng.fused_steps,
        "rollbacks": eng.rollbacks,
        "reorder": bool(reorder),
        "reorder_seconds": reorder_seconds,
        "state_sha256": digest,
        **breakdown,
    }


def cpu_kernel_breakdown(eng: DEMEngine, steps: int) -> dict:
    """Seconds per step of each kernel group on a CPU over ``steps`` further moving steps
    (:meth:`DEMEngine.record_kernel_times`: the integration, the neighbour rebuild in the
    steps that needed one, the force gather), and how many rebuilds the steps needed."""
    times = eng.record_kernel_times()
    try:
        eng.run(steps, moving=True)
    finally:
        eng.kernel_times = None
    return {"cpu_kernel_seconds_per_step": times.per_step(), "cpu_kernel_rebuilds": times.rebuilds}


def state_digest(eng: DEMEngine) -> str:
    """SHA-256 of the final positions, velocities and broken-bond counts (input order)."""
    h = hashlib.sha256()
    for data in (eng.positions(), eng.velocities(), eng.broken_bonds()):
        h.update(np.ascontiguousarray(data).tobytes())
    return h.hexdigest()


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark for each requested particle count; JSON lines on stdout."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--particles", nargs="+", type=float, default=[1e4])
    parser.add_argument("--steps", type=int, default=None, help="timed steps (default: device dependent)")
    parser.add_argument("--block-dim", type=int, nargs="+", default=[256], help="CUDA block sizes to try")
    parser.add_argument(
        "--rebuild-blocks",
        type=int,
        nargs="+",
        default=[REBUILD_BLOCKS],
        help="CUDA blocks of the (mostly idle) rebuild kernels to try (0: one thread each; default the engine's)",
    )
    parser.add_argument(
        "--fast-graphs",
        type=int,
        nargs="+",
        default=[0],
        help="1: CUDA graphs without per-step rebuild kernels (rollback if needed); 0: with",
    )
    parser.add_argument(
        "--fused",
        type=int,
        nargs="+",
        default=[None],
        help="1: fused steps (forces and the next kick-drift in one kernel); 0: separate kernels "
        "(default: the engine's, fused on CUDA only)",
    )
    parser.add_argument(
        "--reorder",
        type=int,
        nargs="+",
        default=[0],
        help="1: re-sort the particles along a Morton curve before the timed steps; 0: cell rows",
    )
    args = parser.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    if wp.get_device(args.device).is_cpu and not wp.is_cpu_available():
        sys.exit(f"--device {args.device}: this Warp build cannot compile CPU kernels (a GPU-only build)")
    bw = copy_bandwidth(args.device, 1 << 24 if wp.get_device(args.device).is_cuda else 1 << 22)
    print(json.dumps({"device": args.device, "copy_bandwidth_bytes_per_second": bw, "warp": wp.__version__}))
    for n in args.particles:
        digests: dict[str, list] = {}
        variants = itertools.product(args.fused, args.fast_graphs, args.reorder, args.block_dim, args.rebuild_blocks)
        for fused, fast, reorder, block_dim, blocks in variants:
            fused = None if fused is None else bool(fused)
            res = bench(int(n), args.device, args.steps, bw, block_dim, blocks, bool(fast), bool(reorder), fused)
            digests.setdefault(res["state_sha256"], []).append(
                {
                    "fused_steps": res["fused_steps"],
                    "fast_graphs": bool(fast),
                    "reorder": bool(reorder),
                    "block_dim": block_dim,
                    "rebuild_blocks": blocks,
                }
            )
            print(json.dumps(res), flush=True)
        # every variant ran the same steps from the same start: one final state expected
        summary = {"particles_target": int(n), "variants": sum(len(v) for v in digests.values())}
        summary["all_final_states_bitwise_equal"] = len(digests) == 1
        summary["final_states"] = digests
        print(json.dumps(summary), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
