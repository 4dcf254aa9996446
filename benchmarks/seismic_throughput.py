"""Throughput of the seismic solvers, and the stage's cost per shot on the default chain.

Prints JSON with two parts.

``results``: for acoustic and elastic at space orders 4 and 8 and each thread count (1 = plain
C, no OpenMP; more: OpenMP): grid points x time steps per second of a shot (whole grid,
absorbing layers included; one elastic update = all five fields), from Devito's reported
operator time (``gpts_per_s``) and from the wall time around ``apply`` (``gpts_per_s_wall``);
the Operator's lowering time (symbolic -> C) and JIT compile+load time in a first process
(fresh Devito and operator caches), and the time a second process takes to get the same
Operator from the stage's operator cache (``second_process_load_seconds``). Each
configuration runs in its own subprocesses so that caches and thread pools do not leak
between measurements; the throughput is the best of 3 shots. The 1-minute load average
before each measurement is reported: other processes on the cores distort the figures,
OpenMP ones above all.

``chain`` (``--chain``): the seismic stage as the workflow runs it, on the default scene
(config/config.yaml) and a model.nc of its domain (12 m throw, air over the hanging wall; or
``--model``), with a fresh operator cache. A first process builds the Operator (the
``cold_cache_*`` ratios); then, with the cache warm (the workflow's steady state: the cache
outlives a run), the workflow's batched jobs: ``python -m pipeline.seismic --batch`` over
groups of ``--per-process`` realizations (default the scene's
``acquisition.realizations_per_process``) of ``--realizations`` (default the scene's seeds),
and for comparison one process per realization (``per_realization_*``). Per shot: Devito's
operator time, the stage time (shots.nc ``stage_seconds``, summed over a batch's files, which
partition its time from the entry to the last file's write, after the interpreter has
imported the stage's modules; the libraries' own lazy imports, SymPy's and netCDF4, are
made with them) and the process wall time. The stage processes run with Python's bytecode
cache on (``PYTHONDONTWRITEBYTECODE`` removed from their environment), as in a user's
installation. ``stage_to_operator_ratio`` and
``process_to_operator_ratio``: of the batched jobs, the median over ``--repeat`` repetitions
of them (default 3; each repetition's figure in ``stage_to_operator_ratio_runs``: the
figures of one process move by 0.05-0.1 on a shared machine), against the target
``stage_to_operator_target`` (1.2). ``operator_cache_entry_bytes``: the size of the operator
cache's entry.

    python benchmarks/seismic_throughput.py [--size 400] [--steps 400] [--threads 1,2] [--chain]
    python benchmarks/seismic_throughput.py --chain --no-sweep     # the chain figures only
    python benchmarks/seismic_throughput.py --chain --no-sweep --realizations 8   # a larger group
    python benchmarks/seismic_throughput.py --chain --no-sweep --repeat 10        # a tighter median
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

#: The batched stage's time per shot should stay within this multiple of the operator time.
STAGE_TO_OPERATOR_TARGET = 1.2


def worker(physics: str, so: int, threads: int, size: int, steps: int) -> dict:
    """Build one solver, time lowering, JIT and two shots; return the figures."""
    import numpy as np
    from devito import configuration

    configuration["log-level"] = "ERROR"
    sys.path.insert(0, str(ROOT))
    from pipeline.seismic.analytic import ricker
    from pipeline.seismic.opcache import OperatorCache
    from pipeline.seismic.solver import GridLayout, Solver, choose_dt

    cache = OperatorCache(Path(os.environ["TMPDIR"]) / "operators")

    dx, vp, f0 = 2.0, 3000.0, 25.0
    top = "free_surface"
    lay = GridLayout.build(size, size, dx, 0.0, 0.0, 40.0, top, so)
    dt = choose_dt(dx, vp, so)
    solver = Solver(physics, lay, so, dt, steps + 1, vp, f0, 100, ("pressure",), nthreads=threads, cache=cache)
    vs = np.full(lay.shape, vp / np.sqrt(3.0)) if physics == "elastic" else None
    solver.set_model(np.full(lay.shape, vp), vs, np.full(lay.shape, 2300.0))
    solver.operator  # noqa: B018 - lower, JIT compile (or load from Devito's cache), store in the cache
    w = ricker(np.arange(steps + 1) * dt, f0)
    recs = np.column_stack([np.linspace(10.0, (size - 10) * dx, 100), np.full(100, 4.0)])
    runs, ops = [], []
    for _ in range(3):
        t0 = time.perf_counter()
        solver.shot((size * dx / 2, 10.0), recs, w)
        runs.append(time.perf_counter() - t0)
        ops.append(solver.last_operator_seconds)
    updates = solver.grid_points * (steps + 1)  # the Operator runs time 0 .. nt - 1
    return {
        "physics": physics,
        "space_order": so,
        "threads": threads,
        "grid": list(lay.shape),
        "steps": steps,
        "gpts_per_s": updates / min(ops),
        "gpts_per_s_wall": updates / min(runs),
        "operator_seconds": min(ops),
        "run_seconds": min(runs),
        "lowering_seconds": solver.build_seconds,
        "jit_seconds": solver.compile_seconds,
        "operator_source": solver.operator_source,
        "operator_cache_load_seconds": solver.cache_load_seconds,
    }


def default_chain_model(path: Path, scene) -> Path:
    """A model.nc of the scene's domain: its largest throw on the scene's fault, air over the
    dropped hanging wall, the top layer's vp0 and rho0, a 12 m wide fault zone at 0.87 vp0."""
    import numpy as np
    import xarray as xr

    w, h, hc = scene.domain.width, scene.domain.height, scene.grid.spacing
    rock = scene.materials[scene.layers[-1].material]
    throw = max(scene.snapshots.throws)
    x, z = np.arange(hc / 2, w, hc), np.arange(hc / 2, h, hc)
    X, Z = np.meshgrid(x, z)
    xf = scene.fault.x0 + Z / np.tan(np.radians(scene.fault.dip))
    solid = Z < np.where(X > xf, h - throw, h)
    vp = np.where(solid, np.where(np.abs(X - xf) < 6.0, 0.87, 1.0) * rock.vp0, 0.0)[None]
    rho = np.where(solid, rock.rho0, 0.0)[None]
    dims = ("throw", "z", "x")
    xr.Dataset(
        {
            "vp": (dims, vp, {"units": "m s-1", "long_name": "P-wave velocity"}),
            "vs": (dims, vp / np.sqrt(3.0), {"units": "m s-1", "long_name": "S-wave velocity"}),
            "rho": (dims, rho, {"units": "kg m-3", "long_name": "bulk density"}),
        },
        coords={
            "throw": ("throw", [throw], {"units": "m", "long_name": "throw"}),
            "z": ("z", z, {"units": "m", "long_name": "height above the model base"}),
            "x": ("x", x, {"units": "m", "long_name": "x"}),
        },
    ).to_netcdf(path)
    return path


