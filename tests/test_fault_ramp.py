"""The loading ramp: the boundary slip follows the half-cosine ramp formula to rounding.

The hanging-wall boundary starts at rest and its slip rate rises to ``fault.rate`` along a
half cosine over ``fault.ramp_time`` (:mod:`pipeline.fault.boundaries`). Checked here:
the analytic properties of the formula (zero velocity at the start, continuous velocity and
acceleration at the end of the ramp, slip ``rate T / 2`` at its end, ``rate (t - T / 2)``
after), the engine's slip and wall material speed step by step against it, the unramped
loading bit for bit (``c rate tau``), the step counts at which snapshots are taken, and a
batch of realizations with different time steps (hence different ramps in steps) against
each engine alone.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from pipeline.config import ConfigError, scene_from_dict
from pipeline.fault import driver
from pipeline.fault.batch_run import run_fault_batch
from pipeline.fault.boundaries import fault_boundaries, ramp_slip, steps_to_slip
from pipeline.fault.engine import ContactMaterial, DEMEngine
from tests.test_fault_batch import N_REAL, batch_case, check_batch_engine_matches_alone  # noqa: F401
from tests.test_fault_run import DATA_VARS, THROWS

RATE = 0.5


def lone_disc_engine(ramp_time: float, device: str = "cpu", batch: int = 7, fast_graphs: bool = False) -> DEMEngine:
    """One disc far above the boundaries of a 60-degree normal fault (no contact, no gravity)."""
    bnd = fault_boundaries(100.0, 20.0, 40.0, 60.0, rate=RATE, ramp_time=ramp_time)
    k = 1e9
    return DEMEngine(
        np.array([50.0]),
        np.array([15.0]),
        np.array([1.0]),
        np.array([2500.0 * math.pi]),
        np.zeros(1, np.int32),
        [ContactMaterial(k, k, k, 0.8, 0.3)],
        bnd,
        gravity=0.0,
        damping=0.0,
        bonds=False,
        dt_safety=0.1,
        skin=0.2,
        max_slip=5.0,
        device=device,
        batch=batch,
        fast_graphs=fast_graphs,
    )


def test_ramp_formula_starts_at_rest_and_joins_the_full_rate_smoothly():
    n, ds = 400.0, 1e-3
    c = np.arange(0, 1201, dtype=np.float64)
    s = ramp_slip(c, ds, n)
    assert s[0] == 0.0
    v = np.diff(s) / ds  # slip per step over the full-rate slip per step
    # discrete velocity: 1/2 - (N / pi) sin(pi / 2N) cos(pi (c - 1/2) / N), exactly
    mid = c[1:] - 0.5
    expected = np.where(mid < n, 0.5 - n / math.pi * math.sin(math.pi / (2 * n)) * np.cos(math.pi * mid / n), 1.0)
    assert np.allclose(v, expected, rtol=0, atol=1e-12)
    assert v[0] < 2e-5  # starts at rest: ~ (pi / 2N)^2 / 4 of the rate
    assert np.all(np.diff(v) >= -1e-12)  # the rate never decreases
    # continuous velocity and acceleration across the end of the ramp
    end = int(n)
    assert v[end - 1] == pytest.approx(1.0, abs=1e-5) and v[end] == pytest.approx(1.0, abs=1e-12)
    acc = np.diff(v)
    peak = math.pi / (2 * n)  # the largest acceleration, at mid-ramp (rate pi / 2T)
    assert np.max(acc) == pytest.approx(peak, rel=1e-4)
    assert acc[0] < 0.01 * peak and abs(acc[end - 2]) < 0.02 * peak and abs(acc[end]) < 1e-12
    assert np.max(np.abs(np.diff(acc))) < 0.01 * peak  # no jump in the acceleration anywhere
    # the slip at the end of the ramp is rate T / 2; after it rate (t - T / 2)
    assert s[end] == pytest.approx(0.5 * n * ds, rel=1e-15)
    assert np.allclose(s[end:], (c[end:] - 0.5 * n) * ds, rtol=1e-15, atol=0)
    # no ramp: c ds to the bit
    assert np.array_equal(ramp_slip(c, ds, 0.0), c * ds)


@pytest.mark.parametrize("ramp_steps", [0.0, 123.4, 1000.0])
def test_steps_to_slip_is_the_first_step_that_reaches_the_slip(ramp_steps):
    ds = 2.5e-4
    for target in (1e-7, 0.003, 0.0154, 0.1, 0.125, 0.3, 2.0):
        c = steps_to_slip(target, ds, ramp_steps)
        assert ramp_slip(c, ds, ramp_steps) >= target * (1 - 1e-12)
        assert c == 0 or ramp_slip(c - 1, ds, ramp_steps) < target
    assert steps_to_slip(0.0, ds, ramp_steps) == 0
    if ramp_steps == 0.0:  # unramped: ceil(slip / ds) as before
        assert steps_to_slip(0.1, ds, 0.0) == math.ceil(0.1 / ds - 1e-9)


def test_engine_slip_and_wall_speed_follow_the_ramp_every_step():
    eng = lone_disc_engine(ramp_time=0.05)
    n = eng.ramp_steps
    assert 100 < n < 1000  # the ramp spans many steps (tau ~ 2.8e-4 s)
    ds = RATE * eng.tau
    hw = [k for k, seg in enumerate(eng.boundaries.segments) if seg.name == "hangingwall_base"][0]
    w = np.array(eng.boundaries.segments[hw].w)
    slips, speeds = [], []
    for _ in range(int(1.5 * n) // 7):
        eng.run(7, moving=True)  # batches of 7 steps: the ramp lives in the device clock
        slips.append(eng.slip)
        speeds.append(eng._a["wall_u"].numpy()[hw].copy())
    c = 7 * np.arange(1, len(slips) + 1)
    assert eng.fault_steps == c[-1]
    assert np.allclose(slips, ramp_slip(c, ds, n), rtol=1e-13, atol=1e-18)
    speed = (ramp_slip(c, ds, n) - ramp_slip(c - 1, ds, n)) / eng.tau
    assert np.allclose(np.array(speeds), speed[:, None] * w[None, :], rtol=1e-9, atol=1e-15)
    assert np.allclose(np.array(speeds)[c > n + 1], RATE * w, rtol=0, atol=0)  # after the ramp: the rate
    # the hanging-wall base itself moved by the slip
    p0 = eng._a["wall_p0"].numpy()[hw]
    seg = eng.boundaries.segments[hw]
    assert np.allclose(p0, np.array(seg.a0) + np.array(seg.b0) * slips[-1], rtol=0, atol=1e-12)


def test_no_ramp_is_the_unramped_loading_bit_for_bit():
    eng = lone_disc_engine(ramp_time=0.0)
    eng.run(500, moving=True)
    ds = np.float64(RATE * eng.tau)
    assert eng.slip == np.float64(500) * ds
    assert eng.steps_to_slip(0.01) == math.ceil(0.01 / ds - 1e-9)


def test_scene_key_is_validated(scene_dict):
    scene_dict["fault"]["ramp_time"] = -1.0
    with pytest.raises(ConfigError, match="fault.ramp_time"):
        scene_from_dict(scene_dict)
    scene_dict["fault"]["ramp_time"] = 999.0  # 250 m of slip at 0.5 m/s: longer than the run
    with pytest.raises(ConfigError, match="fault.ramp_time"):
        scene_from_dict(scene_dict)


def test_batch_with_ramps_of_different_lengths_matches_each_run_alone(batch_case):  # noqa: F811
    """Realizations with different time steps ramp over different step counts; the batch
    (one frozen, reordering on) still gives each the bits of its run alone, ramp included."""
    scene, _, packings = batch_case
    ramp = scene.replace(**{"fault.ramp_time": 2.0})  # ~2200 of the 3000 steps
    check_batch_engine_matches_alone(ramp, packings, "cpu")


@pytest.mark.slow
def test_ramped_runs_alone_and_batched_give_the_same_files_and_reach_each_throw(batch_case, tmp_path):  # noqa: F811
    """A 3 s ramp (3 m of slip at 2 m/s): the first snapshot (2 m of throw) is taken inside it,
    the second after it; each realization's ramp spans another number of its own steps. The
    files alone and batched are the same bits, each snapshot is the first step at which the
    boundary reaches its throw, and the ramp is recorded."""
    scene, _, packings = batch_case
    scene = scene.replace(**{"fault.ramp_time": 3.0})
    scene_path = tmp_path / "ramp.yaml"
    scene_path.write_text(scene.to_yaml())
    alone = [driver.run_fault(scene_path, pk, tmp_path / f"alone{r}.nc") for r, pk in enumerate(packings)]
    batched = run_fault_batch(scene_path, packings, [tmp_path / f"batch{r}.nc" for r in range(N_REAL)])
    sin = math.sin(math.radians(scene.fault.dip))
    for a, b in zip(alone, batched, strict=True):
        with xr.open_dataset(a) as da, xr.open_dataset(b) as db:
            for var in DATA_VARS:
                assert np.array_equal(da[var].values, db[var].values), var
            tau, n = da.attrs["timestep"], da.attrs["fault_ramp_steps"]
            assert da.attrs["fault_ramp_time"] == 3.0 and n == pytest.approx(3.0 / tau, rel=1e-12)
            ds = scene.fault.rate * tau
            steps = da["step"].values[1:] - da["step"].values[0]
            assert steps[0] < n < steps[1]  # one snapshot inside the ramp, one after it
            wall = da["wall_throw"].values[1:]
            assert np.allclose(wall, ramp_slip(steps, ds, n) * sin, rtol=1e-12, atol=0)
            assert np.all(wall >= np.array(THROWS) - 1e-9 * ds)
            assert np.all(ramp_slip(steps - 1, ds, n) * sin < np.array(THROWS))
