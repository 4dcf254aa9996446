"""Reverse-time migration solver: three cached Devito Operators over one set of fields.

A :class:`Migrator` fixes what shapes the generated code (grid, space order, number of time
samples, receivers, storage factor, threads) and ``dt``; models (:meth:`Migrator.set_model`)
and shot geometry only change data. Operators: ``forward`` (source wavefield, stored every
``factor`` steps, source illumination, receivers), ``adjoint`` (receiver wavefield run
backwards, imaging condition) and ``demigration`` (reflectivity modelling, the transpose of
the imaging; built only when used). Equations: :mod:`pipeline.image.operators`.

Wavefield strategies (:meth:`Migrator.migrate_shot`):

- ``store``: the forward run keeps every ``factor``-th source-wavefield snapshot of the whole
  record (:func:`storage_bytes`), the adjoint run reads them back.
- ``checkpoint``: the record is cut into segments of ``segment`` time steps (a multiple of
  ``factor``). A first forward sweep keeps only the two time levels of the wavefield at the
  start of every segment (the checkpoints); then, segment by segment from the last, the
  forward run is recomputed from its checkpoint, storing that segment's snapshots only, and
  the adjoint run goes back through the segment. Every Operator then runs on a window of
  ``segment`` steps in local time (the sparse data are shifted into it, the wavefields' time
  buffers moved between windows), so the arithmetic is that of the ``store`` strategy
  (equal images to float32 rounding), for one extra forward run (:func:`checkpoint_plan`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from devito import Operator

from pipeline.image.operators import (
    adjoint_equations,
    build_fields,
    demigration_equations,
    forward_equations,
    sponge_profile,
)
from pipeline.seismic.analytic import ricker_upper_frequency
from pipeline.seismic.solver import GridLayout, check_discretization, half_node_buoyancy, validated_model

__all__ = [
    "SNAPSHOT_OVERSAMPLING",
    "snapshot_factor",
    "storage_bytes",
    "checkpoint_plan",
    "CheckpointPlan",
    "fill_air",
    "Migrator",
]

#: The stored source wavefield samples the product u_s v (band up to 2 f_max, f_max = 2.5 f0)
#: this many times faster than its Nyquist rate: the zero-lag sum over stored steps equals
#: the sum over all steps for band-limited fields once the rate exceeds 2 f_max.
SNAPSHOT_OVERSAMPLING = 2.0


def snapshot_factor(dt: float, f0: float) -> int:
    """Steps between stored source-wavefield snapshots.

    Parameters
    ----------
    dt : float
        Time step [s].
    f0 : float
        Ricker peak frequency [Hz].

    Returns
    -------
    int
        ``max(1, floor(1 / (2 * SNAPSHOT_OVERSAMPLING * f_max * dt)))`` with ``f_max = 2.5 f0``:
        a snapshot rate of ``2 * SNAPSHOT_OVERSAMPLING * f_max``.
    """
    fmax = ricker_upper_frequency(f0)
    return max(1, int(math.floor(1.0 / (2.0 * SNAPSHOT_OVERSAMPLING * fmax * dt) + 1e-9)))


def storage_bytes(shape: tuple[int, int], nt: int, factor: int) -> int:
    """Bytes of the stored source wavefield (float32, ``(nt - 1) // factor + 1`` snapshots)."""
    return int(((nt - 1) // factor + 1) * shape[0] * shape[1] * 4)


@dataclass(frozen=True)
class CheckpointPlan:
    """Segments of the checkpointed strategy and the memory they take.

    Attributes
    ----------
    segment : int
        Time steps per segment (a multiple of the snapshot factor).
    checkpoints : int
        Segments (each starts from a checkpoint of two wavefield time levels).
    snapshots : int
        Snapshots stored per segment.
    bytes : int
        Checkpoints plus one segment's snapshots (float32).
    """

    segment: int
    checkpoints: int
    snapshots: int
    bytes: int


def checkpoint_plan(shape: tuple[int, int], nt: int, factor: int, limit_bytes: float | None = None) -> CheckpointPlan:
    """Segments of the checkpointed strategy: the fewest that fit ``limit_bytes``.

    With ``N = (nt - 1) // factor + 1`` snapshots in the record and ``m`` snapshots per
    segment, ``S = ceil(nt / (m factor))`` segments hold ``2 S + m`` wavefields (two time
    levels per checkpoint, one segment's snapshots): least near ``m = sqrt(2 N)``. The
    recomputation costs one more forward run whatever ``m`` is, but every segment costs
    Operator calls and buffer copies, so among the segmentations that fit the limit the one
    with the fewest segments is taken.

    Parameters
    ----------
    shape : (int, int)
        Full grid shape.
    nt : int
        Time samples (``nt`` time steps are run).
    factor : int
        Steps between snapshots.
    limit_bytes : float, optional
        Memory budget; None (or none fitting): the plan of least memory.

    Returns
    -------
    CheckpointPlan
    """
    n_snap = (nt - 1) // factor + 1
    node_bytes = shape[0] * shape[1] * 4
    plans = []
    for m in range(1, n_snap + 1):  # every length: the ceiling makes the cost uneven in m
        segment = m * factor
        count = -(-nt // segment)
        plans.append(CheckpointPlan(segment, count, m, int((2 * count + m) * node_bytes)))
    fitting = [p for p in plans if limit_bytes is not None and p.bytes <= limit_bytes]
    if fitting:
        return min(fitting, key=lambda p: (p.checkpoints, p.bytes))
    return min(plans, key=lambda p: (p.bytes, p.checkpoints))


def fill_air(values: np.ndarray, air: np.ndarray) -> np.ndarray:
    """Give every vacuum node the value of the first non-vacuum node below it in its column.

    The wavefield is held at zero in vacuum (mask); the filled buoyancy sets the half nodes
    between rock and vacuum to the rock's value (as the seismic stage does), and filled
    moduli keep the update weights finite. Columns of vacuum only take the mean rock value.
    """
    out = np.array(values, dtype=float)
    rock = ~air
    if not rock.any():
        raise ValueError("the migration model holds no rock or fluid")
    mean = float(out[rock].mean())
    for i in range(out.shape[0]):
        col = rock[i]
        if not col.any():
            out[i] = mean
            continue
        first = int(np.argmax(col))
        out[i, :first] = out[i, first]
        below = np.where(col, np.arange(col.size), col.size)
        # vacuum below rock (none in a faulted cover; kept general): the next rock node below
        nxt = np.minimum.accumulate(below[::-1])[::-1]
        holes = ~col & (np.arange(col.size) > first)
        if holes.any():
            idx = np.where(nxt[holes] < col.size, nxt[holes], first)
            out[i, holes] = out[i, idx]
    return out


class Migrator:
    """2D acoustic reverse-time migration with cached Devito Operators.

    Parameters
    ----------
    layout : pipeline.seismic.solver.GridLayout
        Grid, region of interest, absorbing layers and top boundary (the seismic stage's).
    space_order : int
        Order of the staggered first derivatives (even).
    dt : float
        Time step [s] (the data's sample interval).
    nt : int
        Time samples.
    vmax : float
        Largest velocity any migration model may have [m/s] (stability and sponge).
    nrec : int
        Receivers per shot.
    factor : int
        Steps between stored source-wavefield snapshots (1: every step).
    nthreads : int
        OpenMP threads; 1 builds plain C.
    sponge_reflection : float
        Target reflection coefficient of the sponge layers.
    """

    def __init__(
        self,
        layout: GridLayout,
        space_order: int,
        dt: float,
        nt: int,
        vmax: float,
        nrec: int,
        factor: int = 1,
        nthreads: int = 1,
        sponge_reflection: float = 1e-3,
        segment: int | None = None,
    ) -> None:
        check_discretization(layout.dx, dt, vmax, space_order)
        if factor < 1:
            raise ValueError(f"factor must be >= 1, not {factor}")
        if segment is not None and (segment < factor or segment % factor):
            raise ValueError(f"segment = {segment} steps is not a positive multiple of factor = {factor}")
        self.layout = layout
        self.space_order = int(space_order)
        self.dt = float(dt)
        self.nt = int(nt)
        self.vmax = float(vmax)
        self.nrec = int(nrec)
        self.factor = int(factor)
        self.nthreads = int(nthreads)
        self.sponge_reflection = float(sponge_reflection)
        self.segment = None if segment is None or segment >= self.nt else int(segment)
        self.grid = layout.devito_grid()
        self.fields = build_fields(self.grid, self.space_order, self.window, self.nrec, self.factor)
        self._ops: dict[str, Operator] = {}
        self.build_seconds: dict[str, float] = {}
        self.model_vmax: float | None = None
        self.buoyancy: np.ndarray | None = None
        self.steps = 0  # time steps run (all operators), for the cost

    @property
    def strategy(self) -> str:
        """``store`` (the whole record's snapshots) or ``checkpoint`` (segments recomputed)."""
        return "store" if self.segment is None else "checkpoint"

    @property
    def window(self) -> int:
        """Time steps one Operator run covers: ``nt`` (store) or ``segment`` (checkpoint)."""
        return self.nt if self.segment is None else self.segment

    # -- operators ------------------------------------------------------------------------
    def operator(self, name: str) -> Operator:
        """The Devito Operator ``forward``, ``adjoint`` or ``demigration``, built on first use."""
        if name not in self._ops:
            j0 = self.layout.free_surface_row
            builders = {
                "forward": lambda: forward_equations(self.fields, j0, record=True),
                "adjoint": lambda: adjoint_equations(self.fields, j0),
                "demigration": lambda: demigration_equations(self.fields, j0),
            }
            start = time.perf_counter()
            language = "openmp" if self.nthreads > 1 else "C"
            op = Operator(builders[name](), language=language, name=f"rtm_{name}_so{self.space_order}")
            op.cfunction  # noqa: B018 - JIT compile (or load from Devito's cache) and dlopen, outside the runs
            self._ops[name] = op
            self.build_seconds[name] = time.perf_counter() - start
        return self._ops[name]

    def _apply(self, name: str, steps: int | None = None) -> None:
        """Run Operator ``name`` over time steps ``0 .. steps - 1`` (default the window)."""
        steps = self.window if steps is None else int(steps)
        kwargs = {"time_m": 0, "time_M": steps - 1, "dt": np.float32(self.dt)}
        if self.nthreads > 1:
            kwargs["nthreads"] = self.nthreads
        self.operator(name).apply(**kwargs)
        self.steps += steps

    def _whole_record(self, what: str) -> None:
        if self.segment is not None:
            raise RuntimeError(f"{what} runs the whole record: a checkpointing Migrator migrates shots only")

    # -- model ----------------------------------------------------------------------------
    def set_model(self, vp: np.ndarray, rho: np.ndarray) -> None:
        """Load a migration model given on the full grid (see :meth:`GridLayout.pad`).

        Nodes with ``vp <= 0`` or ``rho <= 0`` are vacuum (the wavefield is held at zero).

        Raises
        ------
        ValueError
            Wrong shape, NaN, or a velocity above ``vmax``.
        """
        lay = self.layout
        shape = lay.shape
        vp, rho, _, air, vmax = validated_model(shape, self.vmax, vp, rho)
        self.model_vmax = vmax
        vp_f = fill_air(vp, air)
        rho_f = fill_air(rho, air)
        j0 = lay.free_surface_row
        if j0 is not None:
            # the image method needs the medium mirrored about the surface row (the folded
            # operator is then symmetric); the rows above it are overwritten whatever they held
            k = np.arange(1, j0 + 1)
            vp_f[:, j0 - k] = vp_f[:, j0 + k]
            rho_f[:, j0 - k] = rho_f[:, j0 + k]
        b = 1.0 / rho_f
        kappa = rho_f * vp_f**2
        nx, nz = shape
        z_lo = lay.npml if lay.top == "absorbing" else 0
        damp = sponge_profile(nx, lay.npml, lay.npml, lay.dx, self.vmax, self.sponge_reflection)[:, None]
        damp = damp + sponge_profile(nz, z_lo, lay.npml, lay.dx, self.vmax, self.sponge_reflection)[None, :]
        dt = self.dt
        denom = 1.0 + 0.5 * damp * dt
        c = self.fields.coeffs
        c["c1"].data[:] = 2.0 / denom
        c["c2"].data[:] = -(1.0 - 0.5 * damp * dt) / denom
        c["inj"].data[:] = kappa * dt**2 / denom
        mask = (~air).astype(float)
        if j0 is not None:
            mask[:, : j0 + 1] = 0.0  # the image rows and the surface row are set by the image method
        c["mask"].data[:] = mask
        # buoyancy of the half nodes i + 1/2 (j + 1/2): the seismic stage's 1/mean(rho); the
        # filled vacuum nodes give the rock's own value next to vacuum, as there
        bx, bz = half_node_buoyancy(b)
        h = self.space_order
        for name, arr in (("bx", bx), ("bz", bz)):
            c[name].data_with_halo[:] = np.pad(arr, h, mode="edge")
        self.buoyancy = b

    # -- runs -----------------------------------------------------------------------------
    def reset_images(self) -> None:
        """Zero the stacked image and the source illumination."""
        for f in self.fields.images.values():
            f.data[:] = 0.0

    def _set_source(self, source_xz: Sequence[float], signal: np.ndarray) -> None:
        signal = np.asarray(signal, dtype=float)
        if signal.shape != (self.nt,):
            raise ValueError(f"source signal has {signal.shape} samples, the solver {self.nt}")
        src = self.fields.sparse["src"]
        src.coordinates.data[:] = np.asarray(source_xz, dtype=float).reshape(1, 2)
        src.data[:] = signal[:, None]

    def _set_receivers(self, receivers_xz: np.ndarray, data: np.ndarray | None = None) -> None:
        rec_xz = np.asarray(receivers_xz, dtype=float).reshape(-1, 2)
        if rec_xz.shape[0] != self.nrec:
            raise ValueError(f"{rec_xz.shape[0]} receivers given, the solver was built for {self.nrec}")
        rec = self.fields.sparse["rec"]
        rec.coordinates.data[:] = rec_xz
        rec.data[:] = 0.0 if data is None else np.asarray(data, dtype=float).T

    def point_source(self, source_xz: Sequence[float], wavelet: np.ndarray) -> np.ndarray:
        """Signal ``q[n] = b_s w[n] / dx^2`` of a point source of the seismic stage's convention.

        The seismic stage's pressure solves ``(1/K) p_tt - div(b grad p) = b w delta``; ``b_s``
        is the buoyancy of the node nearest to the source.
        """
        lay = self.layout
        ox, oz = lay.origin
        i = int(round((source_xz[0] - ox) / lay.dx))
        j = int(round((source_xz[1] - oz) / lay.dx))
        return self.buoyancy[i, j] * np.asarray(wavelet, dtype=float) / lay.dx**2

    def forward(self, source_xz: Sequence[float], signal: np.ndarray, receivers_xz: np.ndarray | None = None):
        """Source wavefield of one shot: stored, illumination accumulated.

        Parameters
        ----------
        source_xz : (float, float)
            Source (x, depth) [m].
        signal : ndarray, shape (nt,)
            ``q[n]`` (see :meth:`point_source`).
        receivers_xz : ndarray, optional
            Receivers to record at (the forward modelling operator).

        Returns
        -------
        ndarray, shape (nrec, nt)
            The recorded field (zeros without receivers).
        """
        if self.model_vmax is None:
            raise RuntimeError("set_model() first")
        self._whole_record("forward()")
        self.fields.wavefields["u"].data_with_halo[:] = 0.0
        self._set_source(source_xz, signal)
        self._set_receivers(np.zeros((self.nrec, 2)) + np.asarray(source_xz) if receivers_xz is None else receivers_xz)
        self._apply("forward")
        return np.array(self.fields.sparse["rec"].data, dtype=float).T.copy()

    def adjoint(self, receivers_xz: np.ndarray, data: np.ndarray, source_xz: Sequence[float] | None = None):
        """Adjoint wavefield of one shot's data; the imaging condition adds to the image.

        Parameters
        ----------
        receivers_xz : ndarray, shape (nrec, 2)
            Receiver positions [m].
        data : ndarray, shape (nrec, nt)
            Traces injected as the adjoint source.
        source_xz : (float, float), optional
            Where to sample the adjoint wavefield (the adjoint of the forward modelling).

        Returns
        -------
        ndarray, shape (nt,)
            The adjoint wavefield at ``source_xz`` (zeros at the grid origin without it).
        """
        if self.model_vmax is None:
            raise RuntimeError("set_model() first")
        self._whole_record("adjoint()")
        data = np.asarray(data, dtype=float)
        if data.shape != (self.nrec, self.nt):
            raise ValueError(f"data has shape {data.shape}, expected {(self.nrec, self.nt)}")
        self.fields.wavefields["v"].data_with_halo[:] = 0.0
        self._set_receivers(receivers_xz, data)
        srca = self.fields.sparse["srca"]
        srca.coordinates.data[:] = np.asarray(self.layout.origin if source_xz is None else source_xz).reshape(1, 2)
        srca.data[:] = 0.0
        self._apply("adjoint")
        return np.array(srca.data[:, 0], dtype=float)

    def demigrate(self, reflectivity: np.ndarray, receivers_xz: np.ndarray) -> np.ndarray:
        """Data scattered by ``reflectivity`` (full grid) off the stored source wavefield.

        Call :meth:`forward` first. Overwrites the image (it holds the reflectivity).

        Returns
        -------
        ndarray, shape (nrec, nt)
        """
        self._whole_record("demigrate()")
        self.fields.images["image"].data[:] = np.asarray(reflectivity, dtype=float)
        self.fields.wavefields["du"].data_with_halo[:] = 0.0
        self._set_receivers(receivers_xz)
        self._apply("demigration")
        return np.array(self.fields.sparse["rec"].data, dtype=float).T.copy()

    def migrate_shot(
        self, source_xz: Sequence[float], signal: np.ndarray, receivers_xz: np.ndarray, data: np.ndarray
    ) -> None:
        """Add one shot's image (and source illumination) to the stack, by the Migrator's strategy.

        Parameters
        ----------
        source_xz : (float, float)
            Source (x, depth) [m].
        signal : ndarray, shape (nt,)
            ``q[n]`` (see :meth:`point_source`).
        receivers_xz : ndarray, shape (nrec, 2)
            Receiver positions [m].
        data : ndarray, shape (nrec, nt)
            Traces injected as the adjoint source.
        """
        if self.segment is None:
            self.forward(source_xz, signal)
            self.adjoint(receivers_xz, data)
            return
        if self.model_vmax is None:
            raise RuntimeError("set_model() first")
        signal = np.asarray(signal, dtype=float)
        data = np.asarray(data, dtype=float)
        if signal.shape != (self.nt,) or data.shape != (self.nrec, self.nt):
            raise ValueError(f"signal {signal.shape} / data {data.shape} do not match nt = {self.nt}, {self.nrec} rec")
        fs = self.fields
        u, v = fs.wavefields["u"], fs.wavefields["v"]
        src, rec = fs.sparse["src"], fs.sparse["rec"]
        src.coordinates.data[:] = np.asarray(source_xz, dtype=float).reshape(1, 2)
        self._set_receivers(receivers_xz)
        fs.sparse["srca"].coordinates.data[:] = np.asarray(self.layout.origin).reshape(1, 2)
        segments = [(a, min(self.segment, self.nt - a)) for a in range(0, self.nt, self.segment)]
        illum = fs.images["illum"]
        illum_before = np.array(illum.data)  # the sweep's illumination is recounted on recomputation
        u.data_with_halo[:] = 0.0
        checkpoints = []
        for a, n in segments:
            checkpoints.append((np.array(u.data_with_halo[0]), np.array(u.data_with_halo[2])))
            if a + n == self.nt:
                break  # the last segment is recomputed first anyway
            self._window_source(signal, a, n)
            self._apply("forward", n)
            _move_levels(u, (n % 3, (n - 1) % 3), (0, 2))
        illum.data[:] = illum_before
        v.data_with_halo[:] = 0.0
        for (a, n), (now, before) in zip(reversed(segments), reversed(checkpoints), strict=True):
            u.data_with_halo[0] = now
            u.data_with_halo[2] = before
            self._window_source(signal, a, n)
            self._apply("forward", n)  # this segment's snapshots (and its illumination)
            _move_levels(v, (0, 2), (n % 3, (n - 1) % 3))
            rec.data[:] = 0.0
            rec.data[:n] = data[:, a : a + n].T
            self._apply("adjoint", n)

    def _window_source(self, signal: np.ndarray, start: int, steps: int) -> None:
        src = self.fields.sparse["src"]
        src.data[:] = 0.0
        src.data[:steps, 0] = signal[start : start + steps]

    @property
    def image(self) -> np.ndarray:
        """The stacked cross-correlation image on the full grid (copy)."""
        return np.array(self.fields.images["image"].data, dtype=float)

    @property
    def illumination(self) -> np.ndarray:
        """The stacked source illumination ``sum f dt u_s^2`` on the full grid (copy)."""
        return np.array(self.fields.images["illum"].data, dtype=float)

    @property
    def grid_points(self) -> int:
        """Nodes updated per time step."""
        nx, nz = self.layout.shape
        return nx * nz


def _move_levels(wavefield, source_slots: tuple[int, int], target_slots: tuple[int, int]) -> None:
    """Move two time levels of a 3-level buffer (slot = local time mod 3) to other slots.

    The forward run's levels ``n`` and ``n - 1`` at the end of a window become levels 0 and
    -1 (slots 0 and 2) of the next; the adjoint run's levels 0 and -1 become ``n`` and
    ``n - 1`` of the window before.
    """
    levels = [np.array(wavefield.data_with_halo[k]) for k in source_slots]
    for k, level in zip(target_slots, levels, strict=True):
        wavefield.data_with_halo[k] = level
