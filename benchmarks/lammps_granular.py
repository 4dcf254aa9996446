"""Reference CPU throughput: LAMMPS's granular pair style on one core; prints one JSON line.

The faulting engine's single-core rate (``benchmarks/dem_throughput.py --device cpu``) is
only meaningful next to a reference measured on the same machine at the same time: a shared
sandbox's speed varies by half from one hour to the next. This times LAMMPS
(``pair_style gran/hooke/history``, ``fix nve/sphere``, ``fix enforce2d``) on a comparable
problem: a hexagonal lattice of about N equal discs (radius 1 m, 2500 kg/m^3 per unit
thickness, normal stiffness 7.8 GPa, friction 0.3, the engine's time step 0.1 sqrt(m/k)),
every disc in contact with its six neighbours (overlap 1e-4 of the radius), random
velocities of 1 mm/s, periodic in x and walled in z, the neighbour list checked every step
(skin 0.2 m, as the engine's). LAMMPS has no bonds and uses Newton's third law (each pair
once): it does less work per contact than the engine, which is why it is a reference and not
a copy of the engine's physics.

Runs in the project's environment (the material is ``dem_throughput.PAPER``) with the
``lammps`` Python module and its GRANULAR package (``pip install lammps``; the
PyPI wheel links MPICH: ``pip install mpich`` and put its ``lib`` on ``LD_LIBRARY_PATH``)::

    OMP_NUM_THREADS=1 python benchmarks/lammps_granular.py --particles 1e5 --steps 500
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

from dem_throughput import PAPER  # the engine benchmark's material: one owner of its values


def lattice_commands(n_target: int, seed: int) -> list[str]:
    """The LAMMPS input of the lattice benchmark (about ``n_target`` discs)."""
    radius = 1.0
    spacing = 2.0 * radius * (1.0 - 1e-4)
    columns = max(4, int(round(math.sqrt(4.0 * n_target / math.sqrt(3.0)) / 2.0)) * 2)
    rows = max(4, int(round(n_target / columns)) // 2 * 2)
    width = columns * spacing
    row_height = spacing * math.sqrt(3.0) / 2.0
    height = rows * row_height
    density, stiffness = PAPER["density"], PAPER["k"]
    mass = density * math.pi * radius**2
    tau = PAPER["dt_safety"] * math.sqrt(mass / stiffness)
    commands = [
        "units si",
        "dimension 2",
        "atom_style sphere",
        "boundary p f p",
        "comm_modify vel yes",
        f"lattice custom {spacing} a1 1 0 0 a2 0 {math.sqrt(3.0)} 0 a3 0 0 1 basis 0 0 0 basis 0.5 0.5 0",
        f"region box block 0 {width} {-0.5 * row_height} {height - 0.5 * row_height} -0.5 0.5 units box",
        "create_box 1 box",
        "create_atoms 1 region box",
        f"set type 1 diameter {2 * radius}",
        f"set type 1 density/disc {density}",
        # random velocities of up to 1 mm/s, so that contacts slide and update their history
        f"variable vx atom 1e-3*random(-1,1,{seed})",
        f"variable vy atom 1e-3*random(-1,1,{seed + 1})",
        "velocity all set v_vx v_vy 0.0",
        f"pair_style gran/hooke/history {stiffness} {stiffness} 0.0 0.0 0.3 0",
        "pair_coeff * *",
        "neighbor 0.2 bin",
        "neigh_modify delay 0 every 1 check yes",
        "fix integrate all nve/sphere disc",
        "fix plane all enforce2d",
        f"timestep {tau}",
        "thermo 0",
    ]
    return commands


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=float, default=1e5, help="target number of discs")
    parser.add_argument("--steps", type=int, default=500, help="timed steps (after as many warm-up steps / 5)")
    parser.add_argument("--seed", type=int, default=12345)
    args = parser.parse_args()
    if not (math.isfinite(args.particles) and 100 <= args.particles <= 1e8):
        parser.error(f"--particles must be within 100 and 1e8, not {args.particles}")
    if args.steps < 1:
        parser.error(f"--steps must be at least 1, not {args.steps}")
    try:
        import lammps
    except ImportError as exc:
        sys.exit(f"lammps_granular.py needs the lammps Python module (pip install lammps mpich): {exc}")
    lmp = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    if not lmp.has_package("GRANULAR"):
        sys.exit("this LAMMPS build has no GRANULAR package")
    commands = lattice_commands(int(args.particles), args.seed)
    steps = args.steps
    lmp.commands_list(commands)
    n = lmp.get_natoms()
    lmp.command(f"run {max(1, steps // 5)}")
    t0 = time.perf_counter()
    c0 = time.process_time()
    lmp.command(f"run {steps}")
    seconds = time.perf_counter() - t0
    cpu = time.process_time() - c0
    print(
        json.dumps(
            {
                "code": "LAMMPS gran/hooke/history",
                "lammps_version": lmp.version(),
                "particles": int(n),
                "steps": steps,
                "seconds": seconds,
                "cpu_seconds": cpu,
                "particle_steps_per_second": n * steps / seconds,
            }
        )
    )
    lmp.close()


if __name__ == "__main__":
    main()
