"""The numerical rock laboratory: a disc specimen between four servo-controlled walls.

:class:`RockLab` owns one specimen, the :class:`~pipeline.fault.engine.DEMEngine` that moves
it (the faulting stage's engine, contact law and bonds, with gravity off) and its four rigid,
frictionless walls (bottom and top platens, left and right lateral walls). Between batches of
steps the host reads each wall's normal force (:func:`pipeline.calibrate.kernels.wall_normal_forces`)
and sets each wall's velocity:

* a wall under stress control moves outward at ``v = G (sigma - sigma_target)``, with the gain
  ``G = alpha L / (N_c K dt_batch)`` (``N_c`` discs touching, ``L`` its loaded length): in one
  batch the stress error falls by the fraction ``alpha`` if the discs did not move (PFC's servo),
  plus an integral term (:data:`INTEGRAL_FRACTION`) that removes the lag error of a wall that
  must keep moving (a dilating specimen);
* a platen under strain control moves inward at a constant speed.

Every wall speed is capped: ``v <= v_max`` keeps the loading quasi-static (see
:class:`LabSettings`) and a wall moves less than a quarter of the neighbour skin per batch.

Tests (stress and strain compression positive):

``consolidate(p)``  isotropic servo to the pressure ``p`` until every wall is within
                    ``stress_tolerance`` of it and the mean unbalanced force is below
                    ``equilibrium_ratio`` of the mean wall-contact force;
``bond()``          bonds every pair closer than r0 (the faulting stage's rule);
``biaxial(s3)``     from the bonded state: consolidate to ``s3``, then platens in at a constant
                    strain rate while the lateral walls hold ``s3``;
``tension()``       from the bonded state, unloaded: the top and bottom bands of discs
                    (``grip_diameters`` thick) become grips of very large inertia pulled
                    apart at a constant speed, no walls; the force the specimen transmits to
                    a grip over the specimen width is the tensile stress.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from pipeline.calibrate import kernels as LK
from pipeline.calibrate.analysis import affine_strain
from pipeline.fault.boundaries import Boundaries, Segment
from pipeline.fault.engine import ContactMaterial, DEMEngine

BOTTOM, TOP, LEFT, RIGHT = 0, 1, 2, 3
#: Outward unit normal of each wall (bottom, top, left, right).
OUTWARD = np.array([[0.0, -1.0], [0.0, 1.0], [-1.0, 0.0], [1.0, 0.0]])
#: Integral action of the servo: fraction of the proportional speed accumulated per batch.
INTEGRAL_FRACTION = 0.1
#: Inertia factor of the grip discs of the tension test (their acceleration is negligible).
GRIP_MASS_FACTOR = 1.0e8


class LabError(RuntimeError):
    """A laboratory test that did not reach its state (servo did not converge, no peak)."""


@dataclass(frozen=True)
class LabSettings:
    """How the laboratory cuts and loads a specimen (one owner of the defaults).

    Parameters
    ----------
    width_diameters : float
        Specimen width in mean disc diameters.
    aspect : float
        Height over width.
    seeds : tuple of int
        Packing seeds of the specimens (one specimen each; their spread is reported).
    confining_fractions : tuple of float
        Confining pressures of the biaxial tests, as fractions of the scene's lithostatic
        stress at the base ``rho_p g H``.
    bonding_fraction : float
        Isotropic pressure at which the specimen is bonded, same unit (the faulting stage
        bonds the cover under its own weight: mid-depth is half of it).
    inertial_number : float
        Largest inertial number ``I = eps_rate d_mean sqrt(rho_p / sigma_3)`` of a
        compression (the dense-flow literature calls I < 1e-3 quasi-static, GDR MiDi 2004;
        the default 5e-3 keeps a specimen to minutes on 2 CPU cores; pass 1e-3 for the strict
        limit).
    wave_ratio : float
        Largest wall speed over the wave speed ``sqrt(K / rho_p)``.
    max_axial_strain : float
        Axial strain at which a compression ends.
    damping_ratio : float
        Viscous damping nu as a fraction of the critical ``2 sqrt(K M_mean)`` of one disc.
    servo_gain : float
        alpha of the servo law.
    stress_tolerance, equilibrium_ratio : float
        Convergence of a consolidation (relative stress error, unbalanced-force ratio).
    batch : int
        Steps between servo updates.
    samples : int
        Samples of a test curve.
    grip_diameters : float
        Thickness of each grip of the tension test, in largest diameters.
    """

    width_diameters: float = 10.0
    aspect: float = 2.0
    seeds: tuple[int, ...] = (1, 2, 3)
    confining_fractions: tuple[float, ...] = (0.25, 0.5, 1.0)
    bonding_fraction: float = 0.5
    inertial_number: float = 5.0e-3
    wave_ratio: float = 1.0e-3
    max_axial_strain: float = 0.06
    damping_ratio: float = 0.02
    servo_gain: float = 0.5
    stress_tolerance: float = 0.01
    equilibrium_ratio: float = 0.01
    batch: int = 20
    samples: int = 300
    grip_diameters: float = 1.0
    max_consolidation_steps: int = 400_000

    def key(self) -> dict:
        """The settings as a plain mapping (cache keys, file attributes)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class SpecimenMaterial:
    """What the laboratory needs of one material: contact law, density, bonds."""

    contact: ContactMaterial
    density: float
    bond_range: float
    bonds: bool = True
    friction: bool = True
    rotation: bool = False


