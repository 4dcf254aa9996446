"""Many realizations per device: a batch gives each realization the bits of its run alone.

Three packings of the reduced scene of tests/test_fault_run.py (a hexagonal lattice whose
radii are shrunk by a random 0-3 %, 0-6 % and 0-9 %, so the masses, the time steps
and hence the fault step counts differ and a realization that reaches its last throw first
is frozen while the others go on) are faulted once each alone (``run_fault``) and once in
one batch (``run_fault_batch``); every data variable of every dem.nc must be bitwise equal.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import xarray as xr

from pipeline import stages
from pipeline.cli import StageError
from pipeline.config import ConfigError, scene_from_dict
from pipeline.fault import driver
from pipeline.fault.batch import BatchEngine
from pipeline.fault.batch_run import run_fault_batch
from pipeline.fault.batching import estimated_discs, realization_batches, realizations_per_job
from pipeline.fault.engine import DEMError
from pipeline.fault.lattice import lattice_packing
from pipeline.io import data_sha256, section_sha256, write_dataset
from tests.test_fault_run import DATA_VARS, H, W, small_scene

N_REAL = 3


def shrunk_packing(r: int):
    """The lattice with each radius shrunk by a random 0 to 3 (r + 1) % (masses follow)."""
    pk = lattice_packing(W, H, 1.0)
    rng = np.random.default_rng(100 + r)
    radius = pk["radius"].values * (1.0 - 0.03 * (r + 1) * rng.random(pk.sizes["particle"]))
    pk["radius"].values[:] = radius
    pk["mass"].values[:] = 2500.0 * math.pi * radius**2
    return pk


@pytest.fixture()
def batch_case(tmp_path, scene_dict):
    small = small_scene(scene_dict, checkpoint_every=700)
    small["particles"]["diameter_min"] = 1.8  # the shrunk radii lie in the scene's range
    small["realizations"]["seeds"] = [100 + r for r in range(N_REAL)]  # each packing's seed is the scene's
    scene = scene_from_dict(small)
    scene_path = tmp_path / "scene.yaml"
    scene_path.write_text(scene.to_yaml())
    packings = []
    for r in range(N_REAL):
        path = tmp_path / f"packing{r}.nc"
        write_dataset(shrunk_packing(r), path, stage="pack", scene=scene, realization=r, seed=100 + r)
        packings.append(path)
    return scene, scene_path, packings


def test_batched_faulting_is_bitwise_identical_to_each_run_alone(batch_case, tmp_path):
    scene, scene_path, packings = batch_case
    alone = []
    for r, pk in enumerate(packings):
        out = tmp_path / f"alone{r}.nc"
        driver.run_fault(scene_path, pk, out)
        alone.append(out)
    batched = [tmp_path / f"batch{r}.nc" for r in range(N_REAL)]
    run_fault_batch(scene_path, packings, batched)
    steps = set()
    for a, b in zip(alone, batched, strict=True):
        with xr.open_dataset(a) as da, xr.open_dataset(b) as db:
            for var in DATA_VARS:
                assert np.array_equal(da[var].values, db[var].values), var
            assert np.array_equal(da["throw"].values, db["throw"].values)
            for key in ("timestep", "steps_total", "settle_steps", "fault_steps", "relax_steps", "n_bonds_initial"):
                assert da.attrs[key] == db.attrs[key], key
            assert db.attrs["fault_batch_size"] == N_REAL
            assert int(da["broken_bonds_total"].values[-1]) > 0  # the cover did break
            steps.add(int(da.attrs["fault_steps"]))
        assert data_sha256(a) == data_sha256(b)  # the batch size is volatile: downstream digests agree
        assert not b.with_name(b.name + ".checkpoint.npz").exists()
    # the realizations took different numbers of fault steps: some were frozen while others ran
    assert len(steps) > 1


def test_cli_batch_refuses_mismatched_inputs_and_outputs(batch_case, tmp_path):
    _, scene_path, packings = batch_case
    code = driver.main(["--batch", "--scene", str(scene_path), "--input", *map(str, packings), "--out", "a.nc"])
    assert code == 2
    assert not (tmp_path / "a.nc").exists()
    # an output that is a folder: refused before any packing is read or run
    outs = [tmp_path / f"dem{r}.nc" for r in range(len(packings))]
    outs[-1].mkdir()
    code = driver.main(
        ["--batch", "--scene", str(scene_path), "--input", *map(str, packings), "--out", *map(str, outs)]
    )
    assert code == 2
    assert not any(p.is_file() for p in outs)


def test_batch_refuses_engines_of_different_scenes(batch_case, scene_dict):
    scene, _, packings = batch_case
    pk = driver.read_packing(packings[0], scene)
    e0 = driver.build_engine(scene, pk)
    other_dict = copy.deepcopy(scene_dict)  # the reduced scene (the fixture built it in place)
    other_dict["numerics"]["skin"] = 0.3
    other = scene_from_dict(other_dict)
    e1 = driver.build_engine(other, pk)
    with pytest.raises(DEMError, match="skin"):
        BatchEngine([e0, e1])


def check_batch_engine_matches_alone(
    scene, packings, device: str, fast_graphs: bool = False, steps: int = 3000
) -> None:
    """A batch with realization 1 frozen and reordering on, against each engine alone."""
    engines = []

    def fresh(pk):
        eng = driver.build_engine(scene, driver.read_packing(pk, scene), device)
        eng.form_bonds()
        eng.evaluate()
        eng.set_damping(scene.dem.damping)
        return eng

    engines = [fresh(pk) for pk in packings]
    batch = BatchEngine(engines, fast_graphs=fast_graphs, reorder_every=1000)
    active = [r != 1 for r in range(len(engines))]
    batch.set_active(active)
    batch.run(steps, moving=True)
    assert batch.reorders > 0
    for r, eng in enumerate(engines):
        start = eng.positions()
        if active[r]:
            eng.run(steps, moving=True)
        probe = fresh(packings[r])
        batch.unstack(r, probe)
        assert probe.steps_done == eng.steps_done
        assert np.array_equal(probe.positions(), eng.positions())
        assert np.array_equal(probe.velocities(), eng.velocities())
        assert np.array_equal(probe.angular_velocities(), eng.angular_velocities())
        assert np.array_equal(probe.broken_bonds(), eng.broken_bonds())
        assert probe.elastic_energy() == eng.elastic_energy()
        if not active[r]:
            assert np.array_equal(probe.positions(), start)  # frozen: not a bit changed
        else:
            assert not np.array_equal(probe.positions(), start)


def test_batch_engine_with_a_frozen_realization_and_reordering_matches_alone(batch_case):
    scene, _, packings = batch_case
    check_batch_engine_matches_alone(scene, packings, "cpu")


def test_batch_of_rotating_discs_matches_alone(batch_case):
    """dem.rotation: the spins and torques are batched, frozen and reordered with the rest."""
    scene, _, packings = batch_case
    rotating = scene.replace(**{"dem.rotation": True})
    check_batch_engine_matches_alone(rotating, packings, "cpu")
    eng = driver.build_engine(rotating, driver.read_packing(packings[0], rotating))
    eng.form_bonds()
    eng.run(500)
    assert np.abs(eng.angular_velocities()).max() > 0  # the discs do turn


@pytest.mark.slow
def test_interrupted_batch_resumes_in_a_batch_or_alone_to_the_same_bits(batch_case, tmp_path, monkeypatch):
    scene, scene_path, packings = batch_case
    alone = [driver.run_fault(scene_path, pk, tmp_path / f"alone{r}.nc") for r, pk in enumerate(packings)]
    outs = [tmp_path / f"batch{r}.nc" for r in range(N_REAL)]
    calls = {"n": 0}
    real_run = BatchEngine.run

    def dying_run(self, steps, moving=True):
        calls["n"] += 1
        if calls["n"] > 3:  # killed in the middle of the faulting phase
            raise DEMError("interrupted")
        real_run(self, steps, moving)

    monkeypatch.setattr(BatchEngine, "run", dying_run)
    with pytest.raises(StageError, match="interrupted"):
        run_fault_batch(scene_path, packings, outs)
    monkeypatch.setattr(BatchEngine, "run", real_run)
    ckpts = [out.with_name(out.name + ".checkpoint.npz") for out in outs]
    assert all(c.is_file() for c in ckpts) and not any(out.exists() for out in outs)
    with np.load(ckpts[0]) as data:
        assert str(data["meta/phase"]) == "fault" and int(data["engine/clock"][0]) > 0
    # realization 0 resumes alone from the batch's checkpoint, the others in a batch
    driver.run_fault(scene_path, packings[0], outs[0], resume=True, checkpoint=ckpts[0])
    run_fault_batch(scene_path, packings[1:], outs[1:], resume=True)
    for a, b in zip(alone, outs, strict=True):
        with xr.open_dataset(a) as da, xr.open_dataset(b) as db:
            for var in DATA_VARS:
                assert np.array_equal(da[var].values, db[var].values), var


def test_realizations_per_gpu_is_in_no_slice_and_no_section_digest(scene):
    """Regrouping the faulting jobs changes no slice and no recorded digest; another numerics key does."""
    regrouped = scene.replace(**{"numerics.realizations_per_gpu": 4})
    changed = scene.replace(**{"numerics.dt_safety": 0.5 * scene.numerics.dt_safety})
    for name, k in (("fault", 0), ("report", None)):
        assert stages.slice_of(regrouped, name, k) == stages.slice_of(scene, name, k)
        assert stages.slice_of(changed, name, k) != stages.slice_of(scene, name, k)
    for section in ("numerics", "*"):
        assert section_sha256(regrouped, section) == section_sha256(scene, section)
        assert section_sha256(changed, section) != section_sha256(scene, section)


def test_realizations_per_job_and_batches(scene):
    seeds = len(scene.realizations.seeds)
    assert realization_batches(scene.replace(**{"numerics.realizations_per_gpu": 1})) == [[k] for k in range(seeds)]
    groups = realization_batches(scene.replace(**{"numerics.realizations_per_gpu": 2}))
    assert [k for g in groups for k in g] == list(range(seeds)) and all(1 <= len(g) <= 2 for g in groups)
    # auto: the default scene has about 1.6k discs (measured: 1606 for seed 1), so a job
    # holds every realization up to 1e5 discs
    assert 1400 < estimated_discs(scene) < 1800
    auto = scene.replace(**{"numerics.realizations_per_gpu": "auto"})
    assert realizations_per_job(auto) == min(seeds, math.ceil(1e5 / estimated_discs(scene)))
    with pytest.raises(ConfigError, match="realizations_per_gpu"):
        scene.replace(**{"numerics.realizations_per_gpu": 0})
