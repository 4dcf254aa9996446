"""Several faulting runs of one scene on one device (``python -m pipeline.fault --batch``).

Each realization settles, bonds and relaxes on its own (these phases end at a different
step in each realization), then the faulting phase of all of them runs in one
:class:`~pipeline.fault.batch.BatchEngine`: every launch advances every realization still
short of its last throw. Each realization's snapshots, checkpoints and ``dem.nc`` come
from its own :class:`~pipeline.fault.driver.FaultRun`, whose engine receives the
realization's state back from the batch, so every file holds the same data, bit for bit, as
the realization's run alone (tests/test_fault_batch.py). Only the timing attributes differ
(``wall_time_fault`` is the batch's, shared), and ``fault_batch_size`` records the batch.

Usage::

    python -m pipeline.fault --batch --scene scene.yaml \\
        --input r0/packing.nc r1/packing.nc --out r0/dem.nc r1/dem.nc [--device cuda] [--resume] \\
        [--checkpoint r0/dem.checkpoint.npz r1/dem.checkpoint.npz]

A failure of any realization (a settling that does not converge, a blow-up) fails the
whole batch and writes no file; ``--resume`` continues every realization from its own
checkpoint (``--checkpoint``, default ``<out>.checkpoint.npz``), the same file a single run
writes: a realization may be resumed alone from a batch's checkpoint and vice versa.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from pipeline.cli import StageError, batch_parser, check_batch_files, stage_entry
from pipeline.config import ConfigError, load_scene
from pipeline.fault.batch import BatchEngine
from pipeline.fault.driver import CHUNK, FaultRun, _check_device, read_packing
from pipeline.fault.engine import DEMError
from pipeline.io import sha256_of, write_dataset

log = logging.getLogger("pipeline.fault")


def fault_batch(runs: Sequence[FaultRun]) -> float:
    """The faulting phase of several runs in one batch; returns the batch's wall time [s].

    Every run must stand in its faulting phase (settled, bonded, relaxed, or resumed there).
    Snapshots are taken, and checkpoints written, per run exactly where its own run takes
    them (its fault clock at each target; every ``numerics.checkpoint_every`` of its steps).
    """
    scene = runs[0].scene
    throws = scene.snapshots.throws
    pending: list[list[tuple[float, int]]] = []
    for run in runs:
        if run.phase != "fault":
            raise StageError(f"internal error: a run joins the batch in phase '{run.phase}', not 'fault'")
        run.engine.set_damping(scene.dem.damping)
        done = [float(s["throw"]) for s in run.snapshots]
        pending.append(
            [
                (throw, target)
                for throw, target in zip(throws, run.target_steps, strict=True)
                if not any(abs(d - throw) < 1e-12 for d in done)
            ]
        )
    try:
        batch = BatchEngine([run.engine for run in runs])
    except DEMError as exc:
        raise StageError(str(exc)) from None
    every = scene.numerics.checkpoint_every
    t0 = time.perf_counter()
    while True:
        clocks = batch.clocks()
        for r, run in enumerate(runs):
            while pending[r] and clocks[r] >= pending[r][0][1]:
                throw, _ = pending[r].pop(0)
                batch.unstack(r, run.engine)
                run.snapshots.append(run._snapshot(throw))
                log.info(
                    "realization %d: throw %.3g m reached at step %d (%d broken bonds)",
                    r,
                    throw,
                    run.engine.steps_done,
                    int(run.snapshots[-1]["broken"].sum()) // 2,
                )
        active = [bool(p) for p in pending]
        if not any(active):
            break
        batch.set_active(active)
        m = min(CHUNK, min(p[0][1] - int(clocks[r]) for r, p in enumerate(pending) if p))
        try:
            batch.run(m, moving=True)
        except DEMError as exc:
            raise StageError(str(exc)) from None
        steps = batch.realization_steps()
        for r, run in enumerate(runs):
            if active[r] and run.checkpoint is not None and steps[r] // every > run.last_checkpoint // every:
                batch.unstack(r, run.engine)
                run.save_checkpoint()
    wall = time.perf_counter() - t0
    for run in runs:
        run.wall["fault"] += wall
        run.phase = "done"
    return wall


def run_fault_batch(
    scene_path: str | Path,
    input_paths: Sequence[str | Path],
    out_paths: Sequence[str | Path],
    device: str = "cpu",
    resume: bool = False,
    checkpoints: Sequence[str | Path] | None = None,
) -> list[Path]:
    """Run the faulting stage for several packings of one scene, faulting them in one batch.

    Parameters
    ----------
    scene_path : path
        Scene YAML (the same for every realization).
    input_paths, out_paths : sequence of path
        One packing.nc and one dem.nc per realization, in the same order.
    device : str
        As :func:`pipeline.fault.driver.run_fault`.
    resume : bool
        Continue each realization from its checkpoint.
    checkpoints : sequence of path, optional
        Each realization's checkpoint file (default ``<out>.checkpoint.npz``), the same
        file its single run would use, so a batch resumes single runs and vice versa.

    Returns
    -------
    list of Path
        The written files.
    """
    check_batch_files(input_paths, out_paths, "packings")
    outs = [Path(p) for p in out_paths]
    if checkpoints is None:
        ckpts = [out.with_name(out.name + ".checkpoint.npz") for out in outs]
    elif len(checkpoints) != len(outs):
        raise ConfigError(f"--checkpoint names {len(checkpoints)} files but --out {len(outs)} outputs")
    else:
        ckpts = [Path(c) for c in checkpoints]
    scene = load_scene(scene_path)
    packings = [read_packing(p, scene) for p in input_paths]
    device = _check_device(device)
    runs = []
    for packing, inp, ckpt in zip(packings, input_paths, ckpts, strict=True):
        runs.append(FaultRun(scene, packing, device, ckpt, f"{scene.sha256}:{sha256_of(inp)}"))
    for r, run in enumerate(runs):
        if resume:
            run.load_checkpoint()
        if run.phase in ("settle", "bond"):
            run.engine.set_damping(run.settle_damping)
        if run.phase == "settle":
            log.info("realization %d: settling", r)
            run.settle()
        if run.phase == "bond":
            run.bond()
    wall = fault_batch(runs)
    n_total = sum(run.engine.n for run in runs)
    steps = max(run.target_steps[-1] for run in runs)
    log.info(
        "faulted %d realizations (%d discs) in %.1f s: %.3g aggregate particle-steps/s",
        len(runs),
        n_total,
        wall,
        n_total * steps / wall if wall > 0 else math.inf,
    )
    written = []
    for run, inp, out in zip(runs, input_paths, outs, strict=True):
        ds = run.dataset()
        ds.attrs["fault_batch_size"] = len(runs)
        realization = run.packing.attrs.get("realization")
        written.append(
            write_dataset(
                ds,
                out,
                stage="fault",
                scene=scene,
                inputs=[inp],
                realization=None if realization is None else int(realization),
                seed=int(run.packing.attrs["seed"]) if "seed" in run.packing.attrs else None,
            )
        )
    for run in runs:
        with contextlib.suppress(FileNotFoundError):
            run.checkpoint.unlink()
    return written


def build_parser() -> argparse.ArgumentParser:
    """The batch entry's argument parser."""
    description = "DEM faulting of several packings of one scene, the faulting phase in one batch."
    parser = batch_parser("fault", description, "packing.nc", "dem.nc")
    parser.add_argument("--device", default="cpu", help="cpu | cuda | cuda:N | auto | cuda:auto")
    parser.add_argument("--resume", action="store_true", help="continue each realization from its checkpoint")
    parser.add_argument("--checkpoint", nargs="+", default=None, help="checkpoint files (default <out>.checkpoint.npz)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m pipeline.fault --batch``."""
    parser = build_parser()

    def run(args: argparse.Namespace) -> None:
        run_fault_batch(
            args.scene, args.input, args.out, device=args.device, resume=args.resume, checkpoints=args.checkpoint
        )

    return stage_entry(run, parser, argv)


if __name__ == "__main__":
    sys.exit(main())
