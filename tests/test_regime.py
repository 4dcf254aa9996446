"""Failure regimes: the number Pi, the classification rule, the map's table and figure, the
friction test's statistics, and the fault metric on real bands of the three regimes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pipeline import metrics, pack, regime
from pipeline.config import ConfigError, load_scene
from pipeline.regime_friction import compare, dip_statistics, estimate_cost, welch

from .conftest import ROOT

SCENES = ROOT / "config" / "scenes"
BANDS = Path(__file__).parent / "data" / "default_scene_shear_bands.npz"


def test_pi_of_the_paper_scene_as_printed():
    """K = 7.8 GPa, r0 = 0.05 R_min, R in [0.625, 1.25] m, 500 m cover: Pi = 10.6 (a cantilever)."""
    scene = load_scene(SCENES / "paper_homogeneous_mu03_as_printed.yaml")
    strength = 7.8e9 * 0.05 * 0.625 / (2 * 0.9375)
    assert regime.lattice_tensile_strength(scene) == pytest.approx(strength, rel=1e-12)
    assert regime.lithostatic_stress(scene) == pytest.approx(2500 * 9.81 * 500, rel=1e-12)
    assert regime.pi_number(scene) == pytest.approx(10.6, abs=0.05)


@pytest.mark.parametrize("name", ["paper_homogeneous_mu03", "paper_homogeneous_mu01", "paper_layered"])
def test_shipped_paper_scenes_are_in_the_shear_fault_regime(name):
    """Pi at most the map's shear-fault bound, tensile strength a few MPa (sandstone)."""
    scene = load_scene(SCENES / f"{name}.yaml")
    for material in scene.materials:
        assert regime.pi_number(scene, material) <= regime.SHEAR_FAULT_MAX_PI
        assert 1e6 <= regime.lattice_tensile_strength(scene, material) <= 10e6


def test_default_scene_is_in_the_shear_fault_regime(scene):
    assert regime.pi_number(scene) <= regime.SHEAR_FAULT_MAX_PI


def test_with_pi_sets_the_number_through_the_bond_range(scene):
    for pi in (0.1, 0.45, 10.0):
        changed = regime.with_pi(scene, pi, friction_dynamic=0.1)
        assert regime.pi_number(changed) == pytest.approx(pi, rel=1e-12)
        assert changed.materials["rock"].friction_dynamic == 0.1
        assert changed.materials["rock"].stiffness_attraction == scene.materials["rock"].stiffness_attraction


def test_unknown_material_is_refused(scene):
    with pytest.raises(ConfigError, match="no material 'granite'"):
        regime.pi_number(scene, "granite")


@pytest.mark.parametrize(
    ("subsidence", "opening", "dip", "expected"),
    [
        (0.45, 0.0, math.nan, "cantilever"),
        (0.45, 0.5, 80.0, "cantilever"),  # a hanging wall that does not follow hangs, open or not
        (math.nan, 0.0, 70.0, "cantilever"),
        (1.0, 0.4, 88.0, "block_and_crack"),
        (0.95, 0.25, math.nan, "block_and_crack"),
        (1.0, 0.05, 72.0, "shear_fault"),
        (0.8, 0.0, 60.0, "shear_fault"),
        (1.0, 0.05, math.nan, "unclassified"),
    ],
)
def test_classification_rule(subsidence, opening, dip, expected):
    assert regime.classify(subsidence, opening, dip) == expected


def test_estimated_particle_count_matches_a_packing(scene):
    """The cost estimate's particle count is within 5 % of a real packing's."""
    d, p = scene.domain, scene.particles
    discs = pack.pack_discs(d.width, d.height, p.diameter_min, p.diameter_max, 1)
    assert estimate_cost(scene)["particles"] == pytest.approx(discs.x.size, rel=0.05)


def test_estimated_steps_follow_the_driver_time_step(scene):
    """Faulting steps = slip / (rate tau) + ramp_time / (2 tau) with tau = dt_safety sqrt(m_min / K)."""
    est = estimate_cost(scene)
    tau = 0.1 * math.sqrt(2500.0 * math.pi * 1.0**2 / 1.0e9)
    assert est["timestep"] == pytest.approx(tau, rel=1e-12)
    slip = 12.0 / math.sin(math.radians(60.0))
    ramp = scene.fault.ramp_time / (2.0 * tau)
    assert est["steps"] == pytest.approx(slip / (scene.fault.rate * tau) + ramp + 0.42 / tau, rel=1e-9)


