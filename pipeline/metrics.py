"""Fault metrics measured on gridded strain fields: dip, zone width, throw on marker layers.

Pure numpy functions of one snapshot (one realization, one throw) on a regular grid; no I/O.
:mod:`pipeline.ensemble` applies them to every realization and throw of a scene.

Conventions: ``x`` to the right, ``z`` upward; fields are 2D arrays ``(z, x)`` on cell
centres ``z`` (ascending) and ``x`` (ascending), NaN outside rock. ``dip_direction`` is the
side of the hanging wall (``"right"`` or ``"left"``), as in the scene's ``fault`` block: a
fault dipping towards the right (hanging wall on the right, above the plane) rises to the
left from the basement fault tip, ``x`` decreasing with ``z``.

Main fault band and its dip (:func:`fit_fault_band`)
----------------------------------------------------
1. Candidate cells: rock cells whose maximum shear strain exceeds the threshold.
2. Detection (Hough): for every trial dip from ``dip_min`` to ``dip_max`` (0.5 degree steps)
   of a line dipping towards the hanging wall, the candidate cells are counted in strips of
   width ``strip`` (default three cells) perpendicular to the line; the strip with the most
   cells is the main fault. Antithetic bands (dipping the other way) are never candidates,
   shorter synthetic splays and diffuse near-surface damage collect fewer cells.
3. Line fit: in every grid row the band's core is the run of contiguous cells around the
   highest-shear candidate within ``D`` (perpendicular) of the current line whose shear is
   at least :data:`CORE_FRACTION` (half) of that peak and above the threshold (its full
   width at half maximum; gaps of up to :data:`MAX_GAP` cells without rock, an open crack
   inside the band, are bridged); the row's centre is the shear-weighted mean ``x`` of the
   core. The centres are fitted by weighted least squares ``x_c(z) = a + b z`` (weights:
   the core's total shear), then ``D = max(3 rms, 2 h)`` from the perpendicular rms
   distance of the core cells, and
   the selection and fit are repeated (five passes; the first with ``D`` a tenth of the
   window height). Taking the whole core, not only its cells near the line, makes a row's
   centre independent of where the trial line crosses the band: a line the detection laid
   diagonally across a wide band is turned onto the band's axis in the first pass instead
   of being confirmed by the cells it already passes through; the half-maximum cut keeps
   a weaker splay or antithetic band that touches the main one out of its centre. Fitting
   row centres rather than a 2D principal axis keeps the estimate
   free of the bias the horizontal base and free surface would give a principal-axis fit
   of a truncated band. Quality gates: the fitted rows must span at least ``MIN_EXTENT``
   (0.3) of the rock's height and at least ``MIN_COVERAGE`` (0.6) of the ``2 h`` long bins
   along the band between its ends must hold band cells; otherwise no fault is reported
   (dip NaN, ``flag`` says why), so scattered high-strain cells never give a spurious dip.
4. Dip = ``atan2(1, -s b)`` in degrees, ``s = +1`` for a hanging wall on the right, ``-1`` on
   the left: the dip from the horizontal, down towards the hanging wall, in (0, 180); above
   90 means the band is overturned (dips towards the footwall). The lower and upper halves
   of the band (split at its median height) are fitted separately too (``dip_lower``,
   ``dip_upper``): a flattening or steepening fault shows there.

Zone width (:func:`band_width`)
-------------------------------
In every row crossed by the fitted line, the run of above-threshold cells that contains the
shear maximum within ``D`` of the line is found, its two threshold crossings are located by
linear interpolation between cell centres, and the horizontal width is projected onto the
band normal: ``w = w_h sin(dip)``. The width is the median over rows (rows where the run
touches masked cells or the window edge count, at their measured extent).

Throw on marker layers (:func:`marker_throw`)
---------------------------------------------
For every pair of consecutive marker bands the boundary height in a column is the midpoint
between the top cell of the lower band and the bottom cell of the upper band. Its median
over footwall columns minus its median over hanging-wall columns, both taken at horizontal
distances from ``near`` to ``far`` of the fitted fault line (at that height), is the throw
on that boundary (positive for normal offset); the throw is the median over boundaries.
Quantisation: boundary heights are cell edges, so a throw carries an error of up to one grid
spacing ``h``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Trial dips of the Hough detection [degrees], from the horizontal towards the hanging wall.
DIP_MIN = 5.0
DIP_MAX = 95.0
DIP_STEP = 0.5
#: Passes of the row-centre line fit.
FIT_PASSES = 5
#: Widest gap without rock (cells) bridged inside a row's band core.
MAX_GAP = 2
#: A row's band core: contiguous cells with shear at least this fraction of its peak.
CORE_FRACTION = 0.5
#: Fewest candidate cells (and fitted rows) for a fit.
MIN_CELLS = 10
MIN_ROWS = 3
#: Quality gates of a fitted band: vertical extent (fraction of the rock's height) and the
#: fraction of 2 h long bins along the band, between its ends, that hold band cells.
MIN_EXTENT = 0.3
MIN_COVERAGE = 0.6
#: A band is at least this many times longer than its rms width sqrt(12) rms.
MIN_SLENDERNESS = 3.0
#: Fit flags (``BandFit.flag``) and their meanings (CF flag_meanings). ``FLAG_HANGING`` is set
#: by :func:`no_fault_where_hanging` from the particle motion, not by the strain fit.
FLAG_OK, FLAG_TOO_FEW, FLAG_SHORT, FLAG_GAPPY, FLAG_HANGING = 0, 1, 2, 3, 4
FLAG_MEANINGS = "ok too_few_band_cells band_too_short band_discontinuous hanging_wall_does_not_follow"
#: A hanging wall that subsides less than this fraction of the throw hangs on the footwall:
#: no fault formed (a cantilever), whatever the strain map shows.
MIN_SUBSIDENCE = 0.8


@dataclass(frozen=True)
class BandFit:
    """A line fitted to the main fault band of one snapshot.

    Attributes
    ----------
    dip : float
        Dip [degrees] from the horizontal, down towards the hanging wall (NaN: no band found).
    dip_lower, dip_upper : float
        Dips of the lower and upper halves of the band [degrees].
    x_c, z_c : float
        A point of the fitted line (the weighted centre of the band) [m].
    slope : float
        ``dx/dz`` of the fitted line.
    half_width : float
        Selection half-width ``D`` of the last pass [m].
    rms : float
        Perpendicular rms distance of the selected cells from the line [m].
    n_cells : int
        Candidate cells selected in the last pass.
    z_bottom, z_top : float
        Height range of the fitted rows [m].
    flag : int
        :data:`FLAG_OK`, or why no band was accepted (:data:`FLAG_MEANINGS`).
    """

    dip: float
    dip_lower: float
    dip_upper: float
    x_c: float
    z_c: float
    slope: float
    half_width: float
    rms: float
    n_cells: int
    z_bottom: float
    z_top: float
    flag: int = FLAG_OK

    @property
    def ok(self) -> bool:
        """Whether a band was found and fitted."""
        return bool(np.isfinite(self.dip))

    def x_at(self, z: float | FloatArray) -> float | FloatArray:
        """``x`` [m] of the fitted line at height ``z`` [m]."""
        return self.x_c + self.slope * (np.asarray(z) - self.z_c)


NO_FIT = BandFit(*(math.nan,) * 8, 0, math.nan, math.nan, FLAG_TOO_FEW)


def _no_fit(flag: int) -> BandFit:
    return dataclasses.replace(NO_FIT, flag=flag)


def _side(dip_direction: str) -> float:
    if dip_direction not in ("right", "left"):
        raise ValueError(f"dip_direction must be 'right' or 'left', got {dip_direction!r}")
    return 1.0 if dip_direction == "right" else -1.0


def _spacing(coord: FloatArray) -> float:
    d = np.diff(coord)
    return float(np.median(d)) if d.size else 1.0


def _hough(px: FloatArray, pz: FloatArray, rise: float, strip: float, angles: FloatArray) -> tuple[float, float]:
    """Dip [deg] and offset of the strip of width ``strip`` holding the most points.

    ``rise``: +1 for lines rising to the right (x growing with z), -1 to the left.
    """
    theta = np.deg2rad(angles)[:, None]
    # Line direction (rise cos t, sin t); unit normal n = (-sin t, rise cos t); offset = n . p.
    rho = -np.sin(theta) * px[None, :] + rise * np.cos(theta) * pz[None, :]
    b = strip / 6.0
    lo = rho.min()
    idx = np.floor((rho - lo) / b).astype(np.int64)
    nb = int(idx.max()) + 1
    counts = np.bincount((np.arange(len(angles))[:, None] * nb + idx).ravel(), minlength=len(angles) * nb).reshape(
        len(angles), nb
    )
    csum = np.concatenate([np.zeros((len(angles), 1)), np.cumsum(counts, axis=1)], axis=1)
    k = 6
    window = csum[:, k:] - csum[:, :-k] if nb >= k else csum[:, -1:] - csum[:, :1]
    a, j = np.unravel_index(int(np.argmax(window)), window.shape)
    offset = lo + (j + min(k, nb) / 2.0) * b
    return float(angles[a]), float(offset)


def _row_cores(
    g: FloatArray,
    cand: NDArray[np.bool_],
    cell_of: NDArray[np.int64],
    iz: NDArray[np.int64],
    ix: NDArray[np.int64],
    near: NDArray[np.bool_],
    threshold: float,
) -> NDArray[np.bool_]:
    """Candidates in each row's band core (see the module docstring), as a mask over candidates."""
    nx = g.shape[1]
    out = np.zeros(iz.size, bool)
    void = ~np.isfinite(g)
    for row in np.unique(iz[near]):
        in_row = np.flatnonzero(near & (iz == row))
        peak_col = int(ix[in_row[np.argmax(g[row, ix[in_row]])]])
        cut = max(threshold, CORE_FRACTION * float(g[row, peak_col]))
        line = g[row]
        member = cand[row] & (np.nan_to_num(line, nan=-np.inf) >= cut)
        for step in (-1, 1):
            j, gap = peak_col, 0
            while 0 <= j + step < nx:
                k = j + step
                if member[k]:
                    out[cell_of[row, k]] = True
                    gap = 0
                elif void[row, k] and gap < MAX_GAP:
                    gap += 1
                else:
                    break
                j = k
        out[cell_of[row, peak_col]] = True
    return out


