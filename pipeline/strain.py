"""Per-particle finite strain and exact disc-on-grid area weights (kernels of stage ``grid``).

These are pure, vectorised numpy / scipy functions with no I/O; :mod:`pipeline.grid` is the
orchestration that reads ``dem.nc`` and writes ``strain.nc``.

Per-particle strain (O'Sullivan, Bray and Li 2003, best-fit local deformation gradient)
-----------------------------------------------------------------------------------------
For particle ``i`` with reference (throw 0) neighbourhood ``N(i)`` the relative reference
vectors are ``dX_j = X_j - X_i`` and the current ones ``dx_j = x_j - x_i``. The deformation
gradient ``F`` minimising ``sum_j |dx_j - F dX_j|^2`` is::

    F = B A^-1,   A = sum_j dX_j dX_j^T,   B = sum_j dx_j dX_j^T.

Any affine motion ``x = F0 X + c`` is recovered exactly (up to rounding): ``B = F0 A``.

Neighbourhood: the reference neighbours ``j != i`` with ``|X_j - X_i| <= factor (R_i + R_j)``
(default ``factor = 1.2``: the contacts of the settled packing plus near-contacts). All
neighbours inside the cut-off are found (the k-nearest query is widened until no row
saturates), so the result does not depend on particle order.

Quality flags (``FLAG_*``): a neighbourhood with fewer than ``min_neighbours`` (default 3)
neighbours, or whose second-moment tensor ``A`` is nearly singular (collinear neighbours:
``lambda_min / lambda_max < min_isotropy``, default 0.05), gives NaN strain at every
throw; a fit with ``det F <= 0`` (inverted neighbourhood) gives NaN at that throw.

Derived strains: ``eps_v = det F - 1`` (relative volumetric strain, the paper's quantity);
Green-Lagrange ``E = (F^T F - I) / 2`` and the maximum shear strain
``gamma_max = sqrt(((E_xx - E_zz) / 2)^2 + E_xz^2) = (E_1 - E_2) / 2`` (the radius of
Mohr's circle of ``E``; a tensor shear, half of an engineering shear strain).

Disc-cell overlap
-----------------
:func:`disc_cell_weights` gives the *exact* area of each disc inside each grid cell from the
closed-form area of a disc inside a lower-left quadrant (:func:`unit_disc_corner_area`),
combined by inclusion-exclusion over the four cell corners. Accuracy is rounding only
(about 1e-15 relative per disc).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

FLAG_OK = 0
FLAG_TOO_FEW = 1
FLAG_COLLINEAR = 2
FLAG_INVERTED = 3
FLAG_MEANINGS = "ok too_few_neighbours collinear_neighbours inverted_neighbourhood"

DEFAULT_NEIGHBOUR_FACTOR = 1.2
DEFAULT_MIN_NEIGHBOURS = 3
DEFAULT_MIN_ISOTROPY = 0.05

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Neighbourhood:
    """Reference neighbourhoods of all particles, padded to a fixed width.

    Attributes
    ----------
    index : ndarray of int64, shape (n, k)
        Neighbour indices; padding slots hold ``i`` itself and have ``weight == 0``.
    weight : ndarray of float64, shape (n, k)
        1.0 for a real neighbour, 0.0 for padding.
    count : ndarray of int64, shape (n,)
        Number of real neighbours.
    a_inv : ndarray of float64, shape (n, 2, 2)
        Inverse of the reference second-moment tensor ``A`` (NaN where flagged).
    isotropy : ndarray of float64, shape (n,)
        ``lambda_min / lambda_max`` of ``A`` (0 where ``A`` is zero).
    flag : ndarray of int8, shape (n,)
        ``FLAG_OK``, ``FLAG_TOO_FEW`` or ``FLAG_COLLINEAR``.
    factor : float
        Cut-off factor used: neighbours satisfy ``|dX| <= factor (R_i + R_j)``.
    """

    index: IntArray
    weight: FloatArray
    count: IntArray
    a_inv: FloatArray
    isotropy: FloatArray
    flag: NDArray[np.int8]
    factor: float


def reference_neighbourhood(
    x0: FloatArray,
    z0: FloatArray,
    radius: FloatArray,
    factor: float = DEFAULT_NEIGHBOUR_FACTOR,
    min_neighbours: int = DEFAULT_MIN_NEIGHBOURS,
    min_isotropy: float = DEFAULT_MIN_ISOTROPY,
    k_start: int = 16,
) -> Neighbourhood:
    """Find each particle's reference neighbourhood and its second-moment tensor.

    Parameters
    ----------
    x0, z0 : ndarray, shape (n,)
        Reference (throw 0) centre coordinates [m].
    radius : ndarray, shape (n,)
        Disc radii [m].
    factor : float
        Neighbour cut-off factor: ``j`` is a neighbour of ``i`` when
        ``|X_j - X_i| <= factor * (R_i + R_j)``.
    min_neighbours : int
        Fewer neighbours than this flags the particle ``FLAG_TOO_FEW``.
    min_isotropy : float
        ``lambda_min / lambda_max`` of ``A`` below this flags ``FLAG_COLLINEAR``.
    k_start : int
        Initial width of the k-nearest query; doubled until no row is saturated.

    Returns
    -------
    Neighbourhood
        Padded neighbour table, inverse second-moment tensors and flags.
    """
    x0 = np.asarray(x0, dtype=np.float64)
    z0 = np.asarray(z0, dtype=np.float64)
    radius = np.asarray(radius, dtype=np.float64)
    n = x0.size
    if n == 0:
        raise ValueError("no particles")
    if factor <= 0:
        raise ValueError(f"neighbour factor must be > 0, got {factor}")
    points = np.column_stack([x0, z0])
    tree = cKDTree(points)
    cutoff = factor * 2.0 * float(radius.max())
    k = min(k_start, n)
    while True:
        dist, idx = tree.query(points, k=k, distance_upper_bound=cutoff, workers=1)
        dist = np.atleast_2d(dist).reshape(n, k)
        idx = np.atleast_2d(idx).reshape(n, k)
        if k >= n or not np.isfinite(dist[:, -1]).any():
            break
        k = min(2 * k, n)
    found = np.isfinite(dist)
    self_index = np.arange(n)[:, None]
    idx = np.where(found, idx, self_index)
    keep = found & (idx != self_index)
    keep &= dist <= factor * (radius[:, None] + radius[idx])
    # drop all-padding columns to keep the table narrow
    width = max(int(keep.sum(axis=1).max()), 1)
    order = np.argsort(~keep, axis=1, kind="stable")[:, :width]
    idx = np.take_along_axis(idx, order, axis=1)
    keep = np.take_along_axis(keep, order, axis=1)
    idx = np.where(keep, idx, self_index)
    weight = keep.astype(np.float64)
    count = keep.sum(axis=1).astype(np.int64)

    dx = (x0[idx] - x0[:, None]) * weight
    dz = (z0[idx] - z0[:, None]) * weight
    axx = np.einsum("ij,ij->i", dx, dx)
    axz = np.einsum("ij,ij->i", dx, dz)
    azz = np.einsum("ij,ij->i", dz, dz)
    tr = axx + azz
    disc = np.sqrt(((axx - azz) / 2.0) ** 2 + axz**2)
    lam_max = tr / 2.0 + disc
    lam_min = tr / 2.0 - disc
    with np.errstate(invalid="ignore", divide="ignore"):
        isotropy = np.where(lam_max > 0, lam_min / lam_max, 0.0)
    flag = np.full(n, FLAG_OK, dtype=np.int8)
    flag[isotropy < min_isotropy] = FLAG_COLLINEAR
    flag[count < min_neighbours] = FLAG_TOO_FEW
    det = axx * azz - axz**2
    good = flag == FLAG_OK
    a_inv = np.full((n, 2, 2), np.nan)
    a_inv[good, 0, 0] = azz[good] / det[good]
    a_inv[good, 1, 1] = axx[good] / det[good]
    a_inv[good, 0, 1] = -axz[good] / det[good]
    a_inv[good, 1, 0] = -axz[good] / det[good]
    return Neighbourhood(idx, weight, count, a_inv, isotropy, flag, float(factor))


def deformation_gradient(
    nb: Neighbourhood,
    x0: FloatArray,
    z0: FloatArray,
    x: FloatArray,
    z: FloatArray,
) -> FloatArray:
    """Best-fit deformation gradient of every particle from reference to current positions.

    Parameters
    ----------
    nb : Neighbourhood
        Reference neighbourhoods from :func:`reference_neighbourhood` (same ``x0, z0``).
    x0, z0 : ndarray, shape (n,)
        Reference centres [m].
    x, z : ndarray, shape (n,)
        Current centres [m].

    Returns
    -------
    ndarray, shape (n, 2, 2)
        ``F[i] = [[dx/dX, dx/dZ], [dz/dX, dz/dZ]]``; NaN for flagged neighbourhoods.
    """
    idx, w = nb.index, nb.weight
    dX = (x0[idx] - x0[:, None]) * w
    dZ = (z0[idx] - z0[:, None]) * w
    dx = (np.asarray(x)[idx] - np.asarray(x)[:, None]) * w
    dz = (np.asarray(z)[idx] - np.asarray(z)[:, None]) * w
    b = np.empty((x0.size, 2, 2))
    b[:, 0, 0] = np.einsum("ij,ij->i", dx, dX)
    b[:, 0, 1] = np.einsum("ij,ij->i", dx, dZ)
    b[:, 1, 0] = np.einsum("ij,ij->i", dz, dX)
    b[:, 1, 1] = np.einsum("ij,ij->i", dz, dZ)
    return np.einsum("nij,njk->nik", b, nb.a_inv)


def strain_measures(f: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Volumetric and maximum shear strain from deformation gradients.

    Parameters
    ----------
    f : ndarray, shape (n, 2, 2)
        Deformation gradients (NaN rows allowed).

    Returns
    -------
    eps_v : ndarray, shape (n,)
        ``det F - 1``; NaN where ``F`` is NaN or ``det F <= 0``.
    gamma_max : ndarray, shape (n,)
        ``sqrt(((E_xx - E_zz)/2)^2 + E_xz^2)`` of ``E = (F^T F - I)/2``; NaN likewise.
    inverted : ndarray of bool, shape (n,)
        True where a finite ``F`` has ``det F <= 0`` (flag ``FLAG_INVERTED``).
    """
    f00, f01, f10, f11 = f[:, 0, 0], f[:, 0, 1], f[:, 1, 0], f[:, 1, 1]
    det = f00 * f11 - f01 * f10
    # C = F^T F
    c00 = f00 * f00 + f10 * f10
    c11 = f01 * f01 + f11 * f11
    c01 = f00 * f01 + f10 * f11
    exx_minus_ezz = (c00 - c11) / 2.0
    exz = c01 / 2.0
    gamma = np.sqrt((exx_minus_ezz / 2.0) ** 2 + exz**2)
    with np.errstate(invalid="ignore"):
        inverted = np.isfinite(det) & (det <= 0.0)
    eps_v = det - 1.0
    eps_v[inverted] = np.nan
    gamma[inverted] = np.nan
    return eps_v, gamma, inverted


