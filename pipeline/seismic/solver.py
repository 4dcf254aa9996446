"""Acoustic and elastic 2D solvers: build the Devito Operator once, reuse it for every shot.

A :class:`Solver` fixes everything that shapes the generated code (physics, space order,
grid, number of time steps, receivers, recorded components, source type, threads) and the
time step ``dt``. Models (``set_model``) and shot positions (``shot``) only change data, so
one compiled Operator serves all shots and all realizations of a scene; Devito's on-disk JIT
cache also spares a later process the C compilation.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

# SymPy imports sympy.tensor.tensor lazily, at the first symbolic sum a process makes, which
# unpickling a cached Operator's staggered Functions is, and Devito its data-distribution
# helpers at the first indexing of a Function's data: import them with Devito, so that the
# stage's timed window (stage_seconds, after the stage's modules are imported) holds the
# stage's own work and the process time holds every import
import devito.data.distributed  # noqa: F401
import numpy as np
import sympy.tensor.tensor  # noqa: F401
from devito import Grid, Operator, SpaceDimension

from pipeline.seismic.analytic import ricker_upper_frequency
from pipeline.seismic.opcache import OperatorCache
from pipeline.seismic.operators import (
    FieldSet,
    acoustic_equations,
    cpml_profile,
    elastic_equations,
    staggered_weight_sum,
)

__all__ = [
    "DEVITO_COURANT",
    "critical_dt",
    "choose_dt",
    "points_per_wavelength",
    "DispersionError",
    "check_dispersion",
    "GridLayout",
    "check_discretization",
    "half_node_buoyancy",
    "validated_model",
    "RunArguments",
    "Solver",
    "vacuum_boundary_nodes",
    "vacuum_image_entries",
    "write",
]

#: Courant number ``vmax dt / h`` of the critical dt of Devito's seismic models in 2D
#: (``Model.critical_dt``: 0.42 h / vmax); stricter than the staggered leapfrog limit for
#: every space order up to 16 (0.707, 0.606, 0.550 for orders 2, 4, 8).
DEVITO_COURANT = 0.42


def critical_dt(dx: float, vmax: float, space_order: int) -> float:
    """Stability limit of the 2D staggered leapfrog scheme.

    Parameters
    ----------
    dx : float
        Grid spacing [m] (square cells).
    vmax : float
        Largest P velocity of the model [m/s].
    space_order : int
        Staggered stencil order.

    Returns
    -------
    float
        ``dx / (sqrt(2) vmax sum|c_m|)`` [s]; von Neumann limit of the scheme.
    """
    return dx / (math.sqrt(2.0) * vmax * staggered_weight_sum(space_order))


def choose_dt(dx: float, vmax: float, space_order: int, courant: float = DEVITO_COURANT) -> float:
    """The time step used everywhere: ``min(courant, 0.9 * exact limit) * dx / vmax``.

    Rounded down to a whole microsecond when above 10 us (SEG-Y stores integer us), else to
    three significant digits.

    Parameters
    ----------
    dx, vmax : float
        Grid spacing [m] and largest velocity [m/s] of what is modelled.
    space_order : int
        Stencil order.
    courant : float
        Target Courant number (default Devito's 0.42).

    Returns
    -------
    float
        dt [s].
    """
    dt = min(courant * dx / vmax, 0.9 * critical_dt(dx, vmax, space_order))
    if dt >= 1e-5:
        return math.floor(dt * 1e6) / 1e6
    digits = -int(math.floor(math.log10(dt))) + 2
    return math.floor(dt * 10**digits) / 10**digits


def points_per_wavelength(dx: float, vmin: float, f0: float) -> float:
    """Grid points per minimum wavelength ``vmin / (2.5 f0) / dx``.

    Parameters
    ----------
    dx : float
        Grid spacing [m].
    vmin : float
        Smallest non-zero wave speed modelled [m/s] (Vs for elastic, Vp for acoustic).
    f0 : float
        Ricker peak frequency [Hz]; the upper frequency is ``2.5 f0``.

    Returns
    -------
    float
        Points per wavelength.
    """
    return vmin / ricker_upper_frequency(f0) / dx


class DispersionError(ValueError):
    """The grid is too coarse for the wavelet: fewer points per wavelength than required."""


def check_dispersion(dx: float, vmin: float, f0: float, min_ppw: float, allow_coarse: bool = False) -> float:
    """Refuse a grid spacing below ``min_ppw`` points per minimum wavelength.

    Parameters
    ----------
    dx, vmin, f0 : float
        Grid spacing [m], smallest non-zero velocity [m/s], Ricker peak frequency [Hz].
    min_ppw : float
        Required points per wavelength at ``2.5 f0``.
    allow_coarse : bool
        Return instead of raising (studies of the dispersion error).

    Returns
    -------
    float
        The points per wavelength.

    Raises
    ------
    DispersionError
        With the numbers and the largest acceptable dx.
    """
    ppw = points_per_wavelength(dx, vmin, f0)
    if ppw < min_ppw and not allow_coarse:
        fmax = ricker_upper_frequency(f0)
        raise DispersionError(
            f"dx = {dx:g} m gives {ppw:.2f} points per minimum wavelength "
            f"(v_min = {vmin:.1f} m/s at f_max = 2.5 x {f0:g} Hz = {fmax:g} Hz: "
            f"wavelength {vmin / fmax:.2f} m) < min_points_per_wavelength = {min_ppw:g}; "
            f"use dx <= {vmin / fmax / min_ppw:.4g} m, a lower peak_frequency, or --allow-coarse"
        )
    return ppw


@dataclass(frozen=True)
class GridLayout:
    """Where the region of interest sits in the finite-difference grid.

    Attributes
    ----------
    nx_roi, nz_roi : int
        Nodes of the region of interest (x, depth).
    dx : float
        Spacing [m].
    x0, depth0 : float
        Position of the first region-of-interest node [m] (depth below the initial surface).
    npml : int
        Absorbing layer width in nodes (sides, bottom, and top when absorbing).
    n_top : int
        Rows above the region of interest: ``npml`` (absorbing top) or ``space_order``
        image rows (free surface, at row ``n_top``).
    top : str
        ``free_surface`` or ``absorbing``.
    """

    nx_roi: int
    nz_roi: int
    dx: float
    x0: float
    depth0: float
    npml: int
    n_top: int
    top: str

    @classmethod
    def build(
        cls,
        nx_roi: int,
        nz_roi: int,
        dx: float,
        x0: float,
        depth0: float,
        absorbing_width: float,
        top: str,
        space_order: int,
    ) -> GridLayout:
        """Layout for a region of interest; the layer width is rounded up to whole nodes."""
        if top not in ("free_surface", "absorbing"):
            raise ValueError(f"top must be 'free_surface' or 'absorbing', not {top!r}")
        npml = max(int(math.ceil(absorbing_width / dx - 1e-9)), 0)
        n_top = space_order if top == "free_surface" else npml
        return cls(nx_roi, nz_roi, dx, x0, depth0, npml, n_top, top)

    @property
    def shape(self) -> tuple[int, int]:
        """Full grid shape ``(nx, nz)``."""
        return (self.nx_roi + 2 * self.npml, self.n_top + self.nz_roi + self.npml)

    @property
    def origin(self) -> tuple[float, float]:
        """Physical position of grid node (0, 0) [m]."""
        return (self.x0 - self.npml * self.dx, self.depth0 - self.n_top * self.dx)

    @property
    def free_surface_row(self) -> int | None:
        """Grid row of the flat free surface, or None."""
        return self.n_top if self.top == "free_surface" else None

    @property
    def roi(self) -> tuple[slice, slice]:
        """Index slices of the region of interest in the full grid."""
        return (slice(self.npml, self.npml + self.nx_roi), slice(self.n_top, self.n_top + self.nz_roi))

    def devito_grid(self) -> Grid:
        """The Devito ``Grid`` ``(x, z)`` of the full grid (float32), origin at :attr:`origin`."""
        nx, nz = self.shape
        return Grid(
            shape=(nx, nz),
            extent=((nx - 1) * self.dx, (nz - 1) * self.dx),
            origin=self.origin,
            dimensions=(SpaceDimension(name="x"), SpaceDimension(name="z")),
            dtype=np.float32,
        )

    def pad(self, arr: np.ndarray) -> np.ndarray:
        """Extend a region-of-interest array ``(nx_roi, nz_roi)`` to the full grid.

        Sides and bottom replicate the edge values; above a free surface the rows are the
        mirror image of those below it (the image method needs the buoyancy there); above
        an absorbing top they replicate the top row.
        """
        arr = np.asarray(arr, dtype=float)
        if arr.shape != (self.nx_roi, self.nz_roi):
            raise ValueError(f"array shape {arr.shape} != region of interest {(self.nx_roi, self.nz_roi)}")
        out = np.pad(arr, ((self.npml, self.npml), (0, self.npml)), mode="edge")
        if self.top == "free_surface":
            k = self.n_top
            if out.shape[1] <= k:
                raise ValueError("region of interest thinner than the image rows")
            top = out[:, 1 : k + 1][:, ::-1]
        else:
            top = np.repeat(out[:, :1], self.n_top, axis=1)
        return np.concatenate([top, out], axis=1)


def check_discretization(dx: float, dt: float, vmax: float, space_order: int) -> None:
    """Refuse an odd or too small space order, or a time step above the stability limit.

    Raises
    ------
    ValueError
        Naming the value and the limit.
    """
    if space_order % 2 or space_order < 2:
        raise ValueError(f"space_order must be even and >= 2, not {space_order}")
    limit = critical_dt(dx, vmax, space_order)
    if dt > limit:
        raise ValueError(
            f"dt = {dt:.4g} s exceeds the stability limit {limit:.4g} s "
            f"(dx = {dx:g} m, vmax = {vmax:g} m/s, space order {space_order})"
        )


def write(function, values) -> None:
    """Write values into a Devito Function's data (its domain) in place, as ``.data[:] =`` does.

    NumPy's copy into the Data array: Devito's ``Data.__setitem__`` maps global to local
    indices for a domain decomposed over MPI ranks, which on one rank costs 0.1-0.2 ms a
    call, a few per shot and per model. The values are cast to the Function's dtype the same
    way (rounding to nearest).
    """
    np.copyto(function.data, values, casting="unsafe")


def validated_model(
    shape: tuple[int, int], vmax_limit: float, vp: np.ndarray, rho: np.ndarray, vs: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray, float]:
    """Check a model given on the full grid; return it as float arrays with its vacuum and vmax.

    Parameters
    ----------
    shape : (int, int)
        The full grid's shape.
    vmax_limit : float
        Largest velocity the solver was built for [m/s].
    vp, rho : ndarray
        P velocity [m/s] and density [kg/m3]; ``vp <= 0`` or ``rho <= 0`` is vacuum.
    vs : ndarray, optional
        S velocity [m/s].

    Returns
    -------
    vp, rho, vs, air, vmax
        The arrays (``vs`` None if not given), the vacuum mask and the largest non-vacuum vp.

    Raises
    ------
    ValueError
        Wrong shape, NaN or inf, or a velocity above ``vmax_limit``.
    """
    vp = np.asarray(vp, dtype=float)
    rho = np.asarray(rho, dtype=float)
    vs = None if vs is None else np.asarray(vs, dtype=float)
    for name, arr in (("vp", vp), ("vs", vs), ("rho", rho)):
        if arr is None:
            continue
        if arr.shape != shape:
            raise ValueError(f"{name} has shape {arr.shape}, the grid is {shape}")
        if not np.isfinite(arr).all():
            raise ValueError(f"{name} holds NaN or inf")
    air = (vp <= 0) | (rho <= 0)
    vmax = float(vp[~air].max()) if (~air).any() else 0.0
    if vmax > vmax_limit * (1 + 1e-6):
        raise ValueError(f"model vp max {vmax:g} m/s exceeds the solver's vmax {vmax_limit:g} m/s")
    return vp, rho, vs, air, vmax


def half_node_buoyancy(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Buoyancy at the half nodes ``(i + 1/2, j)`` and ``(i, j + 1/2)`` from the nodes' ``b = 1/rho``.

    ``1 / mean(rho)`` of the two nodes (Graves 1996; Moczo et al. 2002; see :func:`_pair_mean`),
    the node's own value past the last node (edge), the non-vacuum node's where one is vacuum
    (``b = 0``). Array ``[i, j]`` holds the half node after node ``(i, j)``.

    Returns
    -------
    bx, bz : ndarray
        Same shape as ``b``.
    """
    return _mean_x(b), _mean_z(b)


def _harmonic4(mu: np.ndarray) -> np.ndarray:
    """Harmonic mean of mu over the 4 nodes around each (i + 1/2, j + 1/2); 0 if any is 0."""
    mp = np.pad(mu, ((0, 1), (0, 1)), mode="edge")
    quad = np.stack([mp[:-1, :-1], mp[1:, :-1], mp[:-1, 1:], mp[1:, 1:]])
    with np.errstate(divide="ignore"):
        inv = np.where(quad > 0, 1.0 / np.where(quad > 0, quad, 1.0), np.inf)
    out = 4.0 / inv.sum(axis=0)
    return np.where(np.isfinite(inv).all(axis=0), out, 0.0)


def _mean_x(b: np.ndarray) -> np.ndarray:
    """Buoyancy at (i + 1/2, j): 1/mean(rho) of the two nodes, or the non-vacuum one's if one is 0."""
    bp = np.pad(b, ((0, 1), (0, 0)), mode="edge")
    return _pair_mean(bp[:-1], bp[1:])


def _mean_z(b: np.ndarray) -> np.ndarray:
    """Buoyancy at (i, j + 1/2): 1/mean(rho) of the two nodes, or the non-vacuum one's if one is 0."""
    bp = np.pad(b, ((0, 0), (0, 1)), mode="edge")
    return _pair_mean(bp[:, :-1], bp[:, 1:])


def vacuum_boundary_nodes(air: np.ndarray) -> np.ndarray:
    """Non-vacuum nodes with a vacuum node above, below, left or right of them.

    Parameters
    ----------
    air : ndarray of bool, shape (nx, nz)
        Vacuum nodes.

    Returns
    -------
    ndarray of bool
        The medium's outermost nodes along a vacuum: the acoustic solver's pressure-release
        nodes (``p = 0``), where a flat surface would have its image-method row.
    """
    air = np.asarray(air, dtype=bool)
    near = np.zeros_like(air)
    near[:, 1:] |= air[:, :-1]
    near[:, :-1] |= air[:, 1:]
    near[1:] |= air[:-1]
    near[:-1] |= air[1:]
    return near & ~air


def _pair_mean(b1: np.ndarray, b2: np.ndarray) -> np.ndarray:
    """Buoyancy between two nodes: ``1 / mean(rho) = 2 b1 b2 / (b1 + b2)``.

    The density, not its inverse, is averaged along the velocity component (Graves 1996;
    Moczo et al. 2002): ``rho dv/dt = -dp/dx`` integrated over the cell around the velocity
    node weights ``rho``. Next to vacuum (``b = 0``) the velocity node belongs to the
    medium and takes its buoyancy.
    """
    both = (b1 > 0) & (b2 > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        harmonic = 2.0 * b1 * b2 / np.where(both, b1 + b2, 1.0)
    return np.where(both, harmonic, np.maximum(b1, b2))


def vacuum_image_entries(air: np.ndarray, space_order: int, top_row: int) -> dict[str, np.ndarray]:
    """Image-method entries of the acoustic surfaces under vacuum, column by column.

    A column is open to the sky when it is vacuum from ``top_row`` down to its first medium
    node ``s`` (the surface node, ``p = 0``); there ``p`` is odd about ``s`` and ``v_z`` even
    (``p[s - k] = -p[s + k]``, ``k = 1 .. so/2 + 1``; ``v_z[s - 1 - k] = v_z[s + k]``,
    ``k = 0 .. so/2``; ``v_z[j]`` sits at ``j + 1/2``), exactly as at the flat free surface.
    An image whose mirror node is vacuum (a medium thinner than the stencil) is 0. Vacuum
    under an overhang keeps the plain zero extension.

    Parameters
    ----------
    air : ndarray of bool, shape (nx, nz)
        Vacuum nodes of the full grid.
    space_order : int
        Stencil order.
    top_row : int
        First row of the columns that counts as sky (the flat free-surface row, or 0).

    Returns
    -------
    dict
        ``'p'`` and ``'vz'``: int arrays of shape ``(n, 5)``: destination x, z, source x, z
        and sign (+1, -1 or 0).
    """
    air = np.asarray(air, dtype=bool)
    nx, nz = air.shape
    half = space_order // 2
    rock = ~air
    below = air[:, top_row:]
    first = np.where(rock[:, top_row:].any(axis=1), rock[:, top_row:].argmax(axis=1), below.shape[1]) + top_row
    columns = np.flatnonzero((first > top_row) & (first < nz))
    p_rows, v_rows = [], []
    for i in columns:
        s = int(first[i])
        for k in range(1, half + 2):
            if s - k >= 0:
                ok = s + k < nz and rock[i, s + k]
                p_rows.append((i, s - k, i, min(s + k, nz - 1), -1 if ok else 0))
        for k in range(half + 1):
            if s - 1 - k >= 0:
                ok = s + k < nz and rock[i, s + k]
                v_rows.append((i, s - 1 - k, i, min(s + k, nz - 1), 1 if ok else 0))
    return {name: np.array(rows, dtype=np.int64).reshape(-1, 5) for name, rows in (("p", p_rows), ("vz", v_rows))}


class RunArguments:
    """An Operator's arguments prepared once, for running it again and again on new data.

    Devito's ``Operator.apply`` processes its arguments on every call: defaults, checks
    against the iteration space, and the ctypes structures that point the generated code at
    each Function's data buffer (7 ms a call on the default scene's acoustic Operator, 5 %
    of a shot). None of that depends on the values in the buffers, only on the buffers
    themselves, the keyword arguments and the Operator, so a solver whose shots and models
    write every field, coefficient and sparse point into the same buffers in place
    (:func:`write`, :meth:`FieldSet.zero`), with the same iteration range and ``dt``, can
    prepare them once (``Operator.arguments``) and call the compiled function
    (``Operator.cfunction``) with the same values for every shot. The values hold the
    buffers' addresses, so this only holds while no Function's data is reallocated, which
    Devito never does after the first allocation; the receivers' data are the buffers the
    generated code writes. Only a process of one rank (no MPI): ``apply`` also scatters and
    gathers sparse data across ranks.

    Parameters
    ----------
    operator : devito.Operator
        A compiled Operator.
    kwargs : dict
        Its run-time arguments (``time_m``, ``time_M``, ``dt``, ``nthreads``), as ``apply``
        takes them.

    Raises
    ------
    RuntimeError
        Devito runs with MPI.
    """

    def __init__(self, operator: Operator, kwargs: dict) -> None:
        from devito import configuration
        from devito.types import Timer

        if configuration["mpi"]:
            raise RuntimeError("prepared Operator arguments need a single-rank run (Devito's mpi is on)")
        self.operator = operator
        self.kwargs = dict(kwargs)
        self.arguments = operator.arguments(**self.kwargs)  # keeps the ctypes structures alive
        self.values = [self.arguments[p.name] for p in operator.parameters]
        timers = [p for p in operator.parameters if isinstance(p, Timer)]
        if len(timers) != 1:
            raise RuntimeError(f"Operator {operator.name} has {len(timers)} profiling timers, not one")
        self.sections = tuple(timers[0].sections)
        self.timers = self.arguments[timers[0].name]._obj  # the C struct of the sections' times

    def run(self) -> float:
        """Run the compiled function once; return its time [s], the sum of its profiled sections.

        Each section's C timer accumulates, so all are zeroed first (as ``apply`` does); the
        sum is the operator time Devito's ``apply`` reports for its sections, less its
        rounding of each section up to a microsecond.

        Raises
        ------
        RuntimeError
            The generated code returned an error code.
        """
        for name in self.sections:
            setattr(self.timers, name, 0.0)
        status = self.operator.cfunction(*self.values)
        if status:
            raise RuntimeError(f"Devito Operator {self.operator.name} failed with status {status}")
        return float(sum(getattr(self.timers, name) for name in self.sections))


class Solver:
    """A 2D acoustic or elastic finite-difference solver with a cached Devito Operator.

    Parameters
    ----------
    physics : {'acoustic', 'elastic'}
        Equations solved.
    layout : GridLayout
        Grid, region of interest, absorbing layers and top boundary.
    space_order : int
        Staggered stencil order (even).
    dt : float
        Time step [s], fixed for the solver's life; checked against the stability limit
        for ``vmax`` and against every model given to :meth:`set_model`.
    nt : int
        Number of time samples (``t = n dt``, ``n = 0 .. nt-1``).
    vmax : float
        Largest velocity any model may have [m/s] (dt and the C-PML are built for it).
    f0 : float
        Ricker peak frequency [Hz] (C-PML frequency shift).
    nrec : int
        Number of receivers per shot.
    components : sequence of str
        Recorded components among ``pressure``, ``vx``, ``vz``.
    source : {'pressure', 'explosive', 'fz', 'fx'}
        Source type ('pressure' for acoustic; elastic: explosive or point force).
    nthreads : int
        OpenMP threads; 1 builds plain C (no OpenMP).
    pml_reflection : float
        Theoretical C-PML reflection coefficient.
    pml_subdomains : bool
        Update the C-PML memory variables only inside the absorbing strips (Devito
        SubDomains): 2-10 % faster per step on 2D grids but 2-3x longer to compile;
        default False: over the whole grid (one loop nest).
    cache : OperatorCache, optional
        On-disk cache of built Operators: a solver with the same defining parameters in a
        later process loads its fields and compiled Operator instead of building them
        (``operator_source`` says which happened). Timings: ``build_seconds``,
        ``compile_seconds``, ``cache_load_seconds``, and ``operator_seconds`` (Devito's
        reported run time, summed over shots).
    """

    def __init__(
        self,
        physics: str,
        layout: GridLayout,
        space_order: int,
        dt: float,
        nt: int,
        vmax: float,
        f0: float,
        nrec: int,
        components: Sequence[str] = ("pressure",),
        source: str | None = None,
        nthreads: int = 1,
        pml_reflection: float = 1e-4,
        pml_subdomains: bool = False,
        cache: OperatorCache | None = None,
    ) -> None:
        if physics not in ("acoustic", "elastic"):
            raise ValueError(f"physics must be 'acoustic' or 'elastic', not {physics!r}")
        check_discretization(layout.dx, dt, vmax, space_order)
        bad = set(components) - {"pressure", "vx", "vz"}
        if bad or not components:
            raise ValueError(f"unknown or no components: {sorted(bad)}")
        source = source or ("pressure" if physics == "acoustic" else "explosive")
        allowed = ("pressure",) if physics == "acoustic" else ("explosive", "fz", "fx")
        if source not in allowed:
            raise ValueError(f"source {source!r} not available for {physics} (use one of {allowed})")
        self.physics = physics
        self.layout = layout
        self.space_order = space_order
        self.dt = float(dt)
        self.nt = int(nt)
        self.vmax = float(vmax)
        self.f0 = float(f0)
        self.nrec = int(nrec)
        self.components = tuple(components)
        self.source = source
        self.nthreads = int(nthreads)
        self.pml_reflection = pml_reflection
        nx, nz = layout.shape
        self.image_capacity = nx * (space_order // 2 + 2) if physics == "acoustic" else 0
        self.build_seconds = 0.0  # lowering the equations to C (0 when loaded from the cache)
        self.compile_seconds = 0.0  # JIT compile, or load from Devito's JIT cache, and dlopen
        self.cache_load_seconds = 0.0
        self.cache_store_seconds = 0.0
        self.operator_seconds = 0.0  # Devito's reported run time, summed over shots
        self.last_operator_seconds = 0.0
        self.operator_source = "built"
        self.model_vmax: float | None = None
        self._operator: Operator | None = None
        self._run_arguments: RunArguments | None = None
        self._cache = cache
        self._cache_key = None
        if cache is not None:
            self._cache_key = cache.key(
                {
                    "physics": physics,
                    "layout": dataclasses.asdict(layout),
                    "space_order": space_order,
                    "nt": self.nt,
                    "nrec": self.nrec,
                    "components": list(self.components),
                    "source": source,
                    "language": self.language,
                    "pml_subdomains": bool(pml_subdomains),
                    "image_capacity": self.image_capacity,
                }
            )
            hit = cache.load(self._cache_key)
            if hit is not None:
                (self.fields, self._operator), self.cache_load_seconds = hit
                self.grid = self.fields.grid
                self._eqs = None
                self.operator_source = "cache"
                self.fields.allocate()
                self._set_pml()
                return
        self.grid = layout.devito_grid()
        widths = (layout.npml, layout.npml if layout.top == "absorbing" else 0) if pml_subdomains else None
        if physics == "acoustic":
            build, extra = acoustic_equations, {"vacuum_images": self.image_capacity}
        else:
            build, extra = elastic_equations, {"source": source}
        self.fields, self._eqs = build(
            self.grid,
            space_order,
            self.nt,
            self.nrec,
            self.components,
            layout.free_surface_row,
            pml_widths=widths,
            **extra,
        )
        self.fields.allocate()
        self._set_pml()

    # -- operator -------------------------------------------------------------------------
    @property
    def language(self) -> str:
        """Devito language of the generated code: ``C`` for one thread, else ``openmp``."""
        return "openmp" if self.nthreads > 1 else "C"

    @property
    def operator(self) -> Operator:
        """The Devito Operator: from the cache, or built and compiled on first use (then stored)."""
        if self._operator is None:
            start = time.perf_counter()
            op = Operator(self._eqs, language=self.language, name=f"{self.physics}_so{self.space_order}")
            self.build_seconds = time.perf_counter() - start
            start = time.perf_counter()
            op.cfunction  # noqa: B018 - JIT compile (or load from Devito's cache) and dlopen
            self.compile_seconds = time.perf_counter() - start
            self._operator = op
            if self._cache is not None:
                # prepared first, so that the entry carries what running needs and no more
                # (see OperatorCache.store)
                self._arguments()
                self.cache_store_seconds = self._cache.store(self._cache_key, (self.fields, op))
        return self._operator

    def _arguments(self) -> RunArguments:
        """The Operator's prepared arguments, the same for every shot and model of the solver."""
        if self._run_arguments is None:
            kwargs = {"time_m": 0, "time_M": self.nt - 1, "dt": np.float32(self.dt)}
            if self.nthreads > 1:
                kwargs["nthreads"] = self.nthreads
            self._run_arguments = RunArguments(self.operator, kwargs)
        return self._run_arguments

    def _set_pml(self) -> None:
        lay = self.layout
        nx, nz = lay.shape
        c = self.fields.coeffs
        z_lo = lay.npml if lay.top == "absorbing" else 0
        for axis, n, lo, hi in (("x", nx, lay.npml, lay.npml), ("z", nz, z_lo, lay.npml)):
            for loc, stag in (("i", False), ("h", True)):
                a, b = cpml_profile(n, lo, hi, lay.dx, self.dt, self.vmax, self.f0, stag, self.pml_reflection)
                write(c[f"pml_a{axis}{loc}"], a)
                write(c[f"pml_b{axis}{loc}"], b)

    # -- model ----------------------------------------------------------------------------
    def set_model(self, vp: np.ndarray, vs: np.ndarray | None, rho: np.ndarray) -> None:
        """Load a model given on the full grid ``(nx, nz)`` (see :meth:`GridLayout.pad`).

        Cells with ``vp <= 0`` or ``rho <= 0`` are vacuum (air): zero buoyancy and moduli.
        ``vs`` is ignored by the acoustic solver; ``vs = 0`` makes an elastic cell fluid.

        Raises
        ------
        ValueError
            Wrong shape, NaN, or a velocity above the solver's ``vmax`` (dt was fixed for it).
        """
        shape = self.layout.shape
        vs = np.zeros(shape) if vs is None else vs
        vp, rho, vs, air, vmax = validated_model(shape, self.vmax, vp, rho, vs)
        if self.physics == "elastic" and np.any(vs[~air] * math.sqrt(2) > vp[~air] * (1 + 1e-9)):
            raise ValueError("vs > vp / sqrt(2): negative lambda")
        self.model_vmax = vmax
        b = np.where(air, 0.0, 1.0 / np.where(air, 1.0, rho))
        rho_s = np.where(air, 0.0, rho)
        c2 = np.where(air, 0.0, vp**2)
        j0 = self.layout.free_surface_row
        c = self.fields.coeffs
        bx_arr, bz_arr = half_node_buoyancy(b)
        write(c["c2"], c2)
        if self.physics == "acoustic":
            write(c["bx"], bx_arr)
            write(c["bz"], bz_arr)
            kappa = rho_s * c2
            if j0 is not None:
                kappa[:, : j0 + 1] = 0.0
            # pressure release on the rock's own boundary nodes, as on the flat surface row
            # j0 (and as the elastic solver's free-surface nodes): the surface lies at the top
            # edge of the rock cells, where the driver measures source and receiver depths,
            # not one node out in the vacuum
            kappa[vacuum_boundary_nodes(air)] = 0.0
            write(c["K"], kappa)
            self._set_images(air)
            return
        mu = np.where(air, 0.0, rho_s * vs**2)
        lam = rho_s * c2 - 2.0 * mu
        l2m = lam + 2.0 * mu
        c11, c13, d13, d33 = l2m.copy(), lam.copy(), lam.copy(), l2m.copy()
        muxz = _harmonic4(mu)
        if j0 is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                surf = np.where(l2m[:, j0] > 0, 4.0 * mu[:, j0] * (lam[:, j0] + mu[:, j0]) / l2m[:, j0], 0.0)
            c11[:, j0] = surf
            c13[:, j0] = d13[:, j0] = d33[:, j0] = 0.0
            for arr in (c11, c13, d13, d33):
                arr[:, :j0] = 0.0
            muxz[:, :j0] = 0.0
            # SOFI2D-style: no velocity update above the surface (ghost velocities stay 0)
            bx_arr[:, :j0] = 0.0
            bz_arr[:, :j0] = 0.0
            fluid_top = np.repeat((mu[:, j0] <= 0)[:, None].astype(float), shape[1], axis=1)
            write(c["fsmask"], fluid_top)
        # staircase topography: a rock node under vacuum ("top") is a free-surface node like
        # row j0 (s_zz = 0, s_xx from dvx/dx alone, no v_z above it); a rock node beside
        # vacuum ("side") is its vertical counterpart (s_xx = 0, s_zz from dvz/dz alone, no
        # v_x beside it); a node that is both has s_xx = s_zz = 0. The shear-stress
        # derivative normal to the surface is doubled there (kxz, kzx: zero stresses in the
        # vacuum give half the value of odd stress images).
        rock = ~air
        top = np.zeros(shape, dtype=bool)
        top[:, 1:] = rock[:, 1:] & air[:, :-1]
        left = np.zeros(shape, dtype=bool)
        left[1:] = rock[1:] & air[:-1]
        right = np.zeros(shape, dtype=bool)
        right[:-1] = rock[:-1] & air[1:]
        side = left | right
        if j0 is not None:
            top[:, : j0 + 1] = False
            side[:, :j0] = False
        with np.errstate(divide="ignore", invalid="ignore"):
            surf = np.where(l2m > 0, 4.0 * mu * (lam + mu) / np.where(l2m > 0, l2m, 1.0), 0.0)
        only_top, only_side, corner = top & ~side, side & ~top, top & side
        c11[only_top] = surf[only_top]
        c13[only_top] = d13[only_top] = d33[only_top] = 0.0
        d33[only_side] = surf[only_side]
        c11[only_side] = c13[only_side] = d13[only_side] = 0.0
        c11[corner] = c13[corner] = d13[corner] = d33[corner] = 0.0
        bz_arr[:, :-1][top[:, 1:]] = 0.0
        bx_arr[right] = 0.0
        bx_arr[:-1][left[1:]] = 0.0
        kxz = np.ones(shape)
        kxz[top] = 2.0
        kxz[:-1][top[1:]] = 2.0
        kzx = np.ones(shape)
        kzx[side] = 2.0
        kzx[:, :-1][side[:, 1:]] = 2.0
        write(c["kxz"], kxz)
        write(c["kzx"], kzx)
        write(c["bx"], bx_arr)
        write(c["bz"], bz_arr)
        write(c["c11"], c11)
        write(c["c13"], c13)
        write(c["d13"], d13)
        write(c["d33"], d33)
        write(c["muxz"], muxz)

    def _set_images(self, air: np.ndarray) -> None:
        """Fill the acoustic image tables for the vacuum surfaces of a model."""
        top = self.layout.free_surface_row or 0
        entries = vacuum_image_entries(air, self.space_order, top)
        # unused entries copy a node onto itself: one that no entry writes, the deepest
        # node of the first column (bottom absorbing layer)
        idle = (0, air.shape[1] - 1)
        for name, rows in entries.items():
            if len(rows) > self.image_capacity:
                raise ValueError(f"{len(rows)} {name} image nodes exceed the solver's {self.image_capacity}")
            if len(rows) and ((rows[:, 0] == idle[0]) & (rows[:, 1] == idle[1])).any():
                raise ValueError("the grid's bottom-left node is vacuum under a surface")
            full = np.empty((self.image_capacity, 5), dtype=np.int64)
            full[:] = (idle[0], idle[1], idle[0], idle[1], 1)
            full[: len(rows)] = rows
            write(self.fields.images[name], full)
        self.image_nodes = {name: len(rows) for name, rows in entries.items()}

    # -- shots ----------------------------------------------------------------------------
    def source_signal(self, wavelet: np.ndarray) -> np.ndarray:
        """Samples fed to the source: ``W_{n+1/2} = dt sum_{k<=n} w_k`` (pressure/explosive,
        injected into a rate equation) or ``w_n`` (force)."""
        wavelet = np.asarray(wavelet, dtype=float)
        if wavelet.shape != (self.nt,):
            raise ValueError(f"wavelet has {wavelet.shape} samples, the solver {self.nt}")
        if self.source in ("pressure", "explosive"):
            return self.dt * np.cumsum(wavelet)
        return wavelet

    def shot(self, source_xz: Sequence[float], receivers_xz: np.ndarray, wavelet: np.ndarray) -> dict[str, np.ndarray]:
        """Run one shot on the current model.

        Parameters
        ----------
        source_xz : (float, float)
            Source position (x, depth) [m].
        receivers_xz : ndarray, shape (nrec, 2)
            Receiver positions (x, depth) [m].
        wavelet : ndarray, shape (nt,)
            Source time function at ``n dt``.

        Returns
        -------
        dict
            Component name -> traces ``(nrec, nt)`` (float64 copies).
        """
        if self.model_vmax is None:
            raise RuntimeError("set_model() first")
        rec_xz = np.asarray(receivers_xz, dtype=float).reshape(-1, 2)
        if rec_xz.shape[0] != self.nrec:
            raise ValueError(f"{rec_xz.shape[0]} receivers given, the solver was built for {self.nrec}")
        self._check_inside(np.vstack([np.asarray(source_xz, float).reshape(1, 2), rec_xz]))
        fs: FieldSet = self.fields
        fs.zero()
        write(fs.src.coordinates, np.asarray(source_xz, dtype=float).reshape(1, 2))
        write(fs.src, self.source_signal(wavelet)[:, None])
        for rec in fs.recs.values():
            write(rec.coordinates, rec_xz)
            write(rec, 0.0)
        self.last_operator_seconds = self._arguments().run()
        self.operator_seconds += self.last_operator_seconds
        out = {comp: np.array(rec.data, dtype=float).T.copy() for comp, rec in fs.recs.items()}
        for comp, arr in out.items():
            if not np.isfinite(arr).all():
                raise FloatingPointError(f"{comp} traces hold NaN/inf: unstable run")
        return out

    def _check_inside(self, pts: np.ndarray) -> None:
        lay = self.layout
        x_lo, d_lo = lay.x0, lay.depth0
        x_hi = lay.x0 + (lay.nx_roi - 1) * lay.dx
        d_hi = lay.depth0 + (lay.nz_roi - 1) * lay.dx
        tol = 1e-6 * lay.dx
        bad = (pts[:, 0] < x_lo - tol) | (pts[:, 0] > x_hi + tol) | (pts[:, 1] < d_lo - tol) | (pts[:, 1] > d_hi + tol)
        if bad.any():
            p = pts[np.argmax(bad)]
            raise ValueError(
                f"point (x={p[0]:g}, depth={p[1]:g}) m outside the region of interest "
                f"x in [{x_lo:g}, {x_hi:g}], depth in [{d_lo:g}, {d_hi:g}]"
            )

    @property
    def grid_points(self) -> int:
        """Number of grid nodes updated per time step (whole grid, layers included)."""
        nx, nz = self.layout.shape
        return nx * nz
