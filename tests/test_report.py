"""Stage ``report``: builds from a small synthetic ensemble, self-contained HTML, CLI behaviour."""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline import ensemble, report
from tests.test_ensemble import write_realization

ROOT = Path(__file__).resolve().parent.parent


class _Refs(HTMLParser):
    """Every URL-like attribute of the page (src, href, srcset, data, poster, action)."""

    def __init__(self) -> None:
        super().__init__()
        self.refs: list[tuple[str, str, str]] = []
        self.tags: set[str] = set()

    def handle_starttag(self, tag, attrs):
        self.tags.add(tag)
        for name, value in attrs:
            if name in ("src", "href", "srcset", "data", "poster", "action", "xlink:href") and value:
                self.refs.append((tag, name, value))


def _refs(page: str) -> _Refs:
    parser = _Refs()
    parser.feed(page)
    return parser


@pytest.fixture(scope="module")
def small_ensemble(tmp_path_factory, scene):
    """Three realizations with shots and dem files, the ensemble.nc and a scene file."""
    folder = tmp_path_factory.mktemp("rep")
    scene3 = scene.replace(**{"realizations.seeds": [5, 6, 7]})
    scene_path = folder / "scene.yaml"
    scene_path.write_text(scene3.to_yaml())
    files = [p for k, dip in enumerate((57.0, 60.0, 62.0)) for p in write_realization(folder, scene3, k, dip)]
    ens_path = folder / "ensemble.nc"
    assert ensemble.main(["--scene", str(scene_path), "--out", str(ens_path), *map(str, files)]) == 0
    return scene3, scene_path, ens_path, files


def _check_self_contained(index: Path) -> list[str]:
    page = index.read_text()
    parser = _refs(page)
    local = []
    for tag, name, value in parser.refs:
        if value.startswith("#"):
            continue
        assert not re.match(r"^[a-z][a-z0-9+.-]*:|^//", value, re.I), (tag, name, value)
        assert (index.parent / value).is_file(), (tag, name, value)
        local.append(value)
    assert not parser.tags & {"script", "link", "iframe", "object", "embed"}
    assert "@import" not in page and "url(" not in page and "http://" not in page and "https://" not in page
    return local


def test_report_builds_and_references_only_existing_local_figures(tmp_path, small_ensemble):
    scene3, scene_path, ens_path, files = small_ensemble
    out = tmp_path / "report"
    rc = report.main(["--scene", str(scene_path), "--input", str(ens_path), "--out", str(out), *map(str, files)])
    assert rc == 0
    index = out / "index.html"
    local = _check_self_contained(index)
    expected = {f"{stem}.png" for stem in report.FIGURES if stem not in ("dip_vs_friction", "friction_strain_panels")}
    assert set(local) == expected  # every figure but the cross-scene one, each referenced
    assert {p.name for p in out.iterdir()} == expected | {"index.html"}
    page = index.read_text()
    for must in ("Provenance", "seed", scene3.sha256, "sha256", "numpy", "ensemble.nc", "fault_dip", "realization 0"):
        assert must in page, must
    for p in files:  # input checksums listed
        assert p.name in page
    assert "rows listed" not in page and "counted in the statistics" not in page  # 3 realizations: all shown
    assert not list(tmp_path.glob(".report.*"))  # no temporary folder left


def test_report_without_files_uses_recorded_paths_and_compare(tmp_path, small_ensemble, scene):
    _, scene_path, ens_path, _ = small_ensemble
    # another scene with a smaller dynamic friction (a flatter synthetic fault)
    flat = scene.replace(**{"name": "flatter", "materials.rock.friction_dynamic": 0.1, "realizations.seeds": [1, 2]})
    flat_path = tmp_path / "flat.yaml"
    flat_path.write_text(flat.to_yaml())
    flat_files = [p for k in range(2) for p in write_realization(tmp_path, flat, k, 45.0 + k, shots=False)]
    flat_ens = tmp_path / "flat_ensemble.nc"
    assert ensemble.main(["--scene", str(flat_path), "--out", str(flat_ens), *map(str, flat_files)]) == 0
    e = xr.open_dataset(flat_ens)
    assert e.attrs["friction_dynamic_min"] == 0.1 and abs(float(e["fault_dip_mean"][-1]) - 45.5) < 1.5
    out = tmp_path / "report"
    out.mkdir()
    (out / "index.html").write_text("old report")
    (out / "stale.png").write_bytes(b"old figure")
    rc = report.main(
        ["--scene", str(scene_path), "--input", str(ens_path), "--out", str(out), "--compare", str(flat_ens)]
    )
    assert rc == 0
    assert not (out / "stale.png").exists()  # a previous report is replaced as a whole
    local = _check_self_contained(out / "index.html")
    assert {"dip_vs_friction.png", "friction_strain_panels.png", "strain_panels.png"} <= set(local)