def particle_strain(
    nb: Neighbourhood,
    x0: FloatArray,
    z0: FloatArray,
    x: FloatArray,
    z: FloatArray,
) -> tuple[FloatArray, FloatArray, NDArray[np.int8]]:
    """Per-particle ``eps_v``, maximum shear strain and quality flag at one throw.

    Parameters
    ----------
    nb : Neighbourhood
        Reference neighbourhoods.
    x0, z0, x, z : ndarray, shape (n,)
        Reference and current centres [m].

    Returns
    -------
    eps_v, gamma_max : ndarray, shape (n,)
        Strains (dimensionless); NaN where flagged.
    flag : ndarray of int8, shape (n,)
        ``FLAG_OK``, ``FLAG_TOO_FEW``, ``FLAG_COLLINEAR`` or ``FLAG_INVERTED``.
    """
    f = deformation_gradient(nb, x0, z0, x, z)
    eps_v, gamma, inverted = strain_measures(f)
    flag = nb.flag.copy()
    flag[inverted] = FLAG_INVERTED
    return eps_v, gamma, flag


# --------------------------------------------------------------------------- overlap


def _segment_integral(t: FloatArray) -> FloatArray:
    """``int_{-1}^{t} sqrt(1 - s^2) ds`` for ``t`` in [-1, 1]."""
    return 0.5 * (t * np.sqrt(np.maximum(1.0 - t * t, 0.0)) + np.arcsin(t)) + np.pi / 4.0


