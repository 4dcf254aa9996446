"""Peak memory and wall time of the ensemble stage against the number of realizations; prints JSON.

Synthetic per-realization files on the default scene's grid (strain.nc and model.nc of
4 throws x 30 x 120 cells, dem.nc, and shots.nc of the default acquisition's size: 2 shots x
56 receivers x 2233 samples), written once with the test suite's generator (contracts of
docs/contracts.md), then ``python -m pipeline.ensemble`` over the first 10, 100, 1000 of them,
each in a fresh child process that reports its own peak RSS (``getrusage(RUSAGE_SELF)``) and
wall time. Optionally the report stage too (``--report``). Usage::

    nice python benchmarks/ensemble_memory.py [--counts 10 100 1000] [--workdir DIR] [--budget-mib 8] [--report]

Files are distinct per realization for the first ``--distinct`` realizations and copies (with
their ``realization`` and ``seed`` attributes rewritten) after that, which is enough for
memory and time, not for statistics.

What grows with the number of realizations N, and why (peak memory should not):

- disk, temporarily: the ensemble's spill, N x 8 bytes x (5 x cells + a gather's samples);
- ensemble.nc: the N x N ``gather_correlation`` (8 N^2 bytes per shot and component, an output
  of that size by nature, written a block of rows at a time) and the O(N) per-realization
  metrics; the memory holds one block (within ``--memory-budget``) and the metrics (a few kB
  per realization);
- wall time: reading and hashing N realizations' files, linearly; the gather-correlation pass
  reads the spill once per block of rows, ``ceil(8 N^2 x shots x components / (budget / 4))``
  times, so beyond the budget its volume grows as N^3 (N = 1000, 2 shots, 8 MiB: 8 passes).
  The spill is stored in column tiles of the chunk width, so each chunk is one contiguous read
  of ``budget / 4`` bytes: when the spill outgrows the page cache (2.6 GB at N = 1000 here),
  the passes stay bound by disk bandwidth, not by one seek per realization and chunk;
- the report: nothing but the O(N) metric variables it reads from ensemble.nc; it draws and
  lists at most ``pipeline.report.figures.REALIZATIONS_SHOWN`` realizations one by one.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

KINDS = ("strain", "model", "shots", "dem")
SHOT_SIZE = (56, 2233)  # receivers, samples of the default acquisition's shots.nc
SCENE_REALIZATIONS = 1000  # seeds listed in the benchmark's scene


def make_files(folder: Path, n: int, distinct: int) -> tuple[Path, list[Path]]:
    """Write the scene and the files of ``n`` realizations (``distinct`` of them generated)."""
    import netCDF4

    from pipeline.config import load_scene
    from tests.test_ensemble import DIPS, write_realization

    scene = load_scene(ROOT / "config" / "config.yaml")
    # one scene whatever n, so that files written for a larger n are reused for a smaller one
    scene = scene.replace(**{"realizations.seeds": list(range(1, max(n, SCENE_REALIZATIONS) + 1))})
    scene_path = folder / "scene.yaml"
    scene_path.write_text(scene.to_yaml())
    for k in range(n):
        target = folder / f"r{k}"
        if all((target / f"{kind}.nc").is_file() for kind in KINDS):
            continue
        if k < distinct:
            write_realization(folder, scene, k, DIPS[k % len(DIPS)], shot_size=SHOT_SIZE)
            continue
        source = folder / f"r{k % distinct}"
        target.mkdir(parents=True, exist_ok=True)
        for kind in KINDS:
            tmp = target / f".{kind}.nc.tmp"
            shutil.copyfile(source / f"{kind}.nc", tmp)
            with netCDF4.Dataset(tmp, "a") as handle:
                handle.setncattr("realization", k)
                handle.setncattr("seed", scene.seed_of(k))
            tmp.replace(target / f"{kind}.nc")
    return scene_path, [folder / f"r{k}" / f"{kind}.nc" for k in range(n) for kind in KINDS]


def child(argv: list[str]) -> None:
    """Run one stage in this process; print its exit code, wall time and peak RSS as JSON."""
    stage, rest = argv[0], argv[1:]
    if stage == "ensemble":
        from pipeline.ensemble import main
    else:
        from pipeline.report import main
    start = time.perf_counter()
    rc = main(rest)
    wall = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB
    print(json.dumps({"rc": rc, "wall_s": wall, "peak_rss_bytes": peak}))


def run_child(args: list[str]) -> dict:
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", *args]
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    if done.returncode != 0:
        raise SystemExit(f"child failed ({done.returncode}): {done.stderr.strip()[-2000:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    if result["rc"] != 0:  # e.g. files of --workdir written under other scene defaults: remove them
        raise SystemExit(f"stage {args[0]} exited {result['rc']}: {done.stderr.strip()[-2000:]}")
    return result


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2:])
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", type=int, nargs="+", default=[10, 100, 1000])
    parser.add_argument("--workdir", type=Path, help="keep the synthetic files here (reused when present)")
    parser.add_argument("--distinct", type=int, default=40, help="realizations generated; the rest are copies")
    parser.add_argument("--budget-mib", type=float, default=None, help="chunk budget of the ensemble stage")
    parser.add_argument("--report", action="store_true", help="time the report stage as well")
    parser.add_argument(
        "--report-only", action="store_true", help="time the report stage alone, on the ensemble_<N>.nc of a workdir"
    )
    args = parser.parse_args()
    folder = args.workdir or Path(tempfile.mkdtemp(prefix="ensemble_memory_"))
    folder.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    scene_path, files = make_files(folder, max(args.counts), args.distinct)
    generate = time.perf_counter() - start
    results = []
    for n in args.counts:
        chosen = [p for p in files if int(p.parent.name[1:]) < n]
        out = folder / f"ensemble_{n}.nc"
        extra = ["--memory-budget", str(args.budget_mib)] if args.budget_mib else []
        row = {"realizations": n, "input_bytes": sum(p.stat().st_size for p in chosen)}
        if not args.report_only:
            row["ensemble"] = run_child(
                ["ensemble", "--scene", str(scene_path), "--out", str(out), *extra, *map(str, chosen)]
            )
        row["ensemble_nc_bytes"] = out.stat().st_size
        if args.report or args.report_only:
            report_dir = folder / f"report_{n}"
            row["report"] = run_child(
                ["report", "--scene", str(scene_path), "--input", str(out), "--out", str(report_dir), *map(str, chosen)]
            )
        results.append(row)
        print(json.dumps(row), file=sys.stderr)
    print(
        json.dumps(
            {
                "benchmark": "ensemble_memory",
                "machine": platform.platform(),
                "cpus": os.cpu_count(),
                "python": platform.python_version(),
                "workdir": str(folder),
                "generate_s": generate,
                "results": results,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
