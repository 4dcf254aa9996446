"""Tests of the ``pack`` stage: density, overlaps, size distribution, determinism, layering, CLI.

Tolerances used here:
- overlap: every disc-disc and disc-wall overlap <= ``OVERLAP_TOLERANCE_FACTOR * R_min``
  (1e-3 R_min), checked by brute force over all pairs, independently of the k-d tree;
- radius distribution: Kolmogorov-Smirnov test of the realised diameters against
  U(diameter_min, diameter_max), alpha = 1e-3 (fixed seeds, so the outcome is reproducible);
- solid fraction >= 0.80 over the whole domain and over its interior.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy import stats
from scipy.spatial.distance import pdist

from pipeline import pack
from pipeline.cli import StageError
from pipeline.config import scene_from_dict
from pipeline.io import VarSpec, read_dataset
from pipeline.packing_kernels import (
    contact_pairs,
    coordination_numbers,
    draw_radii,
    max_overlap,
    rectangle_solid_fraction,
    relax_overlaps,
)

ALPHA = 1e-3
DEFAULT_SCENE = Path(__file__).resolve().parent.parent / "config" / "config.yaml"
BOX = (100.0, 50.0, 1.25, 2.5)  # width, height, d_min, d_max: the paper's sizes, ~1400 discs


@pytest.fixture(scope="module")
def packed():
    """A packing of a 100 x 50 m box with the paper's disc sizes (seed 11)."""
    w, h, dmin, dmax = BOX
    return pack.pack_discs(w, h, dmin, dmax, seed=11)


@pytest.fixture(scope="module")
def demo_dataset(scene):
    """The packing.nc dataset of the default scene, realization 0."""
    d, p = scene.domain, scene.particles
    packing = pack.pack_discs(d.width, d.height, p.diameter_min, p.diameter_max, scene.seed_of(0))
    return pack.packing_dataset(scene, packing)


def _pair_overlaps(packing) -> np.ndarray:
    """R_i + R_j - d_ij over all pairs (brute force)."""
    centres = np.column_stack([packing.x, packing.z])
    d = pdist(centres)
    r = packing.radius
    i, j = np.triu_indices(r.size, k=1)
    return r[i] + r[j] - d


# --- density -------------------------------------------------------------------------------


def test_solid_fraction_at_least_080(packed, demo_dataset):
    metrics = pack.packing_metrics(packed, 0.05 * 0.625)
    assert metrics["solid_fraction"] >= 0.80
    assert metrics["solid_fraction_interior"] >= 0.80
    assert demo_dataset.attrs["solid_fraction"] >= 0.80
    assert demo_dataset.attrs["solid_fraction_interior"] >= 0.80
    # the domain fraction is the disc area over the box area (no disc crosses a wall)
    area = math.pi * np.sum(packed.radius**2) / (packed.width * packed.height)
    assert metrics["solid_fraction"] == pytest.approx(area, rel=1e-6)


def test_coordination_is_that_of_a_dense_packing(demo_dataset, scene):
    # Random dense disc packings have ~3-4 contacts per disc; a loose one far fewer.
    assert 3.0 <= demo_dataset.attrs["mean_coordination_interior"] <= 5.0
    assert demo_dataset.attrs["contact_gap"] == pytest.approx(scene.bond_range)


def test_packing_is_homogeneous_and_isotropic(packed):
    # no holes or clusters: every 10 x 10 m window of the interior is about as dense as the whole
    windows = [
        rectangle_solid_fraction(packed.x, packed.z, packed.radius, a, a + 10.0, b, b + 10.0)
        for a in np.arange(5.0, 95.0, 10.0)
        for b in np.arange(5.0, 45.0, 10.0)
    ]
    assert 0.75 <= min(windows) and max(windows) <= 0.90
    # no preferred contact direction (no rows, no lattice): the contact fabric tensor's
    # eigenvalues differ by less than 0.05 (sampling noise ~ 1/sqrt(contacts) ~ 0.02)
    i, j, _ = contact_pairs(packed.x, packed.z, packed.radius, 0.05 * 0.625)
    nx, nz = packed.x[j] - packed.x[i], packed.z[j] - packed.z[i]
    norm = np.hypot(nx, nz)
    nx, nz = nx / norm, nz / norm
    fabric = np.array([[np.mean(nx * nx), np.mean(nx * nz)], [np.mean(nx * nz), np.mean(nz * nz)]])
    low, high = np.linalg.eigvalsh(fabric)
    assert high - low < 0.05
    # and no hexagonal order: the global bond-orientational order |<exp(6 i theta)>| stays small
    assert abs(np.mean(np.exp(6j * np.arctan2(nz, nx)))) < 0.1