def unit_disc_corner_area(a: FloatArray, b: FloatArray) -> FloatArray:
    """Area of the unit disc inside the quadrant ``{x <= a, y <= b}``.

    Parameters
    ----------
    a, b : array_like
        Corner coordinates relative to the disc centre in units of the radius
        (broadcast together; values outside [-1, 1] are clipped).

    Returns
    -------
    ndarray
        Area in units of the radius squared, in ``[0, pi]``.

    Notes
    -----
    With ``s(x) = sqrt(1 - x^2)`` and ``c = sqrt(1 - b^2)`` the area is
    ``int_{-1}^{a} [clip(b, -s, s) + s] dx``; ``clip(b, -s, s) = b`` for ``|x| <= c`` and
    ``sign(b) s`` otherwise, which integrates in closed form with :func:`_segment_integral`.
    """
    a = np.clip(a, -1.0, 1.0)
    b = np.clip(b, -1.0, 1.0)
    c = np.sqrt(np.maximum(1.0 - b * b, 0.0))
    g_a = _segment_integral(a)
    inner = b * np.maximum(np.minimum(a, c) + c, 0.0)
    outer = _segment_integral(np.minimum(a, -c)) + np.maximum(g_a - _segment_integral(c), 0.0)
    return g_a + inner + np.sign(b) * outer