def test_strain_only_ensemble_and_report(tmp_path, scene):
    """A scene that stops at strain.nc: no model fields, no Vp figure, the rest as usual."""
    scene2 = scene.replace(**{"realizations.seeds": [1, 2]})
    path = tmp_path / "s.yaml"
    path.write_text(scene2.to_yaml())
    files = [
        p
        for k in range(2)
        for p in write_realization(tmp_path, scene2, k, 60.0, shots=False, dem=False)
        if p.name == "strain.nc"
    ]
    ens_path = tmp_path / "ensemble.nc"
    assert ensemble.main(["--scene", str(path), "--out", str(ens_path), *map(str, files)]) == 0
    e = xr.open_dataset(ens_path)
    assert "vp_mean" not in e and "volumetric_strain_quantile" in e and "broken_bonds" not in e
    out = tmp_path / "report"
    assert report.main(["--scene", str(path), "--input", str(ens_path), "--out", str(out), *map(str, files)]) == 0
    local = _check_self_contained(out / "index.html")
    assert "vp_realizations.png" not in local and "ensemble_maps.png" in local
    assert "shot_gathers.png" not in local and "metric_histograms.png" in local
    assert "Not available" in (out / "index.html").read_text()


def test_report_bad_input_exit_2_nothing_written(tmp_path, small_ensemble, capsys):
    _, scene_path, ens_path, files = small_ensemble
    strain = next(p for p in files if p.name == "strain.nc")
    cases = {
        "missing ensemble": ["--input", str(tmp_path / "nope.nc")],
        "not an ensemble": ["--input", str(strain)],
        "bad file": ["--input", str(ens_path), str(tmp_path / "missing.nc")],
        "bad compare": ["--input", str(ens_path), "--compare", str(strain)],
        "bad study": ["--input", str(ens_path), "--study", str(ens_path)],
    }
    precious = tmp_path / "results"
    precious.mkdir()
    (precious / "ensemble.nc").write_text("keep me")
    cases["not a report folder"] = ["--input", str(ens_path), "--out", str(precious)]
    for case, args in cases.items():
        out = tmp_path / "out" / "report"
        rc = report.main(["--scene", str(scene_path), "--out", str(out), *args])
        err = capsys.readouterr().err.strip()
        assert rc == 2, case
        assert len(err.splitlines()) == 1 and err.startswith("pipeline.report: error:"), (case, err)
        assert not out.exists() and not list((tmp_path / "out").glob(".*")), case
    assert (precious / "ensemble.nc").read_text() == "keep me"


def test_every_figure_has_a_snakemake_caption():
    for stem in report.FIGURES:
        caption = ROOT / "workflow" / "report" / f"{stem}.rst"
        assert caption.is_file(), caption
        assert caption.read_text().strip()


def test_report_includes_study_tables_and_pareto_figures(tmp_path, small_ensemble):
    from pipeline.io import write_dataset

    _, scene_path, ens_path, files = small_ensemble
    attrs = {"units": "1", "long_name": "test"}
    study = xr.Dataset(
        {
            "knob": ("setting", np.array(["reference", "dt_safety", "dt_safety"], dtype=object), attrs),
            "label": ("setting", np.array(["reference", "dt_safety=0.2", "dt_safety=0.3"], dtype=object), attrs),
            "wall_time": ("setting", [10.0, 5.0, 3.0], {"units": "s", "long_name": "wall time"}),
            "volumetric_strain_misfit": ("setting", [0.0, 0.2, 0.5], attrs),
            "volumetric_strain_noise": ("setting", [0.3, 0.3, 0.3], attrs),
        },
        coords={"setting": ("setting", np.arange(3), attrs)},
        attrs={"study_name": "toy", "study_seeds": "1 2", "study_description": "A toy sweep."},
    )
    study_path = write_dataset(study, tmp_path / "study.nc", stage="study")
    out = tmp_path / "report"
    rc = report.main(
        [
            "--scene",
            str(scene_path),
            "--input",
            str(ens_path),
            "--out",
            str(out),
            "--study",
            str(study_path),
            *map(str, files),
        ]
    )
    assert rc == 0
    local = _check_self_contained(out / "index.html")
    assert "study_toy_pareto_dt_safety.png" in local
    page = (out / "index.html").read_text()
    assert "Speed against accuracy" in page and "dt_safety=0.3" in page
    not_a_study = report.main(
        ["--scene", str(scene_path), "--input", str(ens_path), "--out", str(tmp_path / "r2"), "--study", str(ens_path)]
    )
    assert not_a_study == 2 and not (tmp_path / "r2").exists()
