"""Scene validation: every refusal names the key path; defaults come from the schema."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from pipeline.config import ConfigError, load_scene, read_yaml, scene_from_dict

from .conftest import ROOT


def _refused(raw: dict, key: str) -> str:
    with pytest.raises(ConfigError) as info:
        scene_from_dict(raw)
    message = str(info.value)
    assert "\n" not in message
    assert key in message, message
    return message


def test_default_and_paper_scenes_validate():
    for path in [ROOT / "config" / "config.yaml", *sorted((ROOT / "config" / "scenes").glob("*.yaml"))]:
        scene = load_scene(path)
        assert scene.name == path.stem or path.name == "config.yaml"
        assert scene.layers[-1].top >= scene.domain.height


def test_paper_scenes_match_the_paper():
    """The *_as_printed scenes hold the printed values; the faulting ones differ only in r0."""
    for name in ("paper_homogeneous_mu03", "paper_homogeneous_mu01", "paper_layered"):
        printed = read_yaml(ROOT / "config" / "scenes" / f"{name}_as_printed.yaml")
        faulting = read_yaml(ROOT / "config" / "scenes" / f"{name}.yaml")
        assert faulting["dem"].pop("bond_range_factor") == 0.0015
        assert printed["dem"].pop("bond_range_factor") == 0.05
        for data in (printed, faulting):
            del data["name"], data["description"]
        assert printed == faulting
    for name in ("paper_homogeneous_mu03", "paper_homogeneous_mu01", "paper_layered"):
        s = load_scene(ROOT / "config" / "scenes" / f"{name}_as_printed.yaml")
        assert (s.domain.width, s.domain.height) == (2000.0, 500.0)
        assert (s.particles.diameter_min, s.particles.diameter_max) == (1.25, 2.5)
        assert s.bond_range == pytest.approx(0.05 * 0.625)
        assert s.dem.damping == 100.0 and s.fault.dip == 60.0 and s.fault.throw == 100.0
        assert s.snapshots.throws == (15.0, 30.0, 45.0, 60.0, 75.0, 90.0, 100.0)
        for m in s.materials.values():
            assert m.stiffness_repulsion == m.stiffness_attraction == m.stiffness_tangential == 7.8e9
            assert m.friction_static == 0.8
    mu = {n: load_scene(ROOT / "config" / "scenes" / f"paper_homogeneous_mu{n}.yaml") for n in ("03", "01")}
    assert mu["03"].materials["rock"].friction_dynamic == 0.3
    assert mu["01"].materials["rock"].friction_dynamic == 0.1
    layered = load_scene(ROOT / "config" / "scenes" / "paper_layered.yaml")
    assert layered.materials["sandstone"].friction_dynamic == 0.3
    assert layered.materials["shale"].friction_dynamic == 0.1


def test_defaults_filled_from_schema(scene_dict):
    del scene_dict["numerics"]
    del scene_dict["dem"]
    s = scene_from_dict(scene_dict)
    assert s.numerics.dt_safety == 0.1 and s.numerics.precision == "float64"
    assert s.dem.gravity == 9.81 and s.dem.bonds is True


def test_float_with_unsigned_exponent_is_a_number(tmp_path, scene_dict):
    scene_dict["materials"]["rock"]["stiffness_repulsion"] = 7.8e9
    text = yaml.safe_dump(scene_dict).replace("7800000000.0", "7.8e9")
    assert "7.8e9" in text
    path = tmp_path / "s.yaml"
    path.write_text(text)
    assert load_scene(path).materials["rock"].stiffness_repulsion == 7.8e9


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (lambda d: d.update(colour="red"), "colour"),
        (lambda d: d["domain"].update(width="wide"), "domain.width"),
        (lambda d: d["particles"].update(diameter_min=-1.0), "particles.diameter_min"),
        (lambda d: d["particles"].update(diameter_min=5.0), "particles.diameter_min"),
        (lambda d: d["fault"].update(dip=0.0), "fault.dip"),
        (lambda d: d["fault"].update(dip=95.0), "fault.dip"),
        (lambda d: d["fault"].update(throw=0.0), "fault.throw"),
        (lambda d: d["fault"].update(throw=-3.0), "fault.throw"),
        (lambda d: d["fault"].update(direction="sideways"), "fault.direction"),
        (lambda d: d["fault"].update(x0=500.0), "fault.x0"),
        (lambda d: d["materials"]["rock"].update(friction_dynamic=0.9), "materials.rock.friction_dynamic"),
        (lambda d: d["materials"]["rock"].update(stiffness_repulsion=0), "materials.rock.stiffness_repulsion"),
        (lambda d: d["materials"]["rock"].pop("vp0"), "materials.rock.vp0"),
        (lambda d: d["layers"][0].update(material="granite"), "layers.0.material"),
        (lambda d: d["layers"][0].update(top=30.0), "layers.0.top"),
        (lambda d: d["snapshots"].update(throws=[6.0, 3.0]), "snapshots.throws"),
        (lambda d: d["snapshots"].update(throws=[3.0, 20.0]), "snapshots.throws"),
        (lambda d: d["numerics"].update(precision="float16"), "numerics.precision"),
        (lambda d: d["numerics"].update(neighbour_capacity=2.5), "numerics.neighbour_capacity"),
        (lambda d: d["grid"].update(spacing=-1.0), "grid.spacing"),
        (lambda d: d["grid"]["window"].update(x_max=-5.0), "grid.window.x_max"),
        (lambda d: d["acquisition"].update(components=["vx"]), "acquisition.components"),
        (lambda d: d["acquisition"]["receivers"].update(first=-100.0), "acquisition.receivers.first"),
        (lambda d: d.pop("acquisition"), "acquisition"),
        (lambda d: d.update(outputs=["packing", "movie"]), "outputs.1"),
        (lambda d: d["realizations"].update(seeds=[1, 1]), "realizations.seeds"),
    ],
)
def test_refusals_name_the_key(scene_dict, edit, key):
    edit(scene_dict)
    _refused(scene_dict, key)


def test_outputs_order_and_wants(scene_dict):
    scene_dict["outputs"] = ["strain", "packing"]
    s = scene_from_dict(scene_dict)
    assert s.outputs == ("packing", "strain")
    assert s.wants("strain") and not s.wants("shots")


def test_replace_revalidates(scene):
    assert scene.replace(**{"numerics.dt_safety": 0.05}).numerics.dt_safety == 0.05
    with pytest.raises(ConfigError, match="fault.dip"):
        scene.replace(**{"fault.dip": 120.0})


def test_slip_vector_normal_and_reverse(scene):
    ux, uz = scene.fault.slip_vector
    assert ux == pytest.approx(0.5) and uz == pytest.approx(-(3**0.5) / 2)
    rev = scene.replace(**{"fault.direction": "reverse", "fault.dip_direction": "left"})
    assert rev.fault.slip_vector == pytest.approx((0.5, 3**0.5 / 2))
    assert scene.fault.slip_for_throw(12.0) == pytest.approx(12.0 / (3**0.5 / 2))


def test_seed_of_and_sha(scene):
    assert scene.seed_of(1) == scene.realizations.seeds[1]
    with pytest.raises(ConfigError, match="realizations.seeds"):
        scene.seed_of(len(scene.realizations.seeds))
    assert scene.sha256 == scene.replace().sha256
    assert scene.sha256 != scene.replace(**{"fault.rate": 1.0}).sha256


def test_bad_yaml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match="bad.yaml"):
        load_scene(bad)
    with pytest.raises(ConfigError, match="missing.yaml"):
        load_scene(tmp_path / "missing.yaml")


def test_entry_point_exit_code_2_one_line(tmp_path, scene_dict):
    scene_dict["fault"]["dip"] = 120.0
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(scene_dict))
    out = tmp_path / "p.nc"
    proc = subprocess.run(
        [sys.executable, "-m", "pipeline.validate", "--scene", str(path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "fault.dip" in proc.stderr
    assert not out.exists()
