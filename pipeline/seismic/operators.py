"""Devito equations of the 2D acoustic and elastic solvers (staggered grid, leapfrog in time).

Grid dimensions are ``(x, z)`` with ``z`` the depth, positive down. Pressure/normal stresses
live on the nodes, ``v_x`` at ``(x + h/2, z)``, ``v_z`` at ``(x, z + h/2)``, ``s_xz`` at
``(x + h/2, z + h/2)`` (Virieux 1986; Devito's staggering convention). Material coefficients
are stored already averaged at the location where they are used, so Devito never averages.

Physics
-------
Acoustic, variable density (first-order velocity-pressure form)::

    v_t = -b grad p                 b = 1/mean(rho) at the velocity nodes
    p_t = -K div v + c^2 W(t) delta  K = rho c^2,  W = int w dt

which in a homogeneous medium is ``(1/c^2) p_tt - lap p = w delta``.

Elastic, isotropic (velocity-stress)::

    v_t = b div sigma (+ b F delta for a force source)
    sxx_t = (lam + 2 mu) dvx/dx + lam dvz/dz  (- vp^2 W delta for an explosive source)
    szz_t = lam dvx/dx + (lam + 2 mu) dvz/dz  (- vp^2 W delta)
    sxz_t = mu_xz (dvx/dz + dvz/dx)          mu_xz: harmonic mean of the 4 nodes' mu

Fluid cells (mu = 0) need nothing special; vacuum (air) cells have b = lam = mu = 0, and a
velocity node next to vacuum takes the buoyancy of its non-vacuum neighbour. Staircase
topography (elastic): a rock node under vacuum is treated like the flat free-surface row
(``s_zz = 0``, ``s_xx`` from ``dvx/dx`` alone, no ``v_z`` above it) and the ``d s_xz/dz``
term of its ``v_x`` is doubled (``kxz = 2``: with zero stresses in the vacuum the staggered
stencil gives exactly half of its value with odd stress images); a rock node beside vacuum
likewise (``s_xx = 0``, ``s_zz`` from ``dvz/dz``, no ``v_x`` beside it, ``kzx = 2`` on
``d s_xz/dx`` of ``v_z``); a node that is both has ``s_xx = s_zz = 0``.

Boundaries
----------
Absorbing: convolutional PML (C-PML, Komatitsch & Martin 2007) with kappa = 1: each
spatial derivative ``d_x f`` becomes ``d_x f + psi`` with the memory variable
``psi <- b_x psi + a_x d_x f``; profiles ``d = d0 (s/L)^2``,
``d0 = -3 v_max ln(R) / (2 L)``, ``alpha = pi f0 (1 - s/L)``.

Free surface (flat, at the grid row ``j0``, depth 0): image method. Acoustic: ``p = 0`` at
``j0``, ``p`` odd and ``v_z`` even about ``j0``. Elastic: stress imaging (Levander 1988):
``s_zz = 0`` at ``j0``, ``s_zz`` and ``s_xz`` odd about it, velocities above computed from the
imaged stresses, and at ``j0`` itself ``s_xx`` from ``4 mu (lam + mu)/(lam + 2 mu) dvx/dx``
(the exact consequence of ``s_zz = 0``).

Surface under vacuum (acoustic): the medium's nodes next to vacuum are pressure-release
nodes (``K = 0``, so ``p = 0``: the surface lies on the rock's top node, as the flat
surface's row ``j0``), and where a column is open to the sky the flat image method is
applied to it through image tables (``p`` odd and ``v_z`` even about the column's first rock
node; Devito indirect indexing): a flat surface under air then gives the flat free
surface's wavefield, not the lower-order one of the vacuum's zero extension.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from devito import (
    Dimension,
    Eq,
    Function,
    Grid,
    SparseTimeFunction,
    SubDomain,
    TensorTimeFunction,
    TimeFunction,
    VectorTimeFunction,
)

__all__ = [
    "FieldSet",
    "absorbing_ramp",
    "cpml_profile",
    "staggered_weight_sum",
    "acoustic_equations",
    "elastic_equations",
]


def staggered_weight_sum(space_order: int) -> float:
    """Sum of the absolute weights of Devito's staggered first-derivative stencil.

    Parameters
    ----------
    space_order : int
        Even stencil order.

    Returns
    -------
    float
        ``sum |c_m|`` for ``d f/dx ~ sum c_m (f(x + (m - 1/2) h) - f(x - (m - 1/2) h)) / h``;
        the leapfrog scheme is stable for ``v_max dt / h <= 1 / (sqrt(2) sum |c_m|)``.
    """
    from sympy import Rational, finite_diff_weights

    half = space_order // 2
    pts = [Rational(2 * m - 1, 2) for m in range(1, half + 1)]
    pts = [-p for p in reversed(pts)] + pts
    weights = finite_diff_weights(1, pts, 0)[1][-1]
    return float(sum(abs(float(w)) for w in weights)) / 2.0


def absorbing_ramp(n: int, n_lo: int, n_hi: int, staggered: bool = False) -> np.ndarray:
    """Normalized depth ``s`` into the absorbing layers along one axis: 0 inside, 1 at the edge.

    Parameters
    ----------
    n : int
        Number of nodes along the axis.
    n_lo, n_hi : int
        Layer widths in nodes at the low and high ends (0: no layer).
    staggered : bool
        Evaluate at ``i + 1/2`` instead of ``i``.

    Returns
    -------
    ndarray, shape (n,)
        ``s`` in [0, 1], linear across each layer.
    """
    pos = np.arange(n, dtype=float) + (0.5 if staggered else 0.0)
    s = np.zeros(n)
    if n_lo > 0:
        s = np.maximum(s, (n_lo - pos) / n_lo)
    if n_hi > 0:
        s = np.maximum(s, (pos - (n - 1 - n_hi)) / n_hi)
    return np.clip(s, 0.0, 1.0)


def cpml_profile(
    n: int,
    n_lo: int,
    n_hi: int,
    h: float,
    dt: float,
    vmax: float,
    f0: float,
    staggered: bool,
    reflection: float = 1e-4,
) -> tuple[np.ndarray, np.ndarray]:
    """C-PML coefficients ``(a, b)`` along one axis.

    Parameters
    ----------
    n : int
        Number of nodes along the axis.
    n_lo, n_hi : int
        Layer widths in nodes at the low and high ends (0: no layer).
    h, dt : float
        Grid spacing [m], time step [s].
    vmax : float
        Velocity used for the damping amplitude [m/s].
    f0 : float
        Peak frequency [Hz] (``alpha_max = pi f0``).
    staggered : bool
        Evaluate at ``i + 1/2`` instead of ``i``.
    reflection : float
        Theoretical normal-incidence reflection coefficient R.

    Returns
    -------
    a, b : ndarray
        ``psi <- b psi + a df``; both zero outside the layers.
    """
    s = absorbing_ramp(n, n_lo, n_hi, staggered)
    a = np.zeros(n)
    b = np.zeros(n)
    inside = s > 0
    if inside.any():
        width = max(n_lo, n_hi) * h
        d0 = -3.0 * vmax * np.log(reflection) / (2.0 * width)
        d = d0 * s[inside] ** 2
        alpha = np.pi * f0 * (1.0 - s[inside])
        b[inside] = np.exp(-(d + alpha) * dt)
        a[inside] = d * (b[inside] - 1.0) / (d + alpha)
    return a, b


@dataclass
class FieldSet:
    """The Devito objects of one solver configuration (fields, coefficients, sparse points)."""

    grid: Grid
    physics: str
    fields: dict = field(default_factory=dict)
    coeffs: dict = field(default_factory=dict)
    memory: dict = field(default_factory=dict)
    src: SparseTimeFunction | None = None
    recs: dict = field(default_factory=dict)
    images: dict = field(default_factory=dict)

    def zero(self) -> None:
        """Reset wavefields and PML memory variables to zero (before each shot)."""
        for f in list(self.fields.values()) + list(self.memory.values()):
            f.data_with_halo.fill(0)  # NumPy's fill: Devito's indexing is for MPI decompositions

    def functions(self) -> list:
        """Every Devito Function of the set: fields, coefficients, memory variables, image
        tables, and the sparse points with their coordinates."""
        sparse = [s for s in (self.src, *self.recs.values()) if s is not None]
        return [
            *self.fields.values(),
            *self.coeffs.values(),
            *self.memory.values(),
            *self.images.values(),
            *sparse,
            *(s.coordinates for s in sparse),
        ]

    def allocate(self) -> None:
        """Allocate every Function's data, zero-filled, halos included.

        Devito allocates a Function's data on first use without clearing it; the solver
        writes every coefficient, profile, table and sparse value a run reads, and zeroes
        the wavefields before each shot, so what stays of the allocation is what no write
        reaches (halos of the coefficients, a mask a model leaves alone): zero, in a set
        just built as in one loaded from the operator cache (whose entries carry no data).
        """
        for f in self.functions():
            if getattr(f, "_data", False) is None and callable(getattr(f, "_create_data", None)):
                # Devito's allocation without the sweep of SymPy's and Devito's caches that
                # its first data access makes for every Function (a quarter of the cached
                # solver's set-up on the default scene; nothing is garbage here), and the
                # whole buffer (halo and padding) zeroed without Devito's indexing
                f._create_data()
                f._data.fill(0)
            else:
                f.data_with_halo.fill(0)


def _coef(grid: Grid, name: str, staggered) -> Function:
    return Function(name=name, grid=grid, staggered=staggered, space_order=2)


def _mem(grid: Grid, name: str, staggered, so: int) -> Function:
    return Function(name=name, grid=grid, staggered=staggered, space_order=so)


def _pml_coefficients(grid: Grid) -> dict:
    """1D C-PML profiles ``pml_{a,b}{x,z}{i,h}`` (integer / half-node positions)."""
    x, z = grid.dimensions
    out = {}
    for axis, dim, n in (("x", x, grid.shape[0]), ("z", z, grid.shape[1])):
        for loc in ("i", "h"):
            for kind in ("a", "b"):
                name = f"pml_{kind}{axis}{loc}"
                stag = dim if loc == "h" else None
                out[name] = Function(name=name, grid=grid, dimensions=(dim,), shape=(n,), staggered=stag, space_order=0)
    return out


#: Columns of an image table (:func:`_image_table`): destination node, source node, sign.
IMAGE_COLUMNS = ("dx", "dz", "sx", "sz", "sign")


def _image_table(grid: Grid, field_name: str, capacity: int) -> Function:
    """An image table, one row per entry ``f[dx, dz] = sign * f[sx, sz]`` (:data:`IMAGE_COLUMNS`).

    One integer Function of shape ``(capacity, 5)``, not one per column: each Function is a
    Devito object that the on-disk operator cache rebuilds and every run's arguments
    process. The sign (-1, 0 or 1) is exact as an integer; the product with the float
    field is the float product.
    """
    n = Dimension(name=f"n_{field_name}img")
    column = Dimension(name=f"c_{field_name}img")
    shape = (capacity, len(IMAGE_COLUMNS))
    return Function(name=f"img_{field_name}", dimensions=(n, column), shape=shape, dtype=np.int32, space_order=0)


def _image_eqs(fld, t, table: Function) -> list:
    n = table.dimensions[0]
    dx, dz, sx, sz, sign = (table[n, k] for k in range(len(IMAGE_COLUMNS)))
    return [Eq(fld[t + 1, dx, dz], sign * fld[t + 1, sx, sz])]


def _sparse(grid: Grid, name: str, npoint: int, nt: int) -> SparseTimeFunction:
    return SparseTimeFunction(name=name, grid=grid, npoint=npoint, nt=nt)


class _Region(SubDomain):
    """A rectangular part of the grid: per axis None (all), ('left', n), ('right', n) or
    ('middle', n_lo, n_hi)."""

    def __init__(self, name: str, spec: tuple, grid: Grid) -> None:
        self.name = name
        self._spec = spec
        super().__init__(grid=grid)

    def define(self, dimensions):
        return {d: (d if sp is None else sp) for d, sp in zip(dimensions, self._spec, strict=True)}


def pml_regions(grid: Grid, pml_widths: tuple[int, int] | None) -> list[tuple[SubDomain | None, bool]]:
    """Split the grid into the interior (no C-PML memory variables) and the absorbing strips.

    Parameters
    ----------
    grid : devito.Grid
        The grid.
    pml_widths : (int, int) or None
        Layer width in nodes on the sides and bottom, and at the top (0: free surface). None
        gives one region, the whole grid, with memory variables everywhere.

    Returns
    -------
    list of (SubDomain or None, bool)
        Regions and whether their updates carry the C-PML terms.
    """
    if pml_widths is None:
        return [(None, True)]
    n, ntop = pml_widths
    if n == 0 and ntop == 0:
        return [(None, False)]
    # the high-side strips are one node wider: the half-node profile of node n - 1 - width
    # (at n - 1/2 - width) is already inside the layer
    mid_x = ("middle", n, n + 1)
    regions = [
        (_Region("interior", (mid_x, ("middle", ntop, n + 1)), grid), False),
        (_Region("pml_left", (("left", n), None), grid), True),
        (_Region("pml_right", (("right", n + 1), None), grid), True),
        (_Region("pml_bottom", (mid_x, ("right", n + 1)), grid), True),
    ]
    if ntop:
        regions.append((_Region("pml_top", (mid_x, ("left", ntop)), grid), True))
    return regions


def _regional(regions, psis, update) -> list:
    """Equations of one update over every region: memory variables only in the layers.

    ``psis``: (psi, b, a, derivative) tuples; ``update(with_pml)`` -> list of (lhs, rhs).
    """
    eqs = []
    for sd, pml in regions:
        if pml:
            eqs += [Eq(psi, b * psi + a * d, subdomain=sd) for psi, b, a, d in psis]
        eqs += [Eq(lhs, rhs, subdomain=sd) for lhs, rhs in update(pml)]
    return eqs


def acoustic_equations(
    grid: Grid,
    space_order: int,
    nt: int,
    nrec: int,
    components: tuple[str, ...],
    free_surface_row: int | None,
    pml_widths: tuple[int, int] | None = None,
    vacuum_images: int = 0,
) -> tuple[FieldSet, list]:
    """Build the acoustic variable-density fields and update equations.

    Parameters
    ----------
    grid : devito.Grid
        2D grid with dimensions ``(x, z)``, z down.
    space_order : int
        Spatial order of the staggered stencils.
    nt : int
        Number of time samples of the source and receivers.
    nrec : int
        Number of receivers.
    components : tuple of str
        Recorded components among ``pressure``, ``vx``, ``vz``.
    free_surface_row : int or None
        Grid row of the flat free surface (image method), or None (top absorbing).
    pml_widths : (int, int) or None
        C-PML widths in nodes (sides/bottom, top) for :func:`pml_regions`; None: memory
        variables over the whole grid.
    vacuum_images : int
        Capacity of the image tables of surfaces under vacuum (0: none). After each
        velocity update ``vz[dst] = sign * vz[src]`` and after each pressure update
        ``p[dst] = sign * p[src]`` for every entry of ``fieldset.images['vz']`` and
        ``fieldset.images['p']`` (integer node indices ``dx, dz, sx, sz`` and ``sign``):
        the image method of the flat surface applied column by column to a surface under
        vacuum (entries that are not needed copy a node onto itself). Each table is one
        integer Function of shape ``(vacuum_images, 5)`` (:data:`IMAGE_COLUMNS`).

    Returns
    -------
    fieldset : FieldSet
        Fields, coefficients (``K``, ``bx``, ``bz``, ``c2`` and the C-PML ``pml_*``), the
        source (``src``: data is ``W_{n+1/2}``), receivers and the image tables.
    equations : list
        Equations for :class:`devito.Operator`, in execution order.
    """
    x, z = grid.dimensions
    t = grid.stepping_dim
    so = space_order
    hx, hz = x.spacing, z.spacing
    dt = grid.stepping_dim.spacing
    p = TimeFunction(name="p", grid=grid, space_order=so, time_order=1)
    v = VectorTimeFunction(name="v", grid=grid, space_order=so, time_order=1)
    vx, vz = v[0], v[1]
    fs = FieldSet(grid=grid, physics="acoustic")
    fs.fields = {"p": p, "vx": vx, "vz": vz}
    fs.coeffs = {
        "K": _coef(grid, "K", None),
        "c2": _coef(grid, "c2", None),
        "bx": _coef(grid, "bx", x),
        "bz": _coef(grid, "bz", z),
        **_pml_coefficients(grid),
    }
    c = fs.coeffs
    fs.memory = {
        "psi_px": _mem(grid, "psi_px", x, so),
        "psi_pz": _mem(grid, "psi_pz", z, so),
        "psi_vx": _mem(grid, "psi_vx", None, so),
        "psi_vz": _mem(grid, "psi_vz", None, so),
    }
    m = fs.memory
    dpx = p.dx(x0=x + hx / 2)
    dpz = p.dz(x0=z + hz / 2)
    regions = pml_regions(grid, pml_widths)

    def velocity(pml: bool) -> list:
        px, pz = (m["psi_px"], m["psi_pz"]) if pml else (0, 0)
        return [(vx.forward, vx - dt * c["bx"] * (dpx + px)), (vz.forward, vz - dt * c["bz"] * (dpz + pz))]

    eqs = _regional(
        regions,
        [(m["psi_px"], c["pml_bxh"], c["pml_axh"], dpx), (m["psi_pz"], c["pml_bzh"], c["pml_azh"], dpz)],
        velocity,
    )
    if free_surface_row is not None:
        j0 = free_surface_row
        eqs += [Eq(vz[t + 1, x, j0 - 1 - k], vz[t + 1, x, j0 + k]) for k in range(so // 2 + 1)]
    if vacuum_images:
        fs.images = {"vz": _image_table(grid, "vz", vacuum_images), "p": _image_table(grid, "p", vacuum_images)}
        eqs += _image_eqs(vz, t, fs.images["vz"])
    dvx = vx.forward.dx(x0=x)
    dvz = vz.forward.dz(x0=z)

    def pressure(pml: bool) -> list:
        qx, qz = (m["psi_vx"], m["psi_vz"]) if pml else (0, 0)
        return [(p.forward, p - dt * c["K"] * (dvx + qx + dvz + qz))]

    eqs += _regional(
        regions,
        [(m["psi_vx"], c["pml_bxi"], c["pml_axi"], dvx), (m["psi_vz"], c["pml_bzi"], c["pml_azi"], dvz)],
        pressure,
    )
    fs.src = _sparse(grid, "src", 1, nt)
    eqs += fs.src.inject(field=p.forward, expr=fs.src * dt * c["c2"] / (hx * hz))
    if free_surface_row is not None:
        j0 = free_surface_row
        eqs += [Eq(p[t + 1, x, j0], 0.0)]
        eqs += [Eq(p[t + 1, x, j0 - k], -p[t + 1, x, j0 + k]) for k in range(1, so // 2 + 2)]
    if vacuum_images:
        eqs += _image_eqs(p, t, fs.images["p"])
    exprs = {"pressure": p, "vx": 0.5 * (vx + vx.forward), "vz": 0.5 * (vz + vz.forward)}
    for comp in components:
        rec = _sparse(grid, f"rec_{comp}", nrec, nt)
        fs.recs[comp] = rec
        eqs += rec.interpolate(expr=exprs[comp])
    return fs, eqs


def elastic_equations(
    grid: Grid,
    space_order: int,
    nt: int,
    nrec: int,
    components: tuple[str, ...],
    free_surface_row: int | None,
    source: str = "explosive",
    pml_widths: tuple[int, int] | None = None,
) -> tuple[FieldSet, list]:
    """Build the isotropic elastic velocity-stress fields and update equations.

    Parameters
    ----------
    grid : devito.Grid
        2D grid with dimensions ``(x, z)``, z down.
    space_order : int
        Spatial order of the staggered stencils.
    nt : int
        Number of time samples of the source and receivers.
    nrec : int
        Number of receivers.
    components : tuple of str
        Recorded components among ``pressure`` (``-(sxx + szz)/2``), ``vx``, ``vz``.
    free_surface_row : int or None
        Grid row of the flat free surface (stress imaging), or None (top absorbing).
    source : str
        ``explosive`` (into ``sxx`` and ``szz``; data ``W_{n+1/2}``), ``fz`` or ``fx``
        (point force; data ``F(t_n)``).
    pml_widths : (int, int) or None
        C-PML widths in nodes (sides/bottom, top) for :func:`pml_regions`; None: memory
        variables over the whole grid.

    Returns
    -------
    fieldset : FieldSet
        Fields, coefficients (``c11``, ``c13``, ``c33`` for ``sxx``; ``d13``, ``d33`` for
        ``szz``; ``muxz``; ``bx``, ``bz``; ``c2`` = vp^2; C-PML ``pml_*``), source, receivers.
    equations : list
        Equations for :class:`devito.Operator`, in execution order.
    """
    x, z = grid.dimensions
    t = grid.stepping_dim
    so = space_order
    hx, hz = x.spacing, z.spacing
    dt = grid.stepping_dim.spacing
    v = VectorTimeFunction(name="v", grid=grid, space_order=so, time_order=1)
    tau = TensorTimeFunction(name="tau", grid=grid, space_order=so, time_order=1, symmetric=True)
    vx, vz = v[0], v[1]
    txx, tzz, txz = tau[0, 0], tau[1, 1], tau[0, 1]
    fs = FieldSet(grid=grid, physics="elastic")
    fs.fields = {"vx": vx, "vz": vz, "txx": txx, "tzz": tzz, "txz": txz}
    fs.coeffs = {
        "c11": _coef(grid, "c11", None),
        "c13": _coef(grid, "c13", None),
        "d13": _coef(grid, "d13", None),
        "d33": _coef(grid, "d33", None),
        "c2": _coef(grid, "c2", None),
        "muxz": _coef(grid, "muxz", (x, z)),
        "fsmask": _coef(grid, "fsmask", None),
        "kxz": _coef(grid, "kxz", x),
        "kzx": _coef(grid, "kzx", z),
        "bx": _coef(grid, "bx", x),
        "bz": _coef(grid, "bz", z),
        **_pml_coefficients(grid),
    }
    c = fs.coeffs
    mem_specs = {
        "psi_xx_x": x,
        "psi_xz_z": x,  # at vx nodes
        "psi_xz_x": z,
        "psi_zz_z": z,  # at vz nodes
        "psi_vx_x": None,
        "psi_vz_z": None,  # at normal-stress nodes
        "psi_vx_z": (x, z),
        "psi_vz_x": (x, z),  # at shear-stress nodes
    }
    fs.memory = {k: _mem(grid, k, s, so) for k, s in mem_specs.items()}
    m = fs.memory
    d_txx_x = txx.dx(x0=x + hx / 2)
    d_txz_z = txz.dz(x0=z)
    d_txz_x = txz.dx(x0=x)
    d_tzz_z = tzz.dz(x0=z + hz / 2)
    regions = pml_regions(grid, pml_widths)

    def velocity(pml: bool) -> list:
        q = {k: (m[k] if pml else 0) for k in ("psi_xx_x", "psi_xz_z", "psi_xz_x", "psi_zz_z")}
        return [
            (vx.forward, vx + dt * c["bx"] * (d_txx_x + q["psi_xx_x"] + c["kxz"] * d_txz_z + q["psi_xz_z"])),
            (vz.forward, vz + dt * c["bz"] * (c["kzx"] * d_txz_x + q["psi_xz_x"] + d_tzz_z + q["psi_zz_z"])),
        ]

    eqs = _regional(
        regions,
        [
            (m["psi_xx_x"], c["pml_bxh"], c["pml_axh"], d_txx_x),
            (m["psi_xz_z"], c["pml_bzi"], c["pml_azi"], d_txz_z),
            (m["psi_xz_x"], c["pml_bxi"], c["pml_axi"], d_txz_x),
            (m["psi_zz_z"], c["pml_bzh"], c["pml_azh"], d_tzz_z),
        ],
        velocity,
    )
    fs.src = _sparse(grid, "src", 1, nt)
    if source == "fz":
        eqs += fs.src.inject(field=vz.forward, expr=fs.src * dt * c["bz"] / (hx * hz))
    elif source == "fx":
        eqs += fs.src.inject(field=vx.forward, expr=fs.src * dt * c["bx"] / (hx * hz))
    if free_surface_row is not None:
        # fluid columns at the surface (fsmask = 1): v_z even about the surface, as in the
        # acoustic image method; solid columns: no velocity above the surface (SOFI2D)
        j0 = free_surface_row
        eqs += [Eq(vz[t + 1, x, j0 - 1 - k], c["fsmask"][x, j0] * vz[t + 1, x, j0 + k]) for k in range(so // 2 + 1)]
    d_vx_x = vx.forward.dx(x0=x)
    d_vz_z = vz.forward.dz(x0=z)
    d_vx_z = vx.forward.dz(x0=z + hz / 2)
    d_vz_x = vz.forward.dx(x0=x + hx / 2)

    def stress(pml: bool) -> list:
        q = {k: (m[k] if pml else 0) for k in ("psi_vx_x", "psi_vz_z", "psi_vx_z", "psi_vz_x")}
        exx = d_vx_x + q["psi_vx_x"]
        ezz = d_vz_z + q["psi_vz_z"]
        return [
            (txx.forward, txx + dt * (c["c11"] * exx + c["c13"] * ezz)),
            (tzz.forward, tzz + dt * (c["d13"] * exx + c["d33"] * ezz)),
            (txz.forward, txz + dt * c["muxz"] * (d_vx_z + q["psi_vx_z"] + d_vz_x + q["psi_vz_x"])),
        ]

    eqs += _regional(
        regions,
        [
            (m["psi_vx_x"], c["pml_bxi"], c["pml_axi"], d_vx_x),
            (m["psi_vz_z"], c["pml_bzi"], c["pml_azi"], d_vz_z),
            (m["psi_vx_z"], c["pml_bzh"], c["pml_azh"], d_vx_z),
            (m["psi_vz_x"], c["pml_bxh"], c["pml_axh"], d_vz_x),
        ],
        stress,
    )
    if source == "explosive":
        amp = -fs.src * dt * c["c2"] / (hx * hz)
        eqs += fs.src.inject(field=txx.forward, expr=amp)
        eqs += fs.src.inject(field=tzz.forward, expr=amp)
    if free_surface_row is not None:
        j0 = free_surface_row
        eqs += [Eq(tzz[t + 1, x, j0], 0.0)]
        eqs += [Eq(tzz[t + 1, x, j0 - k], -tzz[t + 1, x, j0 + k]) for k in range(1, j0 + 1)]
        eqs += [Eq(txz[t + 1, x, j0 - 1 - k], -txz[t + 1, x, j0 + k]) for k in range(j0)]
    exprs = {
        "pressure": -0.5 * (txx + tzz),
        "vx": 0.5 * (vx + vx.forward),
        "vz": 0.5 * (vz + vz.forward),
    }
    for comp in components:
        rec = _sparse(grid, f"rec_{comp}", nrec, nt)
        fs.recs[comp] = rec
        eqs += rec.interpolate(expr=exprs[comp])
    return fs, eqs
