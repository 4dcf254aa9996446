"""The Snakemake chain: planned jobs follow the scene's `outputs` and the stage registry, lint is clean."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from .conftest import ROOT

SNAKEMAKE = [sys.executable, "-m", "snakemake"]


def planned_jobs(tmp_path: Path, scene_dict: dict) -> dict[str, int]:
    """Rule name -> job count from a dry run of `scene_dict` in a scratch directory."""
    scene_file = tmp_path / "scene.yaml"
    scene_file.write_text(yaml.safe_dump(scene_dict))
    proc = subprocess.run(
        [
            *SNAKEMAKE,
            "-n",
            "--cores",
            "2",
            "-s",
            str(ROOT / "Snakefile"),
            "--directory",
            str(tmp_path),
            "--configfile",
            str(scene_file),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    table = proc.stdout.split("Job stats:")[1].split("\n\n")[0] if "Job stats:" in proc.stdout else ""
    counts = {m[1]: int(m[2]) for m in re.finditer(r"^(\w+)\s+(\d+)$", table, re.M)}
    counts.pop("total", None)
    return counts


@pytest.mark.parametrize(
    ("outputs", "rules"),
    [
        (["packing"], ["pack"]),
        (["strain"], ["pack", "fault", "grid"]),
        (["dem", "model"], ["pack", "fault", "grid", "rockphys"]),
        (["shots"], ["pack", "fault", "grid", "rockphys", "seismic"]),
        (["report"], ["pack", "fault", "grid", "rockphys", "ensemble", "report"]),  # no seismic: not asked
        (["shots", "report"], ["pack", "fault", "grid", "rockphys", "seismic", "ensemble", "report"]),
        (["vtk"], ["pack", "fault", "grid", "vtk"]),  # the VTK series reads dem.nc and strain.nc
        # `image` brings the image ensemble, which the report then shows
        (
            ["image", "report"],
            ["pack", "fault", "grid", "rockphys", "seismic", "image", "image_ensemble"] + ["ensemble", "report"],
        ),
    ],
)
def test_dry_run_follows_outputs(tmp_path, scene_dict, outputs, rules):
    n = len(scene_dict["realizations"]["seeds"])
    scene_dict["outputs"] = outputs
    expected = {"all": 1}
    for rule in rules:
        expected[rule] = 1 if rule in ("ensemble", "report", "image_ensemble") else n
    if "seismic" in expected and n > 1:  # the realizations' shots in one batched job (realizations_per_process)
        del expected["seismic"]
        expected["seismic_batch_0"] = 1
    assert planned_jobs(tmp_path, scene_dict) == expected


def test_seismic_jobs_follow_realizations_per_process(tmp_path, scene_dict):
    scene_dict["realizations"]["seeds"] = [5, 6, 7, 8, 9]
    scene_dict["outputs"] = ["shots"]
    scene_dict["acquisition"]["realizations_per_process"] = 2
    counts = planned_jobs(tmp_path, scene_dict)
    assert {k: v for k, v in counts.items() if k.startswith("seismic")} == {
        "seismic_batch_0": 1,
        "seismic_batch_1": 1,
        "seismic": 1,  # the last group holds one realization: the per-realization rule
    }


def test_realizations_each_get_a_chain(tmp_path, scene_dict):
    scene_dict["realizations"]["seeds"] = [5, 6, 7, 8, 9]
    scene_dict["outputs"] = ["dem"]
    assert planned_jobs(tmp_path, scene_dict) == {"all": 1, "pack": 5, "fault": 5}


def test_dry_run_default_scene_plans_chain(tmp_path):
    # in a scratch directory: results of an earlier real run must not make this a no-op
    proc = subprocess.run(
        [
            *SNAKEMAKE,
            "-n",
            "--cores",
            "2",
            "-s",
            str(ROOT / "Snakefile"),
            "--directory",
            str(tmp_path),
            "--configfile",
            str(ROOT / "config" / "config.yaml"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for rule in ("pack", "fault", "grid", "rockphys", "seismic(_batch_0)?", "ensemble", "report"):
        assert re.search(rf"^{rule}\s+\d+$", proc.stdout, re.M), rule


# A bad scene under Snakemake (exit 2 before any job, one line naming the key) is
# tests/test_rerun.py::test_scene_error_is_one_line.


@pytest.mark.slow
def test_lint_only_asks_for_environments():
    proc = subprocess.run([*SNAKEMAKE, "--lint"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    advice = [line for line in (proc.stdout + proc.stderr).splitlines() if line.strip().startswith("*")]
    unexpected = [
        a
        for a in advice
        if "conda" not in a.lower() and "container" not in a.lower() and "environment" not in a.lower()
    ]
    assert unexpected == [], "\n".join(advice)


def test_rules_follow_the_registry():
    """Every stage of pipeline.stages has its rule file, and the rule's output is the registry's file."""
    from pipeline import stages

    for st in stages.STAGES:
        text = (ROOT / "workflow" / "rules" / f"{st.name}.smk").read_text()
        assert f"rule {st.name}:" in text
        assert f'"results/{{run}}/{st.filename}"' in text
        assert f'stage_inputs("{st.name}")' in text
