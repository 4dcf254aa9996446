"""Seismic stage verification: Devito solvers against analytic 2D solutions.

Every test states its tolerance. Velocities 2000 m/s (P), Ricker 25 Hz unless noted;
"ppw" is points per wavelength at the guard's upper frequency 2.5 f0.
"""

from __future__ import annotations

import pickle
import subprocess
import sys

import numpy as np
import pytest
from devito import configuration

from pipeline.seismic.analytic import (
    acoustic_green_2d,
    elastic_explosive_pressure_2d,
    elastic_force_velocity_2d,
    ricker,
)
from pipeline.seismic.opcache import OperatorCache, run_only_state
from pipeline.seismic.solver import (
    DEVITO_COURANT,
    DispersionError,
    GridLayout,
    RunArguments,
    Solver,
    check_dispersion,
    choose_dt,
    critical_dt,
)

configuration["log-level"] = "WARNING"

C = 2000.0
F0 = 25.0


def misfit(trace: np.ndarray, ref: np.ndarray) -> float:
    """Normalised L2 misfit ||trace - ref|| / ||ref||."""
    return float(np.linalg.norm(trace - ref) / np.linalg.norm(ref))


def homogeneous(
    physics,
    so,
    dx,
    size,
    nt,
    dt,
    recs,
    src,
    *,
    vs=None,
    rho=2000.0,
    top="absorbing",
    width=40.0,
    source=None,
    components=("pressure",),
    origin=(0.0, 0.0),
    f0=F0,
):
    """Run one shot in a homogeneous square region; return traces and the wavelet."""
    n = int(round(size / dx)) + 1
    lay = GridLayout.build(n, n, dx, origin[0], origin[1], width, top, so)
    solver = Solver(physics, lay, so, dt, nt, C, f0, len(recs), components, source=source)
    vs_arr = None if vs is None else np.full(lay.shape, vs)
    solver.set_model(np.full(lay.shape, C), vs_arr, np.full(lay.shape, rho))
    w = ricker(np.arange(nt) * dt, f0)
    return solver.shot(src, np.asarray(recs, dtype=float), w), w


