"""Stability at the extremes of the parameters: each case either runs correctly or
refuses with a clear message; none gives a silent wrong result.

| parameter                    | extreme                     | documented outcome                          |
|------------------------------|-----------------------------|---------------------------------------------|
| time-step safety C           | 0.01                        | runs; collision energy kept to 1e-4         |
|                              | past the stability bound    | refused with both numbers (test_fault_*)    |
| friction                     | mu_s = mu_d = 0             | frictionless sliding, a = g sin(theta)      |
|                              | mu_d = mu_s                 | sticks below tan = mu, slides at g(s - mu c)|
|                              | mu_d = 0 < mu_s             | sticks below, slides frictionless above     |
|                              | mu_d > mu_s                 | refused by the scene schema (test_config)   |
| K_t / K_n                    | 0.1, 1, 10                  | tau follows max(K); a frictional pile stays |
|                              |                             | bounded (energy never grows)                |
| radius ratio R_min/R_max     | 0.9                         | packs; DEM runs                             |
|                              | 0.2                         | overflow of 16 slots refused, naming the    |
|                              |                             | capacity; runs with the paper's bound       |
| throw                        | 0.1 m (a fraction of a disc)| runs; hanging wall moves 0.1 m              |
|                              | 3x the cover (slow)         | runs; the walls move the full throw         |
| particle count               | 2                           | packs and runs                              |
|                              | 1e6 (slow)                  | packs and steps                             |
| precision far from origin    | float32 at x = 3000 m       | freezes: shown by test_fault_contact        |
| rock physics eps_v           | -1, +1, beyond              | clamped and counted (test_rockphys)         |
| seismic Vs = 0               | fluid in the elastic solver | equals the acoustic solver (test_seismic)   |
| seismic velocity contrast    | 10:1 with a fluid layer     | stable, no late-time growth                 |
| seismic dx                   | at the ppw limit            | accepted; just past it refused with numbers |
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.fault.boundaries import box_boundaries
from pipeline.fault.engine import DEMError, max_contacts
from pipeline.fault.lattice import hex_lattice

from .test_fault_contact import M, R, _incline, engine, rock

G = 9.81


# --- time step ----------------------------------------------------------------------------
def test_tiny_time_step_safety_keeps_collision_energy():
    eng = engine([0.0, 2 * R + 0.001], [0.0, 0.0], dt_safety=0.01)
    eng.set_velocities(np.array([[1.0, 0.0], [-1.0, 0.0]]))
    ke0 = eng.kinetic_energy()
    eng.run(int(3 * math.pi * math.sqrt(M / 2 / 7.8e9) / eng.tau))
    assert eng.kinetic_energy() == pytest.approx(ke0, rel=1e-4)


# --- friction -----------------------------------------------------------------------------
def _acceleration(theta: float, mu_s: float, mu_d: float) -> float:
    eng, along = _incline(theta, mu_s, mu_d)
    eng.run(int(0.05 / eng.tau))
    v1, t1 = float(np.dot(eng.velocities()[0], along)), eng.steps_done * eng.tau
    eng.run(int(0.1 / eng.tau))
    v2, t2 = float(np.dot(eng.velocities()[0], along)), eng.steps_done * eng.tau
    return (v2 - v1) / (t2 - t1)


@pytest.mark.parametrize(
    ("mu_s", "mu_d", "tan_theta", "expected"),
    [
        (0.0, 0.0, 0.2, lambda s, c: -G * s),  # frictionless: slides at any angle
        (0.5, 0.5, 0.6, lambda s, c: -G * (s - 0.5 * c)),  # mu_d = mu_s, just above
        (0.5, 0.0, 0.6, lambda s, c: -G * s),  # no dynamic friction once sliding
        (0.5, 0.5, 0.4, lambda s, c: 0.0),  # mu_d = mu_s, below: sticks
        (0.5, 0.0, 0.4, lambda s, c: 0.0),  # mu_d = 0 < mu_s, below: sticks
    ],
)
def test_friction_extremes_on_an_incline(mu_s, mu_d, tan_theta, expected):
    theta = math.atan(tan_theta)
    a = _acceleration(theta, mu_s, mu_d)
    want = expected(math.sin(theta), math.cos(theta))
    assert a == pytest.approx(want, rel=1e-2, abs=1e-3)


# --- stiffness ratio ----------------------------------------------------------------------
@pytest.mark.parametrize("ratio", [0.1, 1.0, 10.0])
def test_tangential_to_normal_stiffness_ratio(ratio):
    k = 7.8e9
    x, z = hex_lattice(8.0, 7.0, R)
    eng = engine(
        x + 0.5,
        z,
        materials=[rock(k_tan=ratio * k)],
        boundaries=box_boundaries(9.0, 20.0, 0.3),
        gravity=G,
        friction=True,
        bonds=True,
        bond_range=0.05 * R,
        damping=0.0,
    )
    # tau follows the stiffest spring
    assert eng.step_info.base == pytest.approx(math.sqrt(M / (k * max(1.0, ratio))), rel=1e-9)
    eng.form_bonds()
    eng.set_velocities(np.random.default_rng(2).normal(0.0, 0.05, size=(x.size, 2)))
    potential = lambda e: float(np.sum(M * G * e.positions()[:, 1]))  # noqa: E731
    e0 = eng.kinetic_energy() + eng.elastic_energy() + potential(eng)
    for _ in range(20):
        eng.run(100)
        e = eng.kinetic_energy() + eng.elastic_energy() + potential(eng)
        assert np.isfinite(e)
        # friction only dissipates; 1 % allows Verlet's bounded energy oscillation
        assert e <= e0 + 0.01 * abs(e0 - potential(eng)) + 1e-6 * abs(e0)


# --- radius ratio and neighbour capacity ----------------------------------------------------
def _ring(r_small: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A disc of radius R touching as many discs of radius r_small as fit around it."""
    n = int(math.pi / math.asin(r_small / (R + r_small)))
    angles = 2 * math.pi * np.arange(n) / n
    d = (R + r_small) * 0.9999
    x = np.concatenate([[0.0], d * np.cos(angles)])
    z = np.concatenate([[0.0], d * np.sin(angles)])
    return x, z, np.concatenate([[R], np.full(n, r_small)])


