"""The faulting stage end to end on CPU: CLI, dem.nc, fault kinematics, determinism, resume.

The run uses a reduced scene (120 x 30 m, a hexagonal lattice of 1012 discs of R = 1 m,
4 m of throw), every DEM parameter set here (independent of the default scene's values):
K = 7.8e7 Pa and r0 = 0.05 R_min, so that gravity stresses (rho g H ~ 0.6 MPa) are
comparable with the bond strength K r0 / (2R) ~ 2 MPa and the cover breaks over the fault
(with 7.8 GPa a 30 m cover simply hangs from its bonds), and the run takes about a second.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline.config import scene_from_dict
from pipeline.fault import driver
from pipeline.fault.lattice import lattice_packing
from pipeline.io import write_dataset

ROOT = Path(__file__).resolve().parent.parent
W, H, X0, THROWS, K_SOFT = 120.0, 30.0, 45.0, (2.0, 4.0), 7.8e7
#: How far the hanging wall of the reduced scene may lag its base at the last throw: with the
#: Coulomb cap reset to the dynamic limit, a crack sliding slowly re-sticks after each reset
#: (its mean friction lies between mu_d and mu_s), and this 30 m block hangs on the crack
#: 0.3 m behind the base at 4 m of throw (measured 3.70 m on the CPU, 3.697 m on an H200)
HANGING_WALL_TOLERANCE = 0.10


def small_scene(scene_dict: dict, **numerics) -> dict:
    d = scene_dict
    d["domain"] = {"width": W, "height": H}
    d["layers"] = [{"material": "rock", "top": H}]
    d["fault"].update({"x0": X0, "throw": THROWS[-1]})
    d["snapshots"]["throws"] = list(THROWS)
    d["fault"].update({"dip": 60.0, "dip_direction": "right", "direction": "normal", "rate": 2.0})
    # a sudden start: this lattice cover is strong (bond strength ~3 rho g H) and the tests
    # below were measured with it; with the default 1 s ramp the stress wave of the start no
    # longer breaks it through, and a reverse fault lifts the whole cover (measured: the
    # footwall 3.0 m up at 4 m of throw). The ramp's own tests set it (tests/test_fault_ramp.py)
    d["fault"]["ramp_time"] = 0.0
    d["particles"].update({"diameter_min": 2.0, "diameter_max": 4.0})
    d["materials"] = {
        "rock": {
            **d["materials"][next(iter(d["materials"]))],
            "stiffness_repulsion": K_SOFT,
            "stiffness_attraction": K_SOFT,
            "stiffness_tangential": K_SOFT,
            "friction_static": 0.8,
            "friction_dynamic": 0.3,
            "particle_density": 2500.0,
        }
    }
    d["dem"].update(
        {
            "gravity": 9.81,
            "damping": 100.0,
            "bond_range_factor": 0.05,
            "bonds": True,
            "friction": True,
            "wall_friction": 0.3,
        }
    )
    d["numerics"].update(
        {
            "dt_safety": 0.1,
            "mass_scaling": 1.0,
            "precision": "float64",
            "skin": 0.2,
            "neighbour_capacity": 16,
            "settle_ke_tolerance": 1e-3,
            "settle_max_time": 20.0,
            "checkpoint_every": 500,
            **numerics,
        }
    )
    d["grid"]["window"] = {"x_min": 0.0, "x_max": W, "z_min": 0.0, "z_max": H}
    if "acquisition" in d:
        d["acquisition"]["shots"] = {"first": 30.0, "last": 90.0, "count": 2}
        d["acquisition"]["receivers"] = {"first": 2.0, "last": W - 2.0, "spacing": 4.0, "depth": 2.0}
    return d


@pytest.fixture()
def case(tmp_path, scene_dict):
    scene = scene_from_dict(small_scene(scene_dict))
    scene_path = tmp_path / "scene.yaml"
    scene_path.write_text(scene.to_yaml())
    packing = tmp_path / "packing.nc"
    write_dataset(lattice_packing(W, H, 1.0), packing, stage="pack", scene=scene, realization=0)
    return scene, scene_path, packing


DATA_VARS = (
    "x",
    "z",
    "vx",
    "vz",
    "broken_bonds",
    "broken_bonds_total",
    "kinetic_energy",
    "elastic_energy",
    "time",
    "step",
    "wall_throw",
    "z_initial",
    "radius",
    "material",
    "layer",
)


def same_data(a: Path, b: Path) -> bool:
    with xr.open_dataset(a) as da, xr.open_dataset(b) as db:
        return all(np.array_equal(da[v].values, db[v].values) for v in DATA_VARS) and np.array_equal(
            da["throw"].values, db["throw"].values
        )


def run_cli(*args: str, **kw) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "pipeline.fault", *args], capture_output=True, text=True, env=env, cwd=ROOT, **kw
    )


def test_small_normal_fault_run(case, tmp_path):
    """The hanging wall moves by the requested throws, the footwall stays, the file holds
    the contract's variables, and the bonds broke only in the zone above the fault."""
    scene, scene_path, packing = case
    out = driver.run_fault(scene_path, packing, tmp_path / "dem.nc")
    ds = xr.open_dataset(out)
    assert list(ds["throw"].values) == [0.0, *THROWS]
    assert ds["x"].dims == ("throw", "particle") and ds["x"].dtype == np.float64
    for name in (
        "x",
        "z",
        "vx",
        "vz",
        "broken_bonds",
        "kinetic_energy",
        "elastic_energy",
        "gravitational_energy",
        "time",
        "step",
        "z_initial",
    ):
        assert "units" in ds[name].attrs and "long_name" in ds[name].attrs
    assert ds.attrs["settle_steps"] > 0 and ds.attrs["settle_ke_ratio"] < 1e-3
    # settling and the relaxation after bonding end in static equilibrium, and say so
    tol = scene.numerics.settle_force_ratio
    assert ds.attrs["settle_force_ratio_tolerance"] == tol
    assert 0 < ds.attrs["settle_force_ratio"] < tol and 0 < ds.attrs["relax_force_ratio"] < tol
    # bonds are born at rest length: pairs with a gap start in tension, the energy jumps
    assert ds.attrs["elastic_energy_bonded"] > ds.attrs["elastic_energy_settled"]
    assert ds.attrs["relax_steps"] % driver.CHUNK == 0  # 0 if bonding left it in equilibrium
    assert ds.attrs["elastic_energy_relaxed"] == pytest.approx(ds["elastic_energy"].values[0], rel=1e-12)
    assert ds.attrs["settle_damping"] > 1e3 * ds.attrs["fault_damping"] > 0
    assert ds.attrs["n_bonds_initial"] > 2 * ds.sizes["particle"]
    tau, rate, dip = ds.attrs["timestep"], scene.fault.rate, math.radians(scene.fault.dip)
    # the boundary reached each throw to within one step's slip
    assert np.all(np.abs(ds["wall_throw"].values[1:] - np.array(THROWS)) <= rate * tau * math.sin(dip) + 1e-12)
    assert ds["step"].values[-1] == ds.attrs["steps_total"]
    x0, z0 = ds["x"].values[0], ds["z"].values[0]
    dz = ds["z"].values[-1] - z0
    trace = X0 + z0 / math.tan(dip)  # the basement fault's dip line projected up
    hanging = x0 > trace + 15.0
    footwall = x0 < X0 - 15.0
    assert hanging.sum() > 100 and footwall.sum() > 100
    assert np.mean(dz[hanging]) == pytest.approx(-THROWS[-1], rel=HANGING_WALL_TOLERANCE)
    assert np.abs(np.mean(dz[footwall])) < 0.05 * THROWS[-1]
    broken = ds["broken_bonds"].values[-1] > 0
    assert ds["broken_bonds_total"].values[0] == 0 and ds["broken_bonds_total"].values[-1] > 5
    assert np.all(np.diff(ds["broken_bonds_total"].values) >= 0)
    assert np.all(np.diff(ds["gravitational_energy"].values) < 0)  # the hanging wall went down
    # every broken bond lies in the zone between x0 and the dip line, widened by H / 4
    assert np.all((x0[broken] > X0 - 0.25 * H) & (x0[broken] < trace[broken] + 0.25 * H))