# --- acoustic accuracy -------------------------------------------------------------------
def test_ricker_tail_has_no_subnormal_numbers():
    """The wavelet is the same number with or without flush-to-zero (Devito's fast-math code
    turns it on when loaded): its underflowing tail is zero, not subnormal. Checked in a fresh
    interpreter, where subnormals survive (this process may have loaded an Operator)."""
    code = (
        "import numpy as np\n"
        "from pipeline.seismic.analytic import ricker\n"
        "t = np.arange(2500) * 1e-4\n"
        "a = (np.pi * 40.0 * (t - 0.025)) ** 2\n"
        "raw = (1 - 2 * a) * np.exp(-a)\n"
        "tiny = np.finfo(np.float64).tiny\n"
        "w = ricker(t, 40.0)\n"
        "print(np.count_nonzero((raw != 0) & (np.abs(raw) < tiny)), np.count_nonzero((w != 0) & (np.abs(w) < tiny)),"
        " int(np.array_equal(w[np.abs(raw) >= tiny], raw[np.abs(raw) >= tiny])))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    raw_subnormal, subnormal, normal_kept = map(int, out)
    assert raw_subnormal > 0  # the formula does underflow into subnormals in this process
    assert subnormal == 0
    assert normal_kept == 1  # every normal sample is the formula's, bit for bit


def test_acoustic_homogeneous_matches_green_function():
    """so4, dx = 2 m (16 ppw), solver's own dt: misfit to G_2D * Ricker below 0.5 %."""
    dx, so = 2.0, 4
    dt = choose_dt(dx, C, so)
    nt = int(0.16 / dt) + 1
    out, w = homogeneous("acoustic", so, dx, 200.0, nt, dt, [[160.0, 100.0], [60.0, 180.0]], (60.0, 100.0))
    for i, r in enumerate((100.0, 80.0)):
        ref = acoustic_green_2d(r, C, w, dt)
        assert misfit(out["pressure"][i], ref) < 5e-3
        assert abs(out["pressure"][i].max() / ref.max() - 1) < 5e-3  # absolute amplitude


def _conv_misfit(so: float, dx: float) -> float:
    dt, nt = 5e-5, 2801  # fixed small dt: the time error stays below the spatial one
    out, w = homogeneous("acoustic", so, dx, 280.0, nt, dt, [[200.0, 120.0]], (80.0, 120.0))
    return misfit(out["pressure"][0], acoustic_green_2d(120.0, C, w, dt))


@pytest.mark.parametrize(("so", "dxs", "lo", "hi"), [(4, (8.0, 4.0), 3.5, 4.8), (8, (10.0, 8.0), 6.5, 9.5)])
def test_convergence_order_cheap(so, dxs, lo, hi):
    """Observed order log(e1/e2)/log(dx1/dx2) within [lo, hi] of the space order.

    so4: dx 8 -> 4 m (4 -> 8 ppw), measured 4.0; so8: dx 10 -> 8 m (3.2 -> 4 ppw), measured 7.4.
    Source and receiver on nodes of every grid; dt = 50 us fixed.
    """
    e = [_conv_misfit(so, dx) for dx in dxs]
    order = np.log(e[0] / e[1]) / np.log(dxs[0] / dxs[1])
    assert lo < order < hi, (e, order)


@pytest.mark.slow
@pytest.mark.parametrize(("so", "dxs", "lo"), [(4, (10.0, 8.0, 5.0, 4.0, 2.0), 3.6), (8, (10.0, 8.0, 5.0), 5.5)])
def test_convergence_order_sweep(so, dxs, lo):
    """Every successive pair of grids converges at least at order ``lo``.

    Measured: so4 4.1, 4.0, 4.0, 4.1; so8 7.4, 6.2 (the last pair nears the 8e-5 floor of the
    float32 fields and the 1e-4 C-PML)."""
    e = [_conv_misfit(so, dx) for dx in dxs]
    orders = np.log(np.array(e[:-1]) / np.array(e[1:])) / np.log(np.array(dxs[:-1]) / np.array(dxs[1:]))
    assert (orders > lo).all(), (e, orders)


# --- elastic -----------------------------------------------------------------------------
def test_elastic_explosive_pressure_matches_analytic():
    """Explosive source, vp 2000, vs 1150: -(sxx+szz)/2 = (lam+mu)/(lam+2mu) G_vp * w within 0.5 %."""
    dx, so, vs = 2.0, 4, 1150.0
    dt = choose_dt(dx, C, so)
    nt = int(0.16 / dt) + 1
    out, w = homogeneous("elastic", so, dx, 200.0, nt, dt, [[160.0, 100.0]], (60.0, 100.0), vs=vs)
    ref = elastic_explosive_pressure_2d(100.0, C, vs, 2000.0, w, dt)
    assert misfit(out["pressure"][0], ref) < 5e-3


def _pick(trace: np.ndarray, pulse: np.ndarray, dt: float, window: tuple[float, float]) -> float:
    """Lag [s] maximising the cross-correlation of trace with pulse, within a lag window."""
    n = len(trace)
    lags = np.arange(-n + 1, n)
    xc = np.correlate(trace, pulse, mode="full")
    ok = (lags * dt >= window[0]) & (lags * dt <= window[1])
    k = np.flatnonzero(ok)[np.argmax(np.abs(xc[ok]))]
    y0, y1, y2 = np.abs(xc[k - 1 : k + 2])
    return (lags[k] + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)) * dt  # parabolic refinement


def test_elastic_force_p_and_s_arrivals():
    """Vertical point force, vp 2000, vs 1000 m/s, so4, dx 2 m (10 ppw for S at 50 Hz).

    Waveforms match the analytic 2D Green's tensor (misfit < 3 %). Arrival times, picked
    by cross-correlation (parabolic sub-sample refinement) for P below the force and S
    beside it at r = 120 m: against the exact elastic trace within 0.1 % of the travel time
    (measured 0.03 %, 0.007 %), and against the phase's far-field pulse G_c * F' that
    starts exactly at r/c within 2 % (measured 1.1 % for P, 0.3 % for S: the near-field
    terms at r = 1.2 lambda_P; swapping P and S would be off by 100 %).
    """
    vp, vs, rho, f0, dx, so = C, 1000.0, 2000.0, 20.0, 2.0, 4
    dt = choose_dt(dx, vp, so)
    nt = int(0.22 / dt) + 1
    src = np.array([80.0, 80.0])
    recs = np.array([[80.0, 200.0], [200.0, 80.0], [180.0, 180.0]])
    out, w = homogeneous(
        "elastic", so, dx, 240.0, nt, dt, recs, tuple(src), vs=vs, rho=rho, source="fz", components=("vx", "vz"), f0=f0
    )
    exact = [elastic_force_velocity_2d(tuple(r - src), vp, vs, rho, w, dt, force=1) for r in recs]
    for i in range(len(recs)):
        assert misfit(out["vz"][i], exact[i][1]) < 3e-2
    assert misfit(out["vx"][2], exact[2][0]) < 3e-2
    dw = np.gradient(w, dt)
    for i, c in ((0, vp), (1, vs)):  # P below the force, S beside it
        t_travel = 120.0 / c
        window = (-0.5 * t_travel, 0.5 * t_travel)
        assert abs(_pick(out["vz"][i], exact[i][1], dt, window)) < 1e-3 * t_travel
        pulse = acoustic_green_2d(120.0, c, dw, dt)  # far-field shape, onset at r / c
        assert abs(_pick(out["vz"][i], pulse, dt, window)) < 2e-2 * t_travel


