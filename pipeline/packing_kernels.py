"""Numerical kernels of the ``pack`` stage: polydisperse disc packing by collective rearrangement.

The packing is built in three steps, all vectorised with NumPy and ``scipy.spatial.cKDTree``:

1. :func:`draw_radii` draws diameters uniformly in ``[d_min, d_max]`` from a NumPy
   :class:`~numpy.random.Generator` until the discs' total area reaches the target solid
   fraction of the box.  Every drawn disc is kept, so the realised radius distribution *is*
   the drawn one (no size bias from rejected placements).
2. :func:`initial_positions` puts each disc, in random order, at a random point of its own
   cell of a jittered grid covering the box (centres kept at least one radius from the walls).
   The discs overlap heavily at this stage.
3. :func:`relax_overlaps` removes the overlaps by minimising the harmonic overlap energy
   ``E = 1/2 sum_pairs max(0, R_i + R_j - d_ij)^2 + 1/2 sum_walls max(0, R_i - d_wall)^2``
   with the FIRE algorithm (Bitzek et al. 2006, with the FIRE 2.0 half-step back-off of
   Guenole et al. 2020) over a two-level Verlet neighbour list.  Below the jamming fraction
   of the polydisperse mixture (about 0.84 in 2D for a size ratio of 2) the minimum has zero
   energy, so FIRE drives every overlap below the requested tolerance; the result says
   (``converged``) whether it got there.

This is a "collective rearrangement" (soft-disc energy minimisation) packing: its cost is one
tree build per neighbour-list rebuild plus a fixed number of vectorised sweeps over the pair
list per iteration (pair differences and force sums are sparse products with the pair-disc
incidence matrix), i.e. linear in the number of discs, with an iteration count that depends
on the solid fraction but hardly on the domain size (~600-750 for 290k discs at 0.82).

All lengths here are plain floats in metres; nothing in this module knows about scenes or files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

__all__ = [
    "RelaxStats",
    "contact_pairs",
    "coordination_numbers",
    "draw_radii",
    "initial_positions",
    "max_overlap",
    "rectangle_solid_fraction",
    "relax_overlaps",
    "spatial_order",
]


def _mean_disc_area_uniform_diameter(d_min: float, d_max: float) -> float:
    """Mean of ``pi D^2 / 4`` for ``D ~ U(d_min, d_max)``."""
    if d_max == d_min:
        return math.pi * d_min**2 / 4.0
    mean_d2 = (d_max**3 - d_min**3) / (3.0 * (d_max - d_min))
    return math.pi * mean_d2 / 4.0


def draw_radii(
    rng: np.random.Generator,
    area: float,
    fraction: float,
    d_min: float,
    d_max: float,
) -> np.ndarray:
    """Draw disc radii until their total area reaches ``fraction * area``.

    Diameters are independent and uniform in ``[d_min, d_max]``.  The draw stops at the first
    disc whose addition makes the cumulative disc area reach the target, so the number of
    discs is ``ceil``-like and the realised fraction exceeds the target by at most one disc.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness (consumed deterministically).
    area : float
        Area of the box to fill [m2].
    fraction : float
        Target solid fraction, in (0, 1).
    d_min, d_max : float
        Diameter bounds [m], ``0 < d_min <= d_max``.

    Returns
    -------
    numpy.ndarray
        Radii [m], float64, in draw order.
    """
    if not (0.0 < d_min <= d_max):
        raise ValueError(f"need 0 < d_min <= d_max, got d_min={d_min}, d_max={d_max}")
    if not (0.0 < fraction < 1.0):
        raise ValueError(f"fraction must lie in (0, 1), got {fraction}")
    if area <= 0.0:
        raise ValueError(f"area must be positive, got {area}")
    target = fraction * area
    n_est = int(target / _mean_disc_area_uniform_diameter(d_min, d_max))
    chunk = int(1.02 * n_est + 6.0 * math.sqrt(n_est + 1.0)) + 16
    diam = rng.uniform(d_min, d_max, chunk)
    cum = np.cumsum(np.pi * diam**2 / 4.0)
    while cum[-1] < target:  # practically never taken: the chunk carries a 2% + 6 sigma margin
        more = rng.uniform(d_min, d_max, chunk)
        diam = np.concatenate([diam, more])
        cum = np.concatenate([cum, cum[-1] + np.cumsum(np.pi * more**2 / 4.0)])
    n = int(np.searchsorted(cum, target)) + 1
    return 0.5 * diam[:n]


def initial_positions(
    rng: np.random.Generator, radius: np.ndarray, width: float, height: float
) -> tuple[np.ndarray, np.ndarray]:
    """Random start positions: one disc per cell of a jittered grid, centres inside the box.

    The box is cut into ``nx * nz >= n`` equal cells; ``n`` distinct cells are chosen at random
    and each disc (in the given order) takes a uniformly random point of its cell.  Centres are
    then clipped to ``[R, width - R] x [R, height - R]``.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness.
    radius : numpy.ndarray
        Disc radii [m], shape ``(n,)``.
    width, height : float
        Box size [m]; every radius must be smaller than half of each.

    Returns
    -------
    x, z : numpy.ndarray
        Centre coordinates [m], shape ``(n,)``.
    """
    n = radius.size
    if 2.0 * float(radius.max(initial=0.0)) > min(width, height):
        raise ValueError("the largest disc does not fit in the box")
    cell = math.sqrt(width * height / n)
    nx = max(1, math.ceil(width / cell))
    nz = max(1, math.ceil(n / nx))
    ax, az = width / nx, height / nz
    cells = rng.permutation(nx * nz)[:n]
    x = (cells % nx + rng.uniform(0.0, 1.0, n)) * ax
    z = (cells // nx + rng.uniform(0.0, 1.0, n)) * az
    np.clip(x, radius, width - radius, out=x)
    np.clip(z, radius, height - radius, out=z)
    return x, z


def spatial_order(x: np.ndarray, z: np.ndarray, band: float) -> np.ndarray:
    """Permutation that sorts points row by row (bands of height ``band``), then by ``x``.

    Used to make gathers over neighbour pairs cache friendly, and to give the output file a
    reproducible, spatially coherent particle order (bottom row first, left to right).

    Parameters
    ----------
    x, z : numpy.ndarray
        Coordinates [m].
    band : float
        Row height [m], positive.

    Returns
    -------
    numpy.ndarray
        Indices, int64.
    """
    rows = np.floor(z / band).astype(np.int64)
    return np.lexsort((x, rows))


@dataclass(frozen=True)
class RelaxStats:
    """Summary of an overlap relaxation.

    Attributes
    ----------
    iterations : int
        FIRE iterations run.
    rebuilds : int
        Neighbour-list (k-d tree) rebuilds.
    max_overlap : float
        Largest disc-disc or disc-wall overlap at the end [m].
    converged : bool
        Whether ``max_overlap`` reached the target.
    """

    iterations: int
    rebuilds: int
    max_overlap: float
    converged: bool


def _pair_list(
    x: np.ndarray, z: np.ndarray, r: np.ndarray, reach: float, skin: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs ``(i < j)`` with gap below ``skin`` (k-d tree order, deterministic); also ``R_i + R_j``."""
    tree = cKDTree(np.column_stack([x, z]), balanced_tree=False, compact_nodes=False)
    pairs = tree.query_pairs(reach, output_type="ndarray")
    if pairs.size == 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty, np.zeros(0)
    i = pairs[:, 0].astype(np.intp)
    j = pairs[:, 1].astype(np.intp)
    swap = i > j
    i[swap], j[swap] = j[swap], i[swap]
    rij = np.take(r, i) + np.take(r, j)
    dx = np.take(x, i) - np.take(x, j)
    dz = np.take(z, i) - np.take(z, j)
    keep = dx * dx + dz * dz < (rij + skin) ** 2
    return i[keep], j[keep], rij[keep]


