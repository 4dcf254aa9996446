"""Many realizations per device: a batch of independent DEM assemblies advanced together.

A small scene leaves a GPU mostly idle (one launch per kernel and step, a few thousand
threads), yet an ensemble is many realizations of the same scene. :class:`BatchEngine`
concatenates the device state of several :class:`~pipeline.fault.engine.DEMEngine` s into
one assembly, so that every launch advances all of them, and keeps each realization's
arithmetic exactly what it is alone (docs/design.md §4.1, §6):

* coordinates are not shifted (a shift would change the rounding); instead each particle
  carries its realization id and the neighbour cells are keyed by (realization, cell), so
  a particle never sees another realization's particles;
* each realization keeps its own boundary segments (entries ``r * n_wall + k``), its own
  time step (the step depends on the lightest disc of the packing), clock and slip;
* each particle's neighbour slots hold the same neighbours in the same order as alone
  (sorted by the original index within the realization) and every force is a per-particle
  gather, so the sums are the same bits;
* neighbour rebuilds are triggered by any realization. The forces do not depend on when the
  (complete) lists were rebuilt (the property the engine's fast graphs rely on too), so the
  extra rebuilds change no bit;
* a realization that has reached its last target is frozen (``active`` 0): its threads
  return at once and its state stays exactly as it was.

Host-side quantities (energies, snapshots, checkpoints) are per realization: :meth:`unstack`
copies a realization's state back into its own engine, where the ordinary single-run code
reads it. The driver (:func:`pipeline.fault.driver.run_fault_batch`) runs settling, bonding
and relaxation per realization (their ends differ per realization), then the faulting phase,
which has a step count fixed by the scene and the time step, in one batch.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import warp as wp

from pipeline.fault import kernels as K
from pipeline.fault.engine import DEMEngine, DEMError

#: particle arrays (internal order) concatenated as they are: the engine's per-particle arrays
#: but the realization index, which the batch makes itself
_PARTICLE_KEYS = tuple(key for key in DEMEngine._PER_PARTICLE if key != "rid")
#: engine settings every realization of a batch must share (the batch takes them over)
_SHARED = (
    "precision",
    "bonds_on",
    "friction_on",
    "rotation",
    "gravity",
    "damping",
    "damping_compiled",
    "r0",
    "skin",
    "cap",
    "n_mat",
    "n_wall",
    "boundaries",
)
#: settings that follow from the shared ones and the device (taken from the first engine)
_DERIVED = ("slot_major", "np_real", "batch", "reach")
#: segment arrays, one block of n_wall entries per realization
_WALL_KEYS = ("wall_a0", "wall_b0", "wall_a1", "wall_b1", "wall_w", "wall_p0", "wall_p1", "wall_u", "wall_flag")


class BatchEngine(DEMEngine):
    """Several realizations of one scene in one device assembly.

    Built from engines of the same scene (same physics switches, precision, contact law,
    boundaries, skin, neighbour capacity and device), each at any point of its run; their
    states are copied in, the engines themselves are left as they are (they receive a
    realization's state back with :meth:`unstack`). :meth:`run` advances every active
    realization by the same number of steps.

    Parameters
    ----------
    engines : sequence of DEMEngine
    fast_graphs, reorder_every, block_dim, rebuild_blocks : optional
        As :class:`DEMEngine` (default: the first engine's).

    Raises
    ------
    DEMError
        Engines that cannot share a batch (what differs is named).
    """

    def __init__(
        self,
        engines: Sequence[DEMEngine],
        *,
        fast_graphs: bool | None = None,
        reorder_every: int | None = None,
        block_dim: int | None = None,
        rebuild_blocks: int | None = None,
    ) -> None:
        if len(engines) < 1:
            raise DEMError("a batch needs at least one engine")
        e0 = engines[0]
        for r, e in enumerate(engines[1:], start=1):
            for attr in _SHARED:
                if getattr(e, attr) != getattr(e0, attr):
                    raise DEMError(f"realization {r} differs from realization 0 in '{attr}'; it cannot join the batch")
            if str(e.device) != str(e0.device):
                raise DEMError(f"realization {r} is on device {e.device}, realization 0 on {e0.device}")
            if e._a["law"].numpy().tobytes() != e0._a["law"].numpy().tobytes():
                raise DEMError(f"realization {r} has another contact law than realization 0")
            if e.n_real != 1:
                raise DEMError("a batch is built from single-realization engines")
        wp.init()
        self.device = e0.device
        self.n_real = len(engines)
        self.sizes = np.array([e.n for e in engines], np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)[:-1]]).astype(np.int64)
        self.n = n = int(self.sizes.sum())
        for attr in _SHARED + _DERIVED:
            setattr(self, attr, getattr(e0, attr))
        self.block_dim = int(e0.block_dim if block_dim is None else block_dim)
        self.rebuild_blocks = int(e0.rebuild_blocks if rebuild_blocks is None else rebuild_blocks)
        self.fast_graphs = bool(e0.fast_graphs if fast_graphs is None else fast_graphs)
        self.fused_steps = e0.fused_steps
        self.reorder_every = int(e0.reorder_every if reorder_every is None else reorder_every)
        self.reorders = self.rollbacks = self._cooldown = 0
        self.kern = K.make_kernels(
            self.precision,
            self.gravity != 0.0,
            self.bonds_on,
            self.friction_on,
            self.damping_compiled,
            self.slot_major,
            self.n_mat == 1,
            batched=True,
            rotation=self.rotation,
        )
        self.step_infos = [e.step_info for e in engines]
        self.taus = np.array([e.tau for e in engines], np.float64)
        self.step_info = e0.step_info
        self.tau = e0.tau  # the contact parameters' tau is not read when batched (tau_r is)
        off = self.offsets
        # internal -> batch input index (the realizations' input orders, one after the other)
        self.perm = np.concatenate([e.perm + o for e, o in zip(engines, off, strict=True)])
        self.mass_np = np.concatenate([e.mass_np for e in engines])
        self.radius_np = np.concatenate([e.radius_np for e in engines])
        self._mass = np.concatenate([e._mass for e in engines])
        self.inertial_mass = np.concatenate([e.inertial_mass for e in engines])
        self.material_np = np.concatenate([e.material_np for e in engines])
        #: realization of each internal particle (host copy of ``rid``)
        self.rid_np = np.repeat(np.arange(self.n_real, dtype=np.int32), self.sizes)

        states = [e.get_state() for e in engines]
        dev = self.device
        a: dict[str, wp.array] = {}
        self._a = a
        for key in _PARTICLE_KEYS + ("nbr_count",):
            src = [s[key] if key in s else e._a[key].numpy() for s, e in zip(states, engines, strict=True)]
            a[key] = wp.array(np.concatenate(src), dtype=e0._a[key].dtype, device=dev)
        a["order"] = wp.array(self.perm.astype(np.int32), dtype=wp.int32, device=dev)
        a["rid"] = wp.array(self.rid_np, dtype=wp.int32, device=dev)
        cap = self.cap
        for key in self._SLOT_ARRAYS:
            blocks = []
            for s, e, o in zip(states, engines, off, strict=True):
                blk = np.asarray(s[key]).reshape(cap, e.n)
                blocks.append(blk + o if key == "nbr" else blk)
            data = np.concatenate(blocks, axis=1)
            a[key] = wp.zeros(cap * n, dtype=e0._a[key].dtype, device=dev)
            self._set_slots(key, data)
        for key in ("s_nbr", "s_hist", "s_bond"):
            a[key] = wp.zeros_like(a[key[2:]])
        a["law"] = e0._a["law"]
        for key in _WALL_KEYS:
            data = [s[key] if key in s else e._a[key].numpy() for s, e in zip(states, engines, strict=True)]
            a[key] = wp.array(np.concatenate(data), dtype=e0._a[key].dtype, device=dev)
        nw = max(self.n_wall, 1)
        pairs = zip(states, engines, strict=True)
        hist = np.concatenate([np.asarray(s["wall_hist"]).reshape(nw, e.n) for s, e in pairs], axis=1)
        a["wall_hist"] = wp.array(np.ascontiguousarray(hist).ravel(), dtype=wp.float32, device=dev)
        a["clock"] = wp.array(np.concatenate([s["clock"] for s in states]), dtype=wp.int64, device=dev)
        a["slip"] = wp.array(np.concatenate([s["slip"] for s in states]), dtype=e0._a["slip"].dtype, device=dev)
        flags = np.max(np.stack([s["flags"] for s in states]), axis=0).astype(np.int32)
        flags[K.FLAG_REBUILD] = 1  # the batch's cell grid is new (an extra rebuild changes no bit)
        a["flags"] = wp.array(flags, dtype=wp.int32, device=dev)
        a["energy"] = wp.zeros(n, dtype=self.kern.real, device=dev)
        a["active"] = wp.array(np.ones(self.n_real, np.int32), dtype=wp.int32, device=dev)
        a["tau_r"] = wp.array(self.taus.astype(self.np_real), dtype=self.kern.real, device=dev)
        rate = self.boundaries.rate
        a["ds_r"] = wp.array(np.array([rate * t for t in self.taus], self.np_real), dtype=self.kern.real, device=dev)
        a["ramp_r"] = wp.array(
            np.concatenate([e._a["ramp_r"].numpy() for e in engines]), dtype=self.kern.real, device=dev
        )
        self.contact_params = self._make_contact_params()
        # one cell grid that covers every realization (any grid of cells at least as large as
        # each realization's gives complete lists, hence the same forces)
        self.cell_size = max(e.cell_size for e in engines)
        self.cell_cap = max(e.cell_cap for e in engines)
        lo = np.min([e.origin for e in engines], axis=0)
        hi = np.max([e.origin + np.array([e.ncx, e.ncz]) * e.cell_size for e in engines], axis=0)
        self.origin = lo
        self.ncx = max(int(np.ceil((hi[0] - lo[0]) / self.cell_size)), 1)
        self.ncz = max(int(np.ceil((hi[1] - lo[1]) / self.cell_size)), 1)
        self._alloc_cells()
        self._graphs = {}
        self._cpu_cmds = {}
        self.steps_done = 0
        #: each realization's step count and clock when it joined the batch
        self.start_steps = np.array([e.steps_done for e in engines], np.int64)
        self.start_clock = np.array([int(s["clock"][0]) for s in states], np.int64)

    # ------------------------------------------------------------------ realizations
    def set_active(self, active: Sequence[bool]) -> None:
        """Which realizations the next steps advance (the others stay exactly as they are)."""
        flags = np.asarray(active, dtype=bool)
        if flags.shape != (self.n_real,):
            raise DEMError(f"{self.n_real} active flags expected, got {flags.shape}")
        self._a["active"].assign(flags.astype(np.int32))

    def active(self) -> np.ndarray:
        """The active flag of each realization."""
        return self._a["active"].numpy().astype(bool)

    def clocks(self) -> np.ndarray:
        """Steps each realization has taken with moving boundaries (its fault clock)."""
        return self._a["clock"].numpy().astype(np.int64)

    def realization_steps(self) -> np.ndarray:
        """Each realization's total step count (as its own engine would count it)."""
        return self.start_steps + self.clocks() - self.start_clock

    def run(self, steps: int, moving: bool = True) -> None:
        """Advance every active realization ``steps`` steps.

        Only the faulting phase is batched (moving boundaries), where a realization's step
        count is its clock: an inactive realization's clock stands still.
        """
        if not moving:
            raise DEMError("a batch advances the faulting phase only (moving boundaries)")
        super().run(steps, moving=True)

    def _velocities_internal(self) -> np.ndarray:
        v = self._a["v"].numpy().astype(np.float64)
        f = self._a["f"].numpy().astype(np.float64)
        tau = self.taus[self.rid_np]
        return v + 0.5 * tau[:, None] * f / self.inertial_mass[:, None]

    def reorder(self) -> None:
        """Space-filling-curve order within each realization's block (see :meth:`DEMEngine.reorder`)."""
        super().reorder()
        self.rid_np = self._a["rid"].numpy().astype(np.int32)

    def _adopt_order(self, perm: np.ndarray) -> None:
        raise DEMError("a batch is built from its realizations' engines, not restored from a state")

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Not supported: checkpoints are per realization (:meth:`unstack`, then the engine's own)."""
        raise DEMError("a batch is not restored from a state; rebuild it from the realizations' engines")

    def set_wall_motion(self, a0: np.ndarray, b0: np.ndarray, a1: np.ndarray, b1: np.ndarray) -> None:
        """Not supported: each realization keeps the segments its engine had when it joined."""
        raise DEMError("a batch keeps each realization's boundary segments; set them on its engine before batching")

    def realization_state(self, r: int) -> dict[str, np.ndarray]:
        """Realization r's state in the layout of its own engine's :meth:`DEMEngine.get_state`."""
        if not 0 <= r < self.n_real:
            raise DEMError(f"realization {r} outside 0..{self.n_real - 1}")
        a = self._a
        lo = int(self.offsets[r])
        size = int(self.sizes[r])
        hi = lo + size
        if not np.all(self.rid_np[lo:hi] == r):
            raise DEMError("internal error: realization blocks are not contiguous")
        state: dict[str, np.ndarray] = {}
        for key in ("x", "v", "f", "x_ref", "broken", "wall_mask", "nbr_count", "omega", "torque"):
            state[key] = a[key].numpy()[lo:hi].copy()
        for key in self._SLOT_ARRAYS:
            blk = np.ascontiguousarray(self._slots(key)[:, lo:hi])
            if key == "nbr":
                blk = blk - lo
            state[key] = blk.astype(a[key].numpy().dtype).ravel()
        nw = max(self.n_wall, 1)
        state["wall_hist"] = np.ascontiguousarray(a["wall_hist"].numpy().reshape(nw, self.n)[:, lo:hi]).ravel()
        for key in ("wall_p0", "wall_p1", "wall_u"):
            state[key] = a[key].numpy()[r * nw : (r + 1) * nw].copy()
        state["clock"] = a["clock"].numpy()[r : r + 1].copy()
        state["slip"] = a["slip"].numpy()[2 * r : 2 * r + 2].copy()
        flags = a["flags"].numpy().copy()
        flags[K.FLAG_REBUILD] = 1  # the engine rebuilds its lists before its next step (no bit changes)
        state["flags"] = flags
        state["steps_done"] = np.array(self.realization_steps()[r], np.int64)
        state["perm"] = (self.perm[lo:hi] - lo).astype(np.int64)
        return state

    def unstack(self, r: int, engine: DEMEngine) -> None:
        """Copy realization r's current state into its own engine (snapshots, checkpoints)."""
        engine.set_state(self.realization_state(r))

    def _check_flags(self) -> None:
        try:
            super()._check_flags()
        except DEMError as exc:
            flags = self._flags()
            if flags[K.FLAG_BAD] > 0:
                r = int(self.rid_np[int(flags[K.FLAG_BAD]) - 1])
                raise DEMError(f"realization {r} of the batch: {exc}") from None
            raise
