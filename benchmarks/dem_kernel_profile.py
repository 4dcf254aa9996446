"""Where a DEM step's time goes on a GPU: device time of each kernel, per step.

Builds the throughput benchmark's bonded lattice (benchmarks/dem_throughput.py), settles it,
then launches the faulting steps one kernel at a time (no CUDA graph) under Warp's activity
timer (``wp.timing_begin``: CUDA events around every launch) and sums each kernel's device
time. The rebuild kernels run every step and return at once unless a rebuild is due; their
launches are split into idle ones and rebuilds (a rebuild is a step whose ``build_lists``
launch took more than three times the median one). Prints one JSON object per particle
count::

    python benchmarks/dem_kernel_profile.py --device cuda --particles 1e5 3e5 1e6

Fields: per kernel the launches, total device milliseconds and microseconds per step, for
the rebuild kernels also the median idle launch and the mean rebuild launch; the sum over
kernels per step, the wall time per step of the same steps captured in a CUDA graph (what the
engine runs), and the gap between the two (launch and scheduling cost the kernel times do
not show). ``isolated_microseconds``: each kernel of a fused step alone, a CUDA graph of
many launches of it timed on the host, so without the timer's own cost: the first kernel
(``walls``), the same with the segments not moving or without the clock, and with every
stored segment mask cleared (its cost away from the segments), the idle ``build`` and the
``step``, and an empty one-thread kernel (the cost of a graph node). ``boundary``: the
discs near a segment and their mean segments. A last line gives each compiled kernel's
registers and spill memory per thread.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from dem_throughput import build  # noqa: E402

REBUILD_KERNELS = ("clear", "build")


@wp.kernel
def empty_kernel(flags: wp.array(dtype=wp.int32)):
    flags[0] = flags[0]


def kernel_name(result_name: str) -> str:
    """The engine's short name of a timed kernel (``forward kernel forces_1a2b`` -> ``forces``)."""
    name = result_name.removeprefix("forward kernel ")
    for short, key in (
        ("integrate", "integrate"),
        ("clear", "clear_cells"),
        ("walls", "bin_and_walls"),  # binning at a rebuild, the segment contacts (fused: the clock)
        ("build", "build_lists"),
        ("forces", "forces"),
        ("step", "step"),  # fused: forces, then the next kick-drift
    ):
        if key in name:  # a closure's kernel name carries its qualification and hash
            return short
    return name


def profile(n_target: int, device: str, steps: int, rebuild_blocks: int, fused: bool = True) -> dict:
    """Kernel device times of ``steps`` faulting steps of an ``n_target``-disc lattice."""
    eng = build(n_target, device, rebuild_blocks=rebuild_blocks, fused_steps=fused)
    eng.run(500, moving=False)
    eng.form_bonds()
    eng.run(500, moving=True)  # warm-up (kernels loaded, caches)
    plan = eng._plan(True, eng.fused_steps)  # the engine's own launches, one by one
    wp.synchronize_device(eng.device)
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
    eng._steps(plan, steps, eng._always)
    results = wp.timing_end()
    eng.steps_done += steps
    launches: dict[str, list[float]] = {}
    for res in results:
        launches.setdefault(kernel_name(res.name), []).append(res.elapsed)
    build_ms = launches.get("build", [])
    threshold = 3.0 * statistics.median(build_ms) if build_ms else 0.0
    rebuild_steps = [k for k, ms in enumerate(build_ms) if ms > threshold]
    kernels = {}
    for name, ms in launches.items():
        entry = {"launches": len(ms), "milliseconds": sum(ms), "microseconds_per_step": 1e3 * sum(ms) / steps}
        if name in REBUILD_KERNELS and len(ms) == steps:
            busy = set(rebuild_steps)
            idle = [t for k, t in enumerate(ms) if k not in busy]
            rebuilt = [t for k, t in enumerate(ms) if k in busy]
            entry["idle_median_microseconds"] = 1e3 * statistics.median(idle) if idle else 0.0
            entry["rebuild_mean_microseconds"] = 1e3 * statistics.mean(rebuilt) if rebuilt else 0.0
        kernels[name] = entry
    kernel_us = sum(k["microseconds_per_step"] for k in kernels.values())
    # the same number of steps as the engine runs them: CUDA graphs of eng.batch steps
    wp.synchronize_device(eng.device)
    t0 = time.perf_counter()
    eng.run(steps, moving=True)
    wp.synchronize_device(eng.device)
    graph_us = 1e6 * (time.perf_counter() - t0) / steps
    masks = eng._a["wall_mask"].numpy()
    near = masks[masks != 0]
    boundary = {
        "discs": int(near.size),
        "mean_segments": float(np.mean([bin(int(m)).count("1") for m in near])) if near.size else 0.0,
    }
    isolated = isolated_kernel_times(eng) if eng.fused_steps else {}
    return {
        "benchmark": "dem_kernel_profile",
        "device_name": eng.device.name if eng.device.is_cuda else "cpu",
        "warp": wp.__version__,
        "particles": int(eng.n),
        "steps": steps,
        "rebuild_blocks": rebuild_blocks,
        "fused_steps": fused,
        "rebuilds": len(rebuild_steps),
        "kernels": kernels,
        "kernel_microseconds_per_step": kernel_us,
        "graph_microseconds_per_step": graph_us,
        "graph_gap_microseconds_per_step": graph_us - kernel_us,
        "graph_particle_steps_per_second": eng.n / (graph_us * 1e-6),
        "isolated_microseconds": isolated,
        "boundary": boundary,
    }


