"""From ``model.nc`` (z up, cell centres) to finite-difference arrays (x, depth down, nodes).

Resampling: each FD node takes the values of the model cell that contains it
(piecewise-constant sampling: interfaces and the air/rock boundary stay sharp; the staggered
averaging of the solver does the smoothing). A node on a cell edge belongs to the cell below
(larger depth) / to the right. Depth is ``domain.height - z``: depth 0 is the initial free
surface. Air (``vp <= 0`` or ``rho <= 0``) stays air: vacuum in both solvers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FDModel", "resample_dataset", "resample_model"]


@dataclass
class FDModel:
    """A model on the nodes of the region of interest.

    Attributes
    ----------
    vp, vs, rho : ndarray, shape (nx, nz)
        Node values, depth increasing along axis 1.
    x0, depth0, dx : float
        First node (x, depth) and spacing [m].
    model_spacing : tuple of float
        Cell size of the source model (x, z) [m].
    """

    vp: np.ndarray
    vs: np.ndarray
    rho: np.ndarray
    x0: float
    depth0: float
    dx: float
    model_spacing: tuple[float, float]

    @property
    def air(self) -> np.ndarray:
        """Vacuum nodes."""
        return (self.vp <= 0) | (self.rho <= 0)

    @property
    def x(self) -> np.ndarray:
        """Node x coordinates [m]."""
        return self.x0 + self.dx * np.arange(self.vp.shape[0])

    @property
    def depth(self) -> np.ndarray:
        """Node depths [m]."""
        return self.depth0 + self.dx * np.arange(self.vp.shape[1])

    def surface_depth(self, x: np.ndarray) -> np.ndarray:
        """Depth of the first non-air node of the column nearest to each ``x`` [m].

        Columns without air give ``depth0`` (the initial free surface when the window
        reaches it); a column of air only gives the model bottom.
        """
        x = np.atleast_1d(np.asarray(x, dtype=float))
        cols = np.clip(np.rint((x - self.x0) / self.dx).astype(int), 0, self.vp.shape[0] - 1)
        rock = ~self.air[cols]
        first = np.where(rock.any(axis=1), rock.argmax(axis=1), rock.shape[1] - 1)
        return self.depth[first]

    def vmin(self, physics: str) -> float:
        """Smallest non-zero wave speed: Vs of solids and Vp of fluids (elastic), Vp (acoustic)."""
        ok = ~self.air
        speeds = [self.vp[ok]]
        if physics == "elastic":
            solid = ok & (self.vs > 0)
            speeds = [self.vs[solid], self.vp[ok & ~(self.vs > 0)]]
        speeds = np.concatenate([s.ravel() for s in speeds])
        if speeds.size == 0:
            raise ValueError("the model holds no rock or fluid")
        return float(speeds.min())

    def vmax(self) -> float:
        """Largest P velocity [m/s]."""
        return float(self.vp[~self.air].max())


def _edges(centres: np.ndarray, name: str) -> tuple[float, float, float]:
    if centres.size < 2:
        raise ValueError(f"coordinate '{name}' needs at least 2 cells")
    steps = np.diff(centres)
    h = float(np.mean(steps))
    if not np.allclose(steps, h, rtol=1e-6, atol=1e-9 * abs(h)):
        raise ValueError(f"coordinate '{name}' is not uniformly spaced")
    return float(min(centres[0], centres[-1]) - abs(h) / 2), float(max(centres[0], centres[-1]) + abs(h) / 2), abs(h)


def resample_model(
    vp: np.ndarray,
    vs: np.ndarray,
    rho: np.ndarray,
    x: np.ndarray,
    z: np.ndarray,
    height: float,
    dx: float,
) -> FDModel:
    """Sample a ``(z, x)`` model (z up, cell centres) onto FD nodes of spacing ``dx``.

    Parameters
    ----------
    vp, vs, rho : ndarray, shape (nz, nx)
        Cell values [m/s, m/s, kg/m3].
    x, z : ndarray
        Cell-centre coordinates [m] (z: height above the model base).
    height : float
        Height of the initial free surface (``domain.height``) [m].
    dx : float
        FD spacing [m].

    Returns
    -------
    FDModel
        Nodes spanning the cells' outer edges: ``x`` from the left edge, depth from
        ``height - z_top_edge`` down to the bottom edge (rounded to whole ``dx``).
    """
    x = np.asarray(x, dtype=float)
    z = np.asarray(z, dtype=float)
    x_lo, x_hi, hx = _edges(x, "x")
    z_lo, z_hi, hz = _edges(z, "z")
    nx = int(np.floor((x_hi - x_lo) / dx + 1e-6)) + 1
    nz = int(np.floor((z_hi - z_lo) / dx + 1e-6)) + 1
    xn = x_lo + dx * np.arange(nx)
    depth0 = height - z_hi
    dn = depth0 + dx * np.arange(nz)
    zn = height - dn
    xorder = np.argsort(x)
    zorder = np.argsort(-z)  # top cell first
    ix = np.clip(np.floor((xn - x_lo) / hx + 1e-9).astype(int), 0, x.size - 1)
    iz = np.clip(np.floor((z_hi - zn) / hz + 1e-9).astype(int), 0, z.size - 1)
    ci = xorder[ix]
    cj = zorder[iz]

    def take(a: np.ndarray) -> np.ndarray:
        a = np.asarray(a, dtype=float)
        return a[np.ix_(cj, ci)].T.copy()

    return FDModel(take(vp), take(vs), take(rho), float(x_lo), float(depth0), float(dx), (hx, hz))


def resample_dataset(sel, height: float, dx: float) -> FDModel:
    """:func:`resample_model` of a model.nc selection at one throw (``vp``, ``vs``, ``rho`` on ``(z, x)``).

    Parameters
    ----------
    sel : xarray.Dataset
        As :func:`pipeline.seismic.driver.select_model` returns it.
    height : float
        Height of the initial free surface (``domain.height``) [m].
    dx : float
        FD spacing [m].
    """
    return resample_model(
        sel["vp"].values, sel["vs"].values, sel["rho"].values, sel["x"].values, sel["z"].values, height, dx
    )