def _row_fit(zr: FloatArray, xr_: FloatArray, wr: FloatArray) -> tuple[float, float]:
    """Weighted least squares ``x = a + b z``; returns (a, b)."""
    w = wr / wr.sum()
    zm, xm = float(np.sum(w * zr)), float(np.sum(w * xr_))
    szz = float(np.sum(w * (zr - zm) ** 2))
    if szz <= 0.0:
        return xm, math.nan
    b = float(np.sum(w * (zr - zm) * (xr_ - xm))) / szz
    return xm - b * zm, b


def _dip_of_slope(b: float, rise: float) -> float:
    return math.degrees(math.atan2(1.0, rise * b)) if np.isfinite(b) else math.nan


def fit_fault_band(
    x: FloatArray,
    z: FloatArray,
    shear: FloatArray,
    threshold: float,
    dip_direction: str = "right",
    *,
    strip: float | None = None,
    dip_min: float = DIP_MIN,
    dip_max: float = DIP_MAX,
) -> BandFit:
    """Find the main fault band of a shear-strain map and fit a line to it.

    Parameters
    ----------
    x, z : ndarray, shape (nx,), (nz,)
        Cell-centre coordinates [m], ascending.
    shear : ndarray, shape (nz, nx)
        Maximum shear strain, NaN outside rock.
    threshold : float
        Cells above it are candidate fault-zone cells.
    dip_direction : {"right", "left"}
        Side of the hanging wall.
    strip : float, optional
        Width of the detection strip [m] (default three cells).
    dip_min, dip_max : float
        Range of trial dips [degrees].

    Returns
    -------
    BandFit
        With dip NaN and a non-zero ``flag`` when fewer than :data:`MIN_CELLS` cells exceed
        the threshold or fewer than :data:`MIN_ROWS` rows can be fitted (``FLAG_TOO_FEW``),
        when the band spans less than :data:`MIN_EXTENT` of the rock's height
        (``FLAG_SHORT``), or when fewer than :data:`MIN_COVERAGE` of the bins along the band
        hold band cells (``FLAG_GAPPY``): scattered strain is no fault.
    """
    rise = -_side(dip_direction)  # a fault dipping right rises to the left
    x = np.asarray(x, float)
    z = np.asarray(z, float)
    g = np.asarray(shear, float)
    h = min(_spacing(x), _spacing(z))
    strip = 3.0 * h if strip is None else float(strip)
    cand = np.isfinite(g) & (g > threshold)
    if cand.sum() < MIN_CELLS:
        return NO_FIT
    iz, ix = np.nonzero(cand)
    px, pz, pw = x[ix], z[iz], g[iz, ix]
    pw = np.minimum(pw, np.quantile(pw, 0.99))  # a few extreme cells must not steer the fit
    cell_of = np.full(g.shape, -1, np.int64)
    cell_of[iz, ix] = np.arange(iz.size)
    angles = np.arange(dip_min, dip_max + 1e-9, DIP_STEP)
    dip0, offset = _hough(px, pz, rise, strip, angles)
    t = math.radians(dip0)
    # Point on the Hough line: offset * n, n = (-sin t, rise cos t); slope dx/dz = rise / tan t.
    x_c, z_c = -offset * math.sin(t), offset * rise * math.cos(t)
    slope = rise * math.cos(t) / math.sin(t)
    half0 = half = max(0.1 * (z[-1] - z[0] + h), 5.0 * h)
    rms = math.nan
    sel = np.zeros(px.shape, bool)
    rows = cols = wts = np.empty(0)
    for _ in range(FIT_PASSES):
        norm = math.hypot(1.0, slope)
        dist = ((px - x_c) - slope * (pz - z_c)) / norm  # perpendicular distance
        near = np.abs(dist) <= half
        if near.sum() < MIN_CELLS:
            return NO_FIT
        sel = _row_cores(g, cand, cell_of, iz, ix, near, threshold)
        zs, xs, ws = pz[sel], px[sel], pw[sel]
        rows, inv = np.unique(zs, return_inverse=True)
        wts = np.bincount(inv, weights=ws)
        cols = np.bincount(inv, weights=ws * xs) / wts
        if rows.size < MIN_ROWS:
            return NO_FIT
        a, b = _row_fit(rows, cols, wts)
        if not np.isfinite(b):
            return NO_FIT
        z_c = float(np.sum(wts * rows) / wts.sum())
        x_c, slope = a + b * z_c, b
        norm = math.hypot(1.0, slope)
        dist = ((xs - x_c) - slope * (zs - z_c)) / norm
        rms = float(np.sqrt(np.sum(ws * dist**2) / ws.sum()))
        half = min(max(3.0 * rms, 2.0 * h), half0)
    rock_height = float(np.isfinite(g).any(axis=1).sum()) * _spacing(z)
    extent = float(rows.max() - rows.min()) + _spacing(z)
    if extent < MIN_EXTENT * rock_height:
        return _no_fit(FLAG_SHORT)
    # continuity along the band: occupied bins of length 2 h along the fitted line
    norm = math.hypot(1.0, slope)
    u = ((xs - x_c) * slope + (zs - z_c)) / norm
    bins = np.floor((u - u.min()) / (2.0 * h)).astype(np.int64)
    if np.unique(bins).size < MIN_COVERAGE * (bins.max() + 1):
        return _no_fit(FLAG_GAPPY)
    if float(u.max() - u.min()) + h < MIN_SLENDERNESS * math.sqrt(12.0) * rms:
        return _no_fit(FLAG_GAPPY)
    zmid = float(np.median(rows))
    halves = []
    for part in (rows <= zmid, rows >= zmid):
        if part.sum() >= MIN_ROWS:
            halves.append(_dip_of_slope(_row_fit(rows[part], cols[part], wts[part])[1], rise))
        else:
            halves.append(math.nan)
    return BandFit(
        dip=_dip_of_slope(slope, rise),
        dip_lower=halves[0],
        dip_upper=halves[1],
        x_c=x_c,
        z_c=z_c,
        slope=slope,
        half_width=half,
        rms=rms,
        n_cells=int(sel.sum()),
        z_bottom=float(rows.min()),
        z_top=float(rows.max()),
    )


