"""The one contact law of the DEM engine: forces against energies, and the Coulomb cap.

docs/design.md §4.1, §8. The force kernel and the energy kernel share the contact law; here
the force is checked against minus the numerical gradient of the energy, and the tangential
spring against the standard capped-spring formulation (Luding 2008, Granular Matter 10:235;
the shear history of LAMMPS ``gran/hooke/history``): a slide resets the spring to the dynamic
limit with its own sign, and the force is minus the spring.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.fault.boundaries import Boundaries, Segment
from pipeline.fault.engine import ContactMaterial, DEMEngine

K_REP, K_ATT, K_TAN = 7.8e9, 5.0e9, 3.0e9
RHO, R = 2500.0, 1.0
M = RHO * math.pi * R * R


def make(x, z, *, boundaries=None, friction=True, mu_s=0.8, mu_d=0.3, k_tan=K_TAN, **kw) -> DEMEngine:
    x = np.atleast_1d(np.asarray(x, float))
    z = np.atleast_1d(np.asarray(z, float))
    opts = {"gravity": 0.0, "damping": 0.0, "bonds": False, "friction": friction, "skin": 0.2 * R}
    opts.update(kw)
    law = ContactMaterial(K_REP, K_ATT, k_tan, mu_s, mu_d)
    return DEMEngine(
        x, z, np.full(x.size, R), np.full(x.size, M), np.zeros(x.size, np.int32), [law], boundaries, **opts
    )


def floor(mu_s: float = 0.8, mu_d: float = 0.3) -> Boundaries:
    seg = Segment("floor", (-50.0, 0.0), (0.0, 0.0), (50.0, 0.0), (0.0, 0.0))
    return Boundaries((seg,), rate=0.0, friction_static=mu_s, friction_dynamic=mu_d)


def set_history(eng: DEMEngine, pair: float | None = None, wall: float | None = None) -> None:
    state = eng.get_state()
    if pair is not None:  # slot 0 of every particle (canonical (cap, n) layout); same value both sides
        state["hist"][: eng.n] = pair
    if wall is not None:
        state["wall_hist"][: eng.n] = wall
    eng.set_state(state)
    eng.evaluate()


EPS = 1e-6  # central-difference step [m]: the energy is quadratic, so only rounding errs
REL = 1e-6  # tolerance on each force component, relative to the force magnitude


def check_gradient(eng: DEMEngine, moved: int, tangential: np.ndarray) -> None:
    """F on disc ``moved`` minus its tangential part equals -dE/dx by central differences."""
    base = eng.positions()
    f = eng.forces()[moved] - tangential
    scale = float(np.linalg.norm(eng.forces()[moved]))
    assert scale > 0
    for axis in (0, 1):
        e = []
        for sign in (1.0, -1.0):
            pos = base.copy()
            pos[moved, axis] += sign * EPS
            eng.set_positions(pos)
            e.append(eng.elastic_energy())
        grad = (e[0] - e[1]) / (2 * EPS)
        assert -grad == pytest.approx(f[axis], abs=REL * scale), f"axis {axis}"
    eng.set_positions(base)


def tangential_part(eng: DEMEngine, delta: float, normal: np.ndarray, k_tan: float = K_TAN) -> np.ndarray:
    """Tangential force -K_t delta t on the disc whose contact normal is ``normal``."""
    t = np.array([-normal[1], normal[0]])
    return -k_tan * delta * t


def check_tangential_energy(eng: DEMEngine, delta: float, *, pair: bool) -> None:
    """The tangential force along t is -dE/d(delta) (the spring's energy and force agree)."""
    e = []
    for sign in (1.0, -1.0):
        d = delta + sign * 1e-7
        set_history(eng, pair=d if pair else None, wall=None if pair else d)
        e.append(eng.elastic_energy())
    set_history(eng, pair=delta if pair else None, wall=None if pair else delta)
    de = (e[0] - e[1]) / 2e-7
    # each side of a pair holds half the spring: the pair's energy derivative is K_t delta
    assert de == pytest.approx(K_TAN * delta, rel=1e-5)


def test_bonded_pair_in_tension_force_is_minus_the_energy_gradient():
    """A bonded pair stretched by half of r0 along an oblique line (K_r^+ branch)."""
    r0 = 0.05 * R
    eng = make([0.0, 2 * R + 0.001], [0.0, 0.0], bonds=True, bond_range=r0, friction=False)
    assert eng.form_bonds() == 1
    gap = 0.5 * r0
    u = np.array([math.cos(0.3), math.sin(0.3)])
    eng.set_positions(np.array([[0.0, 0.0], (2 * R + gap) * u]))
    f = eng.forces()
    assert f[0] == pytest.approx(K_ATT * gap * u, rel=1e-9)  # attraction K+ g towards disc 1
    check_gradient(eng, 0, np.zeros(2))
    check_gradient(eng, 1, np.zeros(2))


@pytest.mark.parametrize("delta", [0.0, 2e-5])
def test_overlapping_unbonded_pair_force_is_minus_the_energy_gradient(delta):
    """An overlapping pair (K_r^- branch), with and without a stuck tangential spring."""
    overlap = 2e-3
    u = np.array([math.cos(1.1), math.sin(1.1)])
    eng = make([0.0, (2 * R - overlap) * u[0]], [0.0, (2 * R - overlap) * u[1]])
    set_history(eng, pair=delta)
    assert K_TAN * delta < 0.8 * K_REP * overlap  # below the static limit: it sticks
    normal = -u  # disc 0: h = (x_0 - x_1)/|.|
    tan = tangential_part(eng, delta, normal)
    assert eng.forces()[0] == pytest.approx(K_REP * overlap * normal + tan, rel=1e-7, abs=1e-6)
    check_gradient(eng, 0, tan)
    check_gradient(eng, 1, -tan)
    if delta:
        check_tangential_energy(eng, delta, pair=True)


@pytest.mark.parametrize("x_disc", [3.0, 50.0 + 0.6])
@pytest.mark.parametrize("delta", [0.0, 1e-5])
def test_disc_at_a_wall_force_is_minus_the_energy_gradient(x_disc, delta):
    """A disc pressed on a segment: in its interior, and past its end (vertex contact)."""
    overlap = 1.5e-3
    if x_disc < 50.0:
        centre, normal = np.array([x_disc, R - overlap]), np.array([0.0, 1.0])
    else:
        normal = np.array([math.sin(0.5), math.cos(0.5)])  # around the end vertex (50, 0)
        centre = np.array([50.0, 0.0]) + (R - overlap) * normal
    eng = make([centre[0]], [centre[1]], boundaries=floor())
    set_history(eng, wall=delta)
    tan = tangential_part(eng, delta, normal)
    assert eng.forces()[0] == pytest.approx(K_REP * overlap * normal + tan, rel=1e-7, abs=1e-6)
    check_gradient(eng, 0, tan)
    if delta:
        check_tangential_energy(eng, delta, pair=False)


# ------------------------------------------------------------------ Coulomb cap
def reference_impact(vt0: float, z0: float, tau: float, steps: int, mu_s: float, mu_d: float) -> tuple[np.ndarray, int]:
    """A disc (K_t = K_r) hitting the floor at (vt0, -1) m/s, integrated like the engine
    (leap-frog, half-step velocity in the tangential increment, float32 history) with the
    capped spring written out plainly. Returns the full-step tangential velocities and the
    number of sliding steps."""
    x, v, f = np.array([0.0, z0]), np.array([vt0, -1.0]), np.zeros(2)
    delta, slid, out = 0.0, 0, []
    for _ in range(steps):
        v = v + f * (tau / M)
        x = x + v * tau
        overlap = R - x[1]
        f = np.zeros(2)
        if overlap > 0:
            fn = K_REP * overlap
            trial = delta - v[0] * tau  # along t = perp(h) = (-1, 0) for h = (0, 1)
            if K_REP * abs(trial) > mu_s * fn:
                trial = math.copysign(mu_d * fn / K_REP, trial)
                slid += 1
            delta = float(np.float32(trial))
            f = np.array([K_REP * delta, fn])  # -K_t delta t
        else:
            delta = 0.0
        out.append(v[0] + 0.5 * tau * f[0] / M)
    return np.array(out), slid


def test_oblique_impact_that_slides_then_sticks_keeps_its_tangential_rebound():
    """An oblique impact on the floor (no gravity, no damping, K_t = K_r, tangential speed
    0.9 of the normal one, above mu_s = 0.8): it slides while the normal force is small, then
    sticks, and the tangential spring throws the disc back (the tangential velocity changes
    sign; a force that opposed the velocity in every sliding step, as a per-step Coulomb
    switch does, keeps the disc sliding forward to +0.3 m/s). The engine follows the plainly
    written capped-spring law step by step (1e-9 of v0), and the tangential force changes
    sign at most twice during the contact (it does not flip from step to step)."""
    vt0, mu_s, mu_d, z0 = 0.9, 0.8, 0.3, R + 2e-4
    eng = make([0.0], [z0], boundaries=floor(mu_s, mu_d), dt_safety=0.02, k_tan=K_REP)
    eng.set_velocities(np.array([[vt0, -1.0]]))
    steps = int(1.5 * math.pi * math.sqrt(M / K_REP) / eng.tau)
    vt, ft = [], []
    for _ in range(steps):
        eng.run(1)
        vt.append(eng.velocities()[0, 0])
        ft.append(eng.forces()[0, 0])
    ref, slid = reference_impact(vt0, z0, eng.tau, steps, mu_s, mu_d)
    vt, ft = np.array(vt), np.array(ft)
    assert slid >= 3  # the reference really slid before sticking
    assert np.max(np.abs(vt - ref)) < 1e-9
    assert eng.velocities()[0, 1] > 0.9  # bounced off
    assert vt[-1] < -0.1  # tangential rebound: moving back
    signs = np.sign(ft[ft != 0.0])
    assert np.count_nonzero(np.diff(signs)) <= 2


def drive_cycle(path: np.ndarray, mu_s: float, mu_d: float) -> tuple[float, float, np.ndarray]:
    """Move a disc pressed into the floor (fixed overlap) kinematically along ``path`` (x
    positions, one a step) and return the work done on it by the contact, the change of the
    contact's stored energy, and the tangential force at each step."""
    overlap = 2e-3
    eng = make([path[0]], [R - overlap], boundaries=floor(mu_s, mu_d))
    tau = eng.tau
    e0 = eng.elastic_energy()
    f_prev = eng.forces()[0, 0]
    work, fx = 0.0, []
    for x_next in path[1:]:
        state = eng.get_state()
        x_now = float(state["x"][0, 0])
        state["v"][0] = ((x_next - x_now) / tau, 0.0)  # the increment the contact sees
        state["x"][0, 0] = x_next
        eng.set_state(state)
        f_next = eng.evaluate()[0, 0]
        work += 0.5 * (f_prev + f_next) * (x_next - x_now)
        f_prev = f_next
        fx.append(f_next)
    return work, eng.elastic_energy() - e0, np.array(fx)


@pytest.mark.parametrize(("mu_s", "mu_d"), [(0.8, 0.3), (0.5, 0.5)])
def test_no_contact_gains_energy_over_a_stick_slip_reverse_cycle(mu_s, mu_d):
    """A closed tangential cycle 0 -> +A -> -A -> 0 at fixed normal force, A ten times the
    sticking range: the energy put in by the driver (minus the contact's work on the disc)
    exceeds the change of stored spring energy (dissipation >= 0, to 1e-9 of the friction
    work scale mu_s F_n A); a cycle within the sticking range dissipates nothing (to the same
    tolerance), and the force stays within [mu_d, mu_s] |F_n| once sliding."""
    fn = K_REP * 2e-3
    stick = mu_s * fn / K_TAN
    amp = 10 * stick
    seg = np.linspace(0.0, 1.0, 400)
    path = np.concatenate([amp * seg, amp * (1 - 2 * seg[1:]), -amp * (1 - seg[1:])])
    work, stored, fx = drive_cycle(path, mu_s, mu_d)
    scale = mu_s * fn * amp
    dissipated = -work - stored
    assert dissipated >= -1e-9 * scale
    assert dissipated > 0.1 * mu_d * fn * amp  # it really slid (4 A of sliding at about mu_d F_n)
    assert np.max(np.abs(fx)) <= mu_s * fn * (1 + 1e-6)
    assert np.abs(fx[399 - 20]) >= mu_d * fn * (1 - 1e-6)  # sliding, at or above the dynamic limit
    small = 0.5 * stick
    work, stored, _ = drive_cycle(np.concatenate([small * seg, small * (1 - seg[1:])]), mu_s, mu_d)
    assert abs(-work - stored) <= 1e-9 * scale
