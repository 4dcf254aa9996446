"""Fused steps (the forces of one step and the kick-drift of the next in one kernel) give the
bits of the separate kernels.

docs/design.md §4.1: the ``step`` kernel reads positions, velocities, spins and segments
from one buffer and writes the other; the rebuild request alternates between two flag slots.
Every test runs the same assembly fused and unfused and compares the whole state, bit for
bit, over batches that end in either buffer, with neighbour rebuilds in both.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.fault import kernels as K
from pipeline.fault.batch import BatchEngine
from pipeline.fault.boundaries import fault_boundaries
from pipeline.fault.engine import ContactMaterial, DEMEngine
from pipeline.fault.lattice import hex_lattice

R, RHO, K_SOFT = 1.0, 2500.0, 7.8e7  # soft: bonds break, discs slide and rebuilds are frequent
WIDTH, HEIGHT = 24.0, 10.0


def faulting_block(
    fused: bool,
    rotation: bool = False,
    seed: int = 3,
    batch: int = 37,
    device: str = "cpu",
    fast_graphs: bool = False,
    slot_major: bool | None = None,
    rebuild_blocks: int | None = None,
    block_dim: int = 256,
) -> DEMEngine:
    """A bonded lattice between normal-fault boundaries, shaken so that it breaks and slides."""
    x, z = hex_lattice(WIDTH, HEIGHT, R)
    n = x.size
    rng = np.random.default_rng(seed)
    radius = R * (1.0 - 0.05 * rng.random(n))
    eng = DEMEngine(
        x,
        z,
        radius,
        RHO * math.pi * radius**2,
        np.zeros(n, np.int32),
        [ContactMaterial(K_SOFT, K_SOFT, K_SOFT, 0.8, 0.3)],
        fault_boundaries(WIDTH, HEIGHT, 0.4 * WIDTH, 60.0, "right", "normal", rate=2.0, friction=0.3),
        gravity=9.81,
        damping=100.0,
        bond_range=0.05 * R,
        skin=0.05 * R,  # a thin skin: a rebuild every few steps
        max_slip=5.0,
        batch=batch,
        fused_steps=fused,
        rotation=rotation,
        device=device,
        fast_graphs=fast_graphs,
        slot_major=slot_major,
        block_dim=block_dim,
        **({} if rebuild_blocks is None else {"rebuild_blocks": rebuild_blocks}),
    )
    eng.form_bonds()
    eng.set_velocities(rng.normal(0.0, 3.0, size=(n, 2)))
    return eng


def assert_same_state(a: DEMEngine, b: DEMEngine) -> None:
    sa, sb = a.get_state(), b.get_state()
    assert sa.keys() == sb.keys()
    for key in sa:
        assert np.array_equal(sa[key], sb[key]), key


def run_both(fused: DEMEngine, separate: DEMEngine) -> None:
    """Settle and fault both engines the same steps, then compare their states."""
    for eng in (fused, separate):
        eng.run(120, moving=False)  # batches of 37, 37, 37, 9 steps: both buffers at the end
        eng.run(700, moving=True)
    assert_same_state(fused, separate)


@pytest.mark.parametrize("rotation", [False, True])
def test_fused_steps_give_the_bits_of_separate_kernels(rotation):
    fused, separate = faulting_block(True, rotation), faulting_block(False, rotation)
    run_both(fused, separate)
    assert fused.broken_bonds().sum() > 0 and fused.slip > 0
    assert sum(v != 0 for v in fused.contact_history().values()) > 10
    if rotation:
        assert np.abs(fused.angular_velocities()).max() > 0
    # batches of one step (no fused launch at all) and of two (one) continue the same bits
    for steps, eng_batch in ((1, 1), (2, 2), (5, 2)):
        for eng in (fused, separate):
            eng.batch = eng_batch
            eng.run(steps, moving=True)
        assert_same_state(fused, separate)
    assert fused.elastic_energy() == separate.elastic_energy()
    assert fused.kinetic_energy() == separate.kinetic_energy()


@pytest.mark.parametrize("fused, rotation", [(True, False), (False, False), (True, True)])
def test_the_gpu_slot_layout_gives_the_bits_of_the_cpu_layout(fused, rotation):
    """The slot-major layout of a GPU (whose pair loop loads each slot one contact ahead)
    run on the CPU gives the bits of the particle-major layout, through bond breaks, sliding
    and rebuilds: the contact a slot's history and bond state are applied to is the same."""
    gpu_layout = faulting_block(fused, rotation, slot_major=True)
    cpu_layout = faulting_block(fused, rotation, slot_major=False)
    assert gpu_layout.slot_major and not cpu_layout.slot_major
    run_both(gpu_layout, cpu_layout)
    assert gpu_layout.broken_bonds().sum() > 0
    assert sum(v != 0 for v in gpu_layout.contact_history().values()) > 10