def test_deterministic_and_resume_after_sigkill_equals_uninterrupted(case, tmp_path):
    """Two runs give identical data; a CLI run killed with SIGKILL after a checkpoint and
    resumed with --resume writes the same file as the uninterrupted run."""
    scene, scene_path, packing = case
    ref = driver.run_fault(scene_path, packing, tmp_path / "ref.nc")
    again = driver.run_fault(scene_path, packing, tmp_path / "again.nc")
    assert same_data(ref, again)

    out, ckpt = tmp_path / "dem.nc", tmp_path / "dem.ckpt.npz"
    args = ("--scene", str(scene_path), "--input", str(packing), "--out", str(out), "--checkpoint", str(ckpt))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "pipeline.fault", *args, "--resume"],
        env=env,
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 120
    seen = 0
    while time.time() < deadline and proc.poll() is None:
        if ckpt.exists():
            seen += 1
            if seen >= 3:  # a few checkpoints in: well into the faulting phase
                break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    assert ckpt.exists() and not out.exists()
    done = run_cli(*args, "--resume")
    assert done.returncode == 0, done.stderr
    assert "resumed from" in done.stderr
    assert same_data(ref, out)
    assert not ckpt.exists()  # removed after a successful write


def test_cli_bad_input_exits_2_and_writes_nothing(case, tmp_path):
    scene, scene_path, packing = case
    out = tmp_path / "dem.nc"
    res = run_cli("--scene", str(scene_path), "--input", str(tmp_path / "missing.nc"), "--out", str(out))
    errors = [line for line in res.stderr.splitlines() if line.startswith("pipeline.fault: error:")]
    assert res.returncode == 2 and len(errors) == 1 and "missing.nc" in errors[0]
    bad = tmp_path / "bad.nc"
    write_dataset(lattice_packing(W, H, 1.0).drop_vars("mass"), bad, stage="pack", scene=scene)
    res = run_cli("--scene", str(scene_path), "--input", str(bad), "--out", str(out))
    assert res.returncode == 2 and "'mass'" in res.stderr
    assert not out.exists()
    assert not list(tmp_path.glob(".dem.nc*"))


