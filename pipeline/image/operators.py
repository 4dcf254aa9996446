"""Devito equations of acoustic reverse-time migration (second order in time, variable density).

Grid dimensions are ``(x, z)``, ``z`` the depth (positive down), as in :mod:`pipeline.seismic`.

Physics
-------
The modelled field ``u`` (pressure) solves, with ``K = rho c^2`` and ``b = 1/rho``::

    (1/K) (u_tt + d u_t) - div(b grad u) = q

``d`` being the damping of the absorbing layers (zero inside the region of interest). The
spatial operator is ``L u = D^-(b D^+ u)`` per axis, ``D^+`` Devito's staggered first
derivative from the nodes to the half nodes and ``D^-`` back, each of the scheme's space
order. ``D^- = -(D^+)^T``, so ``L`` is symmetric; without damping the scheme is the
staggered velocity-pressure leapfrog of the seismic stage with the velocity eliminated
(same stability limit and dispersion).

Time stepping (leapfrog, centred damping), for every step ``n``::

    A0 u[n+1] + A1 u[n] + A2 u[n-1] = q[n]
    A0 = (1/K)(1/dt^2 + d/(2 dt)),  A1 = -2/(K dt^2) - L,  A2 = (1/K)(1/dt^2 - d/(2 dt))

``A0`` and ``A2`` are diagonal and ``A1`` symmetric, so the transposed system is the same
recursion run backwards in time: the adjoint (receiver) wavefield ``v`` uses the same stencil
with ``v[n-1]`` in place of ``u[n+1]``. Sources and receivers are injected/interpolated with
the same bilinear weights (``P^T`` and ``P``), and the injection carries the weight
``1/A0`` at every node, so that forward and adjoint operators are exact transposes up to
rounding (verified by the adjoint test in ``tests/test_image.py``).

Boundaries: a flat free surface at row ``j0`` by the image method (``u = 0`` at ``j0``,
``u`` odd about it; the medium is mirrored about ``j0`` by
:meth:`pipeline.seismic.solver.GridLayout.pad`, so the folded operator stays symmetric);
vacuum (air) nodes are held at ``u = 0`` by a mask (a pressure-release surface on the
staircase of the first air nodes, a symmetric restriction of ``L``); absorbing layers are a
sponge ``d = d0 (s/L)^2`` with ``d0 = 3 v_max ln(1/R) / (2 L)`` (Cerjan-type damping of the
second-order equation).

Imaging
-------
The demigration operator (reflectivity modelling) ``A r = P_r M^{-1}(r u_s)`` scatters the
source wavefield ``u_s`` at every node in proportion to the reflectivity ``r``; its adjoint is
the zero-lag cross-correlation ``A^T d = sum_n u_s[n] v[n]`` of the source wavefield with the
adjoint wavefield ``v`` driven by the data: the imaging condition of reverse-time migration.
With the source wavefield stored every ``f``-th step, both sums run over those steps with
weight ``f dt``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from devito import ConditionalDimension, Eq, Function, Grid, SparseTimeFunction, TimeFunction

from pipeline.seismic.operators import absorbing_ramp

__all__ = [
    "RTMFields",
    "build_fields",
    "symmetric_laplacian",
    "sponge_profile",
    "wave_update",
    "forward_equations",
    "adjoint_equations",
    "demigration_equations",
]


def sponge_profile(n: int, n_lo: int, n_hi: int, h: float, vmax: float, reflection: float = 1e-3) -> np.ndarray:
    """Damping ``d`` [1/s] along one axis: ``d0 (s/L)^2`` inside the layers, 0 elsewhere.

    Parameters
    ----------
    n : int
        Nodes along the axis.
    n_lo, n_hi : int
        Layer widths in nodes at the low and high ends (0: no layer).
    h : float
        Grid spacing [m].
    vmax : float
        Largest velocity [m/s].
    reflection : float
        Target reflection coefficient R in ``d0 = 3 vmax ln(1/R) / (2 L)``.

    Returns
    -------
    ndarray, shape (n,)
        The damping profile.
    """
    s = absorbing_ramp(n, n_lo, n_hi)
    width = max(n_lo, n_hi, 1) * h
    d0 = 3.0 * vmax * np.log(1.0 / reflection) / (2.0 * width)
    return d0 * s**2


@dataclass
class RTMFields:
    """The Devito objects shared by the forward, adjoint and demigration operators."""

    grid: Grid
    space_order: int
    coeffs: dict = field(default_factory=dict)
    wavefields: dict = field(default_factory=dict)
    sparse: dict = field(default_factory=dict)
    images: dict = field(default_factory=dict)
    saved: TimeFunction | None = None

    def zero_wavefields(self) -> None:
        """Reset the time-stepped wavefields (before each shot)."""
        for f in self.wavefields.values():
            f.data_with_halo[:] = 0.0


def _function(grid: Grid, name: str, so: int = 1) -> Function:
    return Function(name=name, grid=grid, space_order=so)


def build_fields(grid: Grid, space_order: int, nt: int, nrec: int, factor: int) -> RTMFields:
    """Create the coefficient, wave, sparse and image functions of one migration setup.

    Parameters
    ----------
    grid : devito.Grid
        2D grid ``(x, z)``.
    space_order : int
        Order of each staggered first derivative (even).
    nt : int
        Time samples.
    nrec : int
        Receivers per shot.
    factor : int
        The source wavefield is stored every ``factor`` steps.

    Returns
    -------
    RTMFields
        Coefficients ``bx``, ``bz`` (buoyancy at the half nodes ``i + 1/2`` and ``j + 1/2``,
        stored on node ``i`` / ``j``), ``inj`` (``1/A0``), ``c1``/``c2`` (update weights of
        ``u[n]`` and ``u[n-1]``), ``mask`` (1 active, 0 vacuum); wavefields ``u`` (source),
        ``v`` (adjoint), ``du`` (scattered) and ``usave`` (source wavefield every
        ``factor`` steps); sparse ``src``, ``srca`` (adjoint at the source) and ``rec``;
        images ``image`` and ``illum``.
    """
    so = space_order
    fs = RTMFields(grid=grid, space_order=so)
    fs.coeffs = {name: _function(grid, name, so if name in ("bx", "bz") else 1) for name in _COEFFS}
    wave_so = 2 * so  # halo of so nodes: the nested D^-(b D^+ u) reaches so - 1 nodes
    fs.wavefields = {
        name: TimeFunction(name=name, grid=grid, time_order=2, space_order=wave_so) for name in ("u", "v", "du")
    }
    tsub = ConditionalDimension(name="tsub", parent=grid.time_dim, factor=factor)
    nsnap = (nt - 1) // factor + 1
    fs.saved = TimeFunction(name="usave", grid=grid, time_order=0, save=nsnap, time_dim=tsub, space_order=1)
    fs.sparse = {
        "src": SparseTimeFunction(name="src", grid=grid, npoint=1, nt=nt),
        "srca": SparseTimeFunction(name="srca", grid=grid, npoint=1, nt=nt),
        "rec": SparseTimeFunction(name="rec", grid=grid, npoint=nrec, nt=nt),
    }
    fs.images = {"image": _function(grid, "image"), "illum": _function(grid, "illum")}
    return fs


_COEFFS = ("bx", "bz", "inj", "c1", "c2", "mask")


def symmetric_laplacian(u: TimeFunction, bx: Function, bz: Function, so: int):
    """``D^-(b D^+ u)`` summed over x and z.

    ``bx`` (``bz``) holds on node ``i`` the buoyancy of the half node ``i + 1/2``: Devito
    evaluates a node function at ``x + h/2`` on node ``x`` (checked against an explicit
    construction in the tests).
    """
    x, z = u.grid.dimensions
    hx, hz = x.spacing, z.spacing
    lx = (bx * u.dx(x0=x + hx / 2, fd_order=so)).dx(x0=x - hx / 2, fd_order=so)
    lz = (bz * u.dz(x0=z + hz / 2, fd_order=so)).dz(x0=z - hz / 2, fd_order=so)
    return lx + lz


def _free_surface(w, backward: bool, j0: int | None, rows: int) -> list:
    """Image method about row ``j0`` on ``w[n+1]`` (``w[n-1]`` if backward): zero there, odd above."""
    if j0 is None:
        return []
    x, z = w.grid.dimensions
    t = w.grid.stepping_dim
    shift = -1 if backward else 1
    eqs = [Eq(w[t + shift, x, j0], 0.0)]
    eqs += [Eq(w[t + shift, x, j0 - k], -w[t + shift, x, j0 + k]) for k in range(1, rows + 1)]
    return eqs


def wave_update(w: TimeFunction, fs: RTMFields, backward: bool = False, source=0) -> Eq:
    """The leapfrog update of ``w`` (forward: ``w[n+1]``; backward: ``w[n-1]``), masked.

    ``w_new = mask (c1 w[n] + c2 w_old + inj (L w[n] + source))`` with ``c1 = 2/(1 + d dt/2)``,
    ``c2 = -(1 - d dt/2)/(1 + d dt/2)``, ``inj = 1/A0 = K dt^2/(1 + d dt/2)``.
    """
    c = fs.coeffs
    so = fs.space_order
    new, old = (w.backward, w.forward) if backward else (w.forward, w.backward)
    lap = symmetric_laplacian(w, c["bx"], c["bz"], so)
    return Eq(new, c["mask"] * (c["c1"] * w + c["c2"] * old + c["inj"] * (lap + source)))


def forward_equations(fs: RTMFields, free_surface_row: int | None, record: bool = False) -> list:
    """Source wavefield: update, source injection, free surface, storage and illumination.

    ``usave[n / f] = u[n]`` every ``f``-th step; ``illum += f dt u[n]^2`` on the same steps
    (the source illumination of the compensation). ``record`` adds the receivers
    (``rec = P u[n]``; the forward modelling operator of the adjoint test).
    """
    u = fs.wavefields["u"]
    c = fs.coeffs
    src, rec = fs.sparse["src"], fs.sparse["rec"]
    dt = fs.grid.stepping_dim.spacing
    factor = fs.saved.indices[0].factor
    eqs = [wave_update(u, fs)]
    eqs += src.inject(field=u.forward, expr=src * c["inj"] * c["mask"])
    eqs += _free_surface(u, False, free_surface_row, fs.space_order)
    eqs += [Eq(fs.saved, u)]
    illum = fs.images["illum"]
    eqs += [Eq(illum, illum + c["mask"] * factor * dt * fs.saved * fs.saved, implicit_dims=(fs.saved.indices[0],))]
    if record:
        eqs += rec.interpolate(expr=u)
    return eqs


def adjoint_equations(fs: RTMFields, free_surface_row: int | None, image: bool = True) -> list:
    """Adjoint (receiver) wavefield run backwards, with the imaging condition.

    ``v[n-1]`` from ``v[n]``, ``v[n+1]`` and the data ``rec[n]`` injected with ``1/A0``;
    ``image += mask f dt usave * v[n]`` on the stored steps (zero-lag cross-correlation, on
    the nodes the wavefield is solved for: not in vacuum nor in the image rows);
    ``srca = P_s v[n]`` (the adjoint of the forward modelling operator).
    """
    v = fs.wavefields["v"]
    c = fs.coeffs
    rec, srca = fs.sparse["rec"], fs.sparse["srca"]
    dt = fs.grid.stepping_dim.spacing
    factor = fs.saved.indices[0].factor
    eqs = [wave_update(v, fs, backward=True)]
    eqs += rec.inject(field=v.backward, expr=rec * c["inj"] * c["mask"])
    eqs += _free_surface(v, True, free_surface_row, fs.space_order)
    if image:
        img = fs.images["image"]
        eqs += [Eq(img, img + c["mask"] * factor * dt * fs.saved * v, implicit_dims=(fs.saved.indices[0],))]
    eqs += srca.interpolate(expr=v)
    return eqs


def demigration_equations(fs: RTMFields, free_surface_row: int | None) -> list:
    """Scattered wavefield of a reflectivity ``r`` (``image`` holds r): ``A r = P_r M^{-1}(r u_s)``.

    The secondary source ``f dt r usave`` acts on the stored steps, so that this operator is
    the exact transpose of the imaging condition of :func:`adjoint_equations`.
    """
    du = fs.wavefields["du"]
    rec = fs.sparse["rec"]
    dt = fs.grid.stepping_dim.spacing
    factor = fs.saved.indices[0].factor
    refl = fs.images["image"]
    eqs = [wave_update(du, fs)]
    scatter = fs.coeffs["inj"] * fs.coeffs["mask"] * factor * dt * refl * fs.saved
    # on the stored steps only: the conditional dimension of usave guards this update
    eqs += [Eq(du.forward, du.forward + scatter, implicit_dims=(fs.saved.indices[0],))]
    eqs += _free_surface(du, False, free_surface_row, fs.space_order)
    eqs += rec.interpolate(expr=du)
    return eqs
