"""``python -m pipeline.calibrate --scene S.yaml --out calibration.nc``: the rock laboratory.

For every material of the scene: specimens cut from the scene's size distribution (one per
lab seed), bonded under the isotropic pressure ``bonding_fraction * rho_p phi g H``, tested
in biaxial compression at the confining pressures ``confining_fractions * rho_p phi g H`` and
in direct tension (:mod:`pipeline.calibrate.lab`). The file holds the mean over seeds of each
macro-property, its standard deviation over seeds (the seed spread), the per-seed values,
the specimen size, the seeds and the quasi-static checks; a figure per material (stress-strain
curves and the Mohr-Coulomb envelope) is written beside it unless ``--no-plot``.
"""

from __future__ import annotations

import argparse
import json
import logging
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import xarray as xr

from pipeline.calibrate.lab import LabSettings
from pipeline.calibrate.measure import (
    SpecimenResult,
    bond_strength_number,
    confining_pressures,
    lithostatic_stress,
    measure_specimen,
)
from pipeline.cli import stage_entry, stage_parser
from pipeline.config import ConfigError, Scene, load_scene
from pipeline.io import write_dataset

log = logging.getLogger(__name__)

#: Macro-properties over materials: name -> (units, long_name).
PROPERTIES = {
    "youngs_modulus": ("Pa", "Young's modulus (2D, per metre of thickness) from the elastic part of compression"),
    "poisson_ratio": ("1", "Poisson's ratio (2D) from the elastic part of compression"),
    "tensile_strength": ("Pa", "direct tensile strength"),
    "cohesion": ("Pa", "Mohr-Coulomb cohesion of the peak envelope"),
    "friction_angle": ("degree", "Mohr-Coulomb friction angle of the peak envelope"),
}


def measure_material(scene: Scene, material: str, settings: LabSettings, device: str = "cpu") -> list[SpecimenResult]:
    """Every lab seed's specimen of ``material``, tested."""
    return [measure_specimen(scene, material, settings, seed, device=device) for seed in settings.seeds]


