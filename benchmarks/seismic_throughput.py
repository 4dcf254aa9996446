"""Throughput of the seismic solvers: grid-point updates per second and compile times.

Prints JSON: for acoustic and elastic at space orders 4 and 8 with 1 and 2 OpenMP threads
(1 thread = plain C, no OpenMP): grid points x time steps per second of a shot (whole grid,
absorbing layers included; one elastic update = all five fields), the Operator's lowering
time (symbolic -> C, paid by every new process), and the JIT compile+load time cold (fresh
Devito cache directory) and cached (second process, same cache). Each configuration runs
in its own subprocess so that caches and thread pools do not leak between measurements; the
throughput is the best of 3 shots in each of the two processes. The 1-minute load average
before each measurement is reported: other processes on the cores distort the figures,
OpenMP ones above all (a descheduled thread stalls its team at every barrier).

    python benchmarks/seismic_throughput.py [--size 400] [--steps 400] [--threads 1,2]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def worker(physics: str, so: int, threads: int, size: int, steps: int) -> dict:
    """Build one solver, time lowering, JIT and two shots; return the figures."""
    import numpy as np
    from devito import configuration

    configuration["log-level"] = "ERROR"
    sys.path.insert(0, str(ROOT))
    from pipeline.seismic.analytic import ricker
    from pipeline.seismic.solver import GridLayout, Solver, choose_dt

    dx, vp, f0 = 2.0, 3000.0, 25.0
    top = "free_surface"
    lay = GridLayout.build(size, size, dx, 0.0, 0.0, 40.0, top, so)
    dt = choose_dt(dx, vp, so)
    solver = Solver(physics, lay, so, dt, steps + 1, vp, f0, 100, ("pressure",), nthreads=threads)
    vs = np.full(lay.shape, vp / np.sqrt(3.0)) if physics == "elastic" else None
    solver.set_model(np.full(lay.shape, vp), vs, np.full(lay.shape, 2300.0))
    t0 = time.perf_counter()
    op = solver.operator
    lowering = time.perf_counter() - t0
    t0 = time.perf_counter()
    op.cfunction  # noqa: B018 - JIT compile (or load from the cache) and dlopen
    jit = time.perf_counter() - t0
    w = ricker(np.arange(steps + 1) * dt, f0)
    recs = np.column_stack([np.linspace(10.0, (size - 10) * dx, 100), np.full(100, 4.0)])
    runs = []
    for _ in range(3):
        t0 = time.perf_counter()
        solver.shot((size * dx / 2, 10.0), recs, w)
        runs.append(time.perf_counter() - t0)
    run = min(runs)
    updates = solver.grid_points * (steps + 1)  # the Operator runs time 0 .. nt - 1
    return {
        "physics": physics,
        "space_order": so,
        "threads": threads,
        "grid": list(lay.shape),
        "steps": steps,
        "gpts_per_s": updates / run,
        "run_seconds": run,
        "lowering_seconds": lowering,
        "jit_seconds": jit,
    }


def spawn(args: list[str], cache: str, timeout: float) -> dict:
    env = dict(os.environ, TMPDIR=cache, OMP_NUM_THREADS=args[2], OMP_PROC_BIND="false")
    cmd = [sys.executable, __file__, "--worker", *args]
    try:
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, check=True)
    except subprocess.TimeoutExpired:
        return {"error": f"timeout after {timeout:.0f} s"}
    except subprocess.CalledProcessError as exc:
        return {"error": exc.stderr.strip().splitlines()[-1] if exc.stderr.strip() else "failed"}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=400, help="region-of-interest nodes per side (dx 2 m)")
    parser.add_argument("--steps", type=int, default=400, help="time steps per timed shot")
    parser.add_argument("--threads", default="1,2", help="comma-separated thread counts")
    parser.add_argument("--orders", default="4,8")
    parser.add_argument("--physics", default="acoustic,elastic")
    parser.add_argument("--timeout", type=float, default=600.0, help="per-measurement limit [s]")
    parser.add_argument(
        "--worker", nargs=5, metavar=("PHYSICS", "SO", "THREADS", "SIZE", "STEPS"), help=argparse.SUPPRESS
    )
    args = parser.parse_args(argv)
    if args.worker:
        p, so, th, size, steps = args.worker
        print(json.dumps(worker(p, int(so), int(th), int(size), int(steps))))
        return 0
    import devito

    results = []
    for physics in args.physics.split(","):
        for so in (int(s) for s in args.orders.split(",")):
            for threads in (int(t) for t in args.threads.split(",")):
                wargs = [physics, str(so), str(threads), str(args.size), str(args.steps)]
                with tempfile.TemporaryDirectory(prefix="devito-bench-") as cache:
                    cold = spawn(wargs, cache, args.timeout)
                    cached = spawn(wargs, cache, args.timeout)
                entry = {
                    "physics": physics,
                    "space_order": so,
                    "threads": threads,
                    "load_average_before": round(os.getloadavg()[0], 2),
                }
                if "error" in cold or "error" in cached:
                    entry["error"] = cold.get("error") or cached.get("error")
                else:
                    entry.update(
                        grid=cold["grid"],
                        steps=cold["steps"],
                        gpts_per_s=max(cold["gpts_per_s"], cached["gpts_per_s"]),
                        mgpts_per_s=round(max(cold["gpts_per_s"], cached["gpts_per_s"]) / 1e6, 2),
                        compile_cold_seconds=round(cold["lowering_seconds"] + cold["jit_seconds"], 3),
                        compile_cached_seconds=round(cached["lowering_seconds"] + cached["jit_seconds"], 3),
                        lowering_seconds=round(cached["lowering_seconds"], 3),
                        jit_cold_seconds=round(cold["jit_seconds"], 3),
                        jit_cached_seconds=round(cached["jit_seconds"], 3),
                    )
                results.append(entry)
                print(json.dumps(entry), file=sys.stderr, flush=True)
    report = {
        "benchmark": "seismic_throughput",
        "unit": "grid points x time steps per second (whole grid incl. absorbing layers)",
        "machine": {
            "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(),
            "devito": devito.__version__,
        },
        "results": results,
    }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