def test_welch_against_known_values():
    """scipy's Welch test: identical samples p = 1; well separated ones p tiny; NaN dropped."""
    a = [70.0, 71.0, 72.0, 73.0]
    assert welch(a, a)["p"] == pytest.approx(1.0)
    res = welch(a, [60.0, 61.0, 62.0, 63.0, None, math.nan])
    assert res["difference"] == pytest.approx(10.0)
    assert res["p"] < 1e-4 and res["n_b"] == 4
    # t = diff / sqrt(s1^2/n1 + s2^2/n2) with s^2 = 5/3
    assert res["t"] == pytest.approx(10.0 / math.sqrt(2 * (5.0 / 3.0) / 4), rel=1e-12)
    assert math.isnan(welch([1.0], [2.0, 3.0])["p"])


def _run(seed: int, mu: float, dips: list[float]) -> dict:
    n = len(dips)
    return {
        "seed": seed,
        "friction_dynamic": mu,
        "throws": [4.0 * (k + 1) for k in range(n)],
        "dip": dips,
        "dip_lower": dips,
        "dip_upper": dips,
        "width": [5.0] * n,
        "subsidence": [1.0] * n,
        "broken_fraction": [0.1] * n,
        "opening": [0.0] * n,
        "regime": "shear_fault" if math.isfinite(dips[-1]) else "unclassified",
    }


def test_dip_statistics_count_runs_without_a_fault():
    runs = [_run(1, 0.1, [math.nan, 70.0]), _run(2, 0.1, [65.0, 72.0]), _run(3, 0.1, [67.0, 74.0])]
    st = dip_statistics(runs)
    assert st["no_fault"] == [1, 0]
    assert st["dip"]["n"] == [2, 3]
    assert st["dip"]["mean"][1] == pytest.approx(72.0)
    assert st["dip"]["se"][1] == pytest.approx(2.0 / math.sqrt(3.0))
    other = dip_statistics([_run(k, 0.3, [80.0 + k, 80.0 + k]) for k in range(3)])
    rows = compare(st, other)
    assert [r["throw"] for r in rows] == [4.0, 8.0]
    assert rows[1]["difference"] == pytest.approx(72.0 - 81.0)


def _summary(runs_a: list[dict], runs_b: list[dict], overrides: dict | None = None) -> dict:
    scenes = {"weak": dip_statistics(runs_a), "strong": dip_statistics(runs_b)}
    for name, runs in (("weak", runs_a), ("strong", runs_b)):
        scenes[name].update(friction_dynamic=runs[0]["friction_dynamic"], particles=100, steps=1000)
        scenes[name]["dem_wall_time"] = [1.0] * len(runs)
    return {
        "device": "cpu",
        "overrides": overrides or {},
        "wall_time": 2.0,
        "plan": {},
        "scenes": scenes,
        "welch": {"a": "weak", "b": "strong", "by_throw": compare(scenes["weak"], scenes["strong"])},
    }