# --- overlaps and walls ----------------------------------------------------------------------


def test_no_overlap_beyond_tolerance(packed):
    tol = pack.OVERLAP_TOLERANCE_FACTOR * 0.5 * BOX[2]
    assert packed.tolerance == pytest.approx(tol)
    overlaps = _pair_overlaps(packed)
    assert overlaps.max() <= tol
    assert max_overlap(packed.x, packed.z, packed.radius, packed.width, packed.height) <= tol
    # the relaxation really did work: many pairs touch (within 5% of R_min)
    assert np.count_nonzero(overlaps > -0.05 * 0.625) > packed.radius.size


def test_discs_inside_the_box(packed):
    tol = packed.tolerance
    r = packed.radius
    assert np.all(packed.x - r >= -tol)
    assert np.all(packed.x + r <= packed.width + tol)
    assert np.all(packed.z - r >= -tol)
    assert np.all(packed.z + r <= packed.height + tol)


def test_max_overlap_and_coordination_on_known_discs():
    # three unit discs in a row: the first two overlap by 0.1, the last two touch exactly
    x = np.array([1.0, 2.9, 4.9])
    z = np.array([1.0, 1.0, 1.0])
    r = np.ones(3)
    assert max_overlap(x, z, r, 10.0, 10.0) == pytest.approx(0.1)
    assert coordination_numbers(x, z, r, 1e-9).tolist() == [1, 2, 1]
    # a disc poking 0.2 through the right wall
    assert max_overlap(np.array([9.2]), np.array([5.0]), np.ones(1), 10.0, 10.0) == pytest.approx(0.2)


def test_relaxation_refuses_to_claim_an_impossible_packing():
    # 0.95 is above any disc packing of this mixture: the stage must fail, not pass it off
    with pytest.raises(StageError, match="did not converge"):
        pack.pack_discs(20.0, 20.0, 1.25, 2.5, seed=3, fraction=0.95, max_iterations=300, max_thinning=0)


def test_small_box_target_and_random_thinning():
    # boxes a few discs high get a lower target; paper-size boxes keep TARGET_FRACTION
    assert pack.target_fraction(2000.0, 500.0, 1.25, 2.5) == pack.TARGET_FRACTION
    assert pack.target_fraction(20.0, 10.0, 1.25, 2.5) < pack.TARGET_FRACTION
    # a box 4 large discs high jams at first; thinning at random removes a few discs, then it packs
    p = pack.pack_discs(20.0, 10.0, 1.25, 2.5, seed=3)
    assert p.removed >= 1
    assert _pair_overlaps(p).max() <= p.tolerance
    assert max_overlap(p.x, p.z, p.radius, p.width, p.height) <= p.tolerance


def test_relax_overlaps_removes_a_single_overlap():
    x, z, st = relax_overlaps(np.array([4.0, 5.0]), np.array([5.0, 5.0]), np.ones(2), 10.0, 10.0, tolerance=1e-6)
    assert st.converged
    assert math.hypot(x[1] - x[0], z[1] - z[0]) >= 2.0 - 1e-6


# --- size distribution -----------------------------------------------------------------------


def test_realised_diameters_are_uniform(packed, demo_dataset, scene):
    w, h, dmin, dmax = BOX
    p = stats.kstest(2.0 * packed.radius, stats.uniform(loc=dmin, scale=dmax - dmin).cdf).pvalue
    assert p > ALPHA
    sp = scene.particles
    diam = 2.0 * demo_dataset["radius"].values
    p = stats.kstest(diam, stats.uniform(loc=sp.diameter_min, scale=sp.diameter_max - sp.diameter_min).cdf).pvalue
    assert p > ALPHA
    assert diam.min() >= sp.diameter_min and diam.max() <= sp.diameter_max


