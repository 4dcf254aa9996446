"""Micro-parameters from rock properties: the laboratory run backwards, cached per material.

A material may be stated by its target macro-properties (``rock_properties``: Young's modulus
and a tensile strength or a cohesion) instead of its stiffnesses. The inversion keeps the
scene's bond range ``r0`` (it decides which pairs are bonded: changing it changes the bond
network, and the measured strength then jumps by tens of per cent from one r0 to the next)
and derives the compressive stiffness ``K = K_r^- = K_t`` and the bond stiffness ``K_r^+``, so
the bond strength is ``K_r^+ r0``:

1. start from the hexagonal-lattice relations scaled by what the laboratory measures on
   these random packings (:data:`PACKING_E`, :data:`PACKING_STRENGTH`):
   ``E = PACKING_E 2 K / sqrt(3)``, ``S = PACKING_STRENGTH K_r^+ r0 / (2 R_mean)``;
2. measure E and the strength S (direct tension for ``tensile_strength``, the Mohr-Coulomb
   envelope of the biaxial tests for ``cohesion``) on the specimens of :data:`INVERSION_SETTINGS`
   (a tensile target needs only the middle compression, for E);
3. update with the scalings E ~ K and S ~ K_r^+ r0 / R: ``K <- K E_target / E``,
   ``K_r^+ <- K_r^+ S_target / S``;
4. stop once both are within :data:`TOLERANCE` (relative) of their targets, or fail after
   :data:`MAX_ITERATIONS`.

The result is cached as JSON under ``cache_dir`` (written atomically), keyed by the
material's targets and friction, the packing parameters and r0, the lab settings and the code
version (the package version and the source of the laboratory and of the engine); the resolved
scene carries a ``calibration`` record (targets, derived stiffnesses, r0, the measured values)
that every output's provenance repeats.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import logging
import math
import os
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from pipeline import __version__
from pipeline.calibrate.analysis import mohr_coulomb
from pipeline.calibrate.lab import LabSettings
from pipeline.calibrate.measure import confining_pressures, measure_specimen
from pipeline.cli import StageError
from pipeline.config import ConfigError, Scene, scene_from_dict
from pipeline.io import publish

log = logging.getLogger(__name__)

#: Relative tolerance on each target property.
TOLERANCE = 0.05
#: Laboratory iterations before the inversion gives up.
MAX_ITERATIONS = 8
#: Specimens of the inversion: one seed, a smaller specimen than the measurement's default.
INVERSION_SETTINGS = LabSettings(seeds=(1,), width_diameters=8.0)
#: E of these bonded random packings over the lattice's 2K/sqrt(3) (measured: 0.35-0.38).
PACKING_E = 0.35
#: Tensile strength over K_r^+ r0 / (2 R_mean) (measured: 0.26-0.35).
PACKING_STRENGTH = 0.3
#: Source files whose change invalidates cached calibrations.
_CODE = (
    "calibrate/lab.py",
    "calibrate/analysis.py",
    "calibrate/measure.py",
    "calibrate/kernels.py",
    "fault/engine.py",
    "fault/kernels.py",
)


def code_version() -> str:
    """Package version and a hash of the laboratory's and the engine's source."""
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for rel in _CODE:
        digest.update((root / rel).read_bytes())
    return f"{__version__}+{digest.hexdigest()[:12]}"


def cache_key(scene: Scene, material: str, settings: LabSettings) -> str:
    """SHA-256 of everything the derived micro-parameters depend on."""
    m = scene.materials[material]
    doc = {
        "rock_properties": m.rock_properties,
        "friction": [m.friction_static, m.friction_dynamic],
        "particle_density": m.particle_density,
        "particles": [scene.particles.distribution, scene.particles.diameter_min, scene.particles.diameter_max],
        "domain_height": scene.domain.height,
        "gravity": scene.dem.gravity,
        "bonds": scene.dem.bonds,
        "bond_range": scene.bond_range,
        "friction_on": scene.dem.friction,
        "rotation": scene.dem.rotation,
        "skin": scene.numerics.skin,
        "neighbour_capacity": scene.numerics.neighbour_capacity,
        "settings": settings.key(),
        "tolerance": TOLERANCE,
        "code": code_version(),
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _with_micro(scene: Scene, material: str, stiffness: float, bond_stiffness: float) -> Scene:
    raw = copy.deepcopy(scene.raw)
    mat = raw["materials"][material]
    mat["stiffness_repulsion"] = mat["stiffness_tangential"] = float(stiffness)
    mat["stiffness_attraction"] = float(bond_stiffness)
    mat.pop("rock_properties", None)
    raw.pop("calibration", None)
    return scene_from_dict(raw, source=f"{scene.name} (calibrating {material})")


def measure_targets(scene: Scene, material: str, settings: LabSettings, device: str = "cpu") -> dict[str, float]:
    """Young's modulus and the strengths of ``material`` (seed means) for the inversion.

    ``cohesion`` is present only where it was measured: the Mohr-Coulomb envelope needs at
    least two confining pressures (a tensile-strength inversion runs one) and a fit. An
    unmeasured value is left out rather than stored as NaN, which no scene file may hold.
    """
    results = [measure_specimen(scene, material, settings, s, device=device) for s in settings.seeds]
    out = {
        "youngs_modulus": float(np.mean([r.youngs_modulus for r in results])),
        "tensile_strength": float(np.mean([r.tensile_strength for r in results])),
    }
    sigma_3 = confining_pressures(scene, material, settings)
    peaks = np.mean([r.peak_strength for r in results], axis=0)
    if sigma_3.size >= 2:
        with contextlib.suppress(ValueError):
            out["cohesion"] = mohr_coulomb(sigma_3, peaks).cohesion
    return out


def invert_material(
    scene: Scene, material: str, settings: LabSettings = INVERSION_SETTINGS, device: str = "cpu"
) -> dict:
    """Derive K and r0 of ``material`` from its rock properties (see the module docstring).

    Returns
    -------
    dict
        ``{"targets", "stiffness", "bond_stiffness", "bond_range", "measured", "iterations", ...}``.

    Raises
    ------
    StageError
        The laboratory did not bring both properties within :data:`TOLERANCE` in
        :data:`MAX_ITERATIONS` iterations.
    """
    targets = dict(scene.materials[material].rock_properties)
    strength_key = "tensile_strength" if "tensile_strength" in targets else "cohesion"
    r_mean = 0.25 * (scene.particles.diameter_min + scene.particles.diameter_max)
    r0 = scene.bond_range
    if not (scene.dem.bonds and r0 > 0):
        raise ConfigError(
            f"materials.{material}.rock_properties: a strength needs bonds (dem.bonds, bond_range_factor > 0)"
        )
    stiffness = targets["youngs_modulus"] * math.sqrt(3.0) / 2.0 / PACKING_E
    bond_stiffness = 2.0 * r_mean * targets[strength_key] / (PACKING_STRENGTH * r0)
    if strength_key == "tensile_strength":  # E needs one compression, the strength none
        settings = replace(
            settings, confining_fractions=(settings.confining_fractions[len(settings.confining_fractions) // 2],)
        )
    history = []
    for it in range(1, MAX_ITERATIONS + 1):
        trial = _with_micro(scene, material, stiffness, bond_stiffness)
        got = measure_targets(trial, material, settings, device=device)
        err_e = got["youngs_modulus"] / targets["youngs_modulus"] - 1.0
        err_s = got.get(strength_key, math.nan) / targets[strength_key] - 1.0
        history.append({"stiffness": stiffness, "bond_stiffness": bond_stiffness, **got})
        log.info(
            "calibrating %s, iteration %d: K %.4g Pa, K_r^+ %.4g Pa -> E %+.1f %%, %s %+.1f %%",
            material,
            it,
            stiffness,
            bond_stiffness,
            100 * err_e,
            strength_key,
            100 * err_s,
        )
        if abs(err_e) <= TOLERANCE and abs(err_s) <= TOLERANCE:
            return {
                "targets": targets,
                "stiffness": stiffness,
                "bond_stiffness": bond_stiffness,
                "bond_range": r0,
                "measured": got,
                "iterations": it,
                "tolerance": TOLERANCE,
                "history": history,
            }
        if not (np.isfinite(err_e) and np.isfinite(err_s)):
            break
        stiffness *= targets["youngs_modulus"] / got["youngs_modulus"]
        bond_stiffness *= targets[strength_key] / got[strength_key]
    raise StageError(
        f"materials.{material}: the rock laboratory did not reach the rock_properties within "
        f"{100 * TOLERANCE:.0f} % in {len(history)} iterations (last: {history[-1]})"
    )


def _write_json(path: Path, doc: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(doc, fh, indent=1, sort_keys=True)
        publish(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def resolve_scene(
    scene: Scene, cache_dir: str | Path, device: str = "cpu", settings: LabSettings = INVERSION_SETTINGS
) -> Scene:
    """The scene with every material stated as rock properties given its derived stiffnesses.

    A scene without such materials is returned unchanged. Derived values come from the cache
    when its key matches, else from :func:`invert_material` (then cached).

    """
    names = scene.uncalibrated_materials
    if not names:
        return scene
    raw = copy.deepcopy(scene.raw)
    for name in names:
        key = cache_key(scene, name, settings)
        path = Path(cache_dir) / f"{name}-{key[:16]}.json"
        if path.is_file():
            doc = json.loads(path.read_text())
            log.info("calibration of %s from the cache %s", name, path)
        else:
            doc = invert_material(scene, name, settings, device=device)
            doc["key"] = key
            doc["code_version"] = code_version()
            _write_json(path, doc)
        mat = raw["materials"][name]
        mat["stiffness_repulsion"] = mat["stiffness_tangential"] = float(doc["stiffness"])
        mat["stiffness_attraction"] = float(doc["bond_stiffness"])
        record = {k: doc[k] for k in ("targets", "stiffness", "bond_stiffness", "bond_range", "measured", "iterations")}
        record.update(tolerance=doc["tolerance"], key=doc["key"], code_version=doc["code_version"])
        raw.setdefault("calibration", {})[name] = record
    return scene_from_dict(raw, source=f"{scene.name} (calibrated)")