def test_pooled_summaries_equal_one_summary_of_every_seed(tmp_path):
    """friction-pool over two seed ranges gives the statistics and the test of all the seeds in
    one summary; summaries of other experiments or of the same seeds are refused."""
    import json

    from pipeline.regime import main
    from pipeline.regime_friction import pool_summaries

    rng = np.random.default_rng(3)
    weak = [_run(k, 0.1, list(75.0 + rng.normal(0, 2, 3))) for k in range(1, 9)]
    strong = [_run(k, 0.3, list(80.0 + rng.normal(0, 2, 3))) for k in range(1, 9)]
    weak[5]["dip"][0] = math.nan  # a run without a band at the first throw
    whole = _summary(weak, strong)
    first, second = _summary(weak[:3], strong[:3]), _summary(weak[3:], strong[3:])
    pooled = pool_summaries([("first.json", first), ("second.json", second)])
    for name in ("weak", "strong"):
        for key in ("seeds", "dip", "width", "no_fault", "regimes", "dem_wall_time"):
            assert pooled["scenes"][name][key] == whole["scenes"][name][key], key  # the same numbers, same code
    assert pooled["scenes"]["weak"]["no_fault"] == [1, 0, 0]
    for got, want in zip(pooled["welch"]["by_throw"], whole["welch"]["by_throw"], strict=True):
        assert got == pytest.approx(want, rel=1e-12)
    assert pooled["wall_time"] == 4.0 and pooled["pooled_from"] == ["first.json", "second.json"]

    paths = []
    for k, summary in enumerate((first, second)):
        paths.append(tmp_path / f"s{k}.json")
        paths[-1].write_text(json.dumps(summary))
    assert main(["friction-pool", *map(str, paths), "--out", str(tmp_path / "pooled.json")]) == 0
    assert json.loads((tmp_path / "pooled.json").read_text())["scenes"]["weak"]["seeds"] == list(range(1, 9))
    with pytest.raises(ConfigError, match=r"seeds \[1, 2, 3\] are in more than one summary"):
        pool_summaries([("a.json", first), ("b.json", first)])
    other = _summary(weak[3:], strong[3:], overrides={"particles.diameter_min": 7.5})
    with pytest.raises(ConfigError, match="b.json: overrides"):
        pool_summaries([("a.json", first), ("b.json", other)])
    stronger = _summary(weak[3:], strong[3:])
    stronger["scenes"]["weak"]["friction_dynamic"] = 0.2
    with pytest.raises(ConfigError, match="b.json: scenes.weak.friction_dynamic"):
        pool_summaries([("a.json", first), ("b.json", stronger)])
    other_packings = _summary(weak[3:], strong[3:])
    other_packings["scenes"]["weak"]["particles"] = 103  # another seed's packing: not refused
    pooled = pool_summaries([("a.json", first), ("b.json", other_packings)])
    assert pooled["scenes"]["weak"]["particles_by_summary"] == [100, 103]


def test_map_table_summary_and_figure(tmp_path):
    runs = []
    for pi, regime_name, sub in ((0.3, "shear_fault", 1.0), (10.0, "cantilever", 0.4)):
        for seed in (1, 2):
            m = regime.RunMeasure(
                pi=pi, friction_dynamic=0.3, seed=seed, tensile_strength=pi * 1e6, lithostatic_stress=1e6
            )
            m.throws = [6.0, 12.0]
            m.subsidence = [sub, sub]
            m.broken_fraction = [0.1, 0.2]
            m.opening = [0.0, 0.01]
            m.dip = [70.0 + seed, 72.0 + seed] if regime_name == "shear_fault" else [math.nan, math.nan]
            m.dip_lower = m.dip_upper = m.width = m.dip
            m.flag = [0, 0] if regime_name == "shear_fault" else [3, 3]
            m.regime = regime_name
            runs.append(m)
    rows = regime.table_rows(runs)
    assert len(rows) == 8
    path = regime.write_csv(rows, tmp_path / "map.csv")
    back = regime.read_csv(path)
    assert back[1]["dip"] == pytest.approx(73.0) and back[1]["regime"] == "shear_fault"
    points = regime.summary(back)
    assert [p["regime"] for p in points] == ["shear_fault", "cantilever"]
    assert points[0]["dip"] == pytest.approx(73.5) and points[0]["dip_n"] == 2
    assert points[1]["dip_n"] == 0 and math.isnan(points[1]["dip"])
    table = regime.markdown_table(points, 1e6)
    assert "| 0.3 | 0.3 | 0.3 | 0.30 | 2 | shear_fault (2/0/0/0)" in table
    assert regime.plot_map(back, tmp_path / "map.png").stat().st_size > 10_000


def test_regime_map_study_file_loads():
    study = regime.load_map(ROOT / "config" / "regime" / "regime_map.yaml")
    assert study.pi and study.friction_dynamic and len(study.seeds) >= 3


def test_regime_map_study_refuses_bad_keys(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"name: x\nscene: {ROOT / 'config' / 'config.yaml'}\nseeds: [1]\npi: [0]\nfriction_dynamic: [0.3]\n")
    with pytest.raises(ConfigError, match="pi.0"):
        regime.load_map(bad)


# ------------------------------------------------------------------ real bands (a fixture)


@pytest.fixture(scope="module")
def bands():
    """Final-throw (12 m) maximum shear strain of three default-geometry runs (seed 1, mu_d 0.3):
    Pi 0.45 (shear fault), 2.3 (block and crack), 10 (cantilever)."""
    with np.load(BANDS) as data:
        return {k: data[k].astype(float) for k in data.files}