def test_ks_test_has_power_against_a_size_bias(packed):
    # the same test rejects a mild bias: discs 5% too large
    w, h, dmin, dmax = BOX
    p = stats.kstest(2.0 * packed.radius * 1.05, stats.uniform(loc=dmin, scale=dmax - dmin).cdf).pvalue
    assert p < ALPHA


def test_no_size_segregation(packed):
    # large and small discs are mixed: bottom and top halves, left and right halves, same sizes
    r, z, x = packed.radius, packed.z, packed.x
    low = z < packed.height / 2
    left = x < packed.width / 2
    assert stats.ks_2samp(r[low], r[~low]).pvalue > ALPHA
    assert stats.ks_2samp(r[left], r[~left]).pvalue > ALPHA


def test_radius_histogram_matches_radii(demo_dataset, scene):
    counts = demo_dataset["radius_histogram"].values
    edges = demo_dataset["radius_bin_edges"].values
    assert counts.sum() == demo_dataset.sizes["particle"]
    assert edges[0] == pytest.approx(scene.particles.radius_min)
    assert edges[-1] == pytest.approx(scene.particles.radius_max)
    # uniform diameters: equal expected counts per bin; chi-square at alpha
    assert stats.chisquare(counts).pvalue > ALPHA


def test_draw_radii_reaches_the_target_area():
    rng = np.random.default_rng(0)
    r = draw_radii(rng, 1000.0, 0.8, 1.0, 2.0)
    area = math.pi * np.cumsum(r**2)
    assert area[-1] >= 800.0 > area[-2]


# --- determinism ---------------------------------------------------------------------------


def test_same_seed_same_packing(packed):
    w, h, dmin, dmax = BOX
    again = pack.pack_discs(w, h, dmin, dmax, seed=11)
    for name in ("x", "z", "radius"):
        assert np.array_equal(getattr(packed, name), getattr(again, name))


def test_different_seed_different_packing(packed):
    w, h, dmin, dmax = BOX
    other = pack.pack_discs(w, h, dmin, dmax, seed=12)
    n = min(other.radius.size, packed.radius.size)
    assert not np.array_equal(other.radius[:n], packed.radius[:n])
    assert not np.allclose(np.sort(other.x[:n]), np.sort(packed.x[:n]))


# --- layering ------------------------------------------------------------------------------


@pytest.fixture()
def layered_scene(scene_dict):
    d = scene_dict
    d["materials"]["shale"] = {**d["materials"]["rock"], "particle_density": 2100.0, "friction_dynamic": 0.2}
    d["layers"] = [{"material": "shale", "top": 25.0}, {"material": "rock", "top": d["domain"]["height"]}]
    return scene_from_dict(d)


def test_material_and_layer_by_centre_height(layered_scene):
    s = layered_scene
    packing = pack.pack_discs(s.domain.width, s.domain.height, s.particles.diameter_min, s.particles.diameter_max, 5)
    ds = pack.packing_dataset(s, packing)
    z = ds["z"].values
    layer = ds["layer"].values
    material = ds["material"].values
    assert np.array_equal(layer, (z >= 25.0).astype(np.int32))
    names = s.material_names  # rock, shale
    assert np.array_equal(material, np.where(z >= 25.0, names.index("rock"), names.index("shale")))
    assert ds.attrs["material_names"] == " ".join(names)
    assert ds["material"].attrs["flag_meanings"] == " ".join(names)
    assert ds["material"].dtype == np.int32 and ds["layer"].dtype == np.int32
    rho = np.where(z >= 25.0, 2500.0, 2100.0)
    np.testing.assert_allclose(ds["mass"].values, rho * math.pi * ds["radius"].values ** 2, rtol=1e-12)
    # both layers are populated and the packing is as dense below as above the interface
    assert 0 < layer.mean() < 1


def test_assign_layers_on_interfaces():
    layer, material = pack.assign_layers(np.array([0.0, 9.999, 10.0, 19.0, 20.0, 25.0]), [10.0, 20.0], [1, 0])
    assert layer.tolist() == [0, 0, 1, 1, 1, 1]
    assert material.tolist() == [1, 1, 0, 0, 0, 0]


# --- solid fraction helper -----------------------------------------------------------------