def _incidence(i: np.ndarray, j: np.ndarray, n: int) -> sparse.csr_matrix:
    """Pair-disc incidence matrix ``B`` (m x n, CSR): row k is ``e_i - e_j`` of pair k.

    ``B @ x`` gives the pairs' coordinate differences and ``B.T @ f`` sums pair forces onto
    the discs (Newton's third law built in); both are single sparse passes, cheaper than
    separate gathers and scatters.
    """
    m = i.size
    indices = np.empty(2 * m, dtype=np.int64)
    indices[0::2] = i
    indices[1::2] = j
    data = np.empty(2 * m)
    data[0::2] = 1.0
    data[1::2] = -1.0
    indptr = np.arange(0, 2 * m + 1, 2, dtype=np.int64)
    return sparse.csr_matrix((data, indices, indptr), shape=(m, n))


def relax_overlaps(
    x: np.ndarray,
    z: np.ndarray,
    radius: np.ndarray,
    width: float,
    height: float,
    *,
    tolerance: float,
    max_iterations: int = 20000,
    skin: float | None = None,
    outer_skin: float | None = None,
    dt_max: float = 0.6,
    max_step: float | None = None,
) -> tuple[np.ndarray, np.ndarray, RelaxStats]:
    """Move discs until no disc-disc or disc-wall overlap exceeds ``tolerance``.

    FIRE minimisation of the harmonic overlap energy (unit stiffness, unit masses, lengths
    scaled by the smallest radius internally).  The walls are the four sides of
    ``[0, width] x [0, height]``.  Iteration stops as soon as the largest overlap is below
    ``tolerance``.

    Neighbours come from a two-level Verlet list: a k-d tree gives the pairs with a gap below
    ``outer_skin`` (rebuilt once any disc has moved more than half of it); from those, the
    pairs with a gap below ``skin`` are re-selected once any disc has moved more than half of
    ``skin`` since the last selection.  No contact can be missed: the displacement bounds are
    tracked exactly (sum of the largest per-iteration step, then the exact displacement).

    Parameters
    ----------
    x, z : numpy.ndarray
        Start centres [m], shape ``(n,)``; not modified.
    radius : numpy.ndarray
        Radii [m], shape ``(n,)``.
    width, height : float
        Box size [m].
    tolerance : float
        Largest overlap accepted [m], positive.
    max_iterations : int, optional
        Give up after this many FIRE iterations (``converged`` is then False).
    skin : float, optional
        Inner Verlet skin [m]; default ``0.3 * R_min``.
    outer_skin : float, optional
        Outer (k-d tree) skin [m]; default ``1.2 * R_min``; at least ``skin``.
    dt_max : float, optional
        Largest FIRE time step in the scaled units (unit mass, unit stiffness).
    max_step : float, optional
        Largest displacement of one disc in one iteration [m]; default ``0.1 * R_min``.

    Returns
    -------
    x, z : numpy.ndarray
        Relaxed centres [m].
    stats : RelaxStats
        Iterations, rebuilds, final overlap and convergence flag.
    """
    n = radius.size
    if tolerance <= 0.0:
        raise ValueError("tolerance must be positive")
    scale = float(radius.min())
    xs = np.array(x, dtype=np.float64) / scale
    zs = np.array(z, dtype=np.float64) / scale
    r = np.asarray(radius, dtype=np.float64) / scale
    w, h = width / scale, height / scale
    tol = tolerance / scale
    skin_in = 0.3 if skin is None else skin / scale
    skin_out = max(1.2 if outer_skin is None else outer_skin / scale, skin_in)
    cap = 0.1 if max_step is None else max_step / scale
    reach = 2.0 * float(r.max()) + skin_out

    vx = np.zeros(n)
    vz = np.zeros(n)
    fx = np.zeros(n)
    fz = np.zeros(n)
    dt, alpha, n_positive = 0.1 * dt_max, 0.1, 0
    alpha_start, f_inc, f_dec, f_alpha, n_min = 0.1, 1.1, 0.5, 0.99, 5

    x_out, z_out, x_in, z_in = xs, zs, xs, zs  # reference positions of the two lists
    rebuilds = 0
    bound_out = math.inf  # upper bound of the largest displacement since the k-d tree rebuild
    bound_in = math.inf  # same since the inner selection
    worst = math.inf
    it = 0
    for it in range(max_iterations + 1):
        if bound_out > 0.5 * skin_out:
            if math.isfinite(bound_out):
                bound_out = math.sqrt(float(np.max((xs - x_out) ** 2 + (zs - z_out) ** 2)))
            if bound_out > 0.5 * skin_out:
                oi, oj, orij = _pair_list(xs, zs, r, reach, skin_out)
                near = np.flatnonzero(
                    (xs < r + skin_out) | (xs > w - r - skin_out) | (zs < r + skin_out) | (zs > h - r - skin_out)
                )
                x_out, z_out = xs.copy(), zs.copy()
                rebuilds += 1
                bound_out = 0.0
                bound_in = math.inf
        if bound_in > 0.5 * skin_in:
            if math.isfinite(bound_in):
                bound_in = math.sqrt(float(np.max((xs - x_in) ** 2 + (zs - z_in) ** 2)))
            if bound_in > 0.5 * skin_in:
                gx = np.take(xs, oi) - np.take(xs, oj)
                gz = np.take(zs, oi) - np.take(zs, oj)
                keep = gx * gx + gz * gz < (orij + skin_in) ** 2
                i, j, rij = oi[keep], oj[keep], orij[keep]
                x_in, z_in = xs.copy(), zs.copy()
                bound_in = 0.0
                m = i.size
                incidence = _incidence(i, j, n)
                gather = incidence  # pair differences: B @ x
                scatter = incidence.T  # pair forces onto discs: B^T @ f (CSC view, no copy)
                d, ov = np.empty(m), np.empty(m)

        # pair forces: f = max(0, R_i + R_j - d) along the centre line
        if m:
            dx = gather @ xs
            dz = gather @ zs
            np.multiply(dx, dx, out=d)
            d += dz * dz
            np.sqrt(d, out=d)
            np.subtract(rij, d, out=ov)
            worst = float(ov.max())
            np.maximum(ov, 0.0, out=ov)
            np.divide(ov, d, out=ov)
            dx *= ov
            dz *= ov
            fx = scatter @ dx
            fz = scatter @ dz
        else:
            worst = -math.inf
            fx[:] = 0.0
            fz[:] = 0.0
        # walls
        if near.size:
            xn, zn, rn = xs[near], zs[near], r[near]
            left, right = rn - xn, xn + rn - w
            bottom, top = rn - zn, zn + rn - h
            fx[near] += np.maximum(left, 0.0) - np.maximum(right, 0.0)
            fz[near] += np.maximum(bottom, 0.0) - np.maximum(top, 0.0)
            worst = max(worst, float(np.max([left.max(), right.max(), bottom.max(), top.max()])))
        if worst <= tol or it == max_iterations:
            break

        # FIRE
        power = float(np.einsum("i,i->", fx, vx) + np.einsum("i,i->", fz, vz))
        if power > 0.0:
            v_norm = math.sqrt(float(np.einsum("i,i->", vx, vx) + np.einsum("i,i->", vz, vz)))
            f_norm = math.sqrt(float(np.einsum("i,i->", fx, fx) + np.einsum("i,i->", fz, fz)))
            if f_norm > 0.0:
                mix = alpha * v_norm / f_norm
                vx *= 1.0 - alpha
                vx += mix * fx
                vz *= 1.0 - alpha
                vz += mix * fz
            n_positive += 1
            if n_positive > n_min:
                dt = min(dt * f_inc, dt_max)
                alpha *= f_alpha
        else:
            n_positive = 0
            dt *= f_dec
            alpha = alpha_start
            xs -= 0.5 * dt * vx
            zs -= 0.5 * dt * vz
            back = 0.5 * dt * math.sqrt(float(np.max(vx * vx + vz * vz)))
            bound_in += back
            bound_out += back
            vx[:] = 0.0
            vz[:] = 0.0
        vx += dt * fx
        vz += dt * fz
        speed2 = vx * vx + vz * vz
        top_speed2 = float(speed2.max())
        if top_speed2 * dt * dt > cap * cap:
            fast = speed2 * (dt * dt) > cap * cap
            shrink = cap / (dt * np.sqrt(speed2[fast]))
            vx[fast] *= shrink
            vz[fast] *= shrink
            step = cap
        else:
            step = dt * math.sqrt(top_speed2)
        xs += dt * vx
        zs += dt * vz
        bound_in += step
        bound_out += step

    stats = RelaxStats(iterations=it, rebuilds=rebuilds, max_overlap=max(worst, 0.0) * scale, converged=worst <= tol)
    return xs * scale, zs * scale, stats


