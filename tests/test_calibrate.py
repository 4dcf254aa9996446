"""The rock laboratory (pipeline.calibrate): analytic lattice values, envelopes, the inversion.

Reference values: a triangular lattice of equal discs joined by central springs K (per metre
of thickness) is isotropic with the 2D Young's modulus E = 2K/sqrt(3) and Poisson's ratio
1/3. A specimen n discs wide (rows alternately n and n-1 discs, walls on the long rows)
carries the axial load on 2(n-1) inclined bonds per row gap instead of 2n: its modulus per
width and its strength per width are (n-1)/n of the infinite lattice's. Loaded across the
rows, each disc's tributary width 2R is held by two bonds at 60 degrees, so the bonds break
(force K r0) at sigma_t = sqrt(3) K r0 / (2R) (times (n-1)/n).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.calibrate.analysis import affine_strain, elastic_constants, mohr_coulomb
from pipeline.calibrate.lab import LabSettings, RockLab, SpecimenMaterial
from pipeline.config import ConfigError, scene_from_dict
from pipeline.fault.engine import ContactMaterial
from pipeline.fault.lattice import hex_lattice

K = 1.0e9
R = 1.0
R0 = 0.05 * R


def _lattice_lab(width: float = 24.0, height: float = 32.0, **settings) -> tuple[RockLab, int]:
    x, z = hex_lattice(width, height, R)
    box = (float((x - R).min()), float((x + R).max()), float((z - R).min()), float((z + R).max()))
    mat = SpecimenMaterial(ContactMaterial(K, K, 0.0, 0.0, 0.0), 2500.0, R0, bonds=True, friction=False)
    st = LabSettings(**{"wave_ratio": 1e-3, "inertial_number": 1.0, "samples": 200, **settings})
    lab = RockLab(x, z, np.full(x.size, R), mat, box, st, skin=0.2 * R)
    n_long = int(round((box[1] - box[0]) / (2 * R)))
    return lab, n_long


def test_hex_lattice_elastic_constants():
    """E within 8 % of (n-1)/n 2K/sqrt(3), nu within 10 % of 1/3 (quasi-static: platen speed 2e-3 c).

    Measured on this 12-disc-wide lattice (2-core CPU): E 5 % below (n-1)/n 2K/sqrt(3), nu = 0.305
    (the lateral walls touch every other row: the edge columns are softer than the bulk).
    """
    lab, n = _lattice_lab(max_axial_strain=0.02, wave_ratio=2e-3)
    bonds = lab.bond()
    assert bonds > 2.5 * lab.n  # every touching pair bonded
    test = lab.biaxial(2.0e6)
    curve = test.arrays()
    assert curve["broken"][-1] == 0
    e, nu = elastic_constants(curve["sigma_a"], curve["sigma_l"], curve["fit_eps_a"], curve["fit_eps_l"])
    expected = 2.0 * K / math.sqrt(3.0) * (n - 1) / n
    assert e == pytest.approx(expected, rel=0.08)
    assert nu == pytest.approx(1.0 / 3.0, rel=0.10)
    # quasi-static: each platen moves at most wave_ratio times the wave speed sqrt(K / rho_p)
    assert test.wall_speed / lab.wave_speed <= 2e-3 * (1 + 1e-12)


def test_compression_rate_obeys_both_quasi_static_caps():
    lab, _ = _lattice_lab(inertial_number=1e-3, wave_ratio=1e-3)
    for sigma_3 in (1e3, 1e6, 1e9):
        rate = lab.compression_rate(sigma_3)
        inertial = rate * lab.d_mean * math.sqrt(2500.0 / sigma_3)
        speed = 0.5 * rate * (lab.q[1] - lab.q[0])
        assert inertial <= 1e-3 * (1 + 1e-12) and speed / lab.wave_speed <= 1e-3 * (1 + 1e-12)
        assert max(inertial / 1e-3, speed / lab.wave_speed / 1e-3) == pytest.approx(1.0)


def test_hex_lattice_tensile_strength():
    """Direct tension across the rows: peak within 20 % of (n-1)/n sqrt(3) K r0 / (2R).

    Measured 13 % below it on a 12-disc-wide lattice: the bonds next to the grips break first.
    """
    lab, n = _lattice_lab()
    lab.bond()
    curve = lab.tension(max_strain=3.0 * R0 / (2 * R)).arrays()
    peak = float(-curve["sigma_a"].min())
    expected = math.sqrt(3.0) * K * R0 / (2.0 * R) * (n - 1) / n
    assert peak == pytest.approx(expected, rel=0.20)
    assert curve["broken"][-1] > 0


def test_mohr_coulomb_recovers_cohesion_and_friction():
    c, phi = 2.0e6, 30.0
    s = math.sin(math.radians(phi))
    s3 = np.array([1e6, 2e6, 4e6])
    s1 = 2 * c * math.cos(math.radians(phi)) / (1 - s) + s3 * (1 + s) / (1 - s)
    env = mohr_coulomb(s3, s1)
    assert env.cohesion == pytest.approx(c, rel=1e-9)
    assert env.friction_angle == pytest.approx(phi, rel=1e-9)
    with pytest.raises(ValueError):
        mohr_coulomb(np.array([1e6, 1e6]), np.array([3e6, 3e6]))


def test_elastic_constants_of_a_hooke_curve():
    e, nu = 3.0e9, 0.25
    s_a = np.linspace(1e6, 2e7, 40)
    s_l = 1e6 + 1e4 * np.sin(np.arange(40))  # an imperfect servo
    eps_a = (s_a - nu * s_l) / e
    eps_l = (s_l - nu * s_a) / e
    s_a = np.append(s_a, 1.5e7)  # past the peak
    s_l, eps_a, eps_l = np.append(s_l, 1e6), np.append(eps_a, 0.01), np.append(eps_l, -0.01)
    got_e, got_nu = elastic_constants(s_a, s_l, eps_a, eps_l)
    assert got_e == pytest.approx(e, rel=1e-9)
    assert got_nu == pytest.approx(nu, rel=1e-9)


def test_affine_strain_of_a_uniform_deformation():
    rng = np.random.default_rng(0)
    ref = rng.uniform(0, 10, (50, 2))
    grad = np.array([[0.01, 0.002], [0.0, -0.03]])
    cur = ref + ref @ grad.T
    assert np.allclose(affine_strain(ref, cur), grad, atol=1e-12)


def _target_scene(scene_dict: dict, rock: dict) -> dict:
    mat = scene_dict["materials"]["rock"]
    for key in ("stiffness_repulsion", "stiffness_attraction", "stiffness_tangential"):
        del mat[key]
    mat["rock_properties"] = rock
    return scene_dict


def test_rock_properties_form_validates(scene_dict):
    s = scene_from_dict(_target_scene(scene_dict, {"youngs_modulus": 2e9, "tensile_strength": 1e6}))
    assert s.uncalibrated_materials == ("rock",)
    assert s.materials["rock"].stiffness_repulsion is None
    assert s.materials["rock"].rock_properties == {"youngs_modulus": 2e9, "tensile_strength": 1e6}


def test_rock_properties_need_a_strength(scene_dict):
    with pytest.raises(ConfigError, match="materials.rock.rock_properties: needs tensile_strength or cohesion"):
        scene_from_dict(_target_scene(scene_dict, {"youngs_modulus": 2e9}))


def test_rock_properties_and_stiffnesses_not_both(scene_dict):
    scene_dict["materials"]["rock"]["rock_properties"] = {"youngs_modulus": 2e9, "cohesion": 1e6}
    with pytest.raises(ConfigError, match="materials.rock.stiffness_repulsion: give either"):
        scene_from_dict(scene_dict)


def test_literal_form_still_valid(scene):
    assert scene.uncalibrated_materials == ()
    assert scene.materials["rock"].rock_properties is None


def _small_scene(scene_dict: dict, bonds: bool) -> object:
    scene_dict["dem"]["bonds"] = bonds
    return scene_from_dict(scene_dict)


def _cohesionless(scene_dict: dict, rotation: bool) -> tuple:
    """A cohesionless specimen of the default scene's discs, loaded strictly quasi-statically."""
    from pipeline.calibrate.measure import confining_pressures, measure_specimen

    scene_dict["dem"]["rotation"] = rotation
    scene = _small_scene(scene_dict, bonds=False)
    st = LabSettings(seeds=(1,), width_diameters=8.0, inertial_number=1e-3)
    return measure_specimen(scene, "rock", st, seed=1), confining_pressures(scene, "rock", st)