# --- interfaces and boundaries -----------------------------------------------------------
@pytest.mark.parametrize(("c2", "rho2", "t_tol"), [(3000.0, 2000.0, 0.04), (2000.0, 1000.0, 0.01)])
def test_flat_interface_reflection_time_sign_amplitude(c2, rho2, t_tol):
    """Acoustic two-layer: reflection at the image-source time, sign and amplitude of R.

    R = (Z2 - Z1)/(Z2 + Z1). Velocity contrast 2000 -> 3000 m/s (R = +0.2) and density-only
    contrast 2000 -> 1000 kg/m3 (R = -1/3, tests the variable-density terms). The interface
    sits halfway between nodes (depth 81 m); the reflection is the two-layer trace minus the
    homogeneous one, compared with R x the image-source field: time by cross-correlation
    within 1 % of the travel time for the density contrast (the image solution is exact when
    the velocities are equal) and 4 % for the velocity contrast (a cylindrical wave's
    reflection differs from the plane-wave R x image by O(1/kr), kr = 6 here: measured 2.8 %);
    peak amplitude within 10 %, sign of R.
    """
    dx, so, size = 2.0, 4, 160.0
    dt = choose_dt(dx, c2 if c2 > C else C, so)
    nt = int(0.12 / dt) + 1
    n = int(size / dx) + 1
    lay = GridLayout.build(n, n, dx, 0.0, 0.0, 40.0, "absorbing", so)
    depth = lay.origin[1] + dx * np.arange(lay.shape[1])
    below = np.broadcast_to(depth > 81.0, lay.shape)
    src, rec = (80.0, 41.0), [[84.0, 41.0]]
    w = ricker(np.arange(nt) * dt, F0)
    traces = []
    for vp2, r2 in ((C, 2000.0), (c2, rho2)):
        solver = Solver("acoustic", lay, so, dt, nt, max(c2, C), F0, 1)
        solver.set_model(np.where(below, vp2, C), None, np.where(below, r2, 2000.0))
        traces.append(solver.shot(src, np.array(rec), w)["pressure"][0])
    refl = traces[1] - traces[0]
    R = (c2 * rho2 - C * 2000.0) / (c2 * rho2 + C * 2000.0)
    r_img = np.hypot(4.0, 2 * (81.0 - 41.0))
    ref = R * acoustic_green_2d(r_img, C, w, dt)
    t_refl = r_img / C
    assert abs(_pick(refl, ref, dt, (-0.5 * t_refl, 0.5 * t_refl))) < t_tol * t_refl
    k, kr = np.argmax(np.abs(refl)), np.argmax(np.abs(ref))
    assert np.sign(refl[k]) == np.sign(R)
    assert abs(refl[k] / ref[kr] - 1) < 0.10