def disc_cell_weights(
    xc: FloatArray,
    zc: FloatArray,
    radius: FloatArray,
    x_min: float,
    z_min: float,
    spacing: float,
    nx: int,
    nz: int,
) -> tuple[IntArray, FloatArray]:
    """Exact overlap areas of discs with the cells of a regular grid.

    Parameters
    ----------
    xc, zc, radius : ndarray, shape (n,)
        Disc centres and radii [m].
    x_min, z_min : float
        Lower-left corner of the grid [m].
    spacing : float
        Cell size [m] (square cells).
    nx, nz : int
        Number of cells along x and z.

    Returns
    -------
    cell : ndarray of int64, shape (n, s)
        Flat cell index ``iz * nx + ix`` of each stencil slot; -1 where the slot lies
        outside the grid or has no overlap.
    area : ndarray of float64, shape (n, s)
        Overlap area [m2] (0 where ``cell == -1``). Row sums equal ``pi R^2`` for discs
        entirely inside the grid.
    """
    xc = np.asarray(xc, dtype=np.float64)
    zc = np.asarray(zc, dtype=np.float64)
    radius = np.asarray(radius, dtype=np.float64)
    n = xc.size
    h = float(spacing)
    k = int(np.ceil(2.0 * float(radius.max(initial=0.0)) / h)) + 1
    ix0 = np.floor((xc - radius - x_min) / h).astype(np.int64)
    iz0 = np.floor((zc - radius - z_min) / h).astype(np.int64)
    offs = np.arange(k + 1)
    # grid-line coordinates relative to the centre, in radii
    u = (x_min + (ix0[:, None] + offs[None, :]) * h - xc[:, None]) / radius[:, None]
    v = (z_min + (iz0[:, None] + offs[None, :]) * h - zc[:, None]) / radius[:, None]
    corner = unit_disc_corner_area(u[:, None, :], v[:, :, None])  # (n, k+1 [z], k+1 [x])
    cell_area = corner[:, 1:, 1:] - corner[:, :-1, 1:] - corner[:, 1:, :-1] + corner[:, :-1, :-1]
    cell_area = np.maximum(cell_area, 0.0) * (radius**2)[:, None, None]
    ix = ix0[:, None, None] + offs[None, None, :k]
    iz = iz0[:, None, None] + offs[None, :k, None]
    inside = (ix >= 0) & (ix < nx) & (iz >= 0) & (iz < nz) & (cell_area > 0.0)
    cell = np.where(inside, iz * nx + ix, -1).reshape(n, k * k)
    area = np.where(inside, cell_area, 0.0).reshape(n, k * k)
    return cell, area


