"""Macro-properties of one material: specimens cut from the scene, tested, summarised over seeds."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from pipeline.calibrate.analysis import elastic_constants, elastic_end, mohr_coulomb, peak_and_residual
from pipeline.calibrate.lab import Curve, LabSettings, RockLab, SpecimenMaterial
from pipeline.config import Scene
from pipeline.fault.engine import ContactMaterial
from pipeline.pack import pack_discs

log = logging.getLogger(__name__)

#: Bulk solid fraction used for the scene's lithostatic stress rho_p phi g H.
LITHOSTATIC_FRACTION = 0.82


@dataclass
class SpecimenResult:
    """What one specimen (one seed) measured."""

    seed: int
    n_discs: int
    width: float
    height: float
    bonds: int
    youngs_modulus: float
    poisson_ratio: float
    tensile_strength: float
    cohesion: float
    friction_angle: float
    peak_strength: np.ndarray
    peak_reached: np.ndarray
    residual_strength: np.ndarray
    inertial_number: np.ndarray
    wave_ratio: float
    curves: list[Curve] = field(repr=False)
    tension_curve: Curve = field(repr=False)


def lithostatic_stress(scene: Scene, material: str) -> float:
    """rho_p phi g H at the base of the scene's cover [Pa] (phi = :data:`LITHOSTATIC_FRACTION`)."""
    rho = scene.materials[material].particle_density
    g = scene.dem.gravity if scene.dem.gravity > 0 else 9.81
    return rho * LITHOSTATIC_FRACTION * g * scene.domain.height


def bond_strength_number(scene: Scene, material: str) -> float:
    """Pi = (K_r^+ r0 / 2 R_mean) / (rho_p g H): bond strength over the lithostatic stress."""
    m = scene.materials[material]
    r_mean = 0.25 * (scene.particles.diameter_min + scene.particles.diameter_max)
    return (m.stiffness_attraction * scene.bond_range / (2.0 * r_mean)) / (
        m.particle_density * (scene.dem.gravity or 9.81) * scene.domain.height
    )


def specimen_material(scene: Scene, material: str) -> SpecimenMaterial:
    """The contact law, density and bonds of one scene material, as the faulting stage uses them."""
    m = scene.materials[material]
    contact = ContactMaterial(
        m.stiffness_repulsion, m.stiffness_attraction, m.stiffness_tangential, m.friction_static, m.friction_dynamic
    )
    return SpecimenMaterial(
        contact, m.particle_density, scene.bond_range, scene.dem.bonds, scene.dem.friction, scene.dem.rotation
    )


def confining_pressures(scene: Scene, material: str, settings: LabSettings) -> np.ndarray:
    """The biaxial tests' confining pressures [Pa]."""
    return np.array(settings.confining_fractions) * lithostatic_stress(scene, material)


def measure_specimen(
    scene: Scene, material: str, settings: LabSettings, seed: int, *, device: str = "cpu"
) -> SpecimenResult:
    """Cut one specimen (seed ``seed``) of ``material`` and run every test on it."""
    p = scene.particles
    d_mean = 0.5 * (p.diameter_min + p.diameter_max)
    width = settings.width_diameters * d_mean
    height = settings.aspect * width
    pack = pack_discs(width, height, p.diameter_min, p.diameter_max, seed)
    mat = specimen_material(scene, material)
    lab = RockLab(
        pack.x,
        pack.z,
        pack.radius,
        mat,
        (0.0, width, 0.0, height),
        settings,
        skin=scene.numerics.skin * p.radius_min,
        neighbour_capacity=scene.numerics.neighbour_capacity,
        device=device,
    )
    litho = lithostatic_stress(scene, material)
    lab.consolidate(settings.bonding_fraction * litho)
    bonds = lab.bond()
    sigma_3 = confining_pressures(scene, material, settings)
    curves = [lab.biaxial(float(s3)) for s3 in sigma_3]
    peaks, residuals, inertial, peak_reached = [], [], [], []
    for s3, c in zip(sigma_3, curves, strict=True):
        a = c.arrays()
        peak, residual, _, reached = peak_and_residual(a["eps_a"], a["sigma_a"], a["sigma_l"])
        if not reached:
            log.warning(
                "material %s seed %d, sigma_3 %.4g Pa: no peak within %.3g axial strain (still hardening)",
                material,
                seed,
                s3,
                settings.max_axial_strain,
            )
        peak_reached.append(reached)
        peaks.append(peak)
        residuals.append(residual)
        inertial.append(c.rate * lab.d_mean * math.sqrt(mat.density / s3))
    mid = curves[len(curves) // 2].arrays()
    end = max(elastic_end(mid["broken"], bonds), 8)
    youngs, poisson = elastic_constants(
        mid["sigma_a"][:end], mid["sigma_l"][:end], mid["fit_eps_a"][:end], mid["fit_eps_l"][:end]
    )
    cohesion, phi = math.nan, math.nan
    if sigma_3.size >= 2:
        try:
            env = mohr_coulomb(sigma_3, np.array(peaks))
            cohesion, phi = env.cohesion, env.friction_angle
        except ValueError as exc:
            log.warning("material %s, seed %d: no Mohr-Coulomb envelope (%s)", material, seed, exc)
    # tension ends past four times the breaking strain of the smallest bonded pair
    max_strain = max(4.0 * mat.bond_range / p.diameter_min, 0.005) if mat.bonds else 0.005
    tension = lab.tension(max_strain)
    tensile = float(-np.min(tension.arrays()["sigma_a"]))
    wave_ratio = max(c.wall_speed for c in [*curves, tension]) / lab.wave_speed
    log.info(
        "material %s seed %d: %d discs, %d bonds, E %.4g Pa, nu %.3f, sigma_t %.4g Pa, c %.4g Pa, phi %.1f deg",
        material,
        seed,
        lab.n,
        bonds,
        youngs,
        poisson,
        tensile,
        cohesion,
        phi,
    )
    return SpecimenResult(
        seed=seed,
        n_discs=lab.n,
        width=width,
        height=height,
        bonds=bonds,
        youngs_modulus=youngs,
        poisson_ratio=poisson,
        tensile_strength=tensile,
        cohesion=cohesion,
        friction_angle=phi,
        peak_strength=np.array(peaks),
        peak_reached=np.array(peak_reached),
        residual_strength=np.array(residuals),
        inertial_number=np.array(inertial),
        wave_ratio=wave_ratio,
        curves=curves,
        tension_curve=tension,
    )