@pytest.mark.parametrize(("rho1", "rho2"), [(2000.0, 1000.0), (1000.0, 3000.0)])
def test_density_contrast_normal_incidence_reflection(rho1, rho2):
    """Density-only contrast (2000 m/s both sides) halfway between nodes (depth 81 m, on the
    velocity nodes that average it), receiver beside the source at 40 m: the reflection
    (two-layer minus homogeneous trace) is R x the image-source field, R = (Z2 - Z1)/(Z2 + Z1)
    (-1/3 and +1/2). With equal velocities R does not depend on the angle, so the image
    source accounts for the geometric spreading exactly. Peak amplitude within 1 % of R
    (measured -0.3 %) and waveform misfit below 1 % (measured 0.3 %, with b = 1/mean(rho)
    at the velocity nodes; the arithmetic mean of 1/rho gives 3.7 % and 1.8 %, its
    reflection peak one sample, 0.42 ms, early for R = -1/3)."""
    dx, so, size, zi = 2.0, 4, 160.0, 81.0
    dt = choose_dt(dx, C, so)
    nt = int(0.12 / dt) + 1
    n = int(size / dx) + 1
    lay = GridLayout.build(n, n, dx, 0.0, 0.0, 40.0, "absorbing", so)
    depth = lay.origin[1] + dx * np.arange(lay.shape[1])
    below = np.broadcast_to(depth > zi, lay.shape)
    src, rec = (80.0, 40.0), np.array([[80.0, 40.0]])
    w = ricker(np.arange(nt) * dt, F0)
    solver = Solver("acoustic", lay, so, dt, nt, C, F0, 1)
    traces = []
    for r2 in (rho1, rho2):
        solver.set_model(np.full(lay.shape, C), None, np.where(below, r2, rho1))
        traces.append(solver.shot(src, rec, w)["pressure"][0])
    refl = traces[1] - traces[0]
    R = (rho2 - rho1) / (rho2 + rho1)
    ref = R * acoustic_green_2d(2 * (zi - src[1]), C, w, dt)
    k = np.argmax(np.abs(refl))
    assert abs(refl[k] / ref[np.argmax(np.abs(ref))] - 1) < 1e-2
    assert misfit(refl, ref) < 1e-2


@pytest.mark.parametrize("physics", ["acoustic", "elastic"])
def test_absorbing_boundary_reflection_level(physics):
    """C-PML of 10 nodes (20 m, 0.5 lambda_P at the peak): boundary reflection below 2e-4
    of the direct wave (measured 4e-5 to 7e-5), at receivers 10 m from a side, the bottom and
    a corner; reference: the same run in a region 200 m larger on every side."""
    dx, so = 2.0, 4
    dt = choose_dt(dx, C, so)
    nt = int(0.2 / dt) + 1
    vs = 1150.0 if physics == "elastic" else None
    recs = [[10.0, 60.0], [60.0, 110.0], [10.0, 10.0]]
    small, _ = homogeneous(physics, so, dx, 120.0, nt, dt, recs, (60.0, 60.0), vs=vs, width=20.0)
    big, _ = homogeneous(physics, so, dx, 520.0, nt, dt, recs, (60.0, 60.0), vs=vs, width=20.0, origin=(-200.0, -200.0))
    for i in range(len(recs)):
        ref = big["pressure"][i]
        level = np.abs(small["pressure"][i] - ref).max() / np.abs(ref).max()
        assert level < 2e-4, (i, level)


@pytest.mark.parametrize(("physics", "vs"), [("acoustic", None), ("elastic", 0.0)])
def test_free_surface_matches_image_solution(physics, vs):
    """Flat free surface, source at 20 m depth: pressure = G(r) - G(r_image) within 1 %
    (acoustic image method; elastic solver with a fluid, vs = 0, through its stress imaging)."""
    dx, so = 2.0, 4
    dt = choose_dt(dx, C, so)
    nt = int(0.2 / dt) + 1
    out, w = homogeneous(
        physics, so, dx, 200.0, nt, dt, [[150.0, 20.0], [150.0, 4.0]], (50.0, 20.0), vs=vs, top="free_surface"
    )
    for i, d in enumerate((20.0, 4.0)):
        ref = acoustic_green_2d(np.hypot(100.0, d - 20.0), C, w, dt) - acoustic_green_2d(
            np.hypot(100.0, d + 20.0), C, w, dt
        )
        assert misfit(out["pressure"][i], ref) < 1e-2


def test_elastic_solid_free_surface_stable():
    """Solid (vs 1150 m/s) under a free surface, 1500 steps: finite, and the energy left at the
    receivers after the waves have gone is below 1 % of the peak (no growing mode)."""
    dx, so = 2.0, 4
    dt = choose_dt(dx, C, so)
    nt = 1500
    out, _ = homogeneous(
        "elastic",
        so,
        dx,
        120.0,
        nt,
        dt,
        [[100.0, 2.0], [60.0, 60.0]],
        (20.0, 10.0),
        vs=1150.0,
        top="free_surface",
        components=("pressure", "vz"),
    )
    for comp in ("pressure", "vz"):
        tr = out[comp]
        assert np.isfinite(tr).all()
        assert np.abs(tr[:, -200:]).max() < 1e-2 * np.abs(tr).max()


