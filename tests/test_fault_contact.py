"""Verification of the DEM contact law and integrator (docs/design.md §4.1, §8).

Each test drives :class:`pipeline.fault.engine.DEMEngine` directly on CPU with a few discs
whose motion is known analytically.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.fault.boundaries import Boundaries, Segment, box_boundaries, fault_boundaries
from pipeline.fault.engine import ContactMaterial, DEMEngine, DEMError, max_contacts, pair_tables
from pipeline.fault.lattice import hex_lattice

K = 7.8e9
RHO = 2500.0
R = 1.0
M = RHO * math.pi * R * R


def rock(k_rep=K, k_att=K, k_tan=K, mu_s=0.8, mu_d=0.3) -> ContactMaterial:
    return ContactMaterial(k_rep, k_att, k_tan, mu_s, mu_d)


def engine(x, z, *, radius=R, materials=None, boundaries=None, **kw) -> DEMEngine:
    x = np.atleast_1d(np.asarray(x, float))
    z = np.atleast_1d(np.asarray(z, float))
    rad = np.full(x.size, radius) if np.isscalar(radius) else np.asarray(radius, float)
    opts = {"gravity": 0.0, "damping": 0.0, "bonds": False, "friction": False, "skin": 0.2 * R}
    opts.update(kw)
    return DEMEngine(
        x, z, rad, RHO * math.pi * rad**2, np.zeros(x.size, np.int32), materials or [rock()], boundaries, **opts
    )


# ---------------------------------------------------------------------------------------
def test_head_on_collision_duration_and_energy():
    """Two equal discs, no damping: contact lasts pi sqrt(m_eff/K), KE restored to 1e-3,
    and the largest overlap is v_rel / omega (the analytic overlap history's peak)."""
    v0 = 1.0
    eng = engine([0.0, 2 * R + 0.002], [0.0, 0.0], dt_safety=0.02, friction=True)
    eng.set_velocities(np.array([[v0, 0.0], [-v0, 0.0]]))
    ke0 = eng.kinetic_energy()
    tau = eng.tau
    in_contact, max_overlap = 0, 0.0
    for _ in range(400):
        eng.run(1)
        x = eng.positions()
        overlap = 2 * R - (x[1, 0] - x[0, 0])
        if overlap > 0:
            in_contact += 1
            max_overlap = max(max_overlap, overlap)
    m_eff = M / 2
    omega = math.sqrt(K / m_eff)
    duration = math.pi / omega
    assert abs(in_contact * tau - duration) <= 2 * tau  # tau = duration / 100 here
    assert abs(in_contact * tau / duration - 1) < 0.02
    assert abs(eng.kinetic_energy() / ke0 - 1) < 1e-3
    assert abs(max_overlap / (2 * v0 / omega) - 1) < 1e-3
    v = eng.velocities()
    assert v[0, 0] == pytest.approx(-v0, rel=1e-3) and v[1, 0] == pytest.approx(v0, rel=1e-3)
    # Newton's third law holds to the last bit: momentum stays exactly zero
    assert abs(v[0, 0] * M + v[1, 0] * M) < 1e-9 * M


def _cluster(dt_safety: float) -> tuple[DEMEngine, float]:
    x, z = hex_lattice(10.0, 9.0, R)
    eng = engine(x, z, bonds=True, bond_range=0.05 * R, dt_safety=dt_safety)
    eng.form_bonds()
    rng = np.random.default_rng(1)
    eng.set_velocities(rng.normal(0.0, 0.01, size=(x.size, 2)))
    return eng, eng.kinetic_energy() + eng.elastic_energy()


def _energy_error(dt_safety: float, duration: float) -> float:
    eng, e0 = _cluster(dt_safety)
    steps = int(round(duration / eng.tau))
    worst = 0.0
    for _ in range(steps // 10):
        eng.run(10)
        e = eng.kinetic_energy() + eng.elastic_energy()
        worst = max(worst, abs(e - e0) / e0)
    return worst


def test_energy_error_scales_with_tau_squared_and_stays_bounded_near_the_bound():
    """A bonded cluster (K+ = K-, a smooth elastic network): velocity Verlet's energy error
    is bounded and scales as tau^2 (ratio 4 for tau halved, accepted 3..5); near the
    stability bound (C = 0.95 C_max) the energy still stays within 50 %."""
    duration = 0.02
    e1 = _energy_error(0.1, duration)
    e2 = _energy_error(0.05, duration)
    assert 3.0 < e1 / e2 < 5.0
    assert e1 < 1e-2
    probe, _ = _cluster(0.1)
    c_max = probe.step_info.tau_max / probe.step_info.base
    assert _energy_error(0.95 * c_max, duration) < 0.5


def test_step_above_the_stability_bound_is_refused():
    probe = engine([0.0, 5.0], [0.0, 0.0])
    info = probe.step_info
    c_max = info.tau_max / info.base
    n_c = max_contacts(R, R, 0.0) + 2
    assert c_max == pytest.approx(math.sqrt(2.0 / n_c))
    with pytest.raises(DEMError, match="exceeds the stability bound") as err:
        engine([0.0, 5.0], [0.0, 0.0], dt_safety=1.01 * c_max)
    msg = str(err.value)
    assert f"{1.01 * c_max * info.base:.6g}" in msg and f"{info.tau_max:.6g}" in msg
    engine([0.0, 5.0], [0.0, 0.0], dt_safety=0.99 * c_max)  # just below: accepted


def test_bond_attraction_and_breakage_at_exactly_r0():
    """Bonded pair: attraction K+ g just below r0, nothing from r0 on; the break is counted
    and permanent (no attraction when the gap closes again); overlap repels with K-."""
    r0 = 0.05 * R
    k_att, k_rep = 5.0e9, 7.8e9
    eng = engine([0.0, 2 * R], [0.0, 0.0], bonds=True, bond_range=r0, materials=[rock(k_rep=k_rep, k_att=k_att)])
    assert eng.form_bonds() == 1
    gap = r0 * (1 - 1e-6)
    eng.set_positions(np.array([[0.0, 0.0], [2 * R + gap, 0.0]]))
    f = eng.forces()
    assert f[0, 0] == pytest.approx(k_att * gap, rel=1e-9)  # disc 0 pulled towards disc 1
    assert f[1, 0] == -f[0, 0]
    assert eng.broken_bonds().tolist() == [0, 0]
    eng.set_positions(np.array([[0.0, 0.0], [2 * R + r0 * (1 + 1e-6), 0.0]]))
    assert np.all(eng.forces() == 0.0)
    assert eng.broken_bonds().tolist() == [1, 1]
    assert eng.bond_count() == 0
    eng.set_positions(np.array([[0.0, 0.0], [2 * R + 0.5 * r0, 0.0]]))
    assert np.all(eng.forces() == 0.0)  # broken for good
    overlap = 1e-3
    eng.set_positions(np.array([[0.0, 0.0], [2 * R - overlap, 0.0]]))
    f = eng.forces()
    assert f[0, 0] == pytest.approx(-k_rep * overlap, rel=1e-9)
    assert eng.broken_bonds().tolist() == [1, 1]


def test_unbonded_pair_within_r0_feels_nothing():
    eng = engine([0.0, 2 * R + 0.01], [0.0, 0.0], bonds=True, bond_range=0.05 * R)
    # no form_bonds(): gap 0.01 < r0 but the pair is not bonded
    assert np.all(eng.evaluate() == 0.0)


def _incline(theta: float, mu_s: float, mu_d: float) -> tuple[DEMEngine, np.ndarray]:
    g = 9.81
    c, s = math.cos(theta), math.sin(theta)
    seg = Segment("incline", (-50 * c, -50 * s), (0.0, 0.0), (50 * c, 50 * s), (0.0, 0.0))
    bnd = Boundaries((seg,), rate=0.0, friction_static=mu_s, friction_dynamic=mu_d)
    delta = M * g * c / K  # equilibrium overlap: no normal bounce
    normal = np.array([-s, c])
    centre = (R - delta) * normal
    eng = engine([centre[0]], [centre[1]], boundaries=bnd, gravity=g, friction=True, dt_safety=0.1)
    # start from the static equilibrium of the tangential spring (no overshoot on loading):
    # t = perp(h) points down the slope, so friction -K_t delta t up the slope needs delta > 0
    state = eng.get_state()
    state["wall_hist"][0] = M * g * s / K
    eng.set_state(state)
    eng.evaluate()
    return eng, np.array([c, s])


@pytest.mark.parametrize("factor", [0.9, 0.5])
def test_disc_sticks_on_an_incline_below_mu_s(factor):
    mu_s, mu_d = 0.5, 0.3
    theta = math.atan(factor * mu_s)
    eng, along = _incline(theta, mu_s, mu_d)
    x0 = eng.positions()[0]
    eng.run(int(0.2 / eng.tau))
    moved = float(np.dot(eng.positions()[0] - x0, along))
    # only the elastic tangential deflection m g sin(theta) / K_t (~4e-6 m) is allowed
    assert abs(moved) < 3 * M * 9.81 * math.sin(theta) / K
    assert np.linalg.norm(eng.velocities()[0]) < 1e-3


@pytest.mark.parametrize("factor", [1.1, 2.0])
def test_disc_slides_on_an_incline_above_mu_s_with_dynamic_friction(factor):
    mu_s, mu_d, g = 0.5, 0.3, 9.81
    theta = math.atan(factor * mu_s)
    eng, along = _incline(theta, mu_s, mu_d)
    eng.run(int(0.05 / eng.tau))
    v1, t1 = float(np.dot(eng.velocities()[0], along)), eng.steps_done * eng.tau
    eng.run(int(0.15 / eng.tau))
    v2, t2 = float(np.dot(eng.velocities()[0], along)), eng.steps_done * eng.tau
    accel = (v2 - v1) / (t2 - t1)
    expected = -g * (math.sin(theta) - mu_d * math.cos(theta))  # down the slope
    assert accel == pytest.approx(expected, rel=1e-2)


def test_tangential_history_survives_forced_neighbour_rebuilds():
    """A frictional pile under gravity: rebuilding the neighbour slots every step gives a
    bit-identical trajectory to the natural schedule (history and bonds carried over)."""
    x, z = hex_lattice(8.0, 7.0, R)
    rng = np.random.default_rng(3)
    vel = rng.normal(0.0, 0.3, size=(x.size, 2))

    def run(force: bool) -> tuple[np.ndarray, dict]:
        eng = engine(
            x + 0.5,
            z,
            boundaries=box_boundaries(9.0, 20.0, 0.3),
            gravity=9.81,
            friction=True,
            bonds=True,
            bond_range=0.05 * R,
            damping=100.0,
        )
        eng.form_bonds()
        eng.set_velocities(vel)
        for _ in range(300):
            if force:
                eng.force_rebuild()
            eng.run(1)
        return eng.positions(), eng.contact_history()

    p_nat, h_nat = run(False)
    p_forced, h_forced = run(True)
    assert np.array_equal(p_nat, p_forced)
    assert sum(abs(v) > 0 for v in h_nat.values()) > 10  # friction really was active
    common = set(h_nat) & set(h_forced)
    assert all(h_nat[k] == h_forced[k] for k in common)
    # each side of a contact keeps the same scalar history (frame of the current tangent)
    assert all(h_forced[(i, j)] == h_forced[(j, i)] for (i, j) in h_forced if (j, i) in h_forced)


def test_neighbour_overflow_is_detected_not_truncated():
    x, z = hex_lattice(12.0, 10.0, R)
    with pytest.raises(DEMError, match="neighbour capacity exceeded.*6 neighbours.*= 4"):
        engine(x, z, neighbour_capacity=4)
    engine(x, z, neighbour_capacity=6)  # six in a hexagonal lattice: fits


def test_float32_freezes_far_from_the_origin_float64_does_not():
    """At x = 3000 m the float32 spacing (2.4e-4 m) exceeds the step v tau = 1e-4 m: a
    float32 engine does not move the disc at all; float64 moves it by v t."""
    v, steps = 1.0, 1000
    moved = {}
    for precision in ("float32", "float64"):
        for x0 in (0.5, 3000.0):
            eng = engine([x0], [10.0], precision=precision, dt_safety=0.1)
            eng.set_velocities(np.array([[v, 0.0]]))
            eng.run(steps)
            moved[precision, x0] = float(eng.positions()[0, 0] - np.float32(x0))
            tau = eng.tau
    expected = v * steps * tau
    assert moved["float64", 3000.0] == pytest.approx(expected, rel=1e-9)
    assert moved["float64", 0.5] == pytest.approx(expected, rel=1e-9)
    assert moved["float32", 0.5] == pytest.approx(expected, rel=1e-3)
    assert moved["float32", 3000.0] == 0.0


def test_hexagonal_lattice_p_wave_speed():
    """A bonded triangular lattice of central springs K (friction off), spacing a = 2R:
    a long-wavelength longitudinal pulse travels at sqrt(9/8) a sqrt(K/m) = 1.0607 a
    sqrt(K/m) (measured from the signed centroid of the right-going pulse in the middle
    rows, before the free top and bottom can reach them), to 1 %."""
    a = 2 * R
    width, height = 96 * a, 70 * a
    x, z = hex_lattice(width, height, R)
    xc, zc, w, amp = 0.5 * width, 0.5 * height, 4.0 * a, 1e-3 * a
    u = amp * np.exp(-(((x - xc) / w) ** 2))
    eng = engine(x, z, bonds=True, bond_range=0.05 * R, dt_safety=0.2)
    eng.form_bonds()
    eng.set_positions(np.stack([x + u, z], axis=1))
    c_theory = math.sqrt(9.0 / 8.0) * a * math.sqrt(K / M)
    t_end = 30 * a / c_theory
    eng.run(int(round(t_end / eng.tau)))
    t = eng.steps_done * eng.tau
    pos = eng.positions()
    mid = (np.abs(z - zc) < 6 * a) & (x > xc)
    ux = pos[mid, 0] - x[mid]
    centroid = float(np.sum(x[mid] * ux) / np.sum(ux))
    speed = (centroid - xc) / t
    assert speed == pytest.approx(c_theory, rel=1e-2)


def test_material_pairs_harmonic_stiffness_and_smaller_friction():
    a, b = rock(k_rep=2e9, k_att=1e9, k_tan=3e9, mu_s=0.8, mu_d=0.3), rock(6e9, 1e9, 1e9, 0.6, 0.1)
    t = pair_tables([a, b])
    assert t["k_rep"][1] == pytest.approx(2 * 2e9 * 6e9 / 8e9) and t["k_rep"][1] == t["k_rep"][2]
    assert t["k_att"][1] == pytest.approx(1e9) and t["k_tan"][0] == 3e9
    assert t["mu_s"][1] == 0.6 and t["mu_d"][2] == 0.1 and t["mu_d"][0] == 0.3


def test_fault_boundaries_kinematics():
    """Normal fault, hanging wall to the right: the HW base and right wall move down-dip;
    the exposed footwall plane runs from (x0, 0) along the dip; 'left' mirrors; reverse
    moves up-dip."""
    dip = math.radians(60)
    s = 2.0
    bnd = fault_boundaries(100.0, 20.0, 40.0, 60.0, "right", "normal", rate=1.0)
    seg = {b.name: b for b in bnd.segments}
    p0, p1 = seg["fault_plane"].endpoints(s)
    assert p0 == (40.0, 0.0)
    assert p1 == pytest.approx((40 + s * math.cos(dip), -s * math.sin(dip)))
    assert seg["hangingwall_base"].endpoints(s)[0] == pytest.approx(p1)
    assert seg["right_wall"].endpoints(s)[0] == pytest.approx((100 + s * math.cos(dip), -s * math.sin(dip)))
    assert seg["left_wall"].endpoints(s) == seg["left_wall"].endpoints(0.0)
    assert seg["footwall_base"].w == (0.0, 0.0) and seg["fault_plane"].w == (0.0, 0.0)
    left = {b.name: b for b in fault_boundaries(100.0, 20.0, 40.0, 60.0, "left", "normal").segments}
    q0, q1 = left["fault_plane"].endpoints(s)
    assert q0 == (40.0, 0.0) and q1 == pytest.approx((40 - s * math.cos(dip), -s * math.sin(dip)))
    assert left["left_wall"].endpoints(s)[0] == pytest.approx((-s * math.cos(dip), -s * math.sin(dip)))
    rev = {b.name: b for b in fault_boundaries(100.0, 20.0, 40.0, 60.0, "right", "reverse").segments}
    assert rev["fault_plane"].endpoints(s)[1] == pytest.approx((40 - s * math.cos(dip), s * math.sin(dip)))
    assert rev["fault_plane"].w == pytest.approx((-math.cos(dip), math.sin(dip)))


@pytest.mark.parametrize("direction", ["normal", "reverse"])
@pytest.mark.parametrize("x_disc", [40.0, 40.3, 39.7, 70.0])
def test_disc_on_the_base_feels_one_contact_at_segment_junctions(x_disc, direction):
    """A disc resting across the footwall/hanging-wall junction at zero slip is pushed
    by K * overlap exactly once (vertex ownership), like anywhere else on the base."""
    bnd = fault_boundaries(100.0, 20.0, 40.0, 60.0, "right", direction, rate=1.0)
    overlap = 1e-3
    eng = engine([x_disc], [R - overlap], boundaries=bnd)
    f = eng.evaluate()[0]
    assert f[1] == pytest.approx(K * overlap, rel=1e-9)
    assert f[0] == pytest.approx(0.0, abs=1e-6 * K * overlap)


def test_collision_between_two_materials_uses_the_harmonic_mean_stiffness():
    """Discs of materials with K = 2 GPa and 6 GPa: the contact lasts pi sqrt(m_eff/K_ab),
    K_ab = 2 K_a K_b / (K_a + K_b) = 3 GPa, to 2 %."""
    ka, kb = 2e9, 6e9
    mats = [rock(ka, ka, ka), rock(kb, kb, kb)]
    eng = DEMEngine(
        np.array([0.0, 2 * R + 0.002]),
        np.zeros(2),
        np.full(2, R),
        np.full(2, M),
        np.array([0, 1], np.int32),
        mats,
        None,
        gravity=0.0,
        damping=0.0,
        bonds=False,
        friction=False,
        dt_safety=0.02,
        skin=0.2 * R,
    )
    eng.set_velocities(np.array([[1.0, 0.0], [-1.0, 0.0]]))
    contact = 0
    for _ in range(400):
        eng.run(1)
        x = eng.positions()
        contact += int(x[1, 0] - x[0, 0] < 2 * R)
    duration = math.pi * math.sqrt((M / 2) / (2 * ka * kb / (ka + kb)))
    assert contact * eng.tau == pytest.approx(duration, rel=2e-2)