def graph_microseconds(eng, launch, reps: int = 200) -> float:
    """Microseconds a launch of ``launch()`` takes in a CUDA graph of ``reps`` of them."""
    launch()  # loads the kernel's module before the capture
    wp.capture_begin(eng.device)
    try:
        for _ in range(reps):
            launch()
    finally:
        graph = wp.capture_end(eng.device)
    wp.capture_launch(graph)
    wp.synchronize_device(eng.device)
    t0 = time.perf_counter()
    for _ in range(3):
        wp.capture_launch(graph)
    wp.synchronize_device(eng.device)
    return 1e6 * (time.perf_counter() - t0) / (3 * reps)


def isolated_kernel_times(eng) -> dict[str, float]:
    """Each kernel of a fused step alone (see the module docstring). Leaves the engine's
    state changed: run it after the measurements that need the state."""
    a = eng._a
    walls = eng._walls_launch(True, 0, advance=True)
    build = eng._rebuild_force_launches(0)[2]
    step = eng._step_launch(0)
    times = {
        "empty": graph_microseconds(
            eng, lambda: wp.launch(empty_kernel, dim=1, inputs=[a["flags"]], device=eng.device)
        ),
        "walls": graph_microseconds(eng, lambda: eng._launch([walls])),
        "build_idle": graph_microseconds(eng, lambda: eng._launch([build])),
        "step": graph_microseconds(eng, lambda: eng._launch([step])),
    }
    # the clock's share: segments not moving (no ramp), and no clock at all
    still = eng._walls_launch(False, 0, advance=True)
    no_clock = eng._walls_launch(True, 0, advance=False)
    times["walls_not_moving"] = graph_microseconds(eng, lambda: eng._launch([still]))
    times["walls_no_clock"] = graph_microseconds(eng, lambda: eng._launch([no_clock]))
    saved = wp.clone(a["wall_mask"])
    a["wall_mask"].zero_()
    times["walls_no_segments"] = graph_microseconds(eng, lambda: eng._launch([walls]))
    times["walls_no_segments_no_clock"] = graph_microseconds(eng, lambda: eng._launch([no_clock]))
    wp.copy(a["wall_mask"], saved)
    return times


def kernel_resources(device: str) -> list[dict]:
    """Registers and local (spill) memory per thread of each DEM kernel Warp compiled for
    ``device``, read back from the kernel cache with CuPy (the driver's JIT for PTX, as Warp's
    own load), and the resident warps per SM (of 64) those registers allow at 256 threads a
    block. Empty where CuPy is missing."""
    try:
        import cupy
    except ImportError:
        return []
    arch = wp.get_device(device).arch
    rows = []
    for path in sorted(Path(wp.config.kernel_cache_dir).glob("*kernels*/module_codegen.sm*")):
        if path.suffix not in (".ptx", ".cubin"):
            continue
        names = sorted(set(re.findall(rb"(\w+_cuda_kernel_forward)", path.read_bytes())))
        try:
            module = cupy.RawModule(path=str(path))
        except Exception as exc:  # a module of another architecture
            rows.append({"module": path.parent.name, "error": str(exc)[:200]})
            continue
        for name in names:
            function = module.get_function(name.decode())
            function = getattr(function, "kernel", function)  # CuPy's RawKernel wraps a Function
            regs = cupy.cuda.driver.funcGetAttribute(4, function.ptr)  # CU_FUNC_ATTRIBUTE_NUM_REGS
            local = cupy.cuda.driver.funcGetAttribute(3, function.ptr)  # ..._LOCAL_SIZE_BYTES
            # registers are allocated per warp in units of 256 (32 threads x 8)
            per_warp = -(-regs * 32 // 256) * 256
            warps = min(64, (65536 // (per_warp * 8)) * 8) if regs else 64
            rows.append(
                {
                    "module": path.parent.name,
                    "kernel": kernel_name(name.decode()),
                    "registers": regs,
                    "local_bytes": local,
                    "resident_warps_per_sm": warps,
                    "arch": arch,
                }
            )
    return rows


def main(argv: list[str] | None = None) -> int:
    """Profile each requested particle count; JSON lines on stdout."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--particles", nargs="+", type=float, default=[1e5])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--rebuild-blocks", type=int, nargs="+", default=[0])
    parser.add_argument(
        "--fused", type=int, nargs="+", default=[1], help="1: fused steps (the default); 0: separate kernels"
    )
    args = parser.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    if not wp.get_device(args.device).is_cuda:
        parser.error("the kernel profile times CUDA activity: pass a CUDA --device")
    for n in args.particles:
        for fused in args.fused:
            for blocks in args.rebuild_blocks:
                print(json.dumps(profile(int(n), args.device, args.steps, blocks, bool(fused))), flush=True)
    print(json.dumps({"benchmark": "dem_kernel_resources", "kernels": kernel_resources(args.device)}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