def test_elastic_free_surface_rayleigh_wave_speed():
    """Solid half-space (vp/vs = sqrt 3, Poisson 0.25), explosive source 2 m deep, so4, dx 2 m:
    the surface wave between receivers at x = 100 and 200 m on the surface travels at the
    Rayleigh speed 0.919402 vs within 1.5 % (measured -0.3 % on vz, -0.1 % on vx; dx 1 m: -0.5 %,
    -0.3 %): the stress-imaging free surface is traction-free."""
    dx, so, vs = 2.0, 4, C / np.sqrt(3.0)
    nx, nz = int(300 / dx) + 1, int(80 / dx) + 1
    lay = GridLayout.build(nx, nz, dx, 0.0, 0.0, 40.0, "free_surface", so)
    dt = choose_dt(dx, C, so)
    nt = int(0.3 / dt) + 1
    solver = Solver("elastic", lay, so, dt, nt, C, F0, 2, ("vz", "vx"))
    solver.set_model(np.full(lay.shape, C), np.full(lay.shape, vs), np.full(lay.shape, 2000.0))
    out = solver.shot((20.0, 2.0), np.array([[100.0, 0.0], [200.0, 0.0]]), ricker(np.arange(nt) * dt, F0))
    c_rayleigh = 0.919402 * vs
    for comp in ("vz", "vx"):
        lag = _pick(out[comp][1], out[comp][0], dt, (0.05, 0.15))
        assert abs(100.0 / lag / c_rayleigh - 1) < 1.5e-2, (comp, 100.0 / lag)


def _vacuum_layer_solver(physics, dx, comps, air=20.0):
    """Half-space under ``air`` m of vacuum (vp = vs = rho = 0) below a flat image surface."""
    so = 4
    lay = GridLayout.build(int(300 / dx) + 1, int(100 / dx) + 1, dx, 0.0, 0.0, 40.0, "free_surface", so)
    dt = choose_dt(dx, C, so)
    nt = int(0.3 / dt) + 1
    depth = lay.origin[1] + dx * np.arange(lay.shape[1])
    vac = np.broadcast_to(depth < air, lay.shape)
    solver = Solver(physics, lay, so, dt, nt, C, F0, 2, comps)
    solver.set_model(np.where(vac, 0.0, C), np.where(vac, 0.0, C / np.sqrt(3.0)), np.where(vac, 0.0, 2000.0))
    return solver, ricker(np.arange(nt) * dt, F0), dt


def test_acoustic_vacuum_layer_is_a_pressure_release_surface():
    """Air cells (vacuum: zero K and buoyancy) above rock, dx 2 m, so4: a pressure-release
    surface on the first rock node (depth 20 m, the top edge of the rock, as the flat surface
    row), imaged like the flat surface: pressure = G(r) - G(r_image) within 1 % (the flat
    image method's figure; the vacuum's plain zero extension, with the surface on the last
    air node, gave 1.6 % at 20 m and 3.3 % at 4 m below the surface)."""
    solver, w, dt = _vacuum_layer_solver("acoustic", 2.0, ("pressure",))
    zs = 40.0
    out = solver.shot((50.0, zs), np.array([[150.0, zs], [150.0, 24.0]]), w)["pressure"]
    surface = 20.0
    for i, d in enumerate((zs, 24.0)):
        ref = acoustic_green_2d(np.hypot(100.0, d - zs), C, w, dt) - acoustic_green_2d(
            np.hypot(100.0, d + zs - 2 * surface), C, w, dt
        )
        assert misfit(out[i], ref) < 1e-2


def test_elastic_vacuum_layer_rayleigh_wave_speed():
    """Solid under 20 m of vacuum (the staircase-topography treatment on a flat case), dx 2 m:
    the surface wave along the first rock row travels at 0.919402 vs within 1.5 % (measured
    -0.2 % on vz, 0.0 % on vx; plain vacuum formalism: -23 %)."""
    solver, w, dt = _vacuum_layer_solver("elastic", 2.0, ("vz", "vx"))
    out = solver.shot((20.0, 22.0), np.array([[100.0, 20.0], [200.0, 20.0]]), w)
    for comp in ("vz", "vx"):
        lag = _pick(out[comp][1], out[comp][0], dt, (0.05, 0.15))
        assert abs(100.0 / lag / (0.919402 * C / np.sqrt(3.0)) - 1) < 1.5e-2, (comp, 100.0 / lag)