def column_extent(
    xc: FloatArray,
    zc: FloatArray,
    radius: FloatArray,
    x_min: float,
    spacing: float,
    nx: int,
) -> tuple[FloatArray, FloatArray]:
    """Highest and lowest point of the discs within each grid column.

    Column ``ix`` is the strip ``[x_min + ix h, x_min + (ix + 1) h]``. A disc reaches
    ``zc + sqrt(R^2 - d^2)`` inside it, ``d`` being the distance from the disc centre to the
    strip along x.

    Parameters
    ----------
    xc, zc, radius : ndarray, shape (n,)
        Disc centres and radii [m].
    x_min, spacing : float
        Left edge of the grid and cell size [m].
    nx : int
        Number of columns.

    Returns
    -------
    top, bottom : ndarray, shape (nx,)
        Highest and lowest disc point per column [m]; NaN in columns no disc reaches.
    """
    h = float(spacing)
    k = int(np.ceil(2.0 * float(radius.max(initial=0.0)) / h)) + 1
    ix0 = np.floor((xc - radius - x_min) / h).astype(np.int64)
    ix = ix0[:, None] + np.arange(k)[None, :]
    left = x_min + ix * h
    d = np.maximum(np.maximum(left - xc[:, None], xc[:, None] - (left + h)), 0.0)
    reach2 = radius[:, None] ** 2 - d**2
    ok = (reach2 > 0.0) & (ix >= 0) & (ix < nx)
    half = np.sqrt(np.where(ok, reach2, 0.0))
    top = np.full(nx, -np.inf)
    bottom = np.full(nx, np.inf)
    cols = ix[ok]
    np.maximum.at(top, cols, (zc[:, None] + half)[ok])
    np.minimum.at(bottom, cols, (zc[:, None] - half)[ok])
    top[~np.isfinite(top)] = np.nan
    bottom[~np.isfinite(bottom)] = np.nan
    return top, bottom


#: An opening is space farther than this many times the smallest radius from every disc: the
#: pores of a dense packing are smaller (three touching equal discs leave a pore whose centre
#: lies 0.155 R from them), a crack or a gap that particles have left is wider.
OPENING_GAP_FACTOR = 0.5
#: Sub-samples per cell side used to measure the open fraction of a cell.
OPENING_SUBSAMPLES = 4
_OPENING_NEIGHBOURS = 16
_OPENING_CHUNK = 200_000


def opening_fraction(
    xc: FloatArray,
    zc: FloatArray,
    radius: FloatArray,
    x_min: float,
    z_min: float,
    spacing: float,
    nx: int,
    nz: int,
    gap: float,
    subsamples: int = OPENING_SUBSAMPLES,
) -> FloatArray:
    """Fraction of each grid cell that is open space inside the particle assembly.

    Every cell is sampled at ``subsamples**2`` points (centres of a regular sub-grid). A
    point is open when it lies farther than ``gap`` from the surface of every disc and
    between the lowest and the highest disc point of its sub-column (strips of width
    ``spacing / subsamples``), so the space above the free surface and below the base is
    never counted as an opening.

    Parameters
    ----------
    xc, zc, radius : ndarray, shape (n,)
        Disc centres and radii [m].
    x_min, z_min, spacing : float
        Lower-left corner of the grid and cell size [m].
    nx, nz : int
        Number of cells along x and z.
    gap : float
        Distance from the nearest disc surface beyond which a point is open [m], > 0.
    subsamples : int
        Sample points per cell side.

    Returns
    -------
    ndarray, shape (nz, nx)
        Open fraction of every cell, in [0, 1].
    """
    if gap <= 0.0:
        raise ValueError(f"gap must be > 0, got {gap}")
    s = int(subsamples)
    h = float(spacing) / s
    fine_x = x_min + (np.arange(nx * s) + 0.5) * h
    fine_z = z_min + (np.arange(nz * s) + 0.5) * h
    top, bottom = column_extent(xc, zc, radius, x_min, h, nx * s)
    inside = (fine_z[:, None] <= top[None, :]) & (fine_z[:, None] >= bottom[None, :])
    iz, ix = np.nonzero(inside)
    open_ = np.zeros(inside.shape, bool)
    if iz.size and xc.size:
        tree = cKDTree(np.column_stack([xc, zc]))
        reach = float(radius.max()) + gap
        points = np.column_stack([fine_x[ix], fine_z[iz]])
        k = min(_OPENING_NEIGHBOURS, xc.size)
        free = np.ones(iz.size, bool)
        for start in range(0, iz.size, _OPENING_CHUNK):
            sl = slice(start, start + _OPENING_CHUNK)
            dist, idx = tree.query(points[sl], k=k, distance_upper_bound=reach)
            dist, idx = dist.reshape(-1, k), idx.reshape(-1, k)
            found = idx < xc.size
            surface = np.where(found, dist - radius[np.minimum(idx, xc.size - 1)], np.inf)
            # k centres all within reach: the point is inside the assembly's solid, not open
            free[sl] = ~((surface <= gap).any(axis=1) | found[:, -1])
        open_[iz[free], ix[free]] = True
    return open_.reshape(nz, s, nx, s).mean(axis=(1, 3))


# ----------------------------------------------------------- synthetic particle sets


