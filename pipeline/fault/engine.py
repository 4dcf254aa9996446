"""The DEM engine: device state of a disc assembly and its time stepping (docs/design.md §4.1).

:class:`DEMEngine` owns every device array (positions, velocities, forces, neighbour slots
with their contact history and bond states, boundary segments, flags) and advances them
with velocity Verlet (eq. 5) through the kernels of :mod:`pipeline.fault.kernels`. It knows
nothing of files or scenes: the driver builds it from a packing and a scene.

One step is: kick-drift (and the boundary clock), a neighbour rebuild when any particle or
segment moved more than half the skin since the last one (the rebuild kernels run every
step and return at once when no rebuild is due, so a batch of steps is a fixed sequence of
launches, captured once into a CUDA graph on a GPU), then the force gather. Host checks
(overflow, non-finite or runaway particles) happen between batches; a failure raises
:class:`DEMError` and leaves nothing behind.

Material pairs use the smaller static and dynamic friction coefficients of the two
materials and the harmonic mean 2 K_a K_b / (K_a + K_b) of each stiffness (two springs in
series, normalised so that equal materials keep K). Disc-segment contacts use the disc's
own stiffnesses and the boundary friction.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import warp as wp

from pipeline.fault import kernels as K
from pipeline.fault.boundaries import Boundaries, steps_to_slip

wp.config.quiet = True


def _morton(ix: np.ndarray, iz: np.ndarray) -> np.ndarray:
    """Z-order (Morton) index of non-negative cell coordinates below 2^32."""

    def spread(v: np.ndarray) -> np.ndarray:
        v = v.astype(np.uint64) & np.uint64(0xFFFFFFFF)
        for shift, mask in (
            (16, 0x0000FFFF0000FFFF),
            (8, 0x00FF00FF00FF00FF),
            (4, 0x0F0F0F0F0F0F0F0F),
            (2, 0x3333333333333333),
            (1, 0x5555555555555555),
        ):
            v = (v | (v << np.uint64(shift))) & np.uint64(mask)
        return v

    return spread(ix) | (spread(iz) << np.uint64(1))


#: CUDA blocks of the idle rebuild kernels: four per SM of an H100/H200 (132 SMs). Measured
#: on an H200 (benchmarks/dem_throughput.py --rebuild-blocks): 0, 264, 528, 1056 blocks gave
#: 4.23, 4.27, 4.30, 4.29e9 particle-steps/s at 3e5 discs and 5.44, 5.54, 5.59, 5.56e9 at 1e6.
REBUILD_BLOCKS = 528


@dataclass
class KernelTimes:
    """Wall seconds of each kernel group over the CPU steps run while recording.

    On a CPU, Warp's launches are synchronous, so the time around a launch is its kernel's;
    GPU launches are asynchronous and not timed here (use a profiler there).
    """

    integrate: float = 0.0
    rebuild: float = 0.0  # the neighbour-list kernel, in the steps that needed it
    forces: float = 0.0  # the segment contacts (with the binning at a rebuild), then the pairs
    steps: int = 0
    rebuilds: int = 0

    def per_step(self) -> dict[str, float]:
        """Seconds per step of each group (0 before any step)."""
        n = max(self.steps, 1)
        return {"integrate": self.integrate / n, "rebuild": self.rebuild / n, "forces": self.forces / n}


@dataclass(frozen=True)
class _StepPlan:
    """The launches of a batch of steps (:meth:`DEMEngine._steps`), as zero-argument callables.

    ``walls``, ``rebuild`` and ``forces`` hold one entry per state buffer (one unless fused):
    the first kernel of a step (binning at a rebuild, the segment contacts), the
    neighbour-list kernel (run when a rebuild is due) and the force kernel. ``step`` holds
    the fused steps from buffer 0 and from buffer 1 (None: unfused), ``step_walls`` their
    first kernels, which also advance the clock; ``copy_back`` moves buffer 1 into buffer 0.
    """

    integrate: Callable[[], None]
    walls: tuple[Callable[[], None], ...]
    rebuild: tuple[list[Callable[[], None]], ...]
    forces: tuple[Callable[[], None], ...]
    step_walls: tuple[Callable[[], None], Callable[[], None]] | None
    step: tuple[Callable[[], None], Callable[[], None]] | None
    copy_back: Callable[[], None]


class DEMError(RuntimeError):
    """A DEM run that cannot go on (unstable step, overflow, blow-up)."""


@dataclass(frozen=True)
class ContactMaterial:
    """Micro-mechanical properties of one particle material.

    Parameters
    ----------
    stiffness_repulsion, stiffness_attraction, stiffness_tangential : float
        K_r^-, K_r^+, K_t [Pa = N/m per metre of thickness].
    friction_static, friction_dynamic : float
        mu_s >= mu_d.
    """

    stiffness_repulsion: float
    stiffness_attraction: float
    stiffness_tangential: float
    friction_static: float
    friction_dynamic: float


def pair_tables(materials: Sequence[ContactMaterial]) -> dict[str, np.ndarray]:
    """Pair property tables (row-major ``a * n + b``), symmetric by construction.

    Stiffnesses: harmonic mean; friction coefficients: the smaller of the two.
    """
    n = len(materials)
    out = {k: np.zeros(n * n) for k in ("k_rep", "k_att", "k_tan", "mu_s", "mu_d")}
    for a in range(n):
        for b in range(a, n):
            ma, mb = materials[a], materials[b]
            vals = {
                "k_rep": _harmonic(ma.stiffness_repulsion, mb.stiffness_repulsion),
                "k_att": _harmonic(ma.stiffness_attraction, mb.stiffness_attraction),
                "k_tan": _harmonic(ma.stiffness_tangential, mb.stiffness_tangential),
                "mu_s": min(ma.friction_static, mb.friction_static),
                "mu_d": min(ma.friction_dynamic, mb.friction_dynamic),
            }
            for key, val in vals.items():
                out[key][a * n + b] = val
                out[key][b * n + a] = val
    return out


def _harmonic(a: float, b: float) -> float:
    return 0.0 if a + b == 0.0 else 2.0 * a * b / (a + b)


def max_contacts(r_min: float, r_max: float, r0: float) -> int:
    """The paper's bound on the number of neighbours of a disc (section 'Integration').

    dim J <= 2 pi / arctan(2 R_m / (R_M + R_m + r0)).
    """
    return int(math.floor(2.0 * math.pi / math.atan(2.0 * r_min / (r_max + r_min + r0))))


@dataclass(frozen=True)
class StepInfo:
    """Time step and its stability bound.

    ``tau = C * min_i sqrt(M_i / K_max)``; the bound is the Gershgorin estimate of the
    largest angular frequency of the linearised contact network, omega^2 <= 2 n_c K_max /
    M_min with n_c the paper's neighbour bound plus two boundary contacts, and velocity
    Verlet's limit tau omega < 2, i.e. ``tau_max = sqrt(2 / n_c) * min sqrt(M / K_max)``.
    """

    tau: float
    tau_max: float
    base: float
    n_contacts: int


@dataclass(frozen=True)
class ForceBalance:
    """How far an assembly is from static equilibrium (the PFC 'mechanical ratio').

    ``ratio`` = mean over particles of the unbalanced force |sum of contact forces +
    gravity| (damping left out) over the mean contact force magnitude (pair contacts
    counted from both sides, segment contacts once); 0 in exact equilibrium. With rotation
    the unbalanced torque counts too: ``ratio`` is the larger of the two means, the torque's
    as |sum of contact torques| / radius (a force at the disc's surface), over the mean
    contact force, so a disc held by balanced forces but turned by a couple is not at rest.
    """

    mean_unbalanced: float
    mean_unbalanced_torque: float  # |torque| / radius [N/m]; 0 without rotation
    mean_contact: float
    contacts: int
    ratio: float


class DEMEngine:
    """Device state and time stepping of a 2D bonded-disc assembly.

    Parameters
    ----------
    x, z : array_like
        Disc centres [m] (z up).
    radius, mass : array_like
        Radii [m] and physical masses [kg per metre of thickness].
    material : array_like of int
        Material index of each disc into ``materials``.
    materials : sequence of ContactMaterial
    boundaries : Boundaries, optional
        Rigid segments (none: free discs).
    gravity : float
        g [m/s^2]; 0 compiles gravity out.
    damping : float
        nu [kg/s per metre]; 0 compiles damping out.
    bond_range : float
        r0 [m].
    bonds, friction : bool
        Physics switches (compiled out when False).
    dt_safety : float
        C in tau = C min sqrt(M/K_max).
    dt : float, optional
        Explicit time step (overrides ``dt_safety``; still checked against the bound).
    mass_scaling : float
        Factor on the inertial masses (gravity uses the physical mass).
    precision : {'float64', 'float32'}
    skin : float
        Neighbour skin [m].
    neighbour_capacity : int
        Contact slots per particle.
    max_slip : float
        Largest boundary slip [m] (sizes the cell grid).
    device : str
        Warp device (``cpu``, ``cuda``, ``cuda:N``).
    batch : int
        Steps between host checks (one CUDA graph per batch length).
    block_dim : int
        CUDA threads per block of the per-particle kernels.
    rebuild_blocks : int
        CUDA blocks of the neighbour-rebuild kernels, which run every step and return at
        once unless a rebuild is due (grid-stride loops; 0: one thread per particle), and
        at most as many blocks' worth of threads stride over the particles in the first
        kernel of a step (``bin_and_walls``). The default, :data:`REBUILD_BLOCKS`, is four
        per SM of an H100/H200; any number gives the same bits.
    fast_graphs : bool
        On CUDA, run batches as graphs of [integrate, forces] only: the lists are rebuilt
        between batches once anything moved a quarter of the skin; a batch in which
        something moved more than half the skin (a contact could have been missed) is
        rolled back and re-run with the rebuild kernels in every step. Forces do not depend
        on when the (complete) lists were rebuilt, so both paths give the same bits.
        Verified bitwise on an H200 (tests/test_fault_gpu.py), but measured slower there
        (2.97e9 against 5.17e9 particle-steps/s at 3e5 discs: the host reads the flags
        before and after every batch), so off by default.
    fused_steps : bool, optional
        Evaluate the forces of each step and the kick-drift of the next in one kernel (one
        pass over the particles instead of two; positions, velocities and segments then
        alternate between two buffers). The same arithmetic as the separate kernels, so the
        same bits (tests/test_fault_fused.py); off runs the separate kernels. Default: on
        on CUDA, where the pass it saves is memory traffic at no cost in occupancy (README,
        "On a GPU"), off on a CPU, where the separate kernels measured faster
        (benchmarks/dem_throughput.py ``--fused 0 1``).
    variable_damping : bool
        Compile the damping term in even if ``damping`` is 0, so that :meth:`set_damping`
        can change nu between phases (settling with more damping than faulting).
    reorder_every : int
        Re-sort the particles in memory along a space-filling curve of their current cells
        (:meth:`reorder`) every this many steps, at a batch boundary (0: never). The results
        are bit-identical with and without it.
    rotation : bool
        The discs rotate (uniform discs, I = M R^2 / 2): the tangential forces exert torques
        about the centres (lever arms to the contact point, which divides the centre line in
        the ratio of the radii; for a segment, the distance to it), the slip at a contact
        includes the surfaces' spin, and the damping acts on the spin at the same rate nu / M
        as on the translation. Off (the paper's model, Hardy and Finch 2005): the discs only
        translate. Needs friction.
    slot_major : bool, optional
        Layout of the neighbour slots: slot-major (``k * n + i``: coalesced loads, and the
        pair loop loads each slot one contact ahead) or particle-major (``i * cap + k``: one
        cache line a particle). Default: slot-major on CUDA, particle-major on a CPU. Both
        give the same bits (tests/test_fault_fused.py runs the GPU layout on the CPU).
    """

    #: kernel timing of the CPU steps, off unless :meth:`record_kernel_times` starts it (a class
    #: default: a :class:`pipeline.fault.batch.BatchEngine` does not run ``__init__``)
    kernel_times: KernelTimes | None = None

    def __init__(
        self,
        x: np.ndarray,
        z: np.ndarray,
        radius: np.ndarray,
        mass: np.ndarray,
        material: np.ndarray,
        materials: Sequence[ContactMaterial],
        boundaries: Boundaries | None = None,
        *,
        gravity: float = 9.81,
        damping: float = 100.0,
        bond_range: float = 0.0,
        bonds: bool = True,
        friction: bool = True,
        dt_safety: float = 0.1,
        dt: float | None = None,
        mass_scaling: float = 1.0,
        precision: str = "float64",
        skin: float = 0.1,
        neighbour_capacity: int = 16,
        max_slip: float = 0.0,
        device: str = "cpu",
        batch: int = 200,
        block_dim: int = 256,
        rebuild_blocks: int = REBUILD_BLOCKS,
        fast_graphs: bool = False,
        fused_steps: bool | None = None,
        variable_damping: bool = False,
        reorder_every: int = 0,
        rotation: bool = False,
        slot_major: bool | None = None,
    ) -> None:
        wp.init()
        self.device = wp.get_device(device)
        self.n = n = int(np.size(x))
        if n < 1:
            raise DEMError("the packing holds no particles")
        radius = np.asarray(radius, dtype=np.float64)
        mass = np.asarray(mass, dtype=np.float64)
        material = np.asarray(material, dtype=np.int32)
        if np.any(radius <= 0) or np.any(mass <= 0):
            raise DEMError("radii and masses must be positive")
        if material.min() < 0 or material.max() >= len(materials):
            raise DEMError(f"material index outside 0..{len(materials) - 1}")
        if mass_scaling <= 0:
            raise DEMError(f"mass_scaling must be positive, got {mass_scaling}")
        self.precision = precision
        self.bonds_on = bool(bonds) and bond_range > 0
        self.friction_on = bool(friction)
        self.gravity = float(gravity)
        self.damping = float(damping)
        self.damping_compiled = damping != 0.0 or bool(variable_damping)
        self.slot_major = self.device.is_cuda if slot_major is None else bool(slot_major)
        self.rotation = bool(rotation)
        if self.rotation and not self.friction_on:
            raise DEMError("rotation needs friction: without tangential forces nothing turns a disc")
        self.kern = K.make_kernels(
            precision,
            gravity != 0.0,
            self.bonds_on,
            self.friction_on,
            damping != 0.0 or bool(variable_damping),
            self.slot_major,
            len(materials) == 1,
            rotation=self.rotation,
        )
        #: realizations held (a :class:`pipeline.fault.batch.BatchEngine` holds several)
        self.n_real = 1
        self.np_real = np.float64 if precision == "float64" else np.float32
        self.r0 = float(bond_range)
        self.skin = float(skin)
        pos = np.stack([np.asarray(x, np.float64).ravel(), np.asarray(z, np.float64).ravel()], axis=1)
        # particles are stored in cell order (row-major cells of the neighbour grid): spatial
        # neighbours are near in memory (cache on CPU, coalescing on GPU) whatever the input
        # order; every public method speaks the caller's order (``perm``: internal -> input)
        cell = 2.0 * float(radius.max()) + self.r0 + self.skin
        ij = np.floor((pos - pos.min(axis=0)) / cell).astype(np.int64)
        self.perm = np.lexsort((ij[:, 0], ij[:, 1]))
        self.mass_np = mass
        pos = pos[self.perm]
        radius, mass, material = radius[self.perm], mass[self.perm], material[self.perm]
        self.radius_np = radius
        self._mass = mass
        self.inertial_mass = mass * mass_scaling
        self.material_np = material
        self.boundaries = boundaries if boundaries is not None else Boundaries(())
        self.cap = int(neighbour_capacity)
        self.batch = int(batch)
        self.block_dim = int(block_dim)
        self.rebuild_blocks = int(rebuild_blocks)
        self.fast_graphs = bool(fast_graphs)
        self.fused_steps = self.device.is_cuda if fused_steps is None else bool(fused_steps)
        self.reorder_every = int(reorder_every)
        self.reorders = 0
        self.rollbacks = 0
        self._cooldown = 0
        if self.cap < 1:
            raise DEMError(f"neighbour_capacity must be >= 1, got {self.cap}")

        tables = pair_tables(materials)
        k_max = max(float(tables[k].max()) for k in ("k_rep", "k_att", "k_tan"))
        if k_max <= 0:
            raise DEMError("all stiffnesses are zero")
        self.step_info = self._step_info(dt_safety, dt, k_max)
        self.tau = self.step_info.tau

        dev = self.device
        real, vec = self.kern.real, self.kern.vec
        self._a = {}

        def arr(name: str, data: np.ndarray, dtype: type) -> wp.array:
            self._a[name] = wp.array(data, dtype=dtype, device=dev)
            return self._a[name]

        cap = self.cap
        arr("x", pos.astype(self.np_real), vec)  # internal (cell) order from here on
        arr("v", np.zeros((n, 2), self.np_real), vec)
        arr("f", np.zeros((n, 2), self.np_real), vec)
        arr("x_ref", pos.astype(self.np_real), vec)
        arr("radius", radius.astype(self.np_real), real)
        arr("inv_mass", (1.0 / self.inertial_mass).astype(self.np_real), real)
        # spin (read only with rotation): a uniform disc, I = M R^2 / 2 with the inertial mass
        arr("omega", np.zeros(n, self.np_real), real)
        arr("torque", np.zeros(n, self.np_real), real)
        arr("inv_inertia", (2.0 / (self.inertial_mass * radius * radius)).astype(self.np_real), real)
        arr("weight", (mass * self.gravity).astype(self.np_real), real)
        arr("material", material, wp.int32)
        arr("order", self.perm.astype(np.int32), wp.int32)  # internal -> input index (the slot sort key)
        arr("nbr", np.zeros(cap * n, np.int32), wp.int32)
        arr("nbr_count", np.zeros(n, np.int32), wp.int32)
        arr("hist", np.zeros(cap * n, np.float32), wp.float32)
        arr("bond", np.zeros(cap * n, np.int8), wp.int8)
        arr("broken", np.zeros(n, np.int32), wp.int32)
        for key in ("s_nbr", "s_hist", "s_bond"):
            src = self._a[key[2:]]
            self._a[key] = wp.zeros_like(src)
        self.n_mat = len(materials)
        self._a["law"] = self._pair_law_array(tables)

        segs = self.boundaries.segments
        nw = max(len(segs), 1)
        self.n_wall = len(segs)

        def seg_field(name: str) -> np.ndarray:
            out = np.zeros((nw, 2))
            for k, seg in enumerate(segs):
                out[k] = getattr(seg, name)
            return out.astype(self.np_real)

        for name in ("a0", "b0", "a1", "b1", "w"):
            arr("wall_" + name, seg_field(name), vec)
        arr("wall_p0", seg_field("a0"), vec)
        arr("wall_p1", seg_field("a1"), vec)
        arr("wall_u", np.zeros((nw, 2), self.np_real), vec)
        wflag = np.zeros(nw, np.int32)
        for k, seg in enumerate(segs):
            wflag[k] = (K.WALL_SKIP_START if seg.skip_start else 0) | (K.WALL_SKIP_END if seg.skip_end else 0)
        arr("wall_flag", wflag, wp.int32)
        arr("wall_mask", np.zeros(n, np.int32), wp.int32)
        arr("wall_hist", np.zeros(nw * n, np.float32), wp.float32)
        arr("clock", np.zeros(1, np.int64), wp.int64)
        arr("slip", np.zeros(2, self.np_real), real)  # per realization: [slip now, slip at the last rebuild]
        # per-realization data of the kernels (one realization here: rid is never read)
        arr("rid", np.zeros(n, np.int32), wp.int32)
        arr("active", np.ones(1, np.int32), wp.int32)
        arr("tau_r", np.array([self.tau], self.np_real), real)
        arr("ds_r", np.array([self.boundaries.rate * self.tau], self.np_real), real)
        arr("ramp_r", np.array([self.ramp_steps], self.np_real), real)  # the loading ramp in steps
        arr("flags", np.zeros(K.N_FLAGS, np.int32), wp.int32)
        arr("energy", np.zeros(n, self.np_real), real)

        self.contact_params = self._make_contact_params()
        self._setup_cells(pos, max_slip)
        self._graphs: dict[tuple, object] = {}
        self._cpu_cmds: dict[tuple, _StepPlan] = {}
        self.steps_done = 0
        # first rebuild and force evaluation: F^0 at rest
        self._set_flag(K.FLAG_REBUILD, 1)
        self._rebuild_and_forces()
        self._check_flags()

    # ------------------------------------------------------------------ setup
    def _pair_law_array(self, tables: dict[str, np.ndarray]) -> wp.array:
        """The pair table as an array of :data:`pipeline.fault.kernels.PAIR_LAW` structs."""
        law_t = self.kern.pair_law
        rows = []
        for p in range(len(tables["k_rep"])):
            row = law_t()
            for field in K.PAIR_LAW_FIELDS:
                setattr(row, field, self.kern.real(float(tables[field][p])))
            rows.append(row)
        return wp.array(rows, dtype=law_t, device=self.device)

    def _make_contact_params(self) -> object:
        params = self.kern.contact_params()
        real = self.kern.real
        params.bond_range = real(self.r0)
        params.damping = real(self.damping)
        params.wall_mu_s = real(self.boundaries.friction_static)
        params.wall_mu_d = real(self.boundaries.friction_dynamic)
        params.tau = real(self.tau)
        return params

    def _step_info(self, dt_safety: float, dt: float | None, k_max: float) -> StepInfo:
        base = float(np.sqrt(self.inertial_mass / k_max).min())
        r_min, r_max = float(self.radius_np.min()), float(self.radius_np.max())
        n_c = max_contacts(r_min, r_max, self.r0) + 2
        tau_max = math.sqrt(2.0 / n_c) * base
        tau = float(dt) if dt is not None else float(dt_safety) * base
        if not tau > 0:
            raise DEMError(f"time step must be positive, got {tau}")
        if tau > tau_max:
            raise DEMError(
                f"time step tau = {tau:.6g} s exceeds the stability bound {tau_max:.6g} s "
                f"(safety factor C = {tau / base:.4g} > C_max = {tau_max / base:.4g}; "
                f"min sqrt(M/K_max) = {base:.6g} s, {n_c} contacts per disc)"
            )
        return StepInfo(tau=tau, tau_max=tau_max, base=base, n_contacts=n_c)

    def _setup_cells(self, pos: np.ndarray, max_slip: float) -> None:
        r_max, r_min = float(self.radius_np.max()), float(self.radius_np.min())
        self.reach = self.r0 + self.skin
        cell = 2.0 * r_max + self.reach
        pts = [pos]
        for seg in self.boundaries.segments:
            for s in (0.0, max_slip):
                p0, p1 = seg.endpoints(s)
                pts.append(np.array([p0, p1]))
        allp = np.concatenate(pts)
        lo = allp.min(axis=0) - 2.0 * cell
        hi = allp.max(axis=0) + 2.0 * cell
        ncx = max(int(np.ceil((hi[0] - lo[0]) / cell)), 1)
        ncz = max(int(np.ceil((hi[1] - lo[1]) / cell)), 1)
        # densest count of centres in a cell: hexagonal packing at spacing 1.8 R_min
        d = 1.8 * r_min
        self.cell_cap = int(np.ceil((cell + d) ** 2 / (0.5 * math.sqrt(3.0) * d * d))) + 2
        self.cell_size = cell
        self.origin = lo
        self.ncx, self.ncz = ncx, ncz
        self._alloc_cells()

    def _alloc_cells(self) -> None:
        cells = self.ncx * self.ncz * self.n_real  # cells keyed by (realization, cell)
        self._a["cell_count"] = wp.zeros(cells, dtype=wp.int32, device=self.device)
        self._a["cell_items"] = wp.zeros(cells * self.cell_cap, dtype=wp.int32, device=self.device)

    # ---------------------------------------------------------------- launches
    #: arrays the fused steps read from one buffer and write to the other (``key + "_alt"``)
    _BUFFERED = ("x", "v", "omega", "wall_p0", "wall_p1", "wall_u")
    #: the rebuild-request flag of a step whose state is in buffer 0 or 1
    _REBUILD_SLOT = (K.FLAG_REBUILD, K.FLAG_REBUILD_ALT)

    def _buffer(self, b: int) -> dict[str, wp.array]:
        """The arrays of state buffer b (0: the engine's own, 1: the fused steps' second)."""
        a = self._a
        if b == 0:
            return {key: a[key] for key in self._BUFFERED}
        for key in self._BUFFERED:
            alt = a.get(key + "_alt")
            if alt is None or alt.shape != a[key].shape:
                # a copy, not uninitialised memory: without rotation no kernel writes the
                # second spin buffer, which must still hold the (zero) spins
                a[key + "_alt"] = wp.clone(a[key])
        return {key: a[key + "_alt"] for key in self._BUFFERED}

    def _integrate_launch(self, moving: bool) -> tuple[str, wp.Kernel, int, list]:
        """The kick-drift of the engine's own buffer, in place from the stored forces."""
        a, k = self._a, self.kern
        n = self.n
        return (
            "integrate",
            k.integrate,
            n + self.n_real,
            [
                a["x"],
                a["v"],
                a["f"],
                a["omega"],
                a["torque"],
                self._kick(),
                a["rid"],
                a["active"],
                a["tau_r"],
                self._loading(moving),
                a["wall_p0"],
                a["wall_p1"],
                a["wall_u"],
                self.n_wall,
                a["clock"],
                a["slip"],
                a["flags"],
                self._REBUILD_SLOT[0],
                n,
            ],
        )

    def _half_skin(self) -> object:
        """How far a particle or segment moves before a neighbour rebuild is due [m]."""
        return self.kern.real(0.5 * self.skin)

    def _kick(self) -> object:
        """What the kick-drift reads besides the state (:data:`kernels.KICK`): the inverse
        inertias, the positions at the last rebuild, the rebuild distance and the step limit
        (a tenth of the smallest radius)."""
        a = self._a
        kick = self.kern.kick()
        kick.inv_mass, kick.inv_inertia, kick.x_ref = a["inv_mass"], a["inv_inertia"], a["x_ref"]
        kick.half_skin = self._half_skin()
        kick.step_limit = self.kern.real(0.1 * float(self.radius_np.min()))
        return kick

    def _loading(self, moving: bool) -> object:
        """The clock's and segments' motion (:data:`kernels.LOADING`), moving or standing."""
        a, real = self._a, self.kern.real
        load = self.kern.loading()
        load.moving, load.rate = int(moving), real(self.boundaries.rate)
        for key in ("ds_r", "ramp_r", "wall_a0", "wall_b0", "wall_a1", "wall_b1", "wall_w"):
            setattr(load, key, a[key])
        load.wall_bmax = real(self.boundaries.speed_per_slip)
        load.half_skin = self._half_skin()
        return load

    def _wall_forces(self) -> list[wp.array]:
        """The segments' force and torque on each particle near one, summed by ``bin_and_walls``
        and read by the force kernels in the same step (scratch, not state)."""
        a = self._a
        if "wall_f" not in a or a["wall_f"].shape[0] != self.n:
            a["wall_f"] = wp.zeros(self.n, dtype=self.kern.vec, device=self.device)
            a["wall_t"] = wp.zeros(self.n, dtype=self.kern.real, device=self.device)
        return [a["wall_f"], a["wall_t"]]

    def _cell_arguments(self) -> list:
        """The cell grid as the binning and list kernels take it: origin, inverse cell size,
        cells across and up, capacity of a cell, the counts and the items."""
        a, real, vec = self._a, self.kern.real, self.kern.vec
        origin = vec(float(self.origin[0]), float(self.origin[1]))
        return [origin, real(1.0 / self.cell_size), self.ncx, self.ncz, self.cell_cap, a["cell_count"], a["cell_items"]]

    def _walls_launch(self, moving: bool, b: int, advance: bool) -> tuple[str, wp.Kernel, int, list]:
        """The first kernel of a step whose state is in buffer b: binning and the segments
        within reach at a rebuild, then the segment contacts; with ``advance`` (the fused
        steps) also the clock and segments of the next step, into buffer 1 - b."""
        a = self._a
        dst = self._buffer(1 - b)
        args = [
            a["flags"],
            self._REBUILD_SLOT[b],
            self._contact_arrays(b),
            self._segment_arrays(b),
            self.contact_params,
            int(advance),
            self._loading(moving),
            a["clock"],
            a["slip"],
            dst["wall_p0"],
            dst["wall_p1"],
            dst["wall_u"],
            self._REBUILD_SLOT[1 - b],
            self._walls_threads(),
        ]
        return ("walls", self.kern.bin_and_walls, self._walls_threads() + self.n_real, args)

    def _walls_threads(self) -> int:
        """Threads of ``bin_and_walls`` over the particles (a realization has one more of
        its own): one a particle, or with ``rebuild_blocks`` at most that many blocks'
        worth, striding over them."""
        if self.rebuild_blocks <= 0:
            return self.n
        return min(self.n, self.rebuild_blocks * self.block_dim)

    def _step_launch(self, b: int) -> tuple[str, wp.Kernel, int, list]:
        """The fused step from buffer b to buffer 1 - b: forces of one step, kick-drift of the next."""
        a = self._a
        dst = self._buffer(1 - b)
        args = [
            self._contact_arrays(b),
            self._segment_arrays(b),
            self.contact_params,
            a["flags"],
            self._kick(),
            dst["x"],
            dst["v"],
            dst["omega"],
            self._REBUILD_SLOT[b],
            self._REBUILD_SLOT[1 - b],
            self.ncx * self.ncz * self.n_real,
        ]
        return ("step", self.kern.step, self.n, args)

    def _rebuild_force_launches(self, b: int = 0) -> list[tuple[str, wp.Kernel, int, list]]:
        """The kernels of a step whose state is in buffer b, a rebuild started by the host
        included: clearing the cells, binning with the segment contacts, the neighbour lists,
        the forces."""
        a, k, real = self._a, self.kern, self.kern.real
        slot = self._REBUILD_SLOT[b]
        n = self.n
        contacts, segments = self._contact_arrays(b), self._segment_arrays(b)  # read by both kernels
        build = [
            a["flags"],
            slot,
            contacts,
            segments,
            real(self.reach),
            a["order"],
            a["s_nbr"],
            a["s_hist"],
            a["s_bond"],
            a["x_ref"],
        ]
        forces = [
            contacts,
            segments,
            self.contact_params,
            a["flags"],
            a["f"],
            a["torque"],
            slot,
            self.ncx * self.ncz * self.n_real,
        ]
        return [
            ("clear", k.clear_cells, self.ncx * self.ncz * self.n_real, [a["flags"], slot, a["cell_count"]]),
            self._walls_launch(False, b, advance=False),
            ("build", k.build_lists, n, build),
            ("forces", k.forces, n, forces),
        ]

    def _segment_arrays(self, b: int = 0) -> object:
        """The cell grid, segments of buffer b and realizations of ``bin_and_walls`` and
        ``build_lists`` by name (:data:`kernels.SEGMENT_ARRAYS`; the particles are the
        buffer's contact arrays)."""
        a, real = self._a, self.kern.real
        buf = self._buffer(b)
        seg = self.kern.segment_arrays()
        seg.wall_p0, seg.wall_p1, seg.wall_u = buf["wall_p0"], buf["wall_p1"], buf["wall_u"]
        for key in ("rid", "tau_r", "wall_flag", "wall_hist"):
            setattr(seg, key, a[key])
        seg.live = a["active"]
        seg.origin, seg.inv_cell, seg.ncx, seg.ncz, seg.cell_cap, seg.cell_count, seg.cell_items = (
            self._cell_arguments()
        )
        seg.wall_reach, seg.n_wall = real(self.skin), self.n_wall
        return seg

    def _contact_arrays(self, b: int = 0) -> object:
        """The arrays of the contact kernels (``forces``, ``step``, ``contact_state``) by name,
        with the positions, velocities and spins of buffer b (:func:`kernels.CONTACT_ARRAYS`)."""
        a = self._a
        buf = self._buffer(b)
        c = self.kern.contact_arrays()
        c.x, c.v, c.omega = buf["x"], buf["v"], buf["omega"]
        for key in ("radius", "material", "weight", "nbr", "nbr_count", "hist", "bond", "law", "wall_mask", "broken"):
            setattr(c, key, a[key])
        c.wall_f, c.wall_t = self._wall_forces()
        c.n_mat, c.cap, c.n = self.n_mat, self.cap, self.n
        return c

    def _launch(self, items: list[tuple[str, wp.Kernel, int, list]]) -> None:
        for name, kernel, dim, args in items:
            blocks = self.rebuild_blocks if name in ("clear", "build") else 0
            wp.launch(kernel, dim=dim, inputs=args, device=self.device, block_dim=self.block_dim, max_blocks=blocks)

    def _rebuild_and_forces(self) -> None:
        self._launch(self._rebuild_force_launches())

    def _copy_back(self) -> None:
        """Buffer 1 into buffer 0 (a batch that ends in the second buffer): the arrays the
        fused steps write (spins only with rotation)."""
        for key in self._BUFFERED:
            if key != "omega" or self.rotation:
                wp.copy(self._a[key], self._a[key + "_alt"])

    def _plan(self, moving: bool, fused: bool, record: bool = False) -> _StepPlan:
        """The launches of a batch as zero-argument callables (recorded commands on a CPU)."""

        def call(item: tuple) -> Callable[[], None]:
            if record:
                return wp.launch(item[1], dim=item[2], inputs=item[3], device=self.device, record_cmd=True).launch
            return lambda: self._launch([item])

        def group(items: list) -> list[Callable[[], None]]:
            return [call(item) for item in items]

        per_buffer = [self._rebuild_force_launches(b) for b in ((0, 1) if fused else (0,))]
        return _StepPlan(
            integrate=call(self._integrate_launch(moving)),
            # binning and the lists: the force kernel before them left the cells empty
            # (``clear`` is for the rebuilds the host starts, whatever ran before)
            walls=tuple(call(items[1]) for items in per_buffer),
            rebuild=tuple(group(items[2:3]) for items in per_buffer),
            forces=tuple(call(items[3]) for items in per_buffer),
            step_walls=tuple(call(self._walls_launch(moving, b, advance=True)) for b in (0, 1)) if fused else None,
            step=tuple(call(self._step_launch(b)) for b in (0, 1)) if fused else None,
            copy_back=self._copy_back,
        )

    def _steps(self, plan: _StepPlan, m: int, rebuild: Callable[[list, int], None]) -> None:
        """m steps of ``plan``: kick-drift, then in each step the first kernel (binning and
        segment contacts), ``rebuild(kernels, flag slot)`` (the lists), forces; fused, the
        forces of each step but the last and the next kick-drift are one launch (after a
        first kernel that also advances the clock)."""
        buf = 0
        plan.integrate()
        for k in range(m):
            last = k == m - 1
            fused = plan.step is not None and not last
            (plan.step_walls if fused else plan.walls)[buf]()
            rebuild(plan.rebuild[buf], self._REBUILD_SLOT[buf])
            if fused:
                plan.step[buf]()
                buf = 1 - buf
            else:
                plan.forces[buf]()
                if not last:
                    plan.integrate()
        if buf == 1:
            plan.copy_back()

    @staticmethod
    def _always(kernels: list, slot: int) -> None:
        for launch in kernels:
            launch()

    @staticmethod
    def _never(kernels: list, slot: int) -> None:
        return None

    # ------------------------------------------------------------------ flags
    def _flags(self) -> np.ndarray:
        return self._a["flags"].numpy()

    def _set_flag(self, index: int, value: int) -> None:
        flags = self._flags()
        flags[index] = value
        self._a["flags"].assign(flags)

    def _check_flags(self) -> None:
        flags = self._flags()
        if flags[K.FLAG_NBR_OVERFLOW] > 0:
            raise DEMError(
                f"neighbour capacity exceeded: a particle has {int(flags[K.FLAG_NBR_OVERFLOW])} neighbours "
                f"within reach but numerics.neighbour_capacity = {self.cap}; raise it"
            )
        if flags[K.FLAG_CELL_OVERFLOW] > 0:
            raise DEMError(
                f"cell list overflow: {int(flags[K.FLAG_CELL_OVERFLOW])} particles in one cell "
                f"(capacity {self.cell_cap}); particles have piled up or left the domain"
            )
        if flags[K.FLAG_BAD] > 0:
            i = int(flags[K.FLAG_BAD]) - 1
            xv = self._a["x"].numpy()[i]
            vv = self._a["v"].numpy()[i]
            raise DEMError(
                f"numerical blow-up at step {self.steps_done}: particle {int(self.perm[i])} "
                f"at ({xv[0]:.6g}, {xv[1]:.6g}) m "
                f"has velocity ({vv[0]:.6g}, {vv[1]:.6g}) m/s (non-finite or moving more than "
                f"0.1 R_min per step); reduce numerics.dt_safety"
            )

    # ------------------------------------------------------------------ stepping
    def run(self, steps: int, moving: bool = False) -> None:
        """Advance ``steps`` time steps (boundaries move when ``moving``).

        Raises
        ------
        DEMError
            On neighbour or cell overflow, or a non-finite/runaway particle.
        """
        left = int(steps)
        while left > 0:
            m = min(left, self.batch)
            self._run_batch(m, moving)
            self.steps_done += m
            left -= m
            self._check_flags()
            every = self.reorder_every
            if every > 0 and self.steps_done // every > (self.steps_done - m) // every:
                self.reorder()

    def reorder(self) -> None:
        """Re-sort the particles in memory by the Morton (Z-order) index of their current cell.

        Every per-particle array, the neighbour rows (their indices remapped) with their
        contact history and bond states, and the segment contact history move with their
        particle; the rows stay sorted by original index, so the force sums, and hence all
        results, are bit-identical to an unsorted run. Public methods keep speaking the
        caller's (input) order.
        """
        a = self._a
        n = self.n
        pos = a["x"].numpy().astype(np.float64)
        ij = np.clip(np.floor((pos - self.origin) / self.cell_size).astype(np.int64), 0, None)
        # new internal -> old internal (realizations of a batch stay in blocks)
        new = np.lexsort((_morton(ij[:, 0], ij[:, 1]), a["rid"].numpy()))
        if np.array_equal(new, np.arange(n)):
            return
        inv = np.empty(n, np.int64)
        inv[new] = np.arange(n)
        for key in self._PER_PARTICLE:
            a[key].assign(a[key].numpy()[new])
        cnt = a["nbr_count"].numpy()
        nbr = self._slots("nbr")[:, new]
        valid = np.arange(self.cap)[:, None] < cnt[new][None, :]
        nbr = np.where(valid, inv[nbr], 0).astype(np.int32)
        self._set_slots("nbr", nbr)
        for key in ("hist", "bond"):
            self._set_slots(key, self._slots(key)[:, new])
        a["nbr_count"].assign(cnt[new])
        nw = max(self.n_wall, 1)
        a["wall_hist"].assign(np.ascontiguousarray(a["wall_hist"].numpy().reshape(nw, n)[:, new]).ravel())
        self.perm = self.perm[new]
        a["order"].assign(self.perm.astype(np.int32))
        self.radius_np = self.radius_np[new]
        self._mass = self._mass[new]
        self.inertial_mass = self.inertial_mass[new]
        self.material_np = self.material_np[new]
        self.reorders += 1

    def _set_slots(self, name: str, data: np.ndarray) -> None:
        """Write a (cap, n) slot array in the device layout."""
        data = np.ascontiguousarray(data if self.slot_major else data.T).ravel()
        self._a[name].assign(data.astype(self._a[name].numpy().dtype))

    def _run_batch(self, m: int, moving: bool) -> None:
        fused = self.fused_steps and self.kernel_times is None
        if self.device.is_cuda:
            if self.fast_graphs and self._cooldown == 0:
                self._run_fast(m, moving)
            else:
                self._cooldown = max(self._cooldown - 1, 0)
                self._run_safe(m, moving)
            return
        # CPU: the flag array is host memory; skip the rebuild launches when none is due.
        # Launches are recorded once and replayed (no argument packing per step).
        key = (bool(moving), fused)
        plan = self._cpu_cmds.get(key)
        if plan is None:
            plan = self._cpu_cmds[key] = self._plan(moving, fused, record=True)
        flags = self._a["flags"].numpy()
        if self.kernel_times is not None:
            plan = self._timed(plan)

        def rebuild_if_due(kernels: list, slot: int) -> None:
            if flags[slot] != 0:
                for launch in kernels:
                    launch()

        self._steps(plan, m, rebuild_if_due)
        if self.kernel_times is not None:
            self.kernel_times.steps += m

    def _timed(self, plan: _StepPlan) -> _StepPlan:
        """An unfused ``plan`` whose kernel groups add their wall time to ``kernel_times``
        (the rebuild group is called only in the steps that need one, so each call counts)."""
        times = self.kernel_times
        clock = time.perf_counter

        def timed(launch: Callable[[], None], group: str) -> Callable[[], None]:
            def run() -> None:
                t0 = clock()
                launch()
                setattr(times, group, getattr(times, group) + clock() - t0)

            return run

        def rebuild() -> None:
            times.rebuilds += 1
            for launch in plan.rebuild[0]:
                launch()

        return _StepPlan(
            integrate=timed(plan.integrate, "integrate"),
            walls=(timed(plan.walls[0], "forces"),),
            rebuild=([timed(rebuild, "rebuild")],),
            forces=(timed(plan.forces[0], "forces"),),
            step_walls=None,
            step=None,
            copy_back=plan.copy_back,
        )

    def record_kernel_times(self) -> KernelTimes:
        """Start timing the kernel groups of every later CPU step (``kernel_times``).

        The timed steps run the unfused kernels (kick-drift, rebuild, forces) in the same
        order, which give the same bits as the fused steps (tests/test_fault_fused.py), so the
        state is bitwise that of untimed steps; ``kernel_times = None`` stops the timing.

        Raises
        ------
        ValueError
            On a GPU (asynchronous launches in CUDA graphs: not timed here).
        """
        if self.device.is_cuda:
            raise ValueError("kernel times are recorded on a CPU only (GPU launches are asynchronous)")
        self.kernel_times = KernelTimes()
        return self.kernel_times

    def _run_safe(self, m: int, moving: bool) -> None:
        """A graph of m full steps, the (mostly idle) rebuild kernels in every step."""

        def record() -> None:
            self._steps(self._plan(moving, self.fused_steps), m, self._always)

        wp.capture_launch(self._graph(("safe", m, bool(moving), self.fused_steps), record))

    def _run_fast(self, m: int, moving: bool) -> None:
        """A graph of m steps without the rebuild kernels, on lists rebuilt just before;
        rollback to :meth:`_run_safe` if anything moved more than half the skin within the batch."""
        a = self._a
        flags = self._flags()
        if flags[K.FLAG_REBUILD] or flags[K.FLAG_SOFT] or flags[K.FLAG_STALE]:
            flags[K.FLAG_REBUILD] = 1
            a["flags"].assign(flags)
            self._launch(self._rebuild_force_launches()[:3])
            flags = self._flags()
            flags[K.FLAG_REBUILD] = flags[K.FLAG_SOFT] = flags[K.FLAG_STALE] = 0
            a["flags"].assign(flags)
        if "backup_x" not in a:
            for key in self._backup_keys:
                a["backup_" + key] = wp.empty_like(a[key])

        def record() -> None:
            for key in self._backup_keys:
                wp.copy(a["backup_" + key], a[key])
            self._steps(self._plan(moving, self.fused_steps), m, self._never)

        wp.capture_launch(self._graph(("fast", m, bool(moving), self.fused_steps), record))
        flags = self._flags()
        if flags[K.FLAG_STALE]:
            for key in self._backup_keys:
                wp.copy(a[key], a["backup_" + key])
            for slot in (*self._REBUILD_SLOT, K.FLAG_STALE, K.FLAG_SOFT, K.FLAG_BAD):
                flags[slot] = 0
            a["flags"].assign(flags)
            self.rollbacks += 1
            self._cooldown = 20
            self._run_safe(m, moving)

    def _graph(self, key: tuple, record) -> object:
        graph = self._graphs.get(key)
        if graph is None:
            # kernels made after the module was last loaded (a batch's variant), or a block
            # size other than the module's, would reload it at their first launch, inside the
            # capture, where unloading is not permitted
            wp.get_module(K.__name__).load(self.device, self.block_dim)
            self._buffer(1)  # scratch allocated outside the capture
            self._wall_forces()
            with wp.ScopedCapture(device=self.device) as capture:
                record()
            graph = capture.graph
            self._graphs[key] = graph
        return graph

    #: State arrays a fast batch leaves alone (its lists were rebuilt just before; the flags
    #: are read and reset around it): the rest of the state is its rollback backup.
    _FAST_BATCH_UNCHANGED = ("x_ref", "nbr", "nbr_count", "wall_mask", "flags")

    @property
    def _backup_keys(self) -> tuple[str, ...]:
        return tuple(key for key in self._state_keys if key not in self._FAST_BATCH_UNCHANGED)

    #: Per-particle arrays, moved with their particle by :meth:`reorder`.
    _PER_PARTICLE = (
        "x",
        "v",
        "f",
        "omega",
        "torque",
        "x_ref",
        "radius",
        "inv_mass",
        "inv_inertia",
        "weight",
        "material",
        "broken",
        "wall_mask",
        "rid",
    )

    def set_damping(self, nu: float) -> None:
        """Change the damping coefficient nu [kg/s per metre] from the next step on."""
        nu = float(nu)
        if nu == self.damping:
            return
        if nu != 0.0 and not self.damping_compiled:
            raise DEMError("damping was compiled out (damping 0 and variable_damping False)")
        self.damping = nu
        self.contact_params = self._make_contact_params()
        self._cpu_cmds = {}
        self._graphs = {}

    def force_rebuild(self) -> None:
        """Request a neighbour rebuild at the next step (tests; history must survive)."""
        self._set_flag(K.FLAG_REBUILD, 1)

    def form_bonds(self) -> int:
        """Bond every listed pair with gap < r0; returns the number of bonds (pairs)."""
        if not self.bonds_on:
            return 0
        a = self._a
        wp.launch(
            self.kern.form_bonds,
            dim=self.n,
            inputs=[
                a["x"],
                a["radius"],
                a["nbr"],
                a["nbr_count"],
                a["bond"],
                self.kern.real(self.r0),
                self.cap,
                self.n,
            ],
            device=self.device,
        )
        return self.bond_count()

    # ------------------------------------------------------------------ state
    @property
    def slip(self) -> float:
        """Current boundary slip [m]."""
        return float(self._a["slip"].numpy()[0])

    @property
    def ramp_steps(self) -> float:
        """Duration of the loading ramp in time steps, ``boundaries.ramp_time / tau`` (0: none)."""
        return self.boundaries.ramp_time / self.tau

    def steps_to_slip(self, slip: float) -> int:
        """Fault steps after which the boundary slip first reaches ``slip`` [m] (ramp included)."""
        return steps_to_slip(slip, self.boundaries.rate * self.tau, self.ramp_steps)

    @property
    def fault_steps(self) -> int:
        """Steps taken with moving boundaries."""
        return int(self._a["clock"].numpy()[0])

    def _external(self, data: np.ndarray) -> np.ndarray:
        out = np.empty_like(data)
        out[self.perm] = data
        return out

    def _velocities_internal(self) -> np.ndarray:
        v = self._a["v"].numpy().astype(np.float64)
        f = self._a["f"].numpy().astype(np.float64)
        return v + 0.5 * self.tau * f / self.inertial_mass[:, None]

    def positions(self) -> np.ndarray:
        """Disc centres (n, 2) [m], float64."""
        return self._external(self._a["x"].numpy().astype(np.float64))

    def forces(self) -> np.ndarray:
        """Forces (n, 2) at the current positions [N/m]."""
        return self._external(self._a["f"].numpy().astype(np.float64))

    def velocities(self) -> np.ndarray:
        """Full-step velocities v^n = v^{n-1/2} + tau/2 F^n / M, (n, 2) [m/s]."""
        return self._external(self._velocities_internal())

    def set_velocities(self, vel: np.ndarray) -> None:
        """Set the full-step velocities (stored as the half step behind the current forces)."""
        vel = np.asarray(vel, np.float64).reshape(self.n, 2)[self.perm]
        f = self._a["f"].numpy().astype(np.float64)
        half = vel - 0.5 * self.tau * f / self.inertial_mass[:, None]
        self._a["v"].assign(half.astype(self.np_real))

    def _inertia(self) -> np.ndarray:
        """I = M R^2 / 2 of each disc, internal order (uniform discs, inertial masses)."""
        return 0.5 * self.inertial_mass * self.radius_np**2

    def moments_of_inertia(self) -> np.ndarray:
        """Inertial moments I = M R^2 / 2 of the discs (uniform discs, inertial masses) [kg m^2/m]."""
        return self._external(self._inertia())

    def _spins_internal(self) -> np.ndarray:
        omega = self._a["omega"].numpy().astype(np.float64)
        torque = self._a["torque"].numpy().astype(np.float64)
        return omega + 0.5 * self.tau * torque / self._inertia()

    def angular_velocities(self) -> np.ndarray:
        """Full-step spins omega^n = omega^{n-1/2} + tau/2 T^n / I, counter-clockwise [rad/s]
        (zero without rotation)."""
        return self._external(self._spins_internal())

    def set_angular_velocities(self, omega: np.ndarray) -> None:
        """Set the full-step spins (stored as the half step behind the current torques).

        Raises
        ------
        DEMError
            The engine was built without rotation.
        """
        if not self.rotation:
            raise DEMError("the discs do not rotate (built with rotation=False)")
        omega = np.asarray(omega, np.float64).reshape(self.n)[self.perm]
        torque = self._a["torque"].numpy().astype(np.float64)
        self._a["omega"].assign((omega - 0.5 * self.tau * torque / self._inertia()).astype(self.np_real))

    def set_positions(self, pos: np.ndarray) -> None:
        """Move the discs (tests); forces are re-evaluated with a rebuild."""
        pos = np.asarray(pos, np.float64).reshape(self.n, 2)[self.perm]
        self._a["x"].assign(pos.astype(self.np_real))
        self.force_rebuild()
        self._rebuild_and_forces()
        self._check_flags()

    def set_wall_motion(self, a0: np.ndarray, b0: np.ndarray, a1: np.ndarray, b1: np.ndarray) -> None:
        """Re-anchor the boundary segments: from now on ``p0(s) = a0 + b0 s``, ``p1(s) = a1 + b1 s``.

        For boundaries under feedback control (the servo-controlled walls of the rock
        laboratory, :mod:`pipeline.calibrate`), set between batches. Arrays are (n_wall, 2)
        in segment order. The end-point rates may not exceed those the engine was built with
        (``Boundaries.speed_per_slip`` sizes the in-batch neighbour check); a neighbour
        rebuild is requested.
        """
        rows = {"a0": a0, "b0": b0, "a1": a1, "b1": b1}
        limit = self.boundaries.speed_per_slip * (1.0 + 1e-9)
        for name, val in rows.items():
            val = np.asarray(val, np.float64).reshape(self.n_wall, 2)
            if name[0] == "b" and np.any(np.hypot(val[:, 0], val[:, 1]) > limit):
                raise DEMError(f"wall end-point rate exceeds the bound {limit:.6g} the engine was built with")
            self._a["wall_" + name].assign(val.astype(self.np_real))
        self.force_rebuild()

    def evaluate(self) -> np.ndarray:
        """Re-evaluate the forces at the current state (rebuild if due); returns them."""
        self._rebuild_and_forces()
        self._check_flags()
        return self.forces()

    def broken_bonds(self) -> np.ndarray:
        """Bonds of each particle broken so far (int)."""
        return self._external(self._a["broken"].numpy().astype(np.int64))

    def bond_count(self) -> int:
        """Intact bonds (pairs)."""
        return int(np.count_nonzero(self._bond_states() == 1)) // 2

    def _slots(self, name: str) -> np.ndarray:
        """A slot array as (cap, n) whatever the device layout."""
        data = self._a[name].numpy()
        return data.reshape(self.cap, self.n) if self.slot_major else data.reshape(self.n, self.cap).T

    def _bond_states(self) -> np.ndarray:
        cnt = self._a["nbr_count"].numpy()
        bond = self._slots("bond")
        mask = np.arange(self.cap)[:, None] < cnt[None, :]
        return bond[mask]

    def neighbour_rows(self) -> list[np.ndarray]:
        """Each particle's neighbour indices (sorted), for diagnostics and tests."""
        cnt = self._a["nbr_count"].numpy()
        nbr = self._slots("nbr")
        inv = np.argsort(self.perm)
        return [np.sort(self.perm[nbr[: cnt[k], k]]) for k in inv]

    def contact_history(self) -> dict[tuple[int, int], float]:
        """Tangential history delta [m] of each listed pair (i, j) from i's side."""
        cnt = self._a["nbr_count"].numpy()
        nbr = self._slots("nbr")
        hist = self._slots("hist")
        out = {}
        perm = self.perm
        for i in range(self.n):
            for k in range(cnt[i]):
                out[(int(perm[i]), int(perm[nbr[k, i]]))] = float(hist[k, i])
        return out

    def kinetic_energy(self) -> float:
        """Kinetic energy 0.5 sum (M v^2 + I omega^2) with the inertial masses, both at the
        full step [J/m]."""
        v = self._velocities_internal()
        e = self.inertial_mass * np.sum(v * v, axis=1)
        if self.rotation:
            omega = self._spins_internal()
            e = e + self._inertia() * omega * omega
        return float(0.5 * np.sum(self._external(e)))

    def _contact_state(self) -> dict[str, np.ndarray]:
        """Per-particle contact diagnostics of the current state, in input order (the
        ``contact_state`` kernel): ``energy``, ``unbalanced``, ``unbalanced_torque`` (over
        the radius; zero without rotation), ``contact_sum`` (float64) and ``contact_count``."""
        a = self._a
        n = self.n
        if "unbalanced" not in a:
            a["unbalanced"] = wp.zeros(n, dtype=self.kern.real, device=self.device)
            a["unbalanced_torque"] = wp.zeros(n, dtype=self.kern.real, device=self.device)
            a["contact_sum"] = wp.zeros(n, dtype=self.kern.real, device=self.device)
            a["contact_count"] = wp.zeros(n, dtype=wp.int32, device=self.device)
        wp.launch(
            self.kern.contact_state,
            dim=n,
            inputs=[
                self._contact_arrays(),
                self.contact_params,
                a["wall_p0"],
                a["wall_p1"],
                a["wall_flag"],
                a["wall_hist"],
                a["rid"],
                self.n_wall,
                a["energy"],
                a["unbalanced"],
                a["unbalanced_torque"],
                a["contact_sum"],
                a["contact_count"],
            ],
            device=self.device,
        )
        # host sums in input order: the same bits whatever the memory order (reorder)
        out = {
            key: self._external(a[key].numpy().astype(np.float64))
            for key in ("energy", "unbalanced", "unbalanced_torque", "contact_sum")
        }
        out["contact_count"] = a["contact_count"].numpy()
        return out

    def elastic_energy(self) -> float:
        """Energy stored in the contact springs (normal and tangential) [J/m]."""
        return float(np.sum(self._contact_state()["energy"]))

    def force_balance(self) -> ForceBalance:
        """Equilibrium measure of the current state (see :class:`ForceBalance`)."""
        state = self._contact_state()
        count = int(np.sum(state["contact_count"], dtype=np.int64))
        total = float(np.sum(state["contact_sum"]))
        mean_contact = total / count if count > 0 else 0.0
        mean_unbalanced = float(np.mean(state["unbalanced"]))
        mean_torque = float(np.mean(state["unbalanced_torque"]))
        worst = max(mean_unbalanced, mean_torque)
        ratio = worst / mean_contact if mean_contact > 0 else math.inf
        return ForceBalance(mean_unbalanced, mean_torque, mean_contact, count, ratio)

    def gravitational_energy(self) -> float:
        """Potential energy sum m g z (physical masses, z above the base) [J/m]."""
        z = self._a["x"].numpy().astype(np.float64)[:, 1]
        return float(np.sum(self._external(self._mass * self.gravity * z)))

    _SLOT_ARRAYS = ("nbr", "hist", "bond")
    _STATE = (
        "x",
        "v",
        "f",
        "x_ref",
        "nbr",
        "nbr_count",
        "hist",
        "bond",
        "broken",
        "wall_mask",
        "wall_hist",
        "wall_p0",
        "wall_p1",
        "wall_u",
        "clock",
        "slip",
        "flags",
    )

    def _adopt_order(self, perm: np.ndarray) -> None:
        """Take the memory order of a state saved after :meth:`reorder` (static arrays follow)."""
        if perm.shape != self.perm.shape or not np.array_equal(np.sort(perm), np.arange(self.n)):
            raise DEMError("checkpoint belongs to another particle set (particle order differs)")
        inv = np.empty(self.n, np.int64)
        inv[self.perm] = np.arange(self.n)
        new = inv[perm]  # new internal -> current internal
        for key in self._PER_PARTICLE:  # the state's own arrays are set from the checkpoint
            if key not in self._state_keys:
                self._a[key].assign(self._a[key].numpy()[new])
        self.perm = perm.astype(self.perm.dtype)
        self._a["order"].assign(self.perm.astype(np.int32))
        self.radius_np = self.radius_np[new]
        self._mass = self._mass[new]
        self.inertial_mass = self.inertial_mass[new]
        self.material_np = self.material_np[new]

    @property
    def _state_keys(self) -> tuple[str, ...]:
        return self._STATE + (("omega", "torque") if self.rotation else ())

    def get_state(self) -> dict[str, np.ndarray]:
        """Everything needed to continue bit-identically (for checkpoints)."""
        state = {key: self._a[key].numpy().copy() for key in self._state_keys}
        for key in self._SLOT_ARRAYS:  # canonical (cap, n) layout: portable across devices
            state[key] = np.ascontiguousarray(self._slots(key)).ravel()
        state["steps_done"] = np.array(self.steps_done, np.int64)
        state["perm"] = self.perm.copy()
        return state

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore a state from :meth:`get_state`."""
        if "perm" in state and not np.array_equal(np.asarray(state["perm"]), self.perm):
            self._adopt_order(np.asarray(state["perm"]))
        for key in self._state_keys:
            if key not in state:
                raise DEMError(f"checkpoint has no array '{key}' (saved without rotation?)")
            src = np.asarray(state[key])
            if key == "flags" and src.shape == (K.FLAG_REBUILD_ALT,):
                # saved before the second rebuild-request slot existed: it is always clear
                # between batches (the slot is written and cleared within a batch)
                src = np.append(src, np.int32(0))
            if key in self._SLOT_ARRAYS and not self.slot_major:
                src = np.ascontiguousarray(src.reshape(self.cap, self.n).T).ravel()
            dst = self._a[key]
            if src.shape != dst.numpy().shape:
                raise DEMError(f"checkpoint array '{key}' has shape {src.shape}, expected {dst.shape}")
            dst.assign(src)
        self.steps_done = int(state["steps_done"])
