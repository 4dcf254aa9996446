"""The stage registry (pipeline.stages): one list of the chain that everything else reads."""

from __future__ import annotations

import os

import pytest

from pipeline import config, ensemble, stages
from pipeline.config import ConfigError, scene_from_dict


def test_chain_order_and_products():
    names = ["pack", "fault", "grid", "rockphys", "seismic", "image", "image_ensemble", "vtk", "ensemble", "report"]
    assert [s.name for s in stages.STAGES] == names
    assert stages.PRODUCTS == config.PRODUCTS
    assert stages.PRODUCTS == ("packing", "dem", "strain", "model", "shots", "image", "vtk", "ensemble", "report")
    assert stages.of_product("dem").name == "fault" and stages.stage("grid").filename == "strain.nc"
    for st in stages.STAGES:  # upstream stages come earlier in the chain
        assert all(stages.STAGES.index(stages.stage(u)) < stages.STAGES.index(st) for u in st.upstream)
    with pytest.raises(KeyError, match="known: pack"):
        stages.stage("migrate")


def test_outputs_validated_against_the_registry(scene_dict):
    scene_dict["outputs"] = ["dem", "migration"]
    with pytest.raises(ConfigError, match="outputs.1"):
        scene_from_dict(scene_dict)


def test_ensemble_reads_the_registry():
    assert ensemble.KIND_OF_STAGE == {"fault": "dem", "grid": "strain", "rockphys": "model", "seismic": "shots"}


def test_sections_read_cumulative(scene):
    own = stages.sections_read("seismic", cumulative=False)
    assert own == ("acquisition",)
    cumulative = stages.sections_read("seismic")
    for upstream in ("pack", "fault", "grid", "rockphys"):  # each covered by itself or a key path around it
        for path in stages.sections_read(upstream, cumulative=False):
            assert any(path == c or path.startswith(f"{c}.") for c in cumulative), path
    assert "ensemble" not in cumulative and "description" not in cumulative
    # dem.bond_range_factor (pack) lies inside dem (fault): listed once, as dem
    assert "dem" in stages.sections_read("fault") and "dem.bond_range_factor" not in stages.sections_read("fault")
    assert stages.sections_read("report") == ("*",)
    # the ensemble reads shots only when the scene asks for them
    no_shots = scene.replace(outputs=["strain", "model", "ensemble"])
    assert "seismic" not in stages.upstream_of("ensemble", no_shots)
    assert "acquisition" not in stages.sections_read("ensemble", scene=no_shots)
    assert "acquisition" in stages.sections_read("ensemble", scene=scene)


def test_lookup_with_wildcard():
    raw = {"materials": {"a": {"vp0": 1.0, "rho0": 2.0}, "b": {"vp0": 3.0}}, "grid": {"spacing": 2.0}}
    assert stages.lookup(raw, "materials.*.vp0") == {"a": 1.0, "b": 3.0}
    assert stages.lookup(raw, "materials.*.rho0") == {"a": 2.0, "b": None}
    assert stages.lookup(raw, "grid.spacing") == 2.0 and stages.lookup(raw, "grid.window") is None
    assert stages.lookup(raw, "*") is raw


def test_slice_follows_the_key_paths(scene):
    base = stages.slice_of(scene, "rockphys", 1)
    assert base["seed"] == scene.seed_of(1) and set(base["code"]) == {"pack", "fault", "grid", "rockphys"}
    assert stages.slice_of(scene.replace(**{"acquisition.dx": 0.8}), "rockphys", 1) == base
    assert stages.slice_of(scene.replace(description="other"), "rockphys", 1) == base
    assert stages.slice_of(scene.replace(**{"materials.rock.rho0": 2200.0}), "rockphys", 1) != base
    assert stages.slice_of(scene.replace(**{"materials.rock.rho0": 2200.0}), "grid", 1) == stages.slice_of(
        scene, "grid", 1
    )
    with pytest.raises(ValueError, match="realization"):
        stages.slice_of(scene, "grid")


def test_write_if_changed_keeps_the_modification_time(tmp_path):
    path = tmp_path / "s" / "slice.yaml"
    assert stages.write_if_changed(path, "a: 1\n")
    os.utime(path, (1_000_000, 1_000_000))
    assert not stages.write_if_changed(path, "a: 1\n")
    assert path.stat().st_mtime == 1_000_000
    assert stages.write_if_changed(path, "a: 2\n") and path.read_text() == "a: 2\n"
    assert path.stat().st_mtime > 1_000_000 and list(path.parent.iterdir()) == [path]


def test_fault_throw_ends_the_run(scene_dict):
    """The DEM run ends at fault.throw: it is the last saved throw even when snapshots stop short."""
    scene_dict["snapshots"]["throws"] = [3.0, 6.0]
    assert scene_from_dict(scene_dict).snapshots.throws == (3.0, 6.0, 12.0)
    scene_dict["snapshots"]["throws"] = [3.0, 12.0]
    assert scene_from_dict(scene_dict).snapshots.throws == (3.0, 12.0)
    scene_dict["snapshots"]["throws"] = [3.0, 13.0]
    with pytest.raises(ConfigError, match="snapshots.throws.*exceeds fault.throw"):
        scene_from_dict(scene_dict)


def test_file_specs_come_from_the_writers():
    """Readers check a file against its writer's FILE_SPEC; docs/contracts.md names every variable."""
    from pathlib import Path

    from pipeline import grid, rockphys

    assert stages.file_spec("grid") == grid.FILE_SPEC and stages.file_spec("rockphys") == rockphys.FILE_SPEC
    assert ensemble.STRAIN_SPEC["volumetric_strain"] is grid.FILE_SPEC["volumetric_strain"]
    assert ensemble.MODEL_SPEC["vp"] is rockphys.FILE_SPEC["vp"]
    with pytest.raises(KeyError, match="does not specify vq"):
        stages.file_spec("rockphys", ["vp", "vq"])
    contracts = (Path(__file__).resolve().parent.parent / "docs" / "contracts.md").read_text()
    for st in stages.STAGES:
        if st.spec:
            for name in stages.file_spec(st.name):
                assert f"`{name}" in contracts, f"{st.filename}: {name} not in docs/contracts.md"