@pytest.mark.slow
def test_cohesionless_envelope_passes_through_the_origin(scene_dict):
    """Rotating discs, no bonds: |c| below 5 % of the largest confining pressure, a peak at every
    confinement, a friction angle of a granular packing. Measured (2-core CPU, seed 1): peaks
    0.73, 1.47, 3.00 MPa at sigma_3 0.30, 0.60, 1.21 MPa (sigma_1 / sigma_3 2.43-2.49),
    c -0.01 MPa (-0.8 %), phi 25.5 deg; at inertial number 5e-3 rate effects give c 0.23 MPa."""
    res, s3 = _cohesionless(scene_dict, rotation=True)
    assert res.peak_reached.all()
    assert abs(res.cohesion) < 0.05 * s3.max()
    assert 5.0 < res.friction_angle < 45.0
    assert np.all(res.inertial_number <= 1e-3 * (1 + 1e-9))


@pytest.mark.slow
def test_non_rotating_discs_lock_without_an_envelope_through_the_origin(scene_dict):
    """The paper's model (discs that only translate), the same specimen and loading: the
    assembly locks and hardens instead of failing (no peak at the lower confinements), with an
    intercept of tens of percent of the largest confinement and a friction angle above 50
    degrees. Measured: c 0.57 MPa (47 %), phi 56 deg, peaks at 6-17 MPa."""
    res, s3 = _cohesionless(scene_dict, rotation=False)
    assert not res.peak_reached.all()
    assert res.cohesion > 0.2 * s3.max()
    assert res.friction_angle > 45.0