def _stage_process(cmd: list[str], outs: list[Path], env: dict, timeout: float, label: str) -> dict:
    """Run one stage process; its figures per shot from the shots.nc files it wrote."""
    import xarray as xr

    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    wall = time.perf_counter() - t0
    if proc.returncode:
        raise RuntimeError((proc.stderr.strip().splitlines() or ["failed"])[-1])
    files = []
    for out in outs:
        with xr.open_dataset(out) as ds:
            files.append({**ds.attrs, "shots": ds.sizes["shot"]})
    shots = sum(f["shots"] for f in files)
    op = sum(f["operator_seconds"] for f in files)
    stage = sum(f["stage_seconds"] for f in files)  # a batch's files partition its stage time
    first = files[0]
    return {
        "process": label,
        "realizations": len(files),
        "operator_source": first["operator_source"],
        "shots": shots,
        "operator_seconds_per_shot": op / shots,
        "stage_seconds_per_shot": stage / shots,
        "process_seconds_per_shot": wall / shots,
        "build_seconds": first["operator_build_seconds"],
        "compile_seconds": first["operator_compile_seconds"],
        "cache_load_seconds": first["operator_cache_load_seconds"],
        "grid_point_updates": sum(f["grid_point_updates"] for f in files),
        "mgpts_per_s_operator": sum(f["grid_point_updates"] for f in files) / op / 1e6,
    }