def calibration_dataset(scene: Scene, settings: LabSettings, results: dict[str, list[SpecimenResult]]) -> xr.Dataset:
    """The macro-properties of every material (mean, seed spread, per seed) as a CF dataset."""
    names = list(results)
    seeds = np.array(settings.seeds, np.int64)
    fractions = np.array(settings.confining_fractions)
    ds = xr.Dataset(
        coords={
            "material": ("material", np.array(names, dtype=object), {"units": "1", "long_name": "material name"}),
            "seed": ("seed", seeds, {"units": "1", "long_name": "packing seed of the specimen"}),
            "confining_fraction": (
                "confining_fraction",
                fractions,
                {"units": "1", "long_name": "confining pressure over the lithostatic stress rho_p phi g H at the base"},
            ),
        }
    )
    for name, (units, long_name) in PROPERTIES.items():
        per_seed = np.array([[getattr(r, name) for r in results[m]] for m in names])
        ds[f"{name}_by_seed"] = (
            ("material", "seed"),
            per_seed,
            {"units": units, "long_name": f"{long_name}, per seed"},
        )
        ds[name] = ("material", np.nanmean(per_seed, axis=1), {"units": units, "long_name": f"{long_name}, seed mean"})
        ds[f"{name}_spread"] = (
            "material",
            np.nanstd(per_seed, axis=1, ddof=1) if seeds.size > 1 else np.zeros(len(names)),
            {"units": units, "long_name": f"{long_name}, standard deviation over seeds"},
        )
    for name, long_name in (("peak_strength", "peak axial stress sigma_1"), ("residual_strength", "residual sigma_1")):
        per_seed = np.array([[getattr(r, name) for r in results[m]] for m in names])
        dims = ("material", "seed", "confining_fraction")
        ds[f"{name}_by_seed"] = (dims, per_seed, {"units": "Pa", "long_name": f"{long_name}, per seed"})
        ds[name] = (dims[::2], per_seed.mean(axis=1), {"units": "Pa", "long_name": f"{long_name}, seed mean"})
        ds[f"{name}_spread"] = (
            dims[::2],
            per_seed.std(axis=1, ddof=1) if seeds.size > 1 else np.zeros_like(per_seed[:, 0]),
            {"units": "Pa", "long_name": f"{long_name}, standard deviation over seeds"},
        )
    ds["peak_reached"] = (
        ("material", "seed", "confining_fraction"),
        np.array([[r.peak_reached for r in results[m]] for m in names]).astype(np.int8),
        {
            "units": "1",
            "long_name": "1: the compression peaked before its last tenth of strain; 0: peak_strength is the "
            "stress at max_axial_strain of a still hardening curve",
        },
    )
    ds["confining_pressure"] = (
        ("material", "confining_fraction"),
        np.array([confining_pressures(scene, m, settings) for m in names]),
        {"units": "Pa", "long_name": "confining pressure sigma_3 of the biaxial tests"},
    )
    ds["inertial_number"] = (
        ("material", "seed", "confining_fraction"),
        np.array([[r.inertial_number for r in results[m]] for m in names]),
        {"units": "1", "long_name": "inertial number eps_rate d_mean sqrt(rho_p / sigma_3) of each compression"},
    )
    ds["wall_speed_ratio"] = (
        ("material", "seed"),
        np.array([[r.wave_ratio for r in results[m]] for m in names]),
        {"units": "1", "long_name": "largest wall or grip speed over the wave speed sqrt(K / rho_p)"},
    )
    ds["n_discs"] = (
        ("material", "seed"),
        np.array([[r.n_discs for r in results[m]] for m in names]),
        {"units": "1", "long_name": "discs in the specimen"},
    )
    ds["n_bonds"] = (
        ("material", "seed"),
        np.array([[r.bonds for r in results[m]] for m in names]),
        {"units": "1", "long_name": "bonds formed in the specimen"},
    )
    ds["specimen_width"] = ("material", [results[m][0].width for m in names], {"units": "m", "long_name": "width"})
    ds["specimen_height"] = ("material", [results[m][0].height for m in names], {"units": "m", "long_name": "height"})
    ds["lithostatic_stress"] = (
        "material",
        [lithostatic_stress(scene, m) for m in names],
        {"units": "Pa", "long_name": "rho_p phi g H at the base of the scene (phi = 0.82)"},
    )
    ds["bond_strength_number"] = (
        "material",
        [bond_strength_number(scene, m) for m in names],
        {"units": "1", "long_name": "Pi = (K_r^+ r0 / 2 R_mean) / (rho_p g H)"},
    )
    ds["tensile_strength_number"] = (
        "material",
        ds["tensile_strength"].values
        / np.array([scene.materials[m].particle_density * (scene.dem.gravity or 9.81) for m in names])
        / scene.domain.height,
        {"units": "1", "long_name": "measured tensile strength over rho_p g H"},
    )
    ds.attrs["lab_settings"] = json.dumps(settings.key())
    ds.attrs["bond_range"] = scene.bond_range
    return ds