@pytest.mark.slow
def test_seed_spread_is_reported(scene_dict, tmp_path):
    from pipeline.calibrate.driver import calibration_dataset, measure_material

    scene = scene_from_dict(scene_dict)
    st = LabSettings(seeds=(1, 2), width_diameters=8.0, inertial_number=5e-3)
    ds = calibration_dataset(scene, st, {"rock": measure_material(scene, "rock", st)})
    for name in ("youngs_modulus", "tensile_strength", "cohesion", "friction_angle", "poisson_ratio"):
        assert ds[f"{name}_spread"].values[0] > 0  # two different packings differ
        assert ds[name].attrs["units"]
    assert ds["peak_strength"].dims == ("material", "confining_fraction")
    assert list(ds["seed"].values) == [1, 2]


@pytest.mark.slow
def test_inversion_recovers_the_targets(scene_dict, tmp_path):
    """Rock properties -> K, r0 -> the laboratory measures the targets within the tolerance."""
    from pipeline.calibrate.inversion import TOLERANCE, measure_targets, resolve_scene

    rock = {"youngs_modulus": 1.5e9, "tensile_strength": 1.0e6}
    scene = scene_from_dict(_target_scene(scene_dict, rock))
    st = LabSettings(seeds=(1,), width_diameters=8.0, inertial_number=5e-3)
    resolved = resolve_scene(scene, cache_dir=tmp_path, settings=st)
    assert resolved.uncalibrated_materials == ()
    record = resolved.raw["calibration"]["rock"]
    assert record["targets"] == rock
    assert "cohesion" not in record["measured"]  # one confining pressure: no envelope, no NaN
    got = measure_targets(resolved, "rock", st)
    assert got["youngs_modulus"] == pytest.approx(rock["youngs_modulus"], rel=TOLERANCE)
    assert got["tensile_strength"] == pytest.approx(rock["tensile_strength"], rel=TOLERANCE)
    # cached: a second resolution runs no laboratory and gives the same parameters
    again = resolve_scene(scene, cache_dir=tmp_path, settings=st)
    assert again.materials["rock"].stiffness_repulsion == resolved.materials["rock"].stiffness_repulsion
    assert len(list(tmp_path.glob("rock-*.json"))) == 1


def test_cli_refuses_fewer_than_three_confining_pressures(tmp_path, capsys):
    from pipeline.calibrate.driver import main
    from tests.conftest import DEFAULT_SCENE

    out = tmp_path / "calibration.nc"
    assert main(["--scene", str(DEFAULT_SCENE), "--out", str(out), "--confining", "0.5", "1.0"]) == 2
    assert "--confining: give at least 3 confining pressures" in capsys.readouterr().err
    assert not out.exists()