def _ratios(runs: list[dict]) -> tuple[float, float]:
    shots = sum(r["shots"] for r in runs)
    op = sum(r["operator_seconds_per_shot"] * r["shots"] for r in runs) / shots
    stage = sum(r["stage_seconds_per_shot"] * r["shots"] for r in runs) / shots
    proc = sum(r["process_seconds_per_shot"] * r["shots"] for r in runs) / shots
    return round(stage / op, 3), round(proc / op, 3)


def chain(
    model: str | None,
    realizations: int | None,
    per_process: int | None,
    threads: int,
    timeout: float,
    repeat: int = 3,
) -> dict:
    """The stage as the workflow runs it, with a fresh operator cache.

    A first process fills the cache (the ``cold_cache_*`` ratios); then, with the cache warm,
    the workflow's batched jobs (``--batch`` over groups of ``per_process`` realizations, the
    scene's ``acquisition.realizations_per_process`` by default), ``repeat`` times
    (``stage_to_operator_ratio``: the median), and, for comparison, one process per
    realization (``per_realization_*``).
    """
    import statistics

    sys.path.insert(0, str(ROOT))
    from pipeline.config import load_scene
    from pipeline.seismic.batching import realizations_per_process

    scene_path = ROOT / "config" / "config.yaml"
    scene = load_scene(scene_path)
    n_real = realizations or len(scene.realizations.seeds)
    per = min(per_process or realizations_per_process(scene), n_real)
    with tempfile.TemporaryDirectory(prefix="seismic-chain-") as tmp:
        tmp = Path(tmp)
        model_path = Path(model) if model else default_chain_model(tmp / "model.nc", scene)
        env = dict(
            os.environ,
            TMPDIR=str(tmp),
            FAULTDEM_OPERATOR_CACHE=str(tmp / "operators"),
            PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
            OMP_NUM_THREADS=str(threads),
        )
        # Python's default: modules imported inside the stage's window (lazily, by the
        # libraries) load from their bytecode cache, as in a user's installation, instead of
        # being compiled from source in every process where the environment forbids the cache
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        base = [sys.executable, "-m", "pipeline.seismic", "--scene", str(scene_path), "--threads", str(threads)]
        seeds = len(scene.realizations.seeds)  # provenance index of realization k: k modulo the scene's seeds

        def single(k: int, label: str) -> dict:
            out = tmp / f"alone{k}.nc"
            cmd = [*base, "--input", str(model_path), "--out", str(out), "--realization", str(k % seeds)]
            return _stage_process(cmd, [out], env, timeout, label)

        load_before = round(os.getloadavg()[0], 2)
        try:
            cold = single(0, "fills the cache")
            entry_bytes = sum(p.stat().st_size for p in (tmp / "operators").glob("*.pkl"))
            alone = [single(k, f"realization {k}") for k in range(n_real)]
            repetitions = []
            for rep in range(repeat):
                batched = []
                for start in range(0, n_real, per):
                    ks = list(range(start, min(start + per, n_real)))
                    outs = [tmp / f"batch{k}.nc" for k in ks]
                    cmd = [*base, "--batch", "--input", *[str(model_path)] * len(ks), "--out", *map(str, outs)]
                    cmd += ["--realization", *(str(k % seeds) for k in ks)]
                    label = f"realizations {ks[0]}-{ks[-1]}, repetition {rep + 1}"
                    batched.append(_stage_process(cmd, outs, env, timeout, label))
                repetitions.append(batched)
        except (RuntimeError, subprocess.TimeoutExpired) as exc:
            return {"error": str(exc)}
    runs = [_ratios(batched) for batched in repetitions]
    stage = statistics.median(r[0] for r in runs)
    proc = statistics.median(r[1] for r in runs)
    alone_stage, alone_proc = _ratios(alone)
    return {
        "scene": str(scene_path.relative_to(ROOT)),
        "model": model or "synthetic: the scene's fault at its largest throw",
        "threads": threads,
        "realizations": n_real,
        "realizations_per_process": per,
        "repetitions": repeat,
        "cold_cache": cold,
        "operator_cache_entry_bytes": entry_bytes,
        "batched": [job for batched in repetitions for job in batched],
        "per_realization": alone,
        "stage_to_operator_ratio": stage,
        "stage_to_operator_ratio_runs": [r[0] for r in runs],
        "stage_to_operator_target": STAGE_TO_OPERATOR_TARGET,
        "process_to_operator_ratio": proc,
        "process_to_operator_ratio_runs": [r[1] for r in runs],
        "per_realization_stage_to_operator_ratio": alone_stage,
        "per_realization_process_to_operator_ratio": alone_proc,
        "cold_cache_stage_to_operator_ratio": _ratios([cold])[0],
        "cold_cache_process_to_operator_ratio": _ratios([cold])[1],
        "load_average_before": load_before,
        "load_average_after": round(os.getloadavg()[0], 2),
        "python_bytecode_cache": True,  # the stage processes may write and read .pyc files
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
    parser.add_argument("--chain", action="store_true", help="also time the stage on the default chain")
    parser.add_argument("--no-sweep", action="store_true", help="skip the throughput sweep")
    parser.add_argument("--model", help="model.nc for --chain (default: a synthetic one of the scene)")
    parser.add_argument("--realizations", type=int, help="realizations of --chain (default: the scene's)")
    parser.add_argument(
        "--per-process", type=int, help="realizations per batched process of --chain (default: the scene's)"
    )
    parser.add_argument("--chain-threads", type=int, default=1, help="OpenMP threads of --chain")
    parser.add_argument("--repeat", type=int, default=3, help="repetitions of --chain's batched jobs")
    parser.add_argument(
        "--worker", nargs=5, metavar=("PHYSICS", "SO", "THREADS", "SIZE", "STEPS"), help=argparse.SUPPRESS
    )
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error(f"--repeat must be at least 1, not {args.repeat}")
    if args.worker:
        p, so, th, size, steps = args.worker
        print(json.dumps(worker(p, int(so), int(th), int(size), int(steps))))
        return 0
    import devito

    results = []
    sweep = [] if args.no_sweep else args.physics.split(",")
    for physics in sweep:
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
                        mgpts_per_s_wall=round(max(cold["gpts_per_s_wall"], cached["gpts_per_s_wall"]) / 1e6, 2),
                        lowering_seconds=round(cold["lowering_seconds"], 3),
                        jit_cold_seconds=round(cold["jit_seconds"], 3),
                        compile_cold_seconds=round(cold["lowering_seconds"] + cold["jit_seconds"], 3),
                        second_process_operator=cached["operator_source"],
                        second_process_load_seconds=round(
                            cached["operator_cache_load_seconds"] + cached["lowering_seconds"] + cached["jit_seconds"],
                            3,
                        ),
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
    if args.chain:
        try:
            report["chain"] = chain(
                args.model, args.realizations, args.per_process, args.chain_threads, args.timeout, args.repeat
            )
        except ImportError as exc:  # the stage's I/O libraries are not installed here
            report["chain"] = {"error": f"{type(exc).__name__}: {exc}"}
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