def test_rectangle_solid_fraction_clips_cut_discs():
    one = np.ones(1)
    # centred on a side: half the disc; on a corner: a quarter
    assert rectangle_solid_fraction(np.array([0.0]), np.array([5.0]), one, 0, 10, 0, 10) == pytest.approx(
        0.5 * math.pi / 100, rel=1e-9
    )
    assert rectangle_solid_fraction(np.array([0.0]), np.array([0.0]), one, 0, 10, 0, 10) == pytest.approx(
        0.25 * math.pi / 100, rel=1e-4
    )
    # off-centre corner cut against the exact area of the disc in the quadrant x > 0, z > 0
    a, b = 0.3, 0.2  # centre
    exact = _disc_quadrant_area(a, b)
    got = rectangle_solid_fraction(np.array([a]), np.array([b]), one, 0, 10, 0, 10) * 100
    assert got == pytest.approx(exact, rel=1e-3)


def _disc_quadrant_area(a: float, b: float) -> float:
    """Area of the unit disc centred at (a, b) in x > 0, z > 0 (fine midpoint rule in x)."""
    n = 200_000
    x = -1.0 + (np.arange(n) + 0.5) * (2.0 / n)
    half = np.sqrt(1.0 - x**2)
    inside = (a + x) > 0
    chord = np.clip(b + half - np.maximum(b - half, 0.0), 0.0, None)
    return float(np.sum(chord[inside]) * (2.0 / n))


# --- command line --------------------------------------------------------------------------

PACKING_SPEC = {
    "x": VarSpec("m", ("particle",)),
    "z": VarSpec("m", ("particle",)),
    "radius": VarSpec("m", ("particle",)),
    "mass": VarSpec("kg m-1", ("particle",)),
    "material": VarSpec("1", ("particle",)),
    "layer": VarSpec("1", ("particle",)),
    "radius_histogram": VarSpec("count", ("radius_bin",)),
    "radius_bin_edges": VarSpec("m", ("radius_bin_edge",)),
}


def test_cli_writes_a_valid_packing(tmp_path, scene):
    out = tmp_path / "r0" / "packing.nc"
    assert pack.main(["--scene", str(DEFAULT_SCENE), "--realization", "1", "--out", str(out)]) == 0
    ds = read_dataset(out, PACKING_SPEC)
    assert ds.attrs["stage"] == "pack"
    assert ds.attrs["realization"] == 1 and ds.attrs["seed"] == scene.seed_of(1)
    assert ds.attrs["scene_sha256"] == scene.sha256
    assert ds["z"].attrs["positive"] == "up"
    n = ds.sizes["particle"]
    assert ds.attrs["n_particles"] == n
    for key in ("solid_fraction", "mean_coordination", "max_overlap", "overlap_tolerance"):
        assert key in ds.attrs
    assert ds.attrs["max_overlap"] <= ds.attrs["overlap_tolerance"]
    assert np.all(ds["z"].values >= 0) and np.all(ds["z"].values <= scene.domain.height)
    assert [p.name for p in out.parent.iterdir()] == ["packing.nc"]  # no temporary left behind
    # the next stage accepts it
    driver = pytest.importorskip("pipeline.fault.driver")
    driver.read_packing(out, scene)


def test_cli_refuses_a_bad_scene(tmp_path, scene_dict, capsys):
    scene_dict["particles"]["diameter_min"] = -1.0
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(scene_dict))
    out = tmp_path / "packing.nc"
    assert pack.main(["--scene", str(bad), "--realization", "0", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "particles.diameter_min" in err
    assert not out.exists() and list(tmp_path.iterdir()) == [bad]


def test_cli_refuses_an_unknown_realization(tmp_path, capsys):
    out = tmp_path / "packing.nc"
    assert pack.main(["--scene", str(DEFAULT_SCENE), "--realization", "99", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "realizations.seeds" in err
    assert not out.exists()


# --- scale (slow) --------------------------------------------------------------------------


@pytest.mark.slow
def test_paper_scene_packs_within_a_minute():
    import time

    t0 = time.perf_counter()
    packing = pack.pack_discs(2000.0, 500.0, 1.25, 2.5, seed=1)
    seconds = time.perf_counter() - t0
    assert 2.7e5 < packing.radius.size < 3.1e5
    metrics = pack.packing_metrics(packing, 0.05 * 0.625)
    assert metrics["solid_fraction"] >= 0.80
    assert metrics["max_overlap"] <= packing.tolerance
    assert seconds < 60.0