def test_elastic_vacuum_wall_rayleigh_wave_speed():
    """A vertical free surface (vacuum for x < 20 m, the scarp's step faces): the surface wave
    down the wall travels at 0.919402 vs within 1.5 % (measured 0.0 % on vz, -0.2 % on vx:
    the mirror image of the horizontal case)."""
    dx = 2.0
    lay = GridLayout.build(int(100 / dx) + 1, int(300 / dx) + 1, dx, 0.0, 0.0, 40.0, "absorbing", 4)
    dt = choose_dt(dx, C, 4)
    nt = int(0.3 / dt) + 1
    xs = lay.origin[0] + dx * np.arange(lay.shape[0])
    vac = np.broadcast_to((xs < 20.0)[:, None], lay.shape)
    solver = Solver("elastic", lay, 4, dt, nt, C, F0, 2, ("vz", "vx"))
    solver.set_model(np.where(vac, 0.0, C), np.where(vac, 0.0, C / np.sqrt(3.0)), np.where(vac, 0.0, 2000.0))
    out = solver.shot((22.0, 60.0), np.array([[20.0, 140.0], [20.0, 240.0]]), ricker(np.arange(nt) * dt, F0))
    for comp in ("vz", "vx"):
        lag = _pick(out[comp][1], out[comp][0], dt, (0.05, 0.15))
        assert abs(100.0 / lag / (0.919402 * C / np.sqrt(3.0)) - 1) < 1.5e-2, (comp, 100.0 / lag)


# --- guards ------------------------------------------------------------------------------
def test_dispersion_guard_refuses_with_numbers():
    """Below min_points_per_wavelength the message carries dx, ppw, v_min, f_max and the limit."""
    with pytest.raises(DispersionError) as err:
        check_dispersion(dx=5.0, vmin=1000.0, f0=25.0, min_ppw=6.0)
    msg = str(err.value)
    for piece in (
        "dx = 5 m",
        "3.20 points",
        "v_min = 1000.0",
        "62.5 Hz",
        "min_points_per_wavelength = 6",
        "dx <= 2.667",
    ):
        assert piece in msg, msg
    assert check_dispersion(5.0, 1000.0, 25.0, 6.0, allow_coarse=True) == pytest.approx(3.2)
    assert check_dispersion(2.0, 1000.0, 25.0, 6.0) == pytest.approx(8.0)


def test_time_step_guard():
    """dt = 0.42 dx/vmax (Devito's critical Courant number), below the staggered limit; a dt
    above the von Neumann limit is refused."""
    for so, limit in ((2, 0.7071), (4, 0.6061), (8, 0.5497)):
        assert critical_dt(1.0, 1.0, so) == pytest.approx(limit, rel=1e-3)
        assert choose_dt(1.0, 1000.0, so) == pytest.approx(DEVITO_COURANT / 1000.0, rel=1e-2)
    lay = GridLayout.build(21, 21, 1.0, 0.0, 0.0, 5.0, "absorbing", 4)
    with pytest.raises(ValueError, match="stability limit"):
        Solver("acoustic", lay, 4, 1.01 * critical_dt(1.0, 3000.0, 4), 10, 3000.0, 25.0, 1)
    solver = Solver("acoustic", lay, 4, choose_dt(1.0, 3000.0, 4), 10, 3000.0, 25.0, 1)
    with pytest.raises(ValueError, match="exceeds the solver's vmax"):
        solver.set_model(np.full(lay.shape, 3500.0), None, np.full(lay.shape, 2000.0))


def test_elastic_fluid_equals_acoustic():
    """The elastic solver with vs = 0 everywhere reproduces the acoustic pressure (1e-3)."""
    dx, so = 2.0, 4
    dt = choose_dt(dx, C, so)
    nt = int(0.1 / dt) + 1
    ac, _ = homogeneous("acoustic", so, dx, 120.0, nt, dt, [[100.0, 60.0]], (30.0, 50.0), width=20.0)
    el, _ = homogeneous("elastic", so, dx, 120.0, nt, dt, [[100.0, 60.0]], (30.0, 50.0), vs=0.0, width=20.0)
    assert misfit(el["pressure"][0], ac["pressure"][0]) < 1e-3