def plot_material(ds: xr.Dataset, material: str, results: list[SpecimenResult], path: Path) -> Path:
    """Stress-strain curves (first seed) and the Mohr-Coulomb envelope of one material."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = results[0]
    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(15, 4.5))
    sel = ds.sel(material=material)
    for s3, c in zip(sel["confining_pressure"].values, first.curves, strict=True):
        a = c.arrays()
        ax1.plot(100 * a["eps_a"], (a["sigma_a"] - a["sigma_l"]) / 1e6, label=f"sigma_3 = {s3 / 1e6:.3g} MPa")
    ax1.set(xlabel="axial strain [%]", ylabel="deviator sigma_1 - sigma_3 [MPa]", title=f"{material}: biaxial")
    ax1.legend(fontsize=8)
    t = first.tension_curve.arrays()
    ax2.plot(-100 * t["eps_a"], -t["sigma_a"] / 1e6)
    ax2.set(xlabel="axial extension [%]", ylabel="tensile stress [MPa]", title="direct tension")
    s3 = sel["confining_pressure"].values
    s1 = sel["peak_strength"].values
    theta = np.linspace(0.0, np.pi, 90)
    for a, b in zip(s3, s1, strict=True):
        centre, radius = 0.5 * (a + b), 0.5 * (b - a)
        ax3.plot((centre + radius * np.cos(theta)) / 1e6, radius * np.sin(theta) / 1e6, color="0.5")
    c, phi = float(sel["cohesion"]), float(sel["friction_angle"])
    if np.isfinite(c) and np.isfinite(phi):
        sn = np.linspace(0.0, s1.max(), 50)
        ax3.plot(
            sn / 1e6, (c + sn * np.tan(np.radians(phi))) / 1e6, "k-", label=f"c = {c / 1e6:.3g} MPa, phi = {phi:.1f}"
        )
        ax3.legend(fontsize=8)
    ax3.set(xlabel="normal stress [MPa]", ylabel="shear stress [MPa]", title="Mohr-Coulomb envelope", aspect="equal")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def settings_from_args(args: argparse.Namespace) -> LabSettings:
    """Lab settings: the defaults of :class:`LabSettings`, changed by the command line."""
    settings = LabSettings()
    changes = {}
    if args.seeds is not None:
        changes["seeds"] = tuple(args.seeds)
    if args.width_diameters is not None:
        changes["width_diameters"] = args.width_diameters
    if args.confining is not None:
        changes["confining_fractions"] = tuple(args.confining)
    if args.inertial_number is not None:
        changes["inertial_number"] = args.inertial_number
    if args.max_axial_strain is not None:
        changes["max_axial_strain"] = args.max_axial_strain
    settings = replace(settings, **changes)
    if len(settings.confining_fractions) < 3:
        raise ConfigError(f"--confining: give at least 3 confining pressures, got {len(settings.confining_fractions)}")
    if any(f <= 0 for f in settings.confining_fractions):
        raise ConfigError("--confining: confining pressures must be positive")
    if len(settings.seeds) < 1:
        raise ConfigError("--seeds: give at least one seed")
    return settings


def run(args: argparse.Namespace) -> Path:
    """Measure every material of the scene and write the calibration file (and figures)."""
    from pipeline.calibrate.inversion import resolve_scene

    scene = load_scene(args.scene)
    settings = settings_from_args(args)
    out = Path(args.out)
    scene = resolve_scene(scene, cache_dir=out.parent / "calibration", device=args.device)
    results = {m: measure_material(scene, m, settings, device=args.device) for m in scene.material_names}
    ds = calibration_dataset(scene, settings, results)
    if "calibration" in scene.raw:
        ds.attrs["calibration_targets"] = json.dumps(scene.raw["calibration"])
    write_dataset(ds, out, stage="calibrate", scene=scene)
    if not args.no_plot:
        for m in scene.material_names:
            plot_material(ds, m, results[m], out.with_name(f"{out.stem}_{m}.png"))
    for m in scene.material_names:
        sel = ds.sel(material=m)
        print(
            f"{m}: E {float(sel.youngs_modulus):.4g} Pa (+-{float(sel.youngs_modulus_spread):.2g}), "
            f"nu {float(sel.poisson_ratio):.3f}, sigma_t {float(sel.tensile_strength):.4g} Pa, "
            f"c {float(sel.cohesion):.4g} Pa, phi {float(sel.friction_angle):.1f} deg, "
            f"Pi {float(sel.bond_strength_number):.3g}, sigma_t/(rho g H) {float(sel.tensile_strength_number):.3g}"
        )
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = stage_parser("calibrate", __doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", help="specimen packing seeds (default 1 2 3)")
    parser.add_argument("--width-diameters", type=float, help="specimen width in mean diameters (default 10)")
    parser.add_argument("--confining", type=float, nargs="+", help="confining pressures over rho_p phi g H")
    parser.add_argument("--inertial-number", type=float, help="largest inertial number of a compression")
    parser.add_argument("--max-axial-strain", type=float, help="axial strain at which a compression ends")
    parser.add_argument("--device", default="cpu", help="Warp device (cpu, cuda, cuda:N)")
    parser.add_argument("--no-plot", action="store_true", help="write no figures")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pipeline-calibrate``."""
    return stage_entry(run, build_parser(), argv)
