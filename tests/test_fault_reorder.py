"""Spatial reordering of the particles in memory leaves every result bit-identical.

docs/design.md §4.1, §6: :meth:`DEMEngine.reorder` re-sorts the particles along a Morton
curve of their current cells, carrying contact history, bond states and the segment history;
the neighbour rows stay sorted by original index, so the force sums do not change.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.fault.boundaries import box_boundaries
from pipeline.fault.engine import ContactMaterial, DEMEngine
from pipeline.fault.lattice import hex_lattice

R, RHO, K = 1.0, 2500.0, 7.8e7  # soft: the bonds break and the discs mix


def pile(reorder_every: int) -> DEMEngine:
    x, z = hex_lattice(20.0, 12.0, R)
    n = x.size
    eng = DEMEngine(
        x + 0.5,
        z,
        np.full(n, R),
        np.full(n, RHO * math.pi * R * R),
        np.zeros(n, np.int32),
        [ContactMaterial(K, K, K, 0.8, 0.3)],
        box_boundaries(21.0, 40.0, 0.3),
        gravity=9.81,
        damping=100.0,
        bond_range=0.05 * R,
        friction=True,
        skin=0.2 * R,
        batch=25,
        reorder_every=reorder_every,
    )
    eng.form_bonds()
    rng = np.random.default_rng(7)
    eng.set_velocities(rng.normal(0.0, 10.0, size=(n, 2)))  # fast enough to break bonds and mix
    return eng


def snapshot(eng: DEMEngine) -> tuple:
    return eng.positions(), eng.velocities(), eng.broken_bonds(), eng.contact_history()


def test_reordered_run_is_bit_identical_and_resumes_from_its_state():
    plain, sorted_ = pile(0), pile(25)
    for _ in range(8):
        plain.run(100)
        sorted_.run(100)
    assert sorted_.reorders > 0 and not np.array_equal(sorted_.perm, plain.perm)
    a, b = snapshot(plain), snapshot(sorted_)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])
    assert a[3] == b[3] and sum(v != 0 for v in a[3].values()) > 10  # friction was active
    assert a[2].sum() > 0  # bonds broke
    assert plain.elastic_energy() == sorted_.elastic_energy()
    # a state saved after reordering continues bit-identically in a fresh engine
    state = sorted_.get_state()
    fresh = pile(25)
    fresh.set_state(state)
    for eng in (plain, fresh):
        eng.run(200)
    assert np.array_equal(plain.positions(), fresh.positions())
    assert plain.contact_history() == fresh.contact_history()


def test_kernel_timing_leaves_the_steps_bit_identical():
    """Timing the CPU kernel groups (the throughput benchmark's breakdown) runs the same
    launches: the state is bitwise that of untimed steps, every step is counted, and the
    rebuilds counted are the steps whose flag asked for one."""
    plain, timed = pile(0), pile(0)
    times = timed.record_kernel_times()
    for eng in (plain, timed):
        eng.run(400)
    a, b = snapshot(plain), snapshot(timed)
    assert all(np.array_equal(u, v) for u, v in zip(a[:3], b[:3], strict=True)) and a[3] == b[3]
    assert times.steps == 400 and 0 < times.rebuilds < 400
    per_step = times.per_step()
    assert per_step["forces"] > 0 and per_step["integrate"] > 0 and per_step["rebuild"] > 0
    timed.kernel_times = None
    for eng in (plain, timed):
        eng.run(100)
    assert times.steps == 400 and np.array_equal(plain.positions(), timed.positions())
