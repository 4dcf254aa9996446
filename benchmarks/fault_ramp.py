"""What the loading ramp does: broken bonds away from the fault and peak kinetic energy.

For each seed, packs the scene (default: config/config.yaml) with the pack stage's code,
settles and bonds it exactly as the faulting stage does (:class:`pipeline.fault.driver.FaultRun`),
then faults the same bonded state once per ramp duration (``fault.ramp_time``; 0 is the
full rate at once) to ``--throw``, sampling every ``--every`` steps. Prints one JSON object
per (seed, ramp)::

    python benchmarks/fault_ramp.py --seeds 1 2 --ramps 0 0.25 1 2 --throw 1.5

Fields: seed, ramp_time [s], ramp_steps, particles, bonds, throw (the wall's, at the end),
peak_kinetic_energy [J/m] and the time it occurred [s], block_kinetic_energy (0.5 M v^2 of
the hanging wall moving as a block at fault.rate, for scale), bonds (pairs) broken during the
faulting (``broken_before_faulting``: during the relaxation after bonding, left out) by zone
at the end: ``broken_near_fault`` (discs whose settled centre lies in the fault zone, the
wedge between the basement fault plane and the vertical through its tip, widened by
``--band`` m on either side), ``broken_away`` (outside it; split into ``broken_away_hanging``,
beyond the fault plane, and ``broken_away_foot``, beyond the vertical), and
``arrival_time`` [s]: when the mean vertical speed of the top
row of discs over the hanging wall first exceeds 10 % of the rate's vertical component
(the loading's first wave across the cover; its speed is ``height / arrival_time``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline import pack  # noqa: E402
from pipeline.config import load_scene  # noqa: E402
from pipeline.devices import init_warp_quietly  # noqa: E402
from pipeline.fault.driver import FaultRun  # noqa: E402


def fault_plane_distance(x: np.ndarray, z: np.ndarray, x0: float, dip: float) -> np.ndarray:
    """Signed distance [m] from the basement fault plane through (x0, 0) (positive: hanging wall, dip right)."""
    rad = math.radians(dip)
    return (x - x0) * math.sin(rad) - z * math.cos(rad)


def measure(scene, seed: int, ramps: list[float], throw: float, every: int, band: float, device: str) -> list[dict]:
    """Settle and bond once, then fault the same state for each ramp duration."""
    scene = scene.replace(**{"fault.throw": throw, "snapshots.throws": [throw], "fault.ramp_time": 0.0})
    d, p = scene.domain, scene.particles
    discs = pack.pack_discs(d.width, d.height, p.diameter_min, p.diameter_max, seed)
    packing = pack.packing_dataset(scene, discs)
    base = FaultRun(scene, packing, device, None, "bench")
    base.engine.set_damping(base.settle_damping)
    base.settle()
    base.bond()
    state = base.engine.get_state()
    n_bonds = base.n_bonds
    broken0 = base.engine.broken_bonds()  # broken while relaxing after bonding (not the loading's)
    f = scene.fault
    pos0 = base.engine.positions()
    dist = fault_plane_distance(pos0[:, 0], pos0[:, 1], f.x0, f.dip)
    # the fault zone: the wedge between the basement fault plane and the vertical through
    # x0 (the cover's band dips between the two), widened by the band on either side
    hanging = dist > band
    foot = (pos0[:, 0] - f.x0) * (1.0 if f.dip_direction == "right" else -1.0) < -band
    near = ~(hanging | foot)
    top = pos0[:, 1] > pos0[:, 1].max() - 2.0 * p.radius_max
    top_hw = top & (dist > 0.0) & (pos0[:, 0] > f.x0 + d.height / math.tan(math.radians(f.dip)) + 10.0)
    mass = base.engine.mass_np
    block_ke = 0.5 * float(np.sum(mass[dist > 0.0])) * f.rate**2
    v_vertical = f.rate * math.sin(math.radians(f.dip))
    out = []
    for ramp in ramps:
        sc = scene.replace(**{"fault.ramp_time": ramp})
        run = FaultRun(sc, packing, device, None, "bench")
        eng = run.engine
        eng.set_state(state)
        eng.set_damping(sc.dem.damping)
        target = eng.steps_to_slip(f.slip_for_throw(throw))
        ke_peak, t_peak, arrival = 0.0, 0.0, math.nan
        t0 = time.perf_counter()
        while eng.fault_steps < target:
            m = min(every, target - eng.fault_steps)
            eng.run(m, moving=True)
            ke = eng.kinetic_energy()
            t = eng.fault_steps * eng.tau
            if ke > ke_peak:
                ke_peak, t_peak = ke, t
            if math.isnan(arrival):
                vz = eng.velocities()[top_hw, 1]
                if -np.mean(vz) > 0.1 * v_vertical:
                    arrival = t
        wall = time.perf_counter() - t0
        broken = eng.broken_bonds() - broken0
        out.append(
            {
                "seed": seed,
                "rate": f.rate,
                "ramp_time": ramp,
                "ramp_steps": eng.ramp_steps,
                "ramp_slip": f.rate * ramp / 2.0,
                "particles": eng.n,
                "bonds": n_bonds,
                "timestep": eng.tau,
                "throw": eng.slip * math.sin(math.radians(f.dip)),
                "fault_steps": eng.fault_steps,
                "peak_kinetic_energy": ke_peak,
                "peak_time": t_peak,
                "block_kinetic_energy": block_ke,
                "final_kinetic_energy": eng.kinetic_energy(),
                "broken_before_faulting": int(broken0.sum()) // 2,
                "broken_total": int(broken.sum()) // 2,
                "broken_near_fault": int(broken[near].sum()) // 2,
                "broken_away": int(broken[~near].sum()) // 2,
                "broken_away_hanging": int(broken[hanging].sum()) // 2,
                "broken_away_foot": int(broken[foot].sum()) // 2,
                "band": band,
                "arrival_time": arrival,
                "seconds": wall,
                "device": str(eng.device),
            }
        )
        print(json.dumps(out[-1]), flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default=str(Path(__file__).resolve().parent.parent / "config" / "config.yaml"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--ramps", type=float, nargs="+", default=[0.0, 0.25, 1.0, 2.0])
    parser.add_argument("--throw", type=float, default=1.5, help="vertical throw at which each run stops [m]")
    parser.add_argument("--every", type=int, default=50, help="steps between samples")
    parser.add_argument("--band", type=float, default=15.0, help="half-width of the fault zone [m]")
    parser.add_argument("--rate", type=float, default=None, help="fault.rate [m/s] (default: the scene's)")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args(argv)
    init_warp_quietly()
    scene = load_scene(args.scene)
    if args.rate is not None:
        scene = scene.replace(**{"fault.rate": args.rate})
    for seed in args.seeds:
        measure(scene, seed, args.ramps, args.throw, args.every, args.band, args.device)
    return 0


if __name__ == "__main__":
    sys.exit(main())
