"""Rotating discs (``dem.rotation``): torques, spin and their conservation laws.

docs/design.md §4.1: with rotation the tangential force of a contact exerts a torque about
each centre (lever arms to the contact point, which divides the centre line in the ratio of
the radii), and the slip includes the surfaces' spin. The tests: angular momentum about the
origin (orbital plus spin) and linear momentum conserved to rounding in a free, frictional,
undamped collision cloud; a spinning disc dropped on a rough floor ends rolling at
v = omega_0 R / 3 (angular momentum about the contact point); the paper's non-rotating model
untouched by the switch; a checkpoint and a spatial reorder continuing bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.fault.boundaries import box_boundaries
from pipeline.fault.engine import ContactMaterial, DEMEngine, DEMError
from pipeline.fault.lattice import hex_lattice

RHO, K = 2500.0, 1.0e8


def cloud(rotation: bool, reorder_every: int = 0, damping: float = 0.0, box: bool = False) -> DEMEngine:
    """Free discs of two sizes, no walls (or, with ``box``, in a rough 12 m wide box under
    gravity), fast random motion and spin."""
    x, z = hex_lattice(12.0, 12.0, 1.0)
    rng = np.random.default_rng(11)
    radius = np.where(rng.random(x.size) < 0.5, 0.8, 1.0)
    eng = DEMEngine(
        x + rng.normal(0, 0.05, x.size),
        z + rng.normal(0, 0.05, x.size),
        radius,
        RHO * math.pi * radius**2,
        np.zeros(x.size, np.int32),
        [ContactMaterial(K, K, K, 0.6, 0.4)],
        box_boundaries(12.0, 30.0, 0.4) if box else None,
        gravity=9.81 if box else 0.0,
        damping=damping,
        bonds=False,
        friction=True,
        skin=0.2,
        batch=50,
        rotation=rotation,
        reorder_every=reorder_every,
    )
    eng.set_velocities(rng.normal(0.0, 3.0, size=(x.size, 2)))
    if rotation:
        eng.set_angular_velocities(rng.normal(0.0, 5.0, size=x.size))
    return eng


def momenta(eng: DEMEngine, mass: np.ndarray) -> tuple[np.ndarray, float]:
    """Linear momentum and angular momentum about the origin (orbital + spin) [per metre]."""
    x, v = eng.positions(), eng.velocities()
    p = (mass[:, None] * v).sum(axis=0)
    orbital = float(np.sum(mass * (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0])))
    return p, orbital + float(np.sum(eng.moments_of_inertia() * eng.angular_velocities()))


def test_free_collisions_conserve_linear_and_angular_momentum():
    """Pairwise forces and torques: momenta conserved to rounding over 2000 frictional steps,
    while the spins change by order one (the torques are real) and friction dissipates."""
    eng = cloud(rotation=True)
    mass = RHO * math.pi * eng.radius_np[np.argsort(eng.perm)] ** 2
    p0, l0 = momenta(eng, mass)
    spin0, ke0 = eng.angular_velocities(), eng.kinetic_energy()
    scale_p = float(np.sum(mass * np.linalg.norm(eng.velocities(), axis=1)))
    scale_l = float(np.sum(mass * np.linalg.norm(eng.positions(), axis=1) * np.linalg.norm(eng.velocities(), axis=1)))
    eng.run(2000)
    p1, l1 = momenta(eng, mass)
    assert np.abs(p1 - p0).max() < 1e-12 * scale_p
    assert abs(l1 - l0) < 1e-11 * scale_l
    assert np.abs(eng.angular_velocities() - spin0).mean() > 0.5  # spins exchanged at contacts
    assert eng.kinetic_energy() < ke0


def test_spinning_disc_on_a_rough_floor_ends_rolling_at_a_third_of_its_rim_speed():
    """Angular momentum about the contact point, I omega_0 = (I + M R^2) v / R: v = omega_0 R / 3
    for a uniform disc, whatever the friction coefficient (it only sets when rolling starts)."""
    radius, omega0 = 1.0, 20.0
    for mu in (0.2, 0.6):
        eng = DEMEngine(
            np.array([5.0]),
            np.array([radius * 0.999]),
            np.array([radius]),
            np.array([RHO * math.pi * radius**2]),
            np.zeros(1, np.int32),
            [ContactMaterial(1.0e9, 1.0e9, 1.0e9, mu, mu)],
            box_boundaries(40.0, 10.0, mu),  # wide: the disc travels 15 m
            gravity=9.81,
            damping=0.0,
            bonds=False,
            friction=True,
            skin=0.1,
            batch=100,
            rotation=True,
        )
        eng.run(20000)  # settle the small drop
        eng.set_velocities(np.zeros((1, 2)))
        eng.set_angular_velocities(np.array([-omega0]))  # clockwise: rolls towards +x
        eng.run(int(4.0 / eng.tau))  # sliding lasts omega_0 R / (3 mu g): 3.4 s and 1.1 s
        vx = eng.velocities()[0, 0]
        rim = -eng.angular_velocities()[0] * radius
        assert vx == pytest.approx(omega0 * radius / 3.0, rel=0.01), mu
        assert rim == pytest.approx(vx, rel=0.01), mu  # rolling without slip


def test_rotation_switch_keeps_the_translating_model_and_needs_friction():
    """rotation=False runs the paper's model: spins stay zero and cannot be set."""
    eng = cloud(rotation=False)
    eng.run(200)
    assert not eng.angular_velocities().any()
    with pytest.raises(DEMError, match="do not rotate"):
        eng.set_angular_velocities(np.zeros(eng.n))
    with pytest.raises(DEMError, match="rotation needs friction"):
        DEMEngine(
            np.zeros(1),
            np.zeros(1),
            np.ones(1),
            np.ones(1),
            np.zeros(1, np.int32),
            [ContactMaterial(K, K, K, 0.6, 0.4)],
            friction=False,
            rotation=True,
        )