@pytest.mark.parametrize("fused, rotation", [(True, False), (False, True)])
def test_a_few_threads_striding_over_the_discs_give_the_bits_of_one_a_disc(fused, rotation):
    """``bin_and_walls`` on fewer threads than discs (each loads ``WALL_LANES`` stored
    segment masks at a time, then bins, finds segments and sums segment contacts for those
    discs) gives the bits of one thread a disc, through rebuilds, bond breaks and sliding on
    the segments. 7 threads for 58 discs: a full group of eight each, then a short one."""
    striding = faulting_block(fused, rotation, rebuild_blocks=1, block_dim=7)
    one_each = faulting_block(fused, rotation, rebuild_blocks=0)
    assert striding._walls_threads() == 7 and one_each._walls_threads() == striding.n
    assert 7 * K.WALL_LANES < striding.n < 14 * K.WALL_LANES
    run_both(striding, one_each)
    assert (striding._a["wall_mask"].numpy() != 0).sum() > 5
    assert striding.broken_bonds().sum() > 0 and striding.slip > 0


def test_a_batch_on_fewer_walls_threads_than_realizations_gives_the_bits_of_one_a_disc():
    """A batch whose ``bin_and_walls`` strides over its particles on fewer threads than it
    has realizations (each of which has a thread of its own for its clock and segments)
    gives the bits of one thread a particle."""
    runs = []
    for blocks, dim in ((1, 2), (0, 256)):
        engines = [faulting_block(True, seed=s) for s in (3, 4, 5)]
        batch = BatchEngine(engines, rebuild_blocks=blocks, block_dim=dim)
        assert (batch._walls_threads() == 2) == (blocks == 1)
        batch.run(300, moving=True)
        runs.append(batch)
    assert_same_state(*runs)
    assert all(runs[0].realization_state(r)["slip"][0] > 0 for r in range(3))


def test_fused_steps_rebuild_in_both_buffers_and_clear_both_flags():
    """With a thin skin the lists are rebuilt in steps of either buffer; between batches both
    rebuild-request slots are clear, so a checkpoint never carries a request of the second."""
    eng = faulting_block(True)
    before = eng._a["x_ref"].numpy().copy()
    rebuilt = 0
    for _ in range(20):
        eng.run(2, moving=True)  # each batch: kick-drift in buffer 0, one fused step into buffer 1
        flags = eng._flags()
        assert flags[K.FLAG_REBUILD] == 0 and flags[K.FLAG_REBUILD_ALT] == 0
        x_ref = eng._a["x_ref"].numpy()
        rebuilt += not np.array_equal(x_ref, before)
        before = x_ref.copy()
    assert rebuilt > 5


def test_fused_batch_with_a_frozen_realization_gives_the_bits_of_separate_kernels():
    """In a batch, the fused kernel copies a frozen realization's state to the other buffer
    unchanged (its particles and its segments)."""
    runs = {}
    for fused in (True, False):
        engines = [faulting_block(fused, seed=s) for s in (3, 4)]
        batch = BatchEngine(engines)
        batch.set_active([True, False])
        start = batch.realization_state(1)
        batch.run(300)
        frozen = batch.realization_state(1)
        for key in ("x", "v", "wall_p0", "wall_p1", "wall_u", "clock", "slip"):
            assert np.array_equal(frozen[key], start[key]), key
        runs[fused] = batch
    assert_same_state(runs[True], runs[False])


def test_a_realization_frozen_after_moving_keeps_its_segments_clock_and_slip():
    """A realization frozen after its segments moved stays exactly where it stopped, in
    fused steps too: the second buffer of its segments, clock and slip (older values from
    the steps before) is overwritten with the current ones, never read."""
    batch = BatchEngine([faulting_block(True, seed=s, batch=36) for s in (3, 4)])
    batch.run(143, moving=True)  # batches that end in either buffer
    batch.set_active([True, False])
    start = batch.realization_state(1)
    batch.run(150, moving=True)
    frozen = batch.realization_state(1)
    for key in ("x", "v", "wall_p0", "wall_p1", "wall_u", "clock"):
        assert np.array_equal(frozen[key], start[key]), key
    # the slip; its second entry, the slip at the last rebuild, follows the batch's rebuilds
    assert frozen["slip"][0] == start["slip"][0] and frozen["slip"][1] == frozen["slip"][0]
    assert batch.realization_state(0)["clock"][0] == start["clock"][0] + 150


def test_a_state_saved_before_the_second_rebuild_slot_resumes_to_the_same_bits():
    """Checkpoints of the previous layout hold six flags; the seventh (the second buffer's
    rebuild request) is clear between batches, so such a state continues bit for bit."""
    eng = faulting_block(True)
    eng.run(100, moving=True)
    state = eng.get_state()
    assert state["flags"].shape == (K.N_FLAGS,) and state["flags"][K.FLAG_REBUILD_ALT] == 0
    old = dict(state, flags=state["flags"][: K.FLAG_REBUILD_ALT])
    resumed = [faulting_block(True), faulting_block(True)]
    resumed[0].set_state(state)
    resumed[1].set_state(old)
    for other in resumed:
        other.run(200, moving=True)
    assert_same_state(resumed[0], resumed[1])


def test_without_rotation_the_spins_stay_zero_whatever_the_second_buffer_held():
    """Without rotation no kernel writes the second buffer's spins, so a batch that ends in
    it must not copy them back: spins that were garbage there (memory reused on a GPU) stay
    out of the state."""
    eng = faulting_block(True, rotation=False)
    eng.run(2, moving=True)  # both buffers exist; the batch ends in the second
    eng._buffer(1)["omega"].fill_(float("nan"))
    eng.run(37, moving=True)
    assert np.array_equal(eng.angular_velocities(), np.zeros(eng.n))