def no_fault_where_hanging(fit: BandFit, subsidence: float) -> BandFit:
    """No fault (dip NaN, ``FLAG_HANGING``) where the hanging wall did not follow the throw.

    Parameters
    ----------
    fit : BandFit
        From :func:`fit_fault_band`.
    subsidence : float
        Median downward displacement of the hanging wall over the throw (NaN: unknown, the
        fit is returned unchanged).

    Returns
    -------
    BandFit
        ``fit``, or a no-fit with ``FLAG_HANGING`` when ``subsidence < MIN_SUBSIDENCE``: a
        cantilever bends, and its bending strain can look like an inclined band.
    """
    if np.isfinite(subsidence) and subsidence < MIN_SUBSIDENCE:
        return _no_fit(FLAG_HANGING)
    return fit


def hanging_wall_subsidence(
    x0: FloatArray, z0: FloatArray, z: FloatArray, throw: float, x_tip: float, height: float, side: float
) -> float:
    """Median downward displacement over ``throw`` of the discs deep in the hanging wall.

    The discs are those that start more than ``height`` from the basement fault tip ``x_tip``
    on the hanging-wall side (``side`` +1 right, -1 left): off the fault whatever way it
    propagates. ``z0``, ``z``: initial and current heights [m]. NaN for a zero throw.
    """
    hanging = side * (np.asarray(x0) - x_tip) > height
    if throw == 0 or not hanging.any():
        return math.nan
    return float(-np.median(np.asarray(z)[hanging] - np.asarray(z0)[hanging]) / throw)