def test_radius_ratio_02_overflows_16_slots_and_fits_the_papers_bound():
    x, z, radius = _ring(0.2 * R)
    assert x.size - 1 == 18
    with pytest.raises(DEMError, match="neighbour capacity exceeded.*= 16"):
        engine(x, z, radius=radius, neighbour_capacity=16)
    capacity = max_contacts(0.2 * R, R, 0.0)
    assert capacity >= 18
    eng = engine(x, z, radius=radius, neighbour_capacity=capacity)
    eng.run(100)
    assert np.isfinite(eng.positions()).all()


def test_radius_ratio_09_packs_and_runs():
    from pipeline import pack

    packing = pack.pack_discs(60.0, 30.0, 3.6, 4.0, seed=3)
    assert packing.radius.min() >= 1.8 - 1e-12 and packing.radius.max() <= 2.0 + 1e-12
    eng = engine(
        packing.x,
        packing.z,
        radius=packing.radius,
        boundaries=box_boundaries(60.0, 60.0, 0.3),
        gravity=G,
        friction=True,
        damping=100.0,
    )
    eng.run(500)
    assert np.isfinite(eng.positions()).all()


# --- particle count -----------------------------------------------------------------------
def test_two_particles_pack_and_run():
    from pipeline import pack

    packing = pack.pack_discs(4.5, 2.5, 2.0, 2.2, seed=1)
    assert packing.radius.size == 2
    eng = engine(
        packing.x,
        packing.z,
        radius=packing.radius,
        boundaries=box_boundaries(4.5, 10.0, 0.3),
        gravity=G,
        friction=True,
        damping=100.0,
    )
    eng.run(2000)
    x = eng.positions()
    assert np.isfinite(x).all() and (x[:, 1] > 0).all()


@pytest.mark.slow
def test_a_million_particles_pack_and_step():
    from pipeline import pack

    packing = pack.pack_discs(1000.0, 1000.0, 0.65, 1.3, seed=1)
    assert packing.radius.size > 1_000_000
    eng = engine(
        packing.x,
        packing.z,
        radius=packing.radius,
        boundaries=box_boundaries(1000.0, 2000.0, 0.3),
        gravity=G,
        friction=True,
        damping=100.0,
        skin=0.2 * 0.325,
    )
    eng.run(10)
    assert np.isfinite(eng.positions()).all()