def test_rotating_run_resumes_from_its_state_and_reorders_bit_for_bit():
    """The spins and torques travel with checkpoints and with the memory reorder."""
    plain, sorted_ = cloud(True, damping=50.0), cloud(True, reorder_every=50, damping=50.0)
    for eng in (plain, sorted_):
        eng.run(500)
    assert sorted_.reorders > 0
    assert np.array_equal(plain.positions(), sorted_.positions())
    assert np.array_equal(plain.angular_velocities(), sorted_.angular_velocities())
    state = plain.get_state()
    assert "omega" in state and "torque" in state
    fresh = cloud(True, damping=50.0)
    fresh.set_state(state)
    for eng in (plain, fresh):
        eng.run(300)
    assert np.array_equal(plain.positions(), fresh.positions())
    assert np.array_equal(plain.angular_velocities(), fresh.angular_velocities())
    with pytest.raises(DEMError, match="no array 'omega'"):
        fresh.set_state({k: v for k, v in state.items() if k != "omega"})


def test_kinetic_energy_counts_translation_and_spin_at_the_same_step():
    """The rotational part uses the full-step spins, as the translational the full-step
    velocities: KE = 0.5 sum (M v^2 + I omega^2) of the public velocities and spins."""
    eng = cloud(rotation=True)
    eng.run(300)  # torques are non-zero: the half-step spin differs from the full step
    mass = RHO * math.pi * eng.radius_np[np.argsort(eng.perm)] ** 2
    v, omega = eng.velocities(), eng.angular_velocities()
    expected = 0.5 * (np.sum(mass * np.sum(v * v, axis=1)) + np.sum(eng.moments_of_inertia() * omega**2))
    assert eng.kinetic_energy() == pytest.approx(expected, rel=1e-12)


def test_equilibrium_measure_counts_the_torques_the_force_kernel_applies():
    """The settle and relaxation criterion (``force_balance``, from ``contact_state``) sees
    the same unbalanced force and torque as the force kernel: in an undamped colliding
    cloud, free and in a rough box under gravity, |F| and |T| / R of every disc agree to
    rounding (the lever arms of pair and segment contacts, the sum's signs), and the ratio
    is the larger mean over the mean contact force."""
    for box in (False, True):
        eng = cloud(rotation=True, box=box)
        eng.run(300)
        force = eng.evaluate()
        torque = eng._external(eng._a["torque"].numpy().astype(np.float64))
        radius = eng._external(eng.radius_np)
        state = eng._contact_state()
        scale = float(np.max(state["contact_sum"]))
        assert np.max(np.abs(torque) / radius) > 0.05 * scale, box  # the couples are real
        np.testing.assert_allclose(state["unbalanced"], np.linalg.norm(force, axis=1), rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(state["unbalanced_torque"], np.abs(torque) / radius, rtol=0, atol=1e-12 * scale)
        balance = eng.force_balance()
        assert balance.mean_unbalanced_torque == pytest.approx(float(np.mean(np.abs(torque) / radius)), rel=1e-12)
        worst = max(balance.mean_unbalanced, balance.mean_unbalanced_torque)
        assert balance.ratio == pytest.approx(worst / balance.mean_contact, rel=1e-15)
    assert np.any(eng._a["wall_hist"].numpy() != 0)  # the box's segments held springs
    still = cloud(rotation=False)
    still.run(300)
    assert still.force_balance().mean_unbalanced_torque == 0.0