def _crossing(xa: float, ga: float, xb: float, gb: float, thr: float) -> float:
    """Where the linear interpolant from (xa, ga) (above thr) to (xb, gb) crosses thr."""
    if not np.isfinite(gb):
        return 0.5 * (xa + xb)  # masked neighbour: the run ends at the cell edge
    return xa + (ga - thr) / (ga - gb) * (xb - xa)


def band_width(
    x: FloatArray,
    z: FloatArray,
    shear: FloatArray,
    threshold: float,
    fit: BandFit,
) -> tuple[float, FloatArray]:
    """Width of the fault zone perpendicular to the fitted band.

    Parameters
    ----------
    x, z : ndarray
        Cell-centre coordinates [m], ascending.
    shear : ndarray, shape (nz, nx)
        Maximum shear strain, NaN outside rock.
    threshold : float
        The zone is where the shear strain exceeds it.
    fit : BandFit
        From :func:`fit_fault_band`.

    Returns
    -------
    width : float
        Median over rows of the perpendicular width [m] (NaN when no row has a zone).
    profile : ndarray, shape (nz,)
        Perpendicular width per row [m]; NaN in rows the band does not reach.
    """
    x = np.asarray(x, float)
    z = np.asarray(z, float)
    g = np.asarray(shear, float)
    profile = np.full(z.shape, np.nan)
    if not fit.ok:
        return math.nan, profile
    h = _spacing(x)
    sin_dip = abs(math.sin(math.radians(fit.dip)))
    reach = fit.half_width / max(sin_dip, 1e-6) + h  # horizontal search half-width
    nx = x.size
    for i in np.nonzero((z >= fit.z_bottom - 0.5 * h) & (z <= fit.z_top + 0.5 * h))[0]:
        xl = float(fit.x_at(z[i]))
        near = np.nonzero(np.abs(x - xl) <= reach)[0]
        if near.size == 0:
            continue
        row = g[i]
        vals = row[near]
        if not np.isfinite(vals).any() or np.nanmax(vals) <= threshold:
            continue
        j = int(near[np.nanargmax(vals)])
        lo = j
        while lo > 0 and np.isfinite(row[lo - 1]) and row[lo - 1] > threshold:
            lo -= 1
        hi = j
        while hi < nx - 1 and np.isfinite(row[hi + 1]) and row[hi + 1] > threshold:
            hi += 1
        left = x[lo] - 0.5 * h if lo == 0 else _crossing(x[lo], row[lo], x[lo - 1], row[lo - 1], threshold)
        right = x[hi] + 0.5 * h if hi == nx - 1 else _crossing(x[hi], row[hi], x[hi + 1], row[hi + 1], threshold)
        profile[i] = (right - left) * sin_dip
    if not np.isfinite(profile).any():
        return math.nan, profile
    return float(np.nanmedian(profile)), profile


