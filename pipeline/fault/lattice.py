"""Regular disc packings (hexagonal lattices) for verification tests and benchmarks.

The production packing comes from the pack stage; these lattices have known elastic
properties (a triangular lattice of central springs K at spacing a has the P-wave speed
sqrt(9/8) a sqrt(K/m) and the 2D Young's modulus 2K/sqrt(3)).
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr


def hex_lattice(
    width: float, height: float, radius: float, origin: tuple[float, float] = (0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray]:
    """Centres of touching discs of ``radius`` on a triangular lattice filling a box.

    Rows are horizontal with spacing ``sqrt(3) radius``; odd rows are shifted by one
    radius. The first row rests on ``z = origin[1]``, the first disc touches ``x = origin[0]``.

    Returns
    -------
    x, z : numpy.ndarray
        Centres [m].
    """
    a = 2.0 * radius
    dz = math.sqrt(3.0) * radius
    xs, zs = [], []
    row = 0
    z = radius
    while z <= height - radius + 1e-12:
        shift = radius if row % 2 else 0.0
        x = radius + shift
        while x <= width - radius + 1e-12:
            xs.append(origin[0] + x)
            zs.append(origin[1] + z)
            x += a
        row += 1
        z = radius + row * dz
    return np.array(xs), np.array(zs)


def lattice_packing(
    width: float,
    height: float,
    radius: float,
    density: float = 2500.0,
    layer_tops: tuple[float, ...] | None = None,
    material_names: tuple[str, ...] = ("rock",),
) -> xr.Dataset:
    """A packing.nc-like dataset of a hexagonal lattice (docs/contracts.md, packing.nc).

    Parameters
    ----------
    width, height, radius, density : float
        Box [m], disc radius [m] and particle density [kg/m3].
    layer_tops : tuple of float, optional
        Layer tops [m] bottom to top; layer k gets material ``k % len(material_names)``.
    material_names : tuple of str
    """
    x, z = hex_lattice(width, height, radius)
    n = x.size
    tops = layer_tops or (height,)
    layer = np.searchsorted(np.asarray(tops), z, side="left").clip(0, len(tops) - 1).astype(np.int32)
    material = (layer % len(material_names)).astype(np.int32)
    rad = np.full(n, radius)
    mass = density * math.pi * rad**2
    mat_attrs = {"units": "1", "long_name": "material index",
                 "flag_values": np.arange(len(material_names), dtype=np.int32),
                 "flag_meanings": " ".join(material_names)}
    return xr.Dataset(
        {
            "x": ("particle", x, {"units": "m", "long_name": "disc centre x"}),
            "z": ("particle", z, {"units": "m", "long_name": "disc centre height", "positive": "up"}),
            "radius": ("particle", rad, {"units": "m", "long_name": "disc radius"}),
            "mass": ("particle", mass, {"units": "kg m-1", "long_name": "disc mass per metre"}),
            "material": ("particle", material, mat_attrs),
            "layer": ("particle", layer, {"units": "1", "long_name": "layer index (bottom = 0)"}),
        },
        attrs={"material_names": " ".join(material_names), "n_particles": n},
    )
