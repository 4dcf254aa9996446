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
    mat_attrs = {
        "units": "1",
        "long_name": "material index",
        "flag_values": np.arange(len(material_names), dtype=np.int32),
        "flag_meanings": " ".join(material_names),
    }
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


def main(argv: list[str] | None = None) -> int:
    """``python -m pipeline.fault.lattice --scene S --radius R --out packing.nc``.

    A stand-in packing (hexagonal lattice filling the scene's domain and layers) for
    benchmarks and tests of the faulting stage; the real packing comes from the pack stage.
    """
    import argparse

    from pipeline.config import load_scene
    from pipeline.io import write_dataset

    parser = argparse.ArgumentParser(prog="pipeline.fault.lattice", description=main.__doc__.splitlines()[0])
    parser.add_argument("--scene", required=True)
    parser.add_argument("--radius", type=float, default=None, help="disc radius [m] (default R_min)")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    scene = load_scene(args.scene)
    radius = args.radius or scene.particles.radius_min
    tops = tuple(layer.top for layer in scene.layers)
    names = scene.material_names
    ds = lattice_packing(
        scene.domain.width, scene.domain.height, radius, scene.materials[names[0]].particle_density, tops, names
    )
    mat_of_layer = np.array([layer.material_index for layer in scene.layers], np.int32)
    ds["material"].values[:] = mat_of_layer[ds["layer"].values]
    dens = np.array([scene.materials[n].particle_density for n in names])
    ds["mass"].values[:] = dens[ds["material"].values] * math.pi * ds["radius"].values ** 2
    write_dataset(ds, args.out, stage="pack", scene=scene, realization=0)
    print(f"{ds.sizes['particle']} discs of radius {radius} m -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