def test_cli_refuses_a_time_step_above_the_stability_bound(tmp_path, scene_dict):
    scene = scene_from_dict(small_scene(scene_dict, dt_safety=0.9))
    scene_path = tmp_path / "scene.yaml"
    scene_path.write_text(scene.to_yaml())
    packing = tmp_path / "packing.nc"
    write_dataset(lattice_packing(W, H, 1.0), packing, stage="pack", scene=scene)
    res = run_cli("--scene", str(scene_path), "--input", str(packing), "--out", str(tmp_path / "dem.nc"))
    assert res.returncode == 2
    assert "stability bound" in res.stderr and "dt_safety" in res.stderr
    assert not (tmp_path / "dem.nc").exists()


def test_blow_up_stops_with_a_clear_error_and_no_output(case, tmp_path):
    """Overlapping discs shot apart at a runaway speed: the run stops naming the particle."""
    scene, scene_path, _ = case
    ds = lattice_packing(W, H, 1.0)
    ds["x"].values[1] = ds["x"].values[0] + 0.2  # 1.8 m overlap: an explosive start
    packing = tmp_path / "boom.nc"
    write_dataset(ds, packing, stage="pack", scene=scene)
    with pytest.raises(driver.StageError, match="blow-up"):
        driver.run_fault(scene_path, packing, tmp_path / "dem.nc")
    assert not (tmp_path / "dem.nc").exists()


def test_reverse_fault_to_the_left_lifts_the_hanging_wall(tmp_path, scene_dict):
    """dip_direction 'left', direction 'reverse': the hanging wall (left of x0) moves up-dip
    by the requested throw while the footwall (right) stays."""
    d = small_scene(scene_dict)
    d["fault"].update({"x0": W - X0, "dip_direction": "left", "direction": "reverse"})
    scene = scene_from_dict(d)
    scene_path = tmp_path / "scene.yaml"
    scene_path.write_text(scene.to_yaml())
    packing = tmp_path / "packing.nc"
    write_dataset(lattice_packing(W, H, 1.0), packing, stage="pack", scene=scene)
    ds = xr.open_dataset(driver.run_fault(scene_path, packing, tmp_path / "dem.nc"))
    x0, z0 = ds["x"].values[0], ds["z"].values[0]
    dz = ds["z"].values[-1] - z0
    trace = (W - X0) - z0 / math.tan(math.radians(scene.fault.dip))
    hanging = x0 < trace - 15.0
    footwall = x0 > W - X0 + 15.0
    assert np.mean(dz[hanging]) == pytest.approx(THROWS[-1], rel=0.05)
    assert np.abs(np.mean(dz[footwall])) < 0.05 * THROWS[-1]


def test_settling_that_does_not_converge_fails_clearly(tmp_path, scene_dict):
    scene = scene_from_dict(small_scene(scene_dict, settle_ke_tolerance=1e-30, settle_max_time=0.5))
    scene_path = tmp_path / "scene.yaml"
    scene_path.write_text(scene.to_yaml())
    packing = tmp_path / "packing.nc"
    write_dataset(lattice_packing(W, H, 1.0), packing, stage="pack", scene=scene)
    with pytest.raises(driver.StageError, match="settling did not converge.*settle_max_time"):
        driver.run_fault(scene_path, packing, tmp_path / "dem.nc")
    assert not (tmp_path / "dem.nc").exists()


def test_progress_bar_only_on_a_terminal(monkeypatch):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    bar = driver._Progress(100, "fault")
    assert bar.bar is None
    bar.update(10, throw="1 m")
    bar.close()


def test_cli_device_auto_without_gpu_runs_on_cpu_and_bad_device_exits_2(case, tmp_path, monkeypatch):
    scene, scene_path, packing = case
    monkeypatch.setattr("pipeline.devices.cuda_device_count", lambda: 0)
    assert driver._check_device("auto") == "cpu"
    with pytest.raises(driver.ConfigError, match="cuda:7"):
        driver._check_device("cuda:7")
    import warp as wp

    with monkeypatch.context() as m:  # a GPU-only Warp build: refused before any work
        m.setattr(wp, "is_cpu_available", lambda: False)
        with pytest.raises(driver.ConfigError, match=r"--device cpu \(auto found no free GPU\): .*CPU kernels"):
            driver._check_device("auto")
        with pytest.raises(driver.ConfigError, match=r"--device cpu: .*CPU kernels"):
            driver.run_fault(scene_path, packing, tmp_path / "no_cpu.nc", device="cpu")
    assert not (tmp_path / "no_cpu.nc").exists()
    res = run_cli(
        "--scene", str(scene_path), "--input", str(packing), "--out", str(tmp_path / "d.nc"), "--device", "tpu"
    )
    assert res.returncode == 2 and "--device tpu" in res.stderr and not (tmp_path / "d.nc").exists()
