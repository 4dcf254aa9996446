"""What re-runs when the scene changes: dry runs after a complete (touched) run of the default scene.

A complete run is made once per module: every output a dry run plans is created empty, then
``snakemake --touch`` marks them up to date in dependency order (with Snakemake's metadata,
as a real run leaves it); each test copies
it, edits one section of the scene and asks ``snakemake -n`` which jobs it plans. The
expected sets follow the stage registry (pipeline.stages): a stage re-runs exactly when a
key path it or an upstream stage reads changed; the README's table says the same.
"""

from __future__ import annotations

import copy
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from pipeline import stages
from pipeline.config import read_yaml

from .conftest import DEFAULT_SCENE, ROOT

SNAKEMAKE = [sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile")]
N = 2  # realizations of the default scene
CHAIN = ("pack", "fault", "grid", "rockphys", "seismic")


def snakemake(workdir: Path, scene: dict, *args: str) -> subprocess.CompletedProcess:
    """Run Snakemake in ``workdir`` on ``scene`` (written to workdir/scene.yaml)."""
    scene_file = workdir / "scene.yaml"
    scene_file.write_text(yaml.safe_dump(scene, sort_keys=False))
    return subprocess.run(
        [*SNAKEMAKE, *args, "--cores", "2", "--directory", str(workdir), "--configfile", str(scene_file)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=900,
    )


def planned(workdir: Path, scene: dict, *targets: str) -> set[tuple[str, int | None]]:
    """(rule, realization) of every job a dry run plans; realization None for per-scene jobs."""
    proc = snakemake(workdir, scene, *targets, "-n")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    jobs = set()
    for block in re.finditer(r"^rule (\w+):\n((?:    .*\n?)*)", proc.stdout, re.M):
        rule, body = block[1], block[2]
        if rule in ("all", "study"):
            continue
        output = re.search(r"output: (.+)", body)
        found = re.findall(r"/r(\d+)/", output[1]) if output else []
        # a batched job (seismic_batch_<b>) stands for the jobs of its realizations
        rule = re.sub(r"_batch_\d+$", "", rule)
        jobs |= {(rule, int(k)) for k in dict.fromkeys(found)} if found else {(rule, None)}
    return jobs


def chain_from(first: str, realizations=range(N), to: str = "seismic") -> set[tuple[str, int | None]]:
    """Jobs of the chain from stage ``first`` to ``to`` for the realizations, plus ensemble and report."""
    names = CHAIN[CHAIN.index(first) : CHAIN.index(to) + 1]
    return {(n, k) for n in names for k in realizations} | {("ensemble", None), ("report", None)}


ONLY_ENSEMBLE = {("ensemble", None), ("report", None)}


@pytest.fixture(scope="module")
def completed(tmp_path_factory) -> Path:
    """A working directory holding a complete, up-to-date (touched) run of the default scene."""
    workdir = tmp_path_factory.mktemp("completed")
    proc = snakemake(workdir, read_yaml(DEFAULT_SCENE), "-n")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for line in re.findall(r"^    output: (.+)$", proc.stdout, re.M):
        for name in line.split(", "):
            (workdir / name).parent.mkdir(parents=True, exist_ok=True)
            (workdir / name).touch()
    # every job touched (forced: the outputs made above are already newer than their slices),
    # so that Snakemake records its metadata (params, code, input sets) as a real run does
    proc = snakemake(workdir, read_yaml(DEFAULT_SCENE), "--touch", "--forceall")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert len(list((workdir / ".snakemake" / "metadata").iterdir())) >= 10, "no job metadata recorded"
    return workdir


@pytest.fixture()
def rundir(completed, tmp_path) -> Path:
    """A private copy of the completed run (modification times kept)."""
    target = tmp_path / "run"
    shutil.copytree(completed, target, symlinks=True)
    return target


def edited(change) -> dict:
    scene = read_yaml(DEFAULT_SCENE)
    change(scene)
    return scene


def _set(path: str, value):
    def change(scene: dict) -> None:
        node = scene
        *parents, leaf = path.split(".")
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node.setdefault(key, {})
        node[leaf] = value

    return change


# One edit of every top-level section of the scene, and what it must re-run.
EDITS = {
    "name": (_set("name", "demo_copy"), None),  # a new results folder: everything, under the new name
    "description": (_set("description", "Vp law {paper} with braces"), {("report", None)}),
    "domain": (_set("domain.width", 250.0), chain_from("pack")),
    "particles": (_set("particles.diameter_max", 3.8), chain_from("pack")),
    "materials (pack)": (_set("materials.rock.particle_density", 2600.0), chain_from("pack")),
    "materials (DEM)": (_set("materials.rock.friction_dynamic", 0.25), chain_from("fault")),
    "materials (rock physics)": (_set("materials.rock.vp0", 3100.0), chain_from("rockphys")),
    "layers": (_set("layers.0.top", 60.5), chain_from("pack")),
    "fault": (_set("fault.rate", 2.5), chain_from("fault")),
    "snapshots": (_set("snapshots.throws", [4.0, 8.0, 12.0]), chain_from("fault")),
    "dem": (_set("dem.damping", 120.0), chain_from("fault")),
    "dem (bond range)": (_set("dem.bond_range_factor", 0.02), chain_from("pack")),
    "numerics": (_set("numerics.dt_safety", 0.08), chain_from("fault")),
    "grid": (_set("grid.spacing", 2.5), chain_from("grid")),
    "rockphys": (_set("rockphys.density_law", "gardner"), chain_from("rockphys")),
    "acquisition": (_set("acquisition.dx", 0.8), chain_from("seismic")),
    "ensemble": (_set("ensemble.quantiles", [0.1, 0.5, 0.9]), ONLY_ENSEMBLE),
    "image": (_set("image.smoothing_length", 12.0), {("report", None)}),  # no image asked: the report shows it
    "outputs": (_set("outputs", ["packing", "dem", "strain", "model", "ensemble", "report"]), ONLY_ENSEMBLE),
}


def test_every_section_has_an_edit():
    """The table above covers every top-level key of the scene schema."""
    schema = yaml.safe_load((ROOT / "workflow" / "schemas" / "config.schema.yaml").read_text())
    # seeds: tests below; `calibration` is written by the rock laboratory, not edited by users
    covered = {label.split()[0] for label in EDITS} | {"realizations", "calibration"}
    assert set(schema["properties"]) == covered


def test_unchanged_scene_plans_nothing(rundir):
    assert planned(rundir, read_yaml(DEFAULT_SCENE)) == set()


@pytest.mark.slow  # one dry run per section (~5-10 s each on 2 cores); the key cases below run by default
@pytest.mark.parametrize("label", list(EDITS))
def test_edit_reruns_exactly_the_stages_that_read_it(rundir, label):
    change, expected = EDITS[label]
    if expected is None:  # a new name is a new scene: its whole chain
        expected = chain_from("pack")
    assert planned(rundir, edited(change)) == expected


def test_acquisition_edit_keeps_the_dem_runs(rundir):
    """After a complete run, acquisition.dx plans only seismic, ensemble and report jobs."""
    jobs = planned(rundir, edited(_set("acquisition.dx", 0.8)))
    assert {rule for rule, _ in jobs} == {"seismic", "ensemble", "report"}


def test_new_seed_runs_one_chain(rundir):
    """A new seed runs its own chain; its seismic job is its group's (acquisition.realizations_per_process)."""
    scene = edited(lambda s: s["realizations"]["seeds"].append(3))
    group = range(N + 1)  # the default group size (8) holds all three realizations
    expected = chain_from("pack", realizations=[N], to="rockphys") | {("seismic", k) for k in group}
    assert planned(rundir, scene) == expected
    scene["acquisition"]["realizations_per_process"] = 1  # one job per realization: nobody else's shots
    # the old realizations' seismic jobs moved from the batched rule to the per-realization
    # one: Snakemake's params, code and input-set triggers re-plan them; on modification
    # times alone, only the new chain runs
    regrouped = {("seismic", k) for k in range(N)}
    assert planned(rundir, scene) == chain_from("pack", realizations=[N]) | regrouped
    assert planned(rundir, scene, "--rerun-triggers", "mtime") == chain_from("pack", realizations=[N])


def test_realizations_per_process_is_in_no_slice(rundir):
    """Regrouping the seismic jobs changes no slice (the files a job's re-run depends on)."""
    before = {p: p.read_text() for p in (rundir / "results" / "demo" / "scene").rglob("*.yaml")}
    planned(rundir, edited(_set("acquisition.realizations_per_process", 1)))
    after = {p: p.read_text() for p in (rundir / "results" / "demo" / "scene").rglob("*.yaml")}
    assert after == before


def test_removed_seed_reruns_ensemble_and_report(rundir):
    """Removing the last seed shrinks its seismic group: that job is re-planned (its rule and
    params and input set changed; with a group of one, the per-realization rule), unless only
    modification times trigger re-runs."""
    scene = edited(lambda s: s["realizations"]["seeds"].pop())
    assert planned(rundir, scene) == ONLY_ENSEMBLE | {("seismic", k) for k in range(N - 1)}
    assert planned(rundir, scene, "--rerun-triggers", "mtime") == ONLY_ENSEMBLE


@pytest.mark.slow
def test_stage_code_change_reruns_from_that_stage(rundir, tmp_path):
    """The slice records each stage's code version: a run made by an older grid module (a
    copy of the workflow whose pipeline/strain.py differs by a comment) re-runs grid onwards
    under the current code. (Editing the slice files alone is no test: the parse writes them
    back unchanged, and Snakemake sees their content equal to what the outputs were made from.)"""
    older = tmp_path / "older"
    older.mkdir()
    for name in ("Snakefile", "workflow", "pipeline", "config"):
        source = ROOT / name
        if source.is_dir():
            shutil.copytree(source, older / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(source, older / name)
    with open(older / "pipeline" / "strain.py", "a") as module:
        module.write("# what an older grid stage would have held\n")
    scene_file = rundir / "scene.yaml"
    scene_file.write_text(yaml.safe_dump(read_yaml(DEFAULT_SCENE), sort_keys=False))
    # cwd = the copy: `python -m snakemake` imports the copy's pipeline package first
    touch = [sys.executable, "-m", "snakemake", "-s", str(older / "Snakefile"), "--touch", "--forceall"]
    proc = subprocess.run(
        [*touch, "--cores", "2", "--directory", str(rundir), "--configfile", str(scene_file)],
        capture_output=True,
        text=True,
        cwd=older,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    recorded = yaml.safe_load((rundir / "results" / "demo" / "scene" / "r0" / "grid.yaml").read_text())
    assert recorded["code"]["grid"] != stages.code_version("grid")  # the copy's version was recorded
    assert planned(rundir, read_yaml(DEFAULT_SCENE)) == chain_from("grid")


def test_scene_error_is_one_line(tmp_path):
    scene = copy.deepcopy(read_yaml(DEFAULT_SCENE))
    scene["fault"]["dip"] = 0.0
    proc = snakemake(tmp_path, scene, "-n")
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "fault.dip" in lines[0] and lines[0].startswith("error: "), proc.stderr


def test_large_scene_with_braces_reaches_the_rules(tmp_path):
    """The scene reaches the rules as files: braces and size do not matter to Snakemake."""
    scene = read_yaml(DEFAULT_SCENE)
    scene["description"] = "{wildcards.k} {paper} " + "x" * 200_000
    proc = snakemake(tmp_path, scene, "-n")
    assert proc.returncode == 0, proc.stderr[-2000:]
    resolved = yaml.safe_load((tmp_path / "results" / "demo" / "scene.yaml").read_text())
    assert resolved["description"] == scene["description"]


@pytest.mark.slow
def test_slices_hold_exactly_what_the_registry_says(tmp_path, scene):
    snakemake(tmp_path, read_yaml(DEFAULT_SCENE), "-n")
    for st in stages.PER_REALIZATION:
        for k in range(N):
            got = yaml.safe_load((tmp_path / "results" / "demo" / "scene" / f"r{k}" / f"{st.name}.yaml").read_text())
            assert got == stages.slice_of(scene, st.name, k)
            assert set(got["sections"]) == set(stages.sections_read(st.name))