def contact_pairs(
    x: np.ndarray, z: np.ndarray, radius: np.ndarray, gap: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All disc pairs whose surface gap ``d - R_i - R_j`` is below ``gap``.

    Parameters
    ----------
    x, z, radius : numpy.ndarray
        Centres and radii [m].
    gap : float
        Gap threshold [m] (may be 0 to list only overlapping/touching pairs).

    Returns
    -------
    i, j : numpy.ndarray
        Pair indices with ``i < j``, sorted.
    g : numpy.ndarray
        Gap of each pair [m] (negative = overlap).
    """
    if radius.size < 2:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty, np.zeros(0)
    i, j, rij = _pair_list(x, z, radius, 2.0 * float(radius.max()) + max(gap, 0.0), gap)
    dx = np.take(x, i) - np.take(x, j)
    dz = np.take(z, i) - np.take(z, j)
    return i, j, np.sqrt(dx * dx + dz * dz) - rij


def max_overlap(x: np.ndarray, z: np.ndarray, radius: np.ndarray, width: float, height: float) -> float:
    """Largest disc-disc or disc-wall overlap [m] (0 when nothing overlaps).

    Parameters
    ----------
    x, z, radius : numpy.ndarray
        Centres and radii [m].
    width, height : float
        Box size [m]; the walls are the sides of ``[0, width] x [0, height]``.

    Returns
    -------
    float
        ``max(0, max_pairs(R_i + R_j - d_ij), max_discs(R - distance to the nearest wall))``.
    """
    _, _, g = contact_pairs(x, z, radius, 0.0)
    worst = float(-g.min()) if g.size else 0.0
    wall = np.max([radius - x, x + radius - width, radius - z, z + radius - height])
    return max(0.0, worst, float(wall))


def coordination_numbers(x: np.ndarray, z: np.ndarray, radius: np.ndarray, gap: float) -> np.ndarray:
    """Number of disc neighbours of each disc with a surface gap below ``gap`` (walls excluded).

    Parameters
    ----------
    x, z, radius : numpy.ndarray
        Centres and radii [m].
    gap : float
        Contact gap tolerance [m].

    Returns
    -------
    numpy.ndarray
        Contacts per disc, int64, shape ``(n,)``.
    """
    i, j, _ = contact_pairs(x, z, radius, gap)
    n = radius.size
    return np.bincount(i, minlength=n) + np.bincount(j, minlength=n)


_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(48)


def rectangle_solid_fraction(
    x: np.ndarray,
    z: np.ndarray,
    radius: np.ndarray,
    x_min: float,
    x_max: float,
    z_min: float,
    z_max: float,
) -> float:
    """Fraction of the rectangle ``[x_min, x_max] x [z_min, z_max]`` covered by discs.

    Discs entirely inside count their full area; discs cut by the rectangle's sides count only
    the part inside (integrated over the disc's polar angle with 48-point Gauss-Legendre
    quadrature per cut disc over the part of its
    width inside; about 1e-4 of a cut disc's area where a horizontal side clips the chord).  Overlaps between discs are
    counted twice, which is negligible for overlaps within the packing tolerance.

    Parameters
    ----------
    x, z, radius : numpy.ndarray
        Centres and radii [m].
    x_min, x_max, z_min, z_max : float
        The rectangle [m], ``x_min < x_max``, ``z_min < z_max``.

    Returns
    -------
    float
        Covered area divided by the rectangle's area.
    """
    if not (x_min < x_max and z_min < z_max):
        raise ValueError("empty rectangle")
    inside = (x - radius >= x_min) & (x + radius <= x_max) & (z - radius >= z_min) & (z + radius <= z_max)
    touching = (x + radius > x_min) & (x - radius < x_max) & (z + radius > z_min) & (z - radius < z_max)
    cut = touching & ~inside
    area = math.pi * float(np.sum(radius[inside] ** 2))
    if cut.any():
        xc, zc, rc = x[cut][:, None], z[cut][:, None], radius[cut][:, None]
        # x = xc + rc sin(t) over the part of the disc between x_min and x_max; the chord at x
        # is [zc - rc cos(t), zc + rc cos(t)] clipped to [z_min, z_max]; dx = rc cos(t) dt.
        t_lo = np.arcsin(np.clip((x_min - xc) / rc, -1.0, 1.0))
        t_hi = np.arcsin(np.clip((x_max - xc) / rc, -1.0, 1.0))
        half_span = 0.5 * (t_hi - t_lo)
        t = 0.5 * (t_hi + t_lo) + half_span * _GAUSS_X[None, :]
        half = rc * np.cos(t)
        chord = np.clip(np.minimum(zc + half, z_max) - np.maximum(zc - half, z_min), 0.0, None)
        area += float(np.sum(chord * half * half_span * _GAUSS_W[None, :]))
    return area / ((x_max - x_min) * (z_max - z_min))