def test_solver_reuses_one_operator_across_shots_and_models():
    """One Operator serves every shot and model of a solver; fields are reset between shots
    (a repeated shot is bit-identical) and a new model changes the traces."""
    lay = GridLayout.build(41, 41, 2.0, 0.0, 0.0, 10.0, "free_surface", 4)
    dt = choose_dt(2.0, 2500.0, 4)
    solver = Solver("acoustic", lay, 4, dt, 150, 2500.0, F0, 2)
    w = ricker(np.arange(150) * dt, F0)
    recs = np.array([[70.0, 4.0], [10.0, 40.0]])
    solver.set_model(np.full(lay.shape, C), None, np.full(lay.shape, 2000.0))
    first = solver.shot((40.0, 10.0), recs, w)["pressure"]
    op = solver.operator
    again = solver.shot((40.0, 10.0), recs, w)["pressure"]
    np.testing.assert_array_equal(first, again)
    solver.set_model(np.full(lay.shape, 2500.0), None, np.full(lay.shape, 2000.0))
    faster = solver.shot((30.0, 10.0), recs, w)["pressure"]
    assert solver.operator is op
    assert not np.allclose(faster, first)


def test_operator_cache_serves_a_new_solver(tmp_path, caplog):
    """A second solver with the same defining parameters loads the built Operator and its
    fields from the on-disk cache (no lowering, no compile) and gives bit-identical traces;
    other parameters miss; an unreadable entry is logged and rebuilt."""
    lay = GridLayout.build(31, 31, 2.0, 0.0, 0.0, 10.0, "free_surface", 4)
    dt = choose_dt(2.0, C, 4)
    w = ricker(np.arange(120) * dt, F0)
    recs = np.array([[50.0, 4.0], [10.0, 40.0]])
    cache = OperatorCache(tmp_path / "ops")

    def traces(nrec=2):
        solver = Solver("acoustic", lay, 4, dt, 120, C, F0, nrec, cache=cache)
        solver.set_model(np.full(lay.shape, C), None, np.full(lay.shape, 2000.0))
        return solver, solver.shot((30.0, 10.0), recs[:nrec], w)["pressure"]

    built, first = traces()
    assert built.operator_source == "built" and built.build_seconds > 0 and len(list(cache.directory.iterdir())) == 1
    loaded, again = traces()
    assert loaded.operator_source == "cache" and loaded.build_seconds == 0 and loaded.compile_seconds == 0
    np.testing.assert_array_equal(first, again)
    assert loaded.operator_seconds > 0
    other, _ = traces(nrec=1)
    assert other.operator_source == "built"
    for entry in cache.directory.glob("*.pkl"):
        entry.write_bytes(b"not a pickle")
    rebuilt, third = traces()
    assert rebuilt.operator_source == "built" and "unreadable" in caplog.text
    np.testing.assert_array_equal(first, third)


def test_operator_cache_rebuilds_relations_as_stored(tmp_path):
    """An entry's SymPy relations come back as they were stored, not evaluated again: the same
    class and arguments (equal, same hash) inside other expressions too, and a relation that
    would evaluate to True stays the relation it was."""
    import sympy

    x, y = sympy.symbols("x y", integer=True)
    stored = {
        "bounds": sympy.And(sympy.Ge(x, 2), sympy.Le(x, y + 4)),
        "open": sympy.Gt(x * y, 0),
        "kept": sympy.Ge(sympy.Integer(2), 1, evaluate=False),
    }
    cache = OperatorCache(tmp_path / "ops")
    assert cache.store("relations", stored) > 0
    loaded, _ = cache.load("relations")
    for name, value in stored.items():
        assert type(loaded[name]) is type(value) and loaded[name] == value and hash(loaded[name]) == hash(value), name
    assert loaded["kept"].args == (sympy.Integer(2), sympy.Integer(1))
    assert pickle.loads(pickle.dumps(stored["kept"])) is sympy.true  # what plain pickling does


def _scarp_model(lay: GridLayout, physics: str, step: float) -> tuple:
    """Rock under air whose surface steps down at x = ``step`` (vacuum image tables in use)."""
    nx, nz = lay.shape
    x = lay.origin[0] + lay.dx * np.arange(nx)
    depth = lay.origin[1] + lay.dx * np.arange(nz)
    air = depth[None, :] < np.where(x < step, 4.0, 12.0)[:, None]
    vp = np.where(air, 0.0, C)
    vs = np.where(air, 0.0, C / np.sqrt(3.0)) if physics == "elastic" else None
    return vp, vs, np.where(air, 0.0, 2000.0)