def _side_columns(
    x: FloatArray, x_fault: float, side: float, near: float, far: float
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Footwall and hanging-wall column masks at horizontal distance [near, far] of the fault."""
    d = side * (x - x_fault)  # > 0 on the hanging-wall side
    hanging = (d >= near) & (d <= far)
    foot = (-d >= near) & (-d <= far)
    return foot, hanging


def boundary_heights(z: FloatArray, marker: NDArray[np.integer], lower: int, upper: int) -> FloatArray:
    """Height of the boundary between marker bands ``lower`` (below) and ``upper``, per column.

    Parameters
    ----------
    z : ndarray, shape (nz,)
        Cell-centre heights [m], ascending.
    marker : ndarray of int, shape (nz, nx)
        Marker band index per cell, negative outside rock.
    lower, upper : int
        Band indices; ``lower`` lies below ``upper``.

    Returns
    -------
    ndarray, shape (nx,)
        Midpoint between the top cell of ``lower`` and the bottom cell of ``upper`` [m];
        NaN where a column lacks either band or they are out of order.
    """
    zz = np.broadcast_to(np.asarray(z, float)[:, None], marker.shape)
    top_lower = np.where(marker == lower, zz, -np.inf).max(axis=0)
    bottom_upper = np.where(marker == upper, zz, np.inf).min(axis=0)
    ok = np.isfinite(top_lower) & np.isfinite(bottom_upper) & (bottom_upper > top_lower)
    out = np.full(top_lower.shape, np.nan)
    out[ok] = 0.5 * (top_lower[ok] + bottom_upper[ok])
    return out


def marker_throw(
    x: FloatArray,
    z: FloatArray,
    marker: NDArray[np.integer],
    fit: BandFit,
    dip_direction: str = "right",
    *,
    near: float,
    far: float,
) -> tuple[float, dict[tuple[int, int], float]]:
    """Throw [m] of the fault measured on the offset of marker-band boundaries.

    Parameters
    ----------
    x, z : ndarray
        Cell-centre coordinates [m], ascending.
    marker : ndarray of int, shape (nz, nx)
        Marker band per cell (negative outside rock); any numbering order (bottom-up or
        top-down): which of two consecutive bands lies below is found from their mean heights.
    fit : BandFit
        The fault line.
    dip_direction : {"right", "left"}
        Side of the hanging wall.
    near, far : float
        Horizontal distances from the fault line [m] between which columns are used on both
        sides (skip the damage zone with ``near``).

    Returns
    -------
    throw : float
        Median over boundaries of (footwall height - hanging-wall height) [m]; positive for
        normal offset; NaN where no boundary is found on both sides.
    per_boundary : dict
        ``(lower, upper) -> throw`` for every boundary measured.
    """
    side = _side(dip_direction)
    marker = np.asarray(marker)
    out: dict[tuple[int, int], float] = {}
    if not fit.ok:
        return math.nan, out
    bands = np.unique(marker[marker >= 0])
    zz = np.broadcast_to(np.asarray(z, float)[:, None], marker.shape)
    for k0, k1 in zip(bands[:-1], bands[1:], strict=True):
        if k1 != k0 + 1:
            continue
        lower, upper = (int(k0), int(k1))
        if zz[marker == k0].mean() > zz[marker == k1].mean():
            lower, upper = upper, lower
        zb = boundary_heights(z, marker, lower, upper)
        if not np.isfinite(zb).any():
            continue
        # Columns at distance [near, far] of the fault line at the boundary's mean height.
        x_fault = float(fit.x_at(float(np.nanmedian(zb))))
        foot, hanging = _side_columns(np.asarray(x, float), x_fault, side, near, far)
        zf, zh = zb[foot], zb[hanging]
        if np.isfinite(zf).any() and np.isfinite(zh).any():
            out[(lower, upper)] = float(np.nanmedian(zf) - np.nanmedian(zh))
    if not out:
        return math.nan, out
    return float(np.median(list(out.values()))), out


def surface_throw(
    x: FloatArray,
    free_surface: FloatArray,
    fit: BandFit,
    dip_direction: str = "right",
    *,
    near: float,
    far: float,
) -> float:
    """Offset [m] of the free surface across the fault (footwall minus hanging wall).

    Parameters
    ----------
    x : ndarray, shape (nx,)
        Column centres [m].
    free_surface : ndarray, shape (nx,)
        Height of the deformed free surface per column [m] (NaN: no rock in the column).
    fit : BandFit
        The fault line, evaluated at the median surface height.
    dip_direction : {"right", "left"}
        Side of the hanging wall.
    near, far : float
        Horizontal distance range of the columns used [m].

    Returns
    -------
    float
        Median footwall height minus median hanging-wall height [m]; NaN if a side is empty.
    """
    side = _side(dip_direction)
    s = np.asarray(free_surface, float)
    if not fit.ok or not np.isfinite(s).any():
        return math.nan
    x_fault = float(fit.x_at(float(np.nanmedian(s))))
    foot, hanging = _side_columns(np.asarray(x, float), x_fault, side, near, far)
    if not (np.isfinite(s[foot]).any() and np.isfinite(s[hanging]).any()):
        return math.nan
    return float(np.nanmedian(s[foot]) - np.nanmedian(s[hanging]))