@dataclass
class Curve:
    """Samples of one test: strains and stresses (compression positive) against time."""

    time: list[float] = field(default_factory=list)
    eps_a: list[float] = field(default_factory=list)
    eps_l: list[float] = field(default_factory=list)
    fit_eps_a: list[float] = field(default_factory=list)
    fit_eps_l: list[float] = field(default_factory=list)
    sigma_a: list[float] = field(default_factory=list)
    sigma_l: list[float] = field(default_factory=list)
    broken: list[int] = field(default_factory=list)
    rate: float = 0.0
    wall_speed: float = 0.0

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, np.float64) for k, v in self.__dict__.items() if isinstance(v, list)}


class RockLab:
    """A specimen, its engine and its four walls; runs consolidation, biaxial and tension tests.

    Parameters
    ----------
    x, z, radius : numpy.ndarray
        Disc centres and radii [m] inside the box ``box``.
    material : SpecimenMaterial
    box : (float, float, float, float)
        Initial wall positions (x_left, x_right, z_bottom, z_top) [m].
    settings : LabSettings
    skin : float
        Neighbour skin [m].
    neighbour_capacity : int
    device : str
        Warp device.
    """

    def __init__(
        self,
        x: np.ndarray,
        z: np.ndarray,
        radius: np.ndarray,
        material: SpecimenMaterial,
        box: tuple[float, float, float, float],
        settings: LabSettings,
        *,
        skin: float,
        neighbour_capacity: int = 16,
        device: str = "cpu",
    ) -> None:
        self.x0, self.z0 = np.asarray(x, np.float64), np.asarray(z, np.float64)
        self.radius = np.asarray(radius, np.float64)
        self.n = self.radius.size
        self.material = material
        self.settings = settings
        self.skin = float(skin)
        self.capacity = int(neighbour_capacity)
        self.device = device
        self.mass = material.density * math.pi * self.radius**2
        k = material.contact.stiffness_repulsion
        self.stiffness = float(k)
        self.d_mean = float(2.0 * self.radius.mean())
        self.wave_speed = math.sqrt(k / material.density)
        self.damping = settings.damping_ratio * 2.0 * math.sqrt(k * float(self.mass.mean()))
        xl, xr, zb, zt = (float(v) for v in box)
        self.q = np.array([zb, zt, xl, xr])  # wall coordinate (along its normal) at anchor time
        self.v = np.zeros(4)  # outward wall speeds
        self.v_int = np.zeros(4)  # integral part of the servo speed (per pair, first wall)
        self.s_anchor = 0.0
        span = max(xr - xl, zt - zb)
        self.extent = (xl - span, xr + span, zb - span, zt + span)
        # the engine's step, known before it is built: tau = C min sqrt(M / K_max)
        k_max = max(k, material.contact.stiffness_attraction, material.contact.stiffness_tangential)
        tau = 0.1 * math.sqrt(float(self.mass.min()) / k_max)
        self.v_cap = 0.25 * self.skin / (settings.batch * tau)
        self.engine = self._make_engine(self.mass)
        self.tau = self.engine.tau
        self._set_walls()
        self._radius_wp = wp.array(self.radius, dtype=wp.float64, device="cpu")
        self._k_wp = wp.array(np.full(self.n, self.stiffness), dtype=wp.float64, device="cpu")
        self._wf = wp.zeros(4, dtype=wp.float64, device="cpu")
        self._wc = wp.zeros(4, dtype=wp.int32, device="cpu")
        self.bonded_state: dict | None = None
        self.steps = 0

    # ------------------------------------------------------------ engine and walls
    def _make_engine(self, mass: np.ndarray) -> DEMEngine:
        """An engine whose four walls stand at the current wall coordinates."""
        x_lo, x_hi, z_lo, z_hi = self.extent
        q = self.q
        # long walls: their ends never come near a disc; the rates bound the servo speed
        up, right = (0.0, self.v_cap), (self.v_cap, 0.0)
        segs = (
            Segment("bottom", (x_lo, q[0]), up, (x_hi, q[0]), up),
            Segment("top", (x_hi, q[1]), up, (x_lo, q[1]), up),
            Segment("left", (q[2], z_hi), right, (q[2], z_lo), right),
            Segment("right", (q[3], z_lo), right, (q[3], z_hi), right),
        )
        walls = Boundaries(segs, rate=1.0, friction_static=0.0, friction_dynamic=0.0)
        m = self.material
        return DEMEngine(
            self.x0,
            self.z0,
            self.radius,
            mass,
            np.zeros(self.n, np.int32),
            [m.contact],
            walls,
            gravity=0.0,
            damping=self.damping,
            bond_range=m.bond_range if m.bonds else 0.0,
            bonds=m.bonds,
            friction=m.friction,
            rotation=m.rotation,
            skin=self.skin,
            neighbour_capacity=self.capacity,
            device=self.device,
            batch=self.settings.batch,
            dt_safety=0.1,
        )

    def _now(self) -> float:
        return self.engine.slip  # walls move with rate 1: the slip is the time [s]

    def wall_coordinates(self) -> np.ndarray:
        """Current wall coordinates (z_bottom, z_top, x_left, x_right) [m]."""
        sign = np.array([-1.0, 1.0, -1.0, 1.0])
        return self.q + sign * self.v * (self._now() - self.s_anchor)

    def _set_walls(self, engine: DEMEngine | None = None) -> None:
        eng = engine or self.engine
        s = self._now()
        q = self.wall_coordinates()
        self.q, self.s_anchor = q, s
        x_lo, x_hi, z_lo, z_hi = self.extent
        sign = np.array([-1.0, 1.0, -1.0, 1.0])
        vel = sign * self.v  # coordinate rate
        q_at0 = q - vel * s  # anchors at slip 0
        a0 = np.array([[x_lo, q_at0[0]], [x_hi, q_at0[1]], [q_at0[2], z_hi], [q_at0[3], z_lo]])
        a1 = np.array([[x_hi, q_at0[0]], [x_lo, q_at0[1]], [q_at0[2], z_lo], [q_at0[3], z_hi]])
        b = np.array([[0.0, vel[0]], [0.0, vel[1]], [vel[2], 0.0], [vel[3], 0.0]])
        eng.set_wall_motion(a0, b, a1, b)

    def wall_forces(self, positions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Normal force [N/m] on each wall and the number of discs touching it."""
        pos = self.engine.positions() if positions is None else positions
        q = self.wall_coordinates()
        x_lo, x_hi, z_lo, z_hi = self.extent
        p0 = np.array([[x_lo, q[0]], [x_hi, q[1]], [q[2], z_hi], [q[3], z_lo]])
        p1 = np.array([[x_hi, q[0]], [x_lo, q[1]], [q[2], z_lo], [q[3], z_hi]])
        wp.launch(
            LK.wall_normal_forces,
            dim=4,
            inputs=[
                wp.array(pos, dtype=wp.vec2d, device="cpu"),
                self._radius_wp,
                self._k_wp,
                wp.array(p0, dtype=wp.vec2d, device="cpu"),
                wp.array(p1, dtype=wp.vec2d, device="cpu"),
                self.n,
            ],
            outputs=[self._wf, self._wc],
            device="cpu",
        )
        return self._wf.numpy().copy(), self._wc.numpy().copy()

    def stresses(self, forces: np.ndarray | None = None) -> np.ndarray:
        """Wall stresses [Pa] (bottom, top, left, right): force over the loaded length."""
        f = self.wall_forces()[0] if forces is None else forces
        q = self.wall_coordinates()
        width, height = q[3] - q[2], q[1] - q[0]
        return f / np.array([width, width, height, height])

    def _servo(self, targets: list[float | None], platen_speed: float, cap: float) -> np.ndarray:
        """Set the wall speeds for the next batch; returns the wall stresses.

        ``targets`` per wall (bottom, top, left, right): a stress [Pa] or None (platen at
        ``platen_speed`` inward); the two walls of a pair share their target.
        """
        force, count = self.wall_forces()
        sigma = self.stresses(force)
        q = self.wall_coordinates()
        lengths = np.array([q[3] - q[2], q[3] - q[2], q[1] - q[0], q[1] - q[0]])
        dt = self.settings.batch * self.tau
        # opposite walls move as a pair (symmetric about the specimen centre) on the mean of
        # their stresses: the servo does not drive a rigid translation of the specimen
        for pair in ((BOTTOM, TOP), (LEFT, RIGHT)):
            target = targets[pair[0]]
            if target is None:
                self.v[list(pair)] = -platen_speed
                continue
            touching = int(count[list(pair)].sum())
            if touching == 0:
                if target <= 0.0:
                    self.v[list(pair)] = 0.0
                    continue
                # approach: as if a row of discs touched the walls (one per mean diameter)
                touching = max(int(2.0 * lengths[pair[0]] / self.d_mean), 1)
                sigma[list(pair)] = 0.0
            gain = 2.0 * self.settings.servo_gain * lengths[pair[0]] / (touching * self.stiffness * dt)
            mean = 0.5 * (sigma[pair[0]] + sigma[pair[1]])
            # proportional + integral: the integral carries the steady wall speed of a specimen
            # that dilates under load, which a proportional servo follows only with a lag error
            self.v_int[pair[0]] = float(
                np.clip(self.v_int[pair[0]] + INTEGRAL_FRACTION * gain * (mean - target), -cap, cap)
            )
            self.v[list(pair)] = float(np.clip(gain * (mean - target) + self.v_int[pair[0]], -cap, cap))
        self._set_walls()
        return sigma

    def _unbalanced_ratio(self, force: np.ndarray, count: np.ndarray) -> float:
        f = self.engine.forces()
        mean_contact = float(force.sum() / max(count.sum(), 1))
        return float(np.mean(np.hypot(f[:, 0], f[:, 1]))) / max(mean_contact, 1e-300)

    def _run(self, steps: int) -> None:
        self.engine.run(steps, moving=True)
        self.steps += steps

    # ------------------------------------------------------------ tests
    def consolidate(self, pressure: float, cap: float | None = None) -> int:
        """Servo all four walls to the isotropic ``pressure`` [Pa] and equilibrium; returns steps."""
        st = self.settings
        cap = self.v_cap if cap is None else min(cap, self.v_cap)
        start = self.steps
        while self.steps - start < st.max_consolidation_steps:
            sigma = self._servo([pressure] * 4, 0.0, cap)
            self._run(st.batch)
            force, count = self.wall_forces()
            if np.all(np.abs(sigma - pressure) <= st.stress_tolerance * pressure):
                if self._unbalanced_ratio(force, count) < st.equilibrium_ratio:
                    self.v[:] = 0.0
                    self._set_walls()
                    return self.steps - start
        raise LabError(
            f"consolidation to {pressure:.4g} Pa did not converge in {st.max_consolidation_steps} steps "
            f"(wall stresses {np.array2string(sigma, precision=4)} Pa)"
        )

    def bond(self) -> int:
        """Bond the specimen as it stands; keeps the bonded state for the tests; returns bonds."""
        count = self.engine.form_bonds()
        self.bonded_state = self._save()
        return count

    def _save(self) -> dict:
        return {"engine": self.engine.get_state(), "q": self.q.copy(), "v": self.v.copy(), "s": self.s_anchor}

    def _restore(self, state: dict) -> None:
        self.engine.set_state(state["engine"])
        self.q, self.v, self.s_anchor = state["q"].copy(), state["v"].copy(), state["s"]
        self.v_int[:] = 0.0
        self._set_walls()

    def compression_rate(self, sigma_3: float) -> float:
        """Axial strain rate [1/s] of a compression at confinement ``sigma_3`` (quasi-static caps)."""
        st = self.settings
        height = self.q[1] - self.q[0]
        rate_i = st.inertial_number / (self.d_mean * math.sqrt(self.material.density / max(sigma_3, 1e-300)))
        rate_w = 2.0 * st.wave_ratio * self.wave_speed / height
        return min(rate_i, rate_w)

    def biaxial(self, sigma_3: float) -> Curve:
        """Biaxial compression at confining pressure ``sigma_3`` [Pa] from the bonded state."""
        if self.bonded_state is None:
            raise LabError("bond() the specimen before testing it")
        st = self.settings
        self._restore(self.bonded_state)
        rate = self.compression_rate(sigma_3)
        self.consolidate(sigma_3, cap=max(rate * (self.q[1] - self.q[0]), 1e-12) * 4.0)
        q0 = self.wall_coordinates()
        h0, w0 = q0[1] - q0[0], q0[3] - q0[2]
        platen = 0.5 * rate * h0
        ref = self.engine.positions()
        inner = self._interior(ref, q0)
        zc = 0.5 * (q0[0] + q0[1])
        vel = np.zeros_like(ref)
        vel[:, 1] = -rate * (ref[:, 1] - zc)
        self.engine.set_velocities(vel)
        duration = st.max_axial_strain / rate
        batches = max(int(math.ceil(duration / (st.batch * self.tau))), 1)
        every = max(batches // st.samples, 1)
        curve = Curve(rate=rate, wall_speed=platen)
        peak = 0.0
        for b in range(batches):
            self._servo([None, None, sigma_3, sigma_3], platen, 4.0 * platen)
            self._run(st.batch)
            if b % every == 0 or b == batches - 1:
                pos = self.engine.positions()
                force, _ = self.wall_forces(pos)
                sig = self.stresses(force)
                q = self.wall_coordinates()
                grad = affine_strain(ref[inner], pos[inner])
                curve.time.append(self._now())
                curve.eps_a.append((h0 - (q[1] - q[0])) / h0)
                curve.eps_l.append((w0 - (q[3] - q[2])) / w0)
                curve.fit_eps_a.append(-grad[1, 1])
                curve.fit_eps_l.append(-grad[0, 0])
                curve.sigma_a.append(0.5 * (sig[0] + sig[1]))
                curve.sigma_l.append(0.5 * (sig[2] + sig[3]))
                curve.broken.append(int(self.engine.broken_bonds().sum()) // 2)
                dev = curve.sigma_a[-1] - curve.sigma_l[-1]
                peak = max(peak, dev)
        return curve

    def _interior(self, pos: np.ndarray, q: np.ndarray) -> np.ndarray:
        margin = 2.0 * float(self.radius.max())
        inner = (
            (pos[:, 0] > q[2] + margin)
            & (pos[:, 0] < q[3] - margin)
            & (pos[:, 1] > q[0] + margin)
            & (pos[:, 1] < q[1] - margin)
        )
        return inner if np.count_nonzero(inner) >= 6 else np.ones(pos.shape[0], bool)

    def tension(self, max_strain: float) -> Curve:
        """Direct tension from the bonded state, first unloaded to zero wall stress.

        Parameters
        ----------
        max_strain : float
            Axial (extension) strain at which the test ends, unless the stress has fallen
            below a fifth of its peak before.
        """
        if self.bonded_state is None:
            raise LabError("bond() the specimen before testing it")
        st = self.settings
        self._restore(self.bonded_state)
        q0 = self.wall_coordinates()
        h0 = q0[1] - q0[0]
        rate = 2.0 * st.wave_ratio * self.wave_speed / h0
        self._unload(0.5 * rate * h0)
        pos = self.engine.positions()
        q0 = self.wall_coordinates()
        w0 = q0[3] - q0[2]
        band = st.grip_diameters * 2.0 * float(self.radius.max())
        top = pos[:, 1] + self.radius > q0[1] - band
        bottom = pos[:, 1] - self.radius < q0[0] + band
        mass = self.mass.copy()
        mass[top | bottom] *= GRIP_MASS_FACTOR
        state = self._save()
        main = self.engine
        try:
            self.engine = eng = self._make_engine(mass)
            eng.set_state(state["engine"])
            far = 10.0 * max(w0, h0)  # walls out of reach: the specimen is free
            self.q = np.array([q0[0] - far, q0[1] + far, q0[2] - far, q0[3] + far])
            self.v[:] = 0.0
            self.s_anchor = self._now()
            self._set_walls()
            return self._pull(pos, top, bottom, rate, w0, h0, max_strain)
        finally:
            self.engine = main

    def _unload(self, speed: float) -> None:
        """Move the walls out (at most ``speed``) until no wall carries load."""
        st = self.settings
        for _ in range(st.max_consolidation_steps // st.batch):
            force, count = self.wall_forces()
            if count.sum() == 0:
                break
            sigma = self.stresses(force)
            q = self.wall_coordinates()
            lengths = np.array([q[3] - q[2], q[3] - q[2], q[1] - q[0], q[1] - q[0]])
            gain = st.servo_gain * lengths / (np.maximum(count, 1) * self.stiffness * st.batch * self.tau)
            self.v = np.where(count > 0, np.minimum(gain * sigma, speed), 0.0)
            self.v = np.where(count > 0, np.maximum(self.v, 0.05 * speed), 0.0)
            self._set_walls()
            self._run(st.batch)
        else:
            raise LabError("unloading before the tension test did not free the walls")
        self.v[:] = 0.0
        self._set_walls()

    def _pull(
        self,
        ref: np.ndarray,
        top: np.ndarray,
        bottom: np.ndarray,
        rate: float,
        w0: float,
        h0: float,
        max_strain: float,
    ) -> Curve:
        st = self.settings
        eng = self.engine
        speed = 0.5 * rate * h0
        zc = 0.5 * (ref[top, 1].mean() + ref[bottom, 1].mean())
        vel = np.zeros_like(ref)
        vel[:, 1] = rate * (ref[:, 1] - zc)
        vel[top, 1], vel[bottom, 1] = speed, -speed
        eng.set_velocities(vel)
        gap0 = ref[top, 1].mean() - ref[bottom, 1].mean()
        duration = max_strain / rate
        batches = max(int(math.ceil(duration / (st.batch * eng.tau))), 1)
        every = max(batches // st.samples, 1)
        curve = Curve(rate=rate, wall_speed=speed)
        peak = 0.0
        for b in range(batches):
            eng.run(st.batch, moving=True)
            self.steps += st.batch
            if b % every and b != batches - 1:
                continue
            pos = eng.positions()
            v = eng.velocities()
            f = eng.forces() + self.damping * v  # contact forces only
            f_top = float(f[top, 1].sum())
            f_bot = float(f[bottom, 1].sum())
            sigma = 0.5 * (f_bot - f_top) / w0  # tension positive
            gap = pos[top, 1].mean() - pos[bottom, 1].mean()
            curve.time.append(self._now())
            curve.eps_a.append(-(gap - gap0) / gap0)
            curve.eps_l.append(0.0)
            curve.fit_eps_a.append(curve.eps_a[-1])
            curve.fit_eps_l.append(0.0)
            curve.sigma_a.append(-sigma)
            curve.sigma_l.append(0.0)
            curve.broken.append(int(eng.broken_bonds().sum()) // 2)
            peak = max(peak, sigma)
            # grips keep their axial speed exactly (their drift over a batch is ~1e-8 of it) and
            # contract laterally with the discs between them: the grips are frictionless, they
            # impose no lateral strain of their own
            grip = top | bottom
            free = ~grip
            xc = pos[free, 0].mean()
            lateral_rate = np.polyfit(pos[free, 0] - xc, v[free, 0], 1)[0]
            v[top, 1], v[bottom, 1] = speed, -speed
            v[grip, 0] = lateral_rate * (pos[grip, 0] - xc)
            eng.set_velocities(v)
            if peak > 0.0 and sigma < 0.2 * peak and curve.broken[-1] > 0:
                break
        return curve