@pytest.mark.parametrize("physics", ["acoustic", "elastic"])
def test_prepared_arguments_give_the_traces_of_operator_apply(physics, monkeypatch):
    """Shots run with the arguments prepared once (RunArguments) are bit for bit those of
    Devito's Operator.apply, which prepares them on every call: across source and receiver
    moves and a new model (new coefficients and, acoustic, new image tables)."""
    lay = GridLayout.build(41, 31, 2.0, 0.0, 0.0, 10.0, "free_surface", 4)
    dt = choose_dt(2.0, C, 4)
    nt = 150
    w = ricker(np.arange(nt) * dt, F0)
    recs = np.array([[20.0, 14.0], [60.0, 20.0]])
    comps = ("pressure",) if physics == "acoustic" else ("pressure", "vx", "vz")

    def run_all() -> tuple[list, Solver]:
        solver = Solver(physics, lay, 4, dt, nt, C, F0, len(recs), comps)
        out = []
        for step in (30.0, 50.0):
            solver.set_model(*_scarp_model(lay, physics, step))
            for src in ((24.0, 16.0), (56.0, 22.0)):
                out.append(solver.shot(src, recs + [[0.0, 2.0 * len(out)]], w))
        return out, solver

    prepared, solver = run_all()
    assert solver.operator_seconds > 0
    if physics == "acoustic":
        assert min(solver.image_nodes.values()) > 0  # the scarp is imaged through the tables

    def apply(self: RunArguments) -> float:
        summary = self.operator.apply(**self.kwargs)
        return float(sum(entry.time for entry in summary.values()))

    monkeypatch.setattr(RunArguments, "run", apply)
    applied, _ = run_all()
    for a, b in zip(prepared, applied, strict=True):
        assert float(np.abs(a["pressure"]).max()) > 0
        for comp in comps:
            np.testing.assert_array_equal(a[comp], b[comp])


def test_operator_cache_entry_holds_no_iet_and_no_data(tmp_path):
    """A cache entry holds what running needs: the Operator without its IET (kept when its
    run-time properties are not computed yet) and the Functions without their data, so the
    whole entry is smaller than the data; the loaded solver still runs the same traces."""
    lay = GridLayout.build(201, 151, 2.0, 0.0, 0.0, 10.0, "free_surface", 4)  # data: 3 MB
    dt = choose_dt(2.0, C, 4)
    cache = OperatorCache(tmp_path / "ops")
    w = ricker(np.arange(120) * dt, F0)
    recs = np.array([[20.0, 14.0], [60.0, 20.0]])
    traces = []
    for _ in range(2):
        solver = Solver("acoustic", lay, 4, dt, 120, C, F0, len(recs), cache=cache)
        solver.set_model(*_scarp_model(lay, "acoustic", 30.0))
        traces.append(solver.shot((24.0, 16.0), recs, w)["pressure"])
    assert solver.operator_source == "cache"
    np.testing.assert_array_equal(traces[0], traces[1])
    (entry,) = cache.directory.glob("*.pkl")
    fields, op = pickle.loads(entry.read_bytes())
    assert op.body is None and op.ccode is not None
    data_bytes = sum(f.data_with_halo.nbytes for f in fields.functions())
    assert entry.stat().st_size < data_bytes / 10
    assert all(not f.data_with_halo.any() for f in fields.functions())  # allocated on use, zero-filled
    fresh = Solver("acoustic", lay, 4, dt, 121, C, F0, len(recs))
    fresh.set_model(*_scarp_model(lay, "acoustic", 30.0))
    assert run_only_state(fresh.operator)["body"] is not None  # not prepared: the IET is kept


@pytest.mark.parametrize(("physics", "top"), [("acoustic", "absorbing"), ("elastic", "free_surface")])
def test_pml_subdomains_give_the_same_traces(physics, top):
    """Memory variables restricted to the absorbing strips (Devito SubDomains) reproduce the
    whole-grid C-PML to float32 rounding (1e-5)."""
    lay = GridLayout.build(31, 31, 2.0, 0.0, 0.0, 10.0, top, 4)
    dt = choose_dt(2.0, C, 4)
    w = ricker(np.arange(200) * dt, F0)
    out = []
    for sub in (False, True):
        solver = Solver(physics, lay, 4, dt, 200, C, F0, 2, ("pressure",), pml_subdomains=sub)
        vs = np.full(lay.shape, 1150.0) if physics == "elastic" else None
        solver.set_model(np.full(lay.shape, C), vs, np.full(lay.shape, 2000.0))
        out.append(solver.shot((30.0, 20.0), np.array([[55.0, 10.0], [5.0, 55.0]]), w)["pressure"])
    assert np.abs(out[1] - out[0]).max() < 1e-5 * np.abs(out[0]).max()
