"""Image stage: adjoint tests of the migration operators, reflector and diffractor imaging, CLI.

Synthetic data come from the stage's own two-way modelling operator (``Migrator.forward``
with receivers) in a model with sharp contrasts; the images are made in the smooth or
constant background, as reverse-time migration is used (docs/design.md §8).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import xarray as xr
from devito import configuration

from pipeline.image.driver import migrate, migrator_for, mute_direct_wave
from pipeline.image.solver import snapshot_factor, storage_bytes
from pipeline.seismic.analytic import ricker, zero_dc
from pipeline.seismic.model import FDModel
from pipeline.seismic.solver import GridLayout, choose_dt

configuration["log-level"] = "WARNING"

DX = 2.0
NX, NZ = 121, 81  # region of interest: x 0..240 m, depth 0..160 m
SO = 4
F0 = 30.0
V0, V1 = 2000.0, 2600.0  # background and the faster medium of the reflectors
VMAX = V1
RECORD = 0.2
NREC = 60  # every 4 m from 2 to 238 m
SHOT_X = (60.0, 100.0, 140.0, 180.0)
DEPTH_SR = 4.0  # source and receiver depth [m]
SETTINGS = SimpleNamespace(
    migration_velocity="undeformed",
    smoothing_length=10.0,
    laplacian_filter=True,
    illumination_epsilon=0.01,
    direct_wave_mute=True,
    memory_limit=256.0,
    dx=0.0,
    shots=0,
)


def layout() -> GridLayout:
    return GridLayout.build(NX, NZ, DX, 0.0, 0.0, 30.0, "free_surface", SO)


def time_setup() -> tuple[float, int]:
    dt = choose_dt(DX, VMAX, SO)
    return dt, int(round(RECORD / dt)) + 1


@pytest.fixture(scope="module")
def migrator():
    dt, nt = time_setup()
    return migrator_for(layout(), SO, dt, nt, VMAX, NREC, snapshot_factor(dt, F0))


def model(vp: np.ndarray) -> FDModel:
    return FDModel(vp, vp / np.sqrt(3), np.full(vp.shape, 2000.0), 0.0, 0.0, DX, (DX, DX))


def grid_xz() -> tuple[np.ndarray, np.ndarray]:
    x = DX * np.arange(NX)
    d = DX * np.arange(NZ)
    return np.meshgrid(x, d, indexing="ij")


def shots_for(migrator, true: FDModel) -> xr.Dataset:
    """Model the shots of ``SHOT_X`` in ``true`` with the two-way operator: a shots.nc-like dataset."""
    lay = migrator.layout
    dt, nt = migrator.dt, migrator.nt
    t = dt * np.arange(nt)
    wavelet = zero_dc(ricker(t, F0), dt, F0)
    rec_x = 2.0 + 4.0 * np.arange(NREC)
    rec_xz = np.column_stack([rec_x, np.full(NREC, DEPTH_SR)])
    migrator.set_model(lay.pad(true.vp), lay.pad(true.rho))
    traces = np.zeros((len(SHOT_X), 1, NREC, nt), dtype=np.float32)
    for k, sx in enumerate(SHOT_X):
        src = (sx, DEPTH_SR)
        traces[k, 0] = migrator.forward(src, migrator.point_source(src, wavelet), rec_xz)
    return xr.Dataset(
        {
            "traces": (("shot", "component", "receiver", "time"), traces),
            "source_x": (("shot",), np.asarray(SHOT_X)),
            "source_depth": (("shot",), np.full(len(SHOT_X), DEPTH_SR)),
            "receiver_x": (("receiver",), rec_x),
            "receiver_depth": (("receiver",), np.full(NREC, DEPTH_SR)),
            "wavelet": (("time",), wavelet),
        },
        coords={"time": ("time", t), "component": ("component", ["pressure"])},
        attrs={"dt": dt, "peak_frequency": F0, "space_order": SO, "dx": DX},
    )


def image_of(migrator, true_vp: np.ndarray, mig_vp: np.ndarray, scattered: bool = False) -> np.ndarray:
    """Image of the shots modelled in ``true_vp``; ``scattered``: of the data minus those of
    the migration model (no direct wave, so no mute)."""
    shots = shots_for(migrator, model(true_vp))
    settings = SETTINGS
    if scattered:
        background = shots_for(migrator, model(mig_vp))
        shots["traces"] = shots["traces"] - background["traces"]
        settings = SimpleNamespace(**{**vars(SETTINGS), "direct_wave_mute": False})
    res = migrate(model(mig_vp), shots, migrator.layout, vmax=VMAX, settings=settings)
    return res["image"]  # (nx, nz)


# -- adjoint tests ---------------------------------------------------------------------------
def _adjoint_model() -> tuple[np.ndarray, np.ndarray]:
    """A random medium with vacuum (a subsided block under air) on the full grid."""
    rng = np.random.default_rng(7)
    shape = layout().shape
    vp = rng.uniform(V0, V1, shape)
    rho = rng.uniform(1800.0, 2600.0, shape)
    lay = layout()
    vp[lay.npml + 70 :, : lay.n_top + 3] = 0.0  # air above the hanging wall
    rho[vp == 0] = 0.0
    return vp, rho


def test_adjoint_of_forward_modelling(migrator):
    """<F s, d> = <s, F^T d> for source -> receivers, free surface and vacuum included.

    float32 arithmetic: the relative mismatch measured is ~3e-7; the bound is 1e-5.
    """
    rng = np.random.default_rng(11)
    migrator.set_model(*_adjoint_model())
    nt = migrator.nt
    src = (101.3, 9.7)
    rec = np.column_stack([np.linspace(3.0, 237.0, NREC), rng.uniform(5.0, 30.0, NREC)])
    s = rng.standard_normal(nt)
    d = rng.standard_normal((NREC, nt))
    fs = migrator.forward(src, s, rec)
    ftd = migrator.adjoint(rec, d, src)
    lhs, rhs = float(np.dot(fs.ravel(), d.ravel())), float(np.dot(s, ftd))
    assert abs(lhs - rhs) <= 1e-5 * abs(lhs)


def test_adjoint_of_demigration_is_the_imaging_condition(migrator):
    """<A r, d> = <r, A^T d>: the image of the stage is the transpose of reflectivity modelling.

    float32 arithmetic: the relative mismatch measured is ~3e-7; the bound is 1e-5.
    """
    rng = np.random.default_rng(12)
    migrator.set_model(*_adjoint_model())
    nt = migrator.nt
    src = (60.0, 4.0)
    rec = np.column_stack([np.linspace(3.0, 237.0, NREC), np.full(NREC, 4.0)])
    wavelet = zero_dc(ricker(migrator.dt * np.arange(nt), F0), migrator.dt, F0)
    migrator.forward(src, migrator.point_source(src, wavelet))
    r = rng.standard_normal(layout().shape)
    ar = migrator.demigrate(r, rec)
    d = rng.standard_normal((NREC, nt))
    migrator.reset_images()
    migrator.adjoint(rec, d)
    lhs, rhs = float(np.dot(ar.ravel(), d.ravel())), float(np.sum(r * migrator.image))
    assert abs(lhs - rhs) <= 1e-5 * abs(lhs)


def test_buoyancy_at_half_nodes_is_the_seismic_stages_inverse_mean_density(migrator):
    """A density step 1500 -> 3000 kg/m3 between two rows: the half node between them carries
    1 / mean(rho) = 1/2250 (the seismic stage's averaging), not the mean buoyancy 1/2000
    (12.5 % apart); away from the step the nodes' own value, and columns (x) untouched."""
    from pipeline.seismic.solver import half_node_buoyancy

    lay = layout()
    shape = lay.shape
    j_step = lay.n_top + 40
    rho = np.where(np.arange(shape[1])[None, :] < j_step, 1500.0, 3000.0) * np.ones(shape)
    migrator.set_model(np.full(shape, V0), rho)
    bz = np.array(migrator.fields.coeffs["bz"].data)
    bx = np.array(migrator.fields.coeffs["bx"].data)
    i = shape[0] // 2
    assert bz[i, j_step - 1] == pytest.approx(1.0 / 2250.0, rel=1e-6)
    assert abs(bz[i, j_step - 1] - 1.0 / 2000.0) > 0.1 / 2000.0
    assert bz[i, j_step - 5] == pytest.approx(1.0 / 1500.0, rel=1e-6)
    assert bz[i, j_step + 5] == pytest.approx(1.0 / 3000.0, rel=1e-6)
    assert np.allclose(bx[:, lay.n_top :], 1.0 / rho[:, lay.n_top :], rtol=1e-6)
    # one owner: the arrays are those of the seismic stage's function on the same buoyancy
    ref_x, ref_z = half_node_buoyancy(migrator.buoyancy)
    assert np.allclose(bx, ref_x, rtol=1e-6) and np.allclose(bz, ref_z, rtol=1e-6)


# -- imaging ---------------------------------------------------------------------------------
def _central(image: np.ndarray, x_lo: float = 60.0, x_hi: float = 180.0) -> np.ndarray:
    x, _ = grid_xz()
    cols = (x[:, 0] >= x_lo) & (x[:, 0] <= x_hi)
    return image[cols]


def test_flat_reflector_imaged_at_its_depth(migrator):
    """A velocity step at 81 m depth, migrated in the upper medium: peak within one dx."""
    x, d = grid_xz()
    depth = 81.0
    true = np.where(d > depth, V1, V0)
    img = _central(image_of(migrator, true, np.full(true.shape, V0)))
    profile = img.mean(axis=0)
    zs = DX * np.arange(NZ)
    deep = zs > 30.0  # below the mute's reach
    z_peak = zs[deep][np.argmax(profile[deep])]
    assert abs(z_peak - depth) <= DX
    # every column sees it there
    per_column = zs[deep][np.argmax(img[:, deep], axis=1)]
    assert np.all(np.abs(per_column - depth) <= DX)


def test_dipping_reflector_imaged_with_its_dip(migrator):
    """A 10-degree dipping velocity step: the fitted dip of the image's peak within 1 degree."""
    x, d = grid_xz()
    dip = 10.0
    z_ref = 70.0 + np.tan(np.radians(dip)) * (x - 120.0)
    true = np.where(d > z_ref, V1, V0)
    image = image_of(migrator, true, np.full(true.shape, V0))
    zs = DX * np.arange(NZ)
    cols = (x[:, 0] >= 70.0) & (x[:, 0] <= 170.0)
    peaks = []
    for i in np.where(cols)[0]:
        window = np.abs(zs - z_ref[i, 0]) < 20.0
        col = np.where(window, image[i], -np.inf)
        j = int(np.argmax(col))
        # parabolic sub-sample peak
        a, b, c = image[i, j - 1], image[i, j], image[i, j + 1]
        peaks.append(zs[j] + DX * 0.5 * (a - c) / (a - 2 * b + c))
    slope = np.polyfit(x[cols, 0], peaks, 1)[0]
    assert abs(np.degrees(np.arctan(slope)) - dip) <= 1.0


def test_point_diffractor_focuses(migrator):
    """A 2 x 2-node fast inclusion centred at (121, 81) m, its scattered data migrated.

    The image energy (image^2 smoothed over 2 nodes) peaks within a tenth of a wavelength
    (lambda = V0 / f0 = 67 m) of the inclusion (measured: 5 m), its half-maximum spot is
    narrower than half a wavelength across and along depth (measured 20 m and 26 m), and
    everywhere farther than a wavelength the energy stays below 1 % of the peak (measured
    0.1 %). (The signed image of a point is not the symmetric peak of a reflector: its phase
    differs by the stationary phase along the reflector, hence the energy.)
    """
    from scipy.ndimage import gaussian_filter

    x, d = grid_xz()
    true = np.full(x.shape, V0)
    true[(np.abs(x - 121.0) < 1.5) & (np.abs(d - 81.0) < 1.5)] = V1
    image = image_of(migrator, true, np.full(true.shape, V0), scattered=True)
    energy = gaussian_filter(image**2, 2.0)
    deep = d > 30.0
    wavelength = V0 / F0
    i, j = np.unravel_index(np.argmax(np.where(deep, energy, -np.inf)), energy.shape)
    assert np.hypot(x[i, j] - 121.0, d[i, j] - 81.0) <= wavelength / 10
    for profile, k in ((energy[:, j], i), (energy[i, :], j)):
        above = profile >= 0.5 * profile[k]
        lo, hi = k, k  # the connected half-maximum run through the peak
        while lo > 0 and above[lo - 1]:
            lo -= 1
        while hi < profile.size - 1 and above[hi + 1]:
            hi += 1
        assert (hi - lo + 1) * DX <= wavelength / 2
    far = (np.hypot(x - 121.0, d - 81.0) > wavelength) & deep
    assert energy[far].max() < 0.01 * energy[i, j]


@pytest.mark.slow  # ~50 s on the 2-core sandbox: the checkpointing Operators are built for it
def test_checkpointed_image_equals_the_stored_one():
    """The flat-reflector shots migrated with the whole record stored and, under a memory limit
    the snapshots exceed, in checkpointed segments: the same image (float32 rounding: measured
    max |difference| 2.9e-7 of the image's max, 2 segments; the bound is 1e-5) and the same
    illumination, the choice recorded, and the checkpoints within the limit."""
    from pipeline.image.solver import checkpoint_plan

    dt, nt = time_setup()
    factor = snapshot_factor(dt, F0)
    full = storage_bytes(layout().shape, nt, factor)
    least = checkpoint_plan(layout().shape, nt, factor)
    assert least.bytes < full / 2
    limit_bytes = (least.bytes + full) / 2
    plan = checkpoint_plan(layout().shape, nt, factor, limit_bytes)
    assert plan.segment % factor == 0 and plan.checkpoints >= 2
    _, d = grid_xz()
    true = np.where(d > 81.0, V1, V0)
    stored_migrator = migrator_for(layout(), SO, dt, nt, VMAX, NREC, factor)
    shots = shots_for(stored_migrator, model(true))
    mig = model(np.full(true.shape, V0))
    stored = migrate(mig, shots, layout(), vmax=VMAX, settings=SETTINGS, shot_indices=[1, 2])
    limit = SimpleNamespace(**{**vars(SETTINGS), "memory_limit": limit_bytes / 2**20})
    ckpt = migrate(mig, shots, layout(), vmax=VMAX, settings=limit, shot_indices=[1, 2])
    assert stored["settings"]["wavefield_strategy"] == "store"
    s = ckpt["settings"]
    assert s["wavefield_strategy"] == "checkpoint" and s["checkpoints"] == plan.checkpoints
    assert s["checkpoint_segment_steps"] == plan.segment and s["storage_mib"] <= s["memory_limit_mib"]
    assert s["forward_runs_per_shot"] == 2
    scale = np.abs(stored["image"]).max()
    assert scale > 0
    assert np.abs(ckpt["image"] - stored["image"]).max() <= 1e-5 * scale
    assert np.allclose(ckpt["illumination"], stored["illumination"], rtol=1e-5, atol=0)


def test_checkpoint_plan_fewest_segments_that_fit():
    """Without a limit the plan's 2 S + m wavefields are the least over every segment length;
    with one, it has the fewest segments whose memory fits (brute-force checks)."""
    from pipeline.image.solver import checkpoint_plan

    for nt, factor in ((620, 10), (2001, 7), (50, 1), (5, 3)):
        plan = checkpoint_plan((10, 10), nt, factor)
        options = [(-(-nt // (m * factor)), m) for m in range(1, (nt - 1) // factor + 2)]
        costs = [2 * s + m for s, m in options]
        assert plan.bytes == min(costs) * 100 * 4
        assert plan.checkpoints == -(-nt // plan.segment) and plan.segment == plan.snapshots * factor
        limit = 1.5 * plan.bytes
        fit = checkpoint_plan((10, 10), nt, factor, limit)
        assert fit.bytes <= limit
        assert fit.checkpoints == min(s for s, m in options if (2 * s + m) * 400 <= limit)


# -- small parts -----------------------------------------------------------------------------
def test_mute_zeroes_until_the_direct_wave_has_passed():
    t = np.linspace(0.0, 0.2, 201)
    traces = np.ones((2, t.size))
    out = mute_direct_wave(traces, t, np.array([0.0, 100.0]), 2000.0, 25.0)
    end0 = 1.75 / 25.0
    assert np.all(out[0, t <= end0] == 0.0) and np.all(out[0, t >= end0 + 0.5 / 25.0] == 1.0)
    assert np.all(out[1, t <= end0 + 0.05] == 0.0)


def test_shot_selection_and_time_decimation():
    from pipeline.image.driver import select_shots, time_decimation

    assert select_shots(4, 0) == [0, 1, 2, 3] and select_shots(4, 2) == [1, 3] and select_shots(5, 1) == [2]
    assert select_shots(7, 7) == list(range(7))
    with pytest.raises(ValueError, match="image.shots = 5"):
        select_shots(4, 5)
    # on the data's own grid the data's step; on a 4x coarser grid ~4x larger, within the band's limit
    dt = choose_dt(1.0, 3000.0, 4)
    assert time_decimation(dt, 1.0, 3000.0, 4, 40.0) == 1
    k = time_decimation(dt, 4.0, 3000.0, 4, 40.0)
    assert k in (3, 4) and k * dt <= choose_dt(4.0, 3000.0, 4) and k * dt <= 1.0 / (4 * 100.0)
    assert time_decimation(dt, 4.0, 3000.0, 4, 400.0) == 1  # a 1000 Hz band: every sample


def test_storage_estimate():
    assert storage_bytes((100, 50), 101, 10) == 11 * 100 * 50 * 4
    assert snapshot_factor(1e-4, 40.0) == 25  # 1 / (2 * 2 * 100 Hz * 1e-4 s)


# -- stage and ensemble ----------------------------------------------------------------------
def _scene_file(tmp_path, **image):
    import yaml

    raw = yaml.safe_load(open("config/config.yaml"))
    raw["outputs"] = ["shots", "image"]
    raw["image"] = image
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def _shots_file(tmp_path, nt: int = 2001) -> tuple:
    """A shots.nc and model.nc pair on the demo grid (traces zero; enough for the refusals)."""
    import sys

    sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
    from test_seismic_stage import fault_model

    model = tmp_path / "model.nc"
    fault_model().to_netcdf(model)
    dt = 1e-4
    t = dt * np.arange(nt)
    ds = xr.Dataset(
        {
            "traces": (("shot", "component", "receiver", "time"), np.zeros((1, 1, 3, nt), np.float32)),
            "source_x": (("shot",), [60.0]),
            "source_depth": (("shot",), [2.0]),
            "receiver_x": (("receiver",), [10.0, 20.0, 30.0]),
            "receiver_depth": (("receiver",), [2.0, 2.0, 2.0]),
            "wavelet": (("time",), ricker(t, 40.0)),
        },
        coords={"time": ("time", t, {"units": "s"}), "component": ("component", ["pressure"])},
        attrs={"dt": dt, "peak_frequency": 40.0, "space_order": 4, "dx": 1.0, "throw": 12.0},
    )
    shots = tmp_path / "shots.nc"
    ds.to_netcdf(shots)
    return shots, model


def test_stage_refuses_a_wavefield_above_the_memory_limit(tmp_path, capsys):
    from pipeline.image.driver import main

    shots, model = _shots_file(tmp_path)
    scene = _scene_file(tmp_path, memory_limit=1.0)
    out = tmp_path / "image.nc"
    code = main(["--scene", str(scene), "--input", str(shots), "--model", str(model), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and not out.exists()
    assert len(err) == 1 and "image.memory_limit" in err[0] and "MiB" in err[0]
    assert "checkpointing it" in err[0]  # the refusal comes only once checkpoints do not fit either


def test_stage_refuses_shots_without_pressure(tmp_path, capsys):
    from pipeline.image.driver import main

    shots, model = _shots_file(tmp_path, nt=11)
    ds = xr.load_dataset(shots).assign_coords(component=["vz"])
    ds.to_netcdf(tmp_path / "vz.nc")
    code = main(
        ["--scene", str(_scene_file(tmp_path)), "--input", str(tmp_path / "vz.nc"), "--model", str(model)]
        + ["--out", str(tmp_path / "image.nc")]
    )
    err = capsys.readouterr().err
    assert code == 2 and "pressure" in err and "vz.nc" in err


def test_image_fault_metrics_recover_an_offset_reflector_set():
    """Reflectors offset by 10 m across a 60-degree fault: the apparent fault dip within 3 degrees
    and position within 3 m of the line, found from the reflector terminations."""
    from pipeline.image.ensemble import dem_fault, image_fault

    xs = np.arange(0.0, 240.0, 1.0)
    zs = np.arange(0.0, 100.0, 1.0)
    X, Z = np.meshgrid(xs, zs)
    x_fault = 100.0 + Z / np.tan(np.radians(60.0))
    hanging = X > x_fault
    shifted = Z - np.where(hanging, 10.0, 0.0)
    img = np.cos(2 * np.pi * shifted / 25.0) * np.exp(-(((shifted % 25.0) - 12.5) ** 2) / 8.0)
    image = xr.DataArray(img, dims=("z", "x"), coords={"z": zs, "x": xs})
    # the strain grid: z up from the base, 100 m high, shear along the fault
    zc = 100.0 - zs
    shear = np.exp(-(((X - x_fault) / 3.0) ** 2))
    strain = xr.Dataset(
        {"max_shear_strain": (("throw", "z", "x"), shear[None])},
        coords={"throw": [10.0], "z": zc, "x": xs},
    )
    dem = dem_fault(strain, 10.0, 100.0, 0.5)
    assert abs(dem["dip"] - 60.0) < 1.0
    app = image_fault(image, dem)
    assert abs(app["dip"] - 60.0) <= 3.0
    assert abs(app["x"] - dem["x"]) <= 3.0


@pytest.mark.slow
def test_stage_end_to_end_writes_a_cf_image(tmp_path):
    """seismic -> image on the faulted test model: image.nc over (throw, z, x), CF depth axis,
    provenance of both inputs, finite values; and the fault zone's own part of the image (the
    image minus that of the same model without the slow zone, both migrated in the undeformed
    layers) lies along the zone: its mean |value| within 12 m of the zone's axis is more than
    twice that farther than 30 m (measured 3.1x; 2.5x against the footwall block alone).

    The image itself is not compared across the zone: with two shots over a 240 m spread the
    steep (60 degree) sides of the zone are imaged as weakly as the migration artefacts of the
    subsided block's air boundary."""
    import sys

    import yaml

    sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
    from test_seismic_stage import fault_model

    from pipeline.image.driver import main as image_main
    from pipeline.seismic.driver import main as seismic_main

    faulted = fault_model()
    plain = faulted.copy(deep=True)
    plain["vp"] = plain["vp"].where(plain["vp"] != 2600.0, 3000.0)
    plain["vs"] = plain["vp"] / np.sqrt(3.0)
    for name in ("vp", "vs"):
        plain[name].attrs = faulted[name].attrs
    raw = yaml.safe_load(open("config/config.yaml"))
    raw["acquisition"].update(dx=2.0, peak_frequency=25.0, record_length=0.12, absorbing_width=30.0)
    raw["outputs"] = ["shots", "image"]
    raw["image"] = {"migration_velocity": "undeformed"}
    scene = tmp_path / "scene.yaml"
    scene.write_text(yaml.safe_dump(raw))
    images = {}
    for name, ds_model in (("faulted", faulted), ("plain", plain)):
        model = tmp_path / f"model_{name}.nc"
        ds_model.to_netcdf(model)
        shots = tmp_path / f"shots_{name}.nc"
        assert seismic_main(["--scene", str(scene), "--input", str(model), "--out", str(shots)]) == 0
        out = tmp_path / f"image_{name}.nc"
        assert image_main(["--scene", str(scene), "--input", str(shots), "--model", str(model), "--out", str(out)]) == 0
        images[name] = xr.load_dataset(out)
    ds = images["faulted"]
    assert ds["image"].dims == ("throw", "z", "x")
    assert ds["z"].attrs["standard_name"] == "depth" and ds["z"].attrs["positive"] == "down"
    assert ds["z"].attrs["units"] == "m" and ds["x"].attrs["units"] == "m"
    assert "shots_faulted.nc sha256:" in ds.attrs["inputs"] and "model_faulted.nc sha256:" in ds.attrs["inputs"]
    assert ds.attrs["wavefield_strategy"] == "store" and ds.attrs["snapshot_factor"] >= 1
    img = ds["image"].isel(throw=0).values
    assert np.isfinite(img).all()
    zone_part = img - images["plain"]["image"].isel(throw=0).values
    z, x = ds["z"].values[:, None], ds["x"].values[None, :]
    distance = np.abs(x - (90.0 + (60.0 - z) / np.tan(np.radians(60.0))))  # to the zone's axis
    band = (z > 20) & (z < 50)
    assert np.abs(zone_part[band & (distance < 12.0)]).mean() > 2.0 * np.abs(zone_part[band & (distance > 30.0)]).mean()