def test_metric_finds_the_real_shear_fault(bands):
    fit = metrics.fit_fault_band(bands["x"], bands["z"], bands["shear_fault"], 0.05, "right")
    assert fit.ok and fit.flag == metrics.FLAG_OK
    assert 70.0 <= fit.dip <= 85.0, fit
    assert fit.z_top - fit.z_bottom > 0.8 * 60.0  # through-going


def test_metric_reports_no_fault_for_the_real_cantilever(bands):
    fit = metrics.fit_fault_band(bands["x"], bands["z"], bands["cantilever"], 0.05, "right")
    assert not fit.ok and fit.flag != metrics.FLAG_OK


def test_metric_finds_the_real_crack_steep(bands):
    fit = metrics.fit_fault_band(bands["x"], bands["z"], bands["block_and_crack"], 0.05, "right")
    assert fit.ok and fit.dip > 80.0, fit


def test_report_section_of_a_map(tmp_path):
    m = regime.RunMeasure(pi=0.3, friction_dynamic=0.3, seed=1, tensile_strength=3e5, lithostatic_stress=1e6)
    m.throws, m.subsidence, m.broken_fraction, m.opening = [12.0], [1.0], [0.2], [0.01]
    m.dip = m.dip_lower = m.dip_upper = [74.0]
    m.width, m.flag, m.regime = [8.0], [0], "shear_fault"
    table = regime.write_csv(regime.table_rows([m]), tmp_path / "map.csv")
    html = regime.report_section(table, tmp_path)
    assert '<h2 id="regimes">' in html and "<td>shear_fault (1/0/0/0)</td>" in html
    assert (tmp_path / "regime_map_map.png").exists()


@pytest.mark.slow
def test_friction_command_end_to_end(tmp_path, scene_dict):
    """Two tiny scenes (mu_d 0.3 and 0.1), two seeds each, a layered one for Vp panels."""
    import json

    import yaml

    from pipeline.regime import main

    small = {
        "domain": {"width": 80.0, "height": 20.0},
        "layers": [{"material": "rock", "top": 20.0}],
        "fault": {**scene_dict["fault"], "x0": 30.0, "throw": 4.0},
        "snapshots": {"throws": [2.0, 4.0]},
        "grid": {"spacing": 2.0, "window": {"x_min": 0.0, "x_max": 80.0, "z_min": 0.0, "z_max": 20.0}},
        "outputs": ["packing", "dem", "strain", "model"],
    }
    paths = []
    for name, mu in (("tiny_mu03", 0.3), ("tiny_mu01", 0.1)):
        data = {**scene_dict, **small, "name": name}
        data.pop("acquisition")
        data["materials"] = {"rock": {**scene_dict["materials"]["rock"], "friction_dynamic": mu}}
        paths.append(tmp_path / f"{name}.yaml")
        paths[-1].write_text(yaml.safe_dump(data))
    out = tmp_path / "summary.json"
    args = ["friction", "--scene", str(paths[0]), "--scene", str(paths[1]), "--layered", str(paths[0])]
    args += ["--seeds", "2", "--layered-seeds", "2", "--out", str(out), "--figures", str(tmp_path / "fig")]
    assert main(args) == 0
    summary = json.loads(out.read_text())
    assert set(summary["scenes"]) == {"tiny_mu03", "tiny_mu01"}
    assert summary["scenes"]["tiny_mu01"]["friction_dynamic"] == 0.1
    assert summary["scenes"]["tiny_mu03"]["throws"] == [2.0, 4.0]
    assert [r["throw"] for r in summary["welch"]["by_throw"]] == [2.0, 4.0]
    assert len(summary["scenes"]["tiny_mu03"]["dip"]["values"]) == 2
    for name in ("tiny_mu03_volumetric_strain.png", "tiny_mu01_max_shear_strain.png", "tiny_mu03_vp.png"):
        assert (tmp_path / "fig" / name).stat().st_size > 5_000


@pytest.mark.parametrize("jobs", [1, 2])
def test_run_in_workers_keeps_task_order_and_reports_each(jobs):
    tasks = [(7, 2), (9, 4), (1, 1), (100, 7)]
    seen = []
    got = regime.run_in_workers(divmod, tasks, jobs, on_done=lambda i, r: seen.append((i, r)))
    assert got == [divmod(*t) for t in tasks]
    assert sorted(seen) == list(enumerate(got))
    with pytest.raises(ZeroDivisionError):
        regime.run_in_workers(divmod, [(1, 0)], jobs)