# --- seismic ------------------------------------------------------------------------------
def test_seismic_extreme_contrast_with_a_fluid_layer_is_stable():
    from pipeline.seismic.analytic import ricker
    from pipeline.seismic.solver import GridLayout, Solver, choose_dt

    dx, so, vmax = 2.0, 4, 6000.0
    n = 81
    lay = GridLayout.build(n, n, dx, 0.0, 0.0, 30.0, "free_surface", so)
    dt = choose_dt(dx, vmax, so)
    nt = int(0.5 / dt)
    solver = Solver("elastic", lay, so, dt, nt, vmax, 15.0, 2, ("pressure", "vz"), source="explosive")
    depth = np.arange(lay.shape[1]) * dx + lay.origin[1]
    vp = np.where(depth[None, :] < 40.0, 600.0, 6000.0) * np.ones(lay.shape)
    vs = np.where(depth[None, :] < 40.0, 0.0, 3464.0) * np.ones(lay.shape)  # fluid over a stiff solid
    rho = np.where(depth[None, :] < 40.0, 1000.0, 2700.0) * np.ones(lay.shape)
    solver.set_model(vp, vs, rho)
    out = solver.shot((80.0, 20.0), np.array([[40.0, 4.0], [120.0, 60.0]]), ricker(np.arange(nt) * dt, 15.0))
    for comp in ("pressure", "vz"):
        tr = out[comp]
        assert np.isfinite(tr).all()
        # the slow layer between a free surface (R = -1) and the stiff solid (R = 0.93) rings
        # for long, physically; an instability would grow: the envelope must not
        windows = np.array_split(np.abs(tr[:, nt // 3 :]), 4, axis=1)
        peaks = [w.max() for w in windows]
        assert all(b <= 1.05 * a for a, b in zip(peaks[:-1], peaks[1:], strict=True)), (comp, peaks)


def test_seismic_grid_at_the_points_per_wavelength_limit():
    from pipeline.seismic.solver import DispersionError, check_dispersion

    vmin, f0, ppw = 1500.0, 20.0, 6.0
    f_max = 2.5 * f0
    dx_limit = vmin / f_max / ppw
    assert check_dispersion(dx_limit, vmin, f0, ppw) == pytest.approx(ppw)
    with pytest.raises(DispersionError, match="min_points_per_wavelength"):
        check_dispersion(dx_limit * 1.001, vmin, f0, ppw)


# --- throw --------------------------------------------------------------------------------
def _fault_run(tmp_path, scene_dict, throws: list[float], bond_range_factor: float | None = None):
    import xarray as xr

    from pipeline.config import scene_from_dict
    from pipeline.fault import driver
    from pipeline.fault.lattice import lattice_packing
    from pipeline.io import write_dataset

    from .test_fault_run import H, W, small_scene

    d = small_scene(scene_dict)
    d["fault"]["throw"] = throws[-1]
    d["snapshots"]["throws"] = throws
    d["outputs"] = ["packing", "dem"]  # a throw past the cover leaves no surface to record shots on
    if bond_range_factor is not None:
        d["dem"]["bond_range_factor"] = bond_range_factor
    scene = scene_from_dict(d)
    scene_path = tmp_path / "scene.yaml"
    scene_path.write_text(scene.to_yaml())
    packing = tmp_path / "packing.nc"
    write_dataset(lattice_packing(W, H, 1.0), packing, stage="pack", scene=scene, realization=0)
    out = driver.run_fault(scene_path, packing, tmp_path / "dem.nc")
    return scene, xr.open_dataset(out)


def test_throw_of_a_fraction_of_a_disc(tmp_path, scene_dict):
    scene, ds = _fault_run(tmp_path, scene_dict, [0.05, 0.1])
    tau, dip = ds.attrs["timestep"], math.radians(scene.fault.dip)
    assert list(ds["throw"].values) == [0.0, 0.05, 0.1]
    assert np.all(np.abs(ds["wall_throw"].values[1:] - [0.05, 0.1]) <= scene.fault.rate * tau * math.sin(dip) + 1e-12)
    assert np.isfinite(ds["x"].values).all()


@pytest.mark.slow
def test_throw_of_three_times_the_cover(tmp_path, scene_dict):
    from .test_fault_run import H

    # The bonds of the shear-fault regime (Pi = (K r0 / 2 R) / (rho g H) = 0.32, the default
    # scene's): the test lattice's own r0 = 0.05 R (Pi 2.7) holds the cover up as a bridge
    # over the gap (measured: its lowest disc at -4.3 m after 90 m of throw).
    scene, ds = _fault_run(tmp_path, scene_dict, [H, 3 * H], bond_range_factor=0.006)
    assert ds["wall_throw"].values[-1] == pytest.approx(3 * H, abs=1e-3)
    assert np.isfinite(ds["x"].values).all()
    # the hanging wall fell with its base: its lowest discs are below -2H (measured -89.0 m)
    assert ds["z"].values[-1].min() < -2 * H
