"""The same kernels on CUDA (with CUDA graphs): physics, determinism, agreement with CPU.

Run with ``pytest -m gpu`` on a machine with a CUDA device.
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import warp as wp
import xarray as xr

from pipeline.config import scene_from_dict
from pipeline.fault import driver
from pipeline.fault.engine import ContactMaterial, DEMEngine
from pipeline.fault.lattice import lattice_packing
from pipeline.io import write_dataset
from tests.test_fault_run import DATA_VARS, HANGING_WALL_TOLERANCE, THROWS, X0, H, W, small_scene

pytestmark = pytest.mark.gpu


@pytest.fixture(scope="module", autouse=True)
def need_cuda():
    wp.init()
    if not wp.is_cuda_available():
        pytest.skip("no CUDA device")


def test_head_on_collision_on_cuda():
    k, rho, r = 7.8e9, 2500.0, 1.0
    m = rho * math.pi * r * r
    eng = DEMEngine(
        np.array([0.0, 2.002]),
        np.zeros(2),
        np.full(2, r),
        np.full(2, m),
        np.zeros(2, np.int32),
        [ContactMaterial(k, k, k, 0.8, 0.3)],
        gravity=0.0,
        damping=0.0,
        bonds=False,
        dt_safety=0.02,
        skin=0.2,
        device="cuda",
        batch=1,
    )
    eng.set_velocities(np.array([[1.0, 0.0], [-1.0, 0.0]]))
    ke0 = eng.kinetic_energy()
    contact = 0
    for _ in range(400):
        eng.run(1)
        x = eng.positions()
        contact += int(x[1, 0] - x[0, 0] < 2 * r)
    duration = math.pi * math.sqrt(m / 2 / k)
    assert abs(contact * eng.tau - duration) <= 2 * eng.tau
    assert abs(eng.kinetic_energy() / ke0 - 1) < 1e-3


def test_cuda_run_is_deterministic(tmp_path, scene_dict):
    """Two CUDA runs (CUDA graphs, atomics only on integers) write identical data, and the
    hanging wall follows the boundary (a CPU run of the same case is compared offline)."""
    scene = scene_from_dict(small_scene(scene_dict))
    scene_path = tmp_path / "scene.yaml"
    scene_path.write_text(scene.to_yaml())
    packing = tmp_path / "packing.nc"
    write_dataset(lattice_packing(W, H, 1.0), packing, stage="pack", scene=scene)
    a = driver.run_fault(scene_path, packing, tmp_path / "a.nc", device="cuda")
    b = driver.run_fault(scene_path, packing, tmp_path / "b.nc", device="cuda")
    da, db = xr.open_dataset(a), xr.open_dataset(b)
    assert all(np.array_equal(da[v].values, db[v].values) for v in DATA_VARS)
    assert da.attrs["device"].startswith("cuda")
    dip = math.radians(scene.fault.dip)
    x0, z0 = da["x"].values[0], da["z"].values[0]
    hanging = x0 > X0 + z0 / math.tan(dip) + 15.0
    dz = da["z"].values[-1] - z0
    assert np.mean(dz[hanging]) == pytest.approx(-THROWS[-1], rel=HANGING_WALL_TOLERANCE)
    assert da["broken_bonds_total"].values[-1] > 5
    keep = os.environ.get("FAULT_GPU_OUT")  # keep the file to compare with a CPU run elsewhere
    if keep:
        shutil.copy(a, Path(keep) / "small_cuda.nc")


def test_grid_stride_rebuild_kernels_give_identical_trajectories():
    """Rebuild kernels on a few blocks (grid-stride loops) and rebuilds forced every step
    give the same bits as one thread per particle on the natural rebuild schedule."""
    from pipeline.fault.boundaries import box_boundaries
    from pipeline.fault.lattice import hex_lattice

    x, z = hex_lattice(30.0, 20.0, 1.0)
    rng = np.random.default_rng(5)
    vel = rng.normal(0.0, 0.5, size=(x.size, 2))
    k = 7.8e9
    out = []
    for blocks, force in ((0, False), (2, True)):
        eng = DEMEngine(
            x + 0.5,
            z,
            np.ones(x.size),
            np.full(x.size, 2500 * math.pi),
            np.zeros(x.size, np.int32),
            [ContactMaterial(k, k, k, 0.8, 0.3)],
            box_boundaries(31.0, 40.0),
            bond_range=0.05,
            skin=0.2,
            device="cuda",
            batch=50,
            rebuild_blocks=blocks,
        )
        eng.form_bonds()
        eng.set_velocities(vel)
        for _ in range(20):
            if force:
                eng.force_rebuild()
            eng.run(10)
        out.append(eng.positions())
    assert np.array_equal(out[0], out[1])


def test_fast_graphs_with_rollback_match_safe_graphs_bit_for_bit():
    """Batches without rebuild kernels (lists rebuilt between batches, rolled back and re-run
    when something moved more than half the skin) give the same bits as rebuild kernels in
    every step; fast discs force some rollbacks."""
    from pipeline.fault.boundaries import box_boundaries
    from pipeline.fault.lattice import hex_lattice

    x, z = hex_lattice(40.0, 30.0, 1.0)
    keep = (np.arange(x.size) % 2) == 0  # a loose gas: room to fly
    x, z = x[keep], z[keep]
    rng = np.random.default_rng(7)
    vel = rng.normal(0.0, 30.0, size=(x.size, 2))
    k = 7.8e9
    out, engines = [], []
    for fast in (False, True):
        eng = DEMEngine(
            x + 0.5,
            z,
            np.ones(x.size),
            np.full(x.size, 2500 * math.pi),
            np.zeros(x.size, np.int32),
            [ContactMaterial(k, k, k, 0.8, 0.3)],
            box_boundaries(41.0, 60.0),
            bonds=False,
            skin=0.2,
            device="cuda",
            batch=50,
            fast_graphs=fast,
        )
        eng.set_velocities(vel)
        eng.run(2000)
        out.append(eng.positions())
        engines.append(eng)
    assert engines[1].rollbacks > 0
    assert np.array_equal(out[0], out[1])


@pytest.mark.parametrize("fast_graphs", [False, True])
def test_loading_ramp_inside_cuda_graphs_follows_the_formula(fast_graphs):
    """The ramp is evaluated in the integration kernel from the device step counter, so a
    CUDA graph (replayed with fixed arguments) still follows it step by step, and a batch
    of a graph gives the slip of the CPU engine."""
    from pipeline.fault.boundaries import ramp_slip
    from tests.test_fault_ramp import RATE, lone_disc_engine

    if not wp.is_cpu_available():  # a GPU-only Warp build (no CPU compiler) cannot run the reference
        pytest.skip("this Warp build cannot compile CPU kernels")
    gpu = lone_disc_engine(ramp_time=0.05, device="cuda", batch=50, fast_graphs=fast_graphs)
    cpu = lone_disc_engine(ramp_time=0.05, device="cpu", batch=50)
    n, ds = gpu.ramp_steps, RATE * gpu.tau
    slips = []
    for _ in range(8):  # the same 50-step graph replayed across the ramp and past its end
        gpu.run(50, moving=True)
        cpu.run(50, moving=True)
        slips.append(gpu.slip)
        assert gpu.slip == pytest.approx(cpu.slip, rel=1e-14, abs=1e-18)
    c = 50 * np.arange(1, 9)
    assert c[-1] > n  # past the end of the ramp
    assert np.allclose(slips, ramp_slip(c, ds, n), rtol=1e-13, atol=1e-18)
    assert np.allclose(gpu._a["wall_u"].numpy(), cpu._a["wall_u"].numpy(), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("fast_graphs", [False, True])
@pytest.mark.parametrize("rotation", [False, True])
def test_fused_steps_on_cuda_give_the_bits_of_separate_kernels(fast_graphs, rotation):
    """The fused step kernel (the default on CUDA) inside CUDA graphs, with and without the
    rebuild kernels in every step, against the separate kernels on the same card in the same
    graph mode (fast graphs rebuild at other steps than full ones, so their lists and
    reference positions differ; their positions are compared in the rollback test above)."""
    from tests.test_fault_fused import faulting_block, run_both

    fused = faulting_block(True, rotation, device="cuda", fast_graphs=fast_graphs)
    separate = faulting_block(False, rotation, device="cuda", fast_graphs=fast_graphs)
    run_both(fused, separate)
    assert fused.broken_bonds().sum() > 0