def hexagonal_packing(
    width: float,
    height: float,
    spacing: float,
    radius_min: float,
    radius_max: float | None = None,
    seed: int = 0,
    jitter: bool = True,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A jittered hexagonal packing of polydisperse discs without overlap.

    Used for verification and benchmarks (not a DEM packing). Lattice sites are spaced
    ``spacing`` apart in rows ``spacing * sqrt(3) / 2`` apart; radii are uniform in
    ``[radius_min, radius_max]`` with ``radius_max <= spacing / 2``; each centre is moved
    from its site by at most ``spacing / 2 - R`` (uniform in that disc), so no two discs
    overlap.

    Parameters
    ----------
    width, height : float
        Extent of the box ``[0, width] x [0, height]`` [m]; discs lie entirely inside.
    spacing : float
        Lattice spacing [m].
    radius_min, radius_max : float
        Radius range [m]; ``radius_max`` defaults to ``spacing / 2``.
    seed : int
        Random seed.
    jitter : bool
        Move centres off the lattice (True) or keep the perfect lattice (False).

    Returns
    -------
    x, z, radius : ndarray, shape (n,)
        Centres and radii [m].
    """
    rmax = spacing / 2.0 if radius_max is None else float(radius_max)
    if not 0 < radius_min <= rmax <= spacing / 2.0 * (1 + 1e-12):
        raise ValueError("need 0 < radius_min <= radius_max <= spacing / 2")
    rng = np.random.default_rng(seed)
    dz = spacing * np.sqrt(3.0) / 2.0
    rows = np.arange(rmax, height - rmax + 1e-12, dz)
    xs, zs = [], []
    for r, zr in enumerate(rows):
        start = rmax + (spacing / 2.0 if r % 2 else 0.0)
        cols = np.arange(start, width - rmax + 1e-12, spacing)
        xs.append(cols)
        zs.append(np.full(cols.size, zr))
    x = np.concatenate(xs)
    z = np.concatenate(zs)
    radius = rng.uniform(radius_min, rmax, x.size)
    if jitter:
        room = np.maximum(spacing / 2.0 - radius, 0.0)
        rho = room * np.sqrt(rng.uniform(0.0, 1.0, x.size))
        phi = rng.uniform(0.0, 2.0 * np.pi, x.size)
        x = np.clip(x + rho * np.cos(phi), radius, width - radius)
        z = np.clip(z + rho * np.sin(phi), radius, height - radius)
    return x, z, radius


def fault_displacement(
    x: FloatArray,
    z: FloatArray,
    x0: float,
    dip: float,
    throw: float,
    side: float = 1.0,
) -> tuple[FloatArray, FloatArray]:
    """Rigid down-dip displacement of a normal fault's hanging wall.

    The fault plane passes through ``(x0, 0)`` dipping ``dip`` degrees towards ``side``
    (+1: the hanging wall lies to the right). Points on the hanging-wall side move by the
    slip ``throw / sin(dip)`` along ``(side cos(dip), -sin(dip))``; the footwall stays.

    Parameters
    ----------
    x, z : ndarray
        Reference positions [m].
    x0, dip, throw : float
        Fault base position [m], dip [degrees] and vertical throw [m].
    side : float
        +1 (hanging wall right) or -1 (left).

    Returns
    -------
    x, z : ndarray
        Displaced positions [m].
    """
    d = np.radians(dip)
    s = fault_signed_distance(x, z, x0, dip, side)
    hanging = s > 0
    slip = throw / np.sin(d)
    xn = np.where(hanging, x + slip * side * np.cos(d), x)
    zn = np.where(hanging, z - slip * np.sin(d), z)
    return xn, zn


def fault_signed_distance(
    x: FloatArray,
    z: FloatArray,
    x0: float,
    dip: float,
    side: float = 1.0,
) -> FloatArray:
    """Signed distance [m] from the fault plane through ``(x0, 0)``; > 0 on the hanging wall.

    Parameters
    ----------
    x, z : ndarray
        Points [m].
    x0, dip : float
        Where the plane meets ``z = 0`` [m] and its dip [degrees].
    side : float
        +1 when the plane dips (and the hanging wall lies) to the right, -1 to the left.

    Returns
    -------
    ndarray
        ``side (x - x0) sin(dip) + z cos(dip)``.
    """
    d = np.radians(dip)
    return side * (np.asarray(x) - x0) * np.sin(d) + np.asarray(z) * np.cos(d)
