"""Bad input stops at the door: a table of refused (and accepted) cases.

Every row gives the case, the input, the expected exit code, a fragment of the one-line
message, and checks that no file is left behind (no output, no hidden temporary file).

Groups: scene values (finite, bounded, integral, sizes, name, geometry), scene text (UTF-8,
duplicate keys, braces), write failures (folder, disk full, read-only, permissions,
file-size limit), signals during a write, damaged checkpoints, input files (infinities,
another scene's sections, discs against the scene, model values, units and all-NaN
fields), provenance digests over data, and a quiet stderr.
"""

from __future__ import annotations

import errno
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import yaml

from pipeline import cli, validate
from pipeline.config import ConfigError, read_yaml, scene_from_dict
from pipeline.io import (
    SECTIONS_ATTRIBUTE,
    InputError,
    VarSpec,
    data_sha256,
    read_dataset,
    read_product,
    recorded_sections,
    sha256_of,
    write_dataset,
)

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SCENE = ROOT / "config" / "config.yaml"
NAN, INF = float("nan"), float("inf")
NO_SHOTS = ["packing", "dem", "strain", "model"]
DELETE = object()


def _base() -> dict:
    return read_yaml(DEFAULT_SCENE)


def _set(*pairs):
    """A scene edit: (dotted key, value) pairs applied to a copy of the default scene."""

    def edit(d: dict) -> dict:
        for dotted, value in pairs:
            node = d
            *parents, leaf = dotted.split(".")
            for key in parents:
                node = node[int(key)] if isinstance(node, list) else node[key]
            if value is DELETE:
                del node[leaf]
            else:
                node[leaf] = value
        return d

    return edit


def _leftovers(folder: Path, keep: set[str]) -> list[str]:
    """Files under ``folder`` other than ``keep`` (hidden temporaries included)."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file() and p.name not in keep)


def _run_validate(tmp_path: Path, text: bytes, capsys, env: dict | None = None, monkeypatch=None) -> tuple[int, str]:
    scene_file = tmp_path / "scene.yaml"
    scene_file.write_bytes(text)
    for key, value in (env or {}).items():
        monkeypatch.setenv(key, value)
    rc = validate.main(["--scene", str(scene_file), "--write", str(tmp_path / "out" / "resolved.yaml")])
    err = capsys.readouterr().err
    return rc, err


# ------------------------------------------------------------------ scene values
SCENE_CASES = [
    # (case, edit, env, exit code, message fragment)
    ("NaN height names domain.height", _set(("domain.height", NAN)), {}, 2, "domain.height: nan is not a finite"),
    ("infinite vp0", _set(("materials.rock.vp0", INF)), {}, 2, "materials.rock.vp0: inf is not a finite"),
    ("-inf fault.x0", _set(("fault.x0", -INF)), {}, 2, "fault.x0: -inf is not a finite"),
    ("NaN in a list", _set(("snapshots.throws", [3.0, NAN])), {}, 2, "snapshots.throws.1: nan"),
    ("NaN stiffness", _set(("materials.rock.stiffness_repulsion", NAN)), {}, 2, "stiffness_repulsion: nan"),
    ("infinite rate", _set(("fault.rate", INF)), {}, 2, "fault.rate: inf is not a finite"),
    ("rate 1e308", _set(("fault.rate", 1e308)), {}, 2, "fault.rate: 1e+308 is greater than the maximum"),
    ("rate that skips the throw", _set(("fault.rate", 500.0)), {}, 2, "fault.rate: 500.0 m/s moves the walls"),
    ("shots.count 2.0", _set(("acquisition.shots.count", 2.0)), {}, 2, "acquisition.shots.count: 2.0 is not of type"),
    ("seeds [1.0, 2.0]", _set(("realizations.seeds", [1.0, 2.0])), {}, 2, "realizations.seeds.0: 1.0 is not of type"),
    ("marker_bands 10.0", _set(("grid.marker_bands", 10.0)), {}, 2, "grid.marker_bands: 10.0 is not of type"),
    ("space_order 4.0", _set(("acquisition.space_order", 4.0)), {}, 2, "acquisition.space_order: 4.0 is not of type"),
    ("neighbour_capacity 16.0", _set(("numerics.neighbour_capacity", 16.0)), {}, 2, "integer is written without"),
    ("boolean for a number", _set(("fault.dip", True)), {}, 2, "fault.dip: True is not of type 'number'"),
    ("1e308 m domain", _set(("domain.width", 1e308)), {}, 2, "domain.width: 1e+308 is greater than the maximum"),
    (
        "1 mm discs",
        _set(("particles.diameter_min", 0.001), ("particles.diameter_max", 0.002)),
        {},
        2,
        "particles.diameter_min: the dem stage would need ~6.68e+09 particles",
    ),
    (
        "1 mm grid spacing",
        _set(("grid.spacing", 0.001), ("outputs", NO_SHOTS), ("acquisition", DELETE)),
        {},
        2,
        "grid.spacing: the grid stage would need ~7.2e+10 grid points",
    ),
    (
        "1 mm grid spacing, limit raised",
        _set(("grid.spacing", 0.001), ("outputs", NO_SHOTS), ("acquisition", DELETE)),
        {"FAULTDEM_MAX_MEMORY_GB": "1e5"},
        0,
        "is valid",
    ),
    ("limit not a number", _set(), {"FAULTDEM_MAX_MEMORY_GB": "lots"}, 2, "FAULTDEM_MAX_MEMORY_GB: 'lots' is not"),
    (
        "1e6 s record",
        _set(("acquisition.record_length", 1e6)),
        {},
        2,
        "acquisition.record_length: 1000000.0 is greater",
    ),
    (
        "9000 s record",
        _set(("acquisition.record_length", 9000.0)),
        {},
        2,
        "acquisition.dx: the seismic stage would need ~3.37e+04 grid points x 8.04e+07 time samples",
    ),
    ("throw 1e300", _set(("fault.throw", 1e300)), {}, 2, "fault.throw: 1e+300 is greater than the maximum"),
    (
        "throw needing 2e9 DEM steps",
        _set(("fault.throw", 9e5), ("snapshots.throws", [9e5]), ("outputs", NO_SHOTS)),
        {},
        2,
        "fault.throw: the DEM needs about 1.85e+09 time steps",
    ),
    (
        "DEM step limit raised",
        _set(("fault.throw", 9e5), ("snapshots.throws", [9e5]), ("outputs", NO_SHOTS)),
        {"FAULTDEM_MAX_STEPS": "1e10"},
        0,
        "is valid",
    ),
    ("1e-300 m discs", _set(("particles.diameter_min", 1e-300)), {}, 2, "inf time steps"),
    (
        "1e-300 m discs only",
        _set(("particles.diameter_min", 1e-300), ("particles.diameter_max", 1e-300)),
        {},
        2,
        "particles.diameter_min: the dem stage would need ~inf particles",
    ),
    (
        "1e-300 m grid spacing",
        _set(("grid.spacing", 1e-300), ("outputs", NO_SHOTS), ("acquisition", DELETE)),
        {},
        2,
        "grid.spacing: the grid stage would need ~inf grid points",
    ),
    ("1e-300 m seismic dx", _set(("acquisition.dx", 1e-300)), {}, 2, "acquisition.dx: the seismic stage would need"),
    (
        "1e-300 m receiver spacing",
        _set(("acquisition.receivers.spacing", 1e-300)),
        {},
        2,
        "acquisition.dx: the seismic stage would need",
    ),
    (
        "settling of 1e6 s",
        _set(("numerics.settle_max_time", 1e6), ("outputs", NO_SHOTS)),
        {},
        2,
        "numerics.settle_max_time: the DEM needs about 3.57e+09 time steps",
    ),
    ("seed 2**70", _set(("realizations.seeds", [2**70])), {}, 2, "realizations.seeds.0: 1180591620717411303424 is"),
    ("seed 2**63 - 1", _set(("realizations.seeds", [2**63 - 1])), {}, 0, "is valid"),
    ("name ..", _set(("name", "..")), {}, 2, "name: '..' does not match"),
    ("name .", _set(("name", ".")), {}, 2, "name: '.' does not match"),
    ("name with a slash", _set(("name", "a/b")), {}, 2, "name: 'a/b' does not match"),
    ("name ../x", _set(("name", "../x")), {}, 2, "name: '../x' does not match"),
    ("hidden name", _set(("name", ".hidden")), {}, 2, "name: '.hidden' does not match"),
    ("receivers.depth below the model", _set(("acquisition.receivers.depth", 100.0)), {}, 2, "receivers.depth: 100.0"),
    ("source_depth at the base", _set(("acquisition.source_depth", 59.5)), {}, 2, "acquisition.source_depth: 59.5"),
    (
        "window outside the domain",
        _set(("grid.window", {"x_min": 1000.0, "x_max": 2000.0, "z_min": 0.0, "z_max": 60.0}), ("outputs", NO_SHOTS)),
        {},
        2,
        "grid.window: x 1000.0..2000.0 m does not overlap the domain",
    ),
    (
        "window above the domain",
        _set(("grid.window", {"x_min": 0.0, "x_max": 240.0, "z_min": 100.0, "z_max": 200.0}), ("outputs", NO_SHOTS)),
        {},
        2,
        "grid.window: z 100.0..200.0 m does not overlap",
    ),
    (
        "200 m throw on a 60 m cover",
        _set(("fault.throw", 200.0), ("snapshots.throws", [50.0, 200.0])),
        {},
        2,
        "acquisition.source_depth: 2.0 m below the hanging wall's surface, which subsides by the largest",
    ),
    (
        "200 m throw on a 60 m cover without shots",
        _set(("fault.throw", 200.0), ("snapshots.throws", [50.0, 200.0]), ("outputs", NO_SHOTS)),
        {},
        0,
        "is valid",
    ),
    ("braces in the description", _set(("description", "Vp law {paper} {{x}}")), {}, 0, "is valid"),
    ("the default scene", _set(), {}, 0, "is valid"),
]


@pytest.mark.parametrize(("case", "edit", "env", "code", "fragment"), SCENE_CASES, ids=[c[0] for c in SCENE_CASES])
def test_scene_values(case, edit, env, code, fragment, tmp_path, capsys, monkeypatch):
    text = yaml.safe_dump(edit(_base()), sort_keys=False).encode()
    rc, err = _run_validate(tmp_path, text, capsys, env, monkeypatch)
    assert rc == code, err
    if code == 0:
        assert _leftovers(tmp_path, {"scene.yaml"}) == ["out/resolved.yaml"]
        assert err == ""
    else:
        assert fragment in err, err
        assert len(err.strip().splitlines()) == 1, err
        assert _leftovers(tmp_path, {"scene.yaml"}) == []  # no output, no temporary file


def test_scene_values_accepted_message(tmp_path, capsys, monkeypatch):
    rc, _ = _run_validate(tmp_path, DEFAULT_SCENE.read_bytes(), capsys)
    assert rc == 0


def test_braces_survive_the_round_trip(tmp_path):
    d = _set(("description", "Vp law {paper} and {{wildcard}}"))(_base())
    scene = scene_from_dict(d)
    again = scene_from_dict(yaml.safe_load(scene.to_yaml()))
    assert again.description == "Vp law {paper} and {{wildcard}}"


# ------------------------------------------------------------------ scene text
_DEFAULT_TEXT = DEFAULT_SCENE.read_text()
TEXT_CASES = [
    ("not UTF-8 (Latin-1)", _DEFAULT_TEXT.replace("laptop CPU", "caf\xe9").encode("latin-1"), 2, "not UTF-8 text"),
    ("UTF-16", _DEFAULT_TEXT.encode("utf-16"), 2, "not UTF-8 text (byte 0xff at offset 0)"),
    ("UTF-8 accents are fine", _DEFAULT_TEXT.replace("laptop CPU", "café").encode(), 0, ""),
    ("duplicate top-level key", (_DEFAULT_TEXT + "\nname: other\n").encode(), 2, "duplicate key 'name' (line"),
    (
        "duplicate nested key",
        _DEFAULT_TEXT.replace("  width: 240.0\n", "  width: 240.0\n  width: 100.0\n").encode(),
        2,
        "duplicate key 'width'",
    ),
    (
        "plain scalar with braces",
        _DEFAULT_TEXT.replace(
            "description: Small homogeneous", "description: Vp law {paper} of a small homogeneous"
        ).encode(),
        0,
        "",
    ),
    ("flow mapping broken", (_DEFAULT_TEXT + "\nextra: {a: 1\n").encode(), 2, "not valid YAML"),
    ("python object tag", (_DEFAULT_TEXT + "\nx: !!python/object:os.system {}\n").encode(), 2, "not valid YAML"),
]


@pytest.mark.parametrize(("case", "data", "code", "fragment"), TEXT_CASES, ids=[c[0] for c in TEXT_CASES])
def test_scene_text(case, data, code, fragment, tmp_path, capsys):
    rc, err = _run_validate(tmp_path, data, capsys)
    assert rc == code, err
    assert fragment in err
    if code:
        assert len(err.strip().splitlines()) == 1, err
        assert _leftovers(tmp_path, {"scene.yaml"}) == []


def test_scene_text_option_refuses_duplicates(capsys):
    rc = validate.main(["--scene-text", _DEFAULT_TEXT + "\nname: again\n"])
    assert rc == 2 and "duplicate key 'name'" in capsys.readouterr().err


# ------------------------------------------------------------------ write failures
def _tiny_dataset() -> xr.Dataset:
    return xr.Dataset({"a": ("n", np.arange(4.0), {"units": "m", "long_name": "a length"})})


def _write_stage(out: Path) -> int:
    """The shared CLI entry running a stage that writes one NetCDF file."""
    parser = cli.stage_parser("probe", "writes one file")
    return cli.stage_entry(lambda args: write_dataset(_tiny_dataset(), args.out, stage="probe"), parser,
                           ["--scene", "unused.yaml", "--out", str(out)])  # fmt: skip


def _raiser(err: int):
    def fail(*args, **kwargs):
        raise OSError(err, os.strerror(err))

    return fail


WRITE_CASES = [
    # (case, target, patch (module attribute, replacement), exit code, fragment)
    ("validate --write: disk full", "validate", ("pipeline.io.os.fsync", _raiser(errno.ENOSPC)), 3, "no space left"),
    ("validate --write: read-only", "validate", ("pipeline.io.tempfile.mkstemp", _raiser(errno.EROFS)), 3, "read-only"),
    ("validate --write: EACCES", "validate", ("pipeline.io.tempfile.mkstemp", _raiser(errno.EACCES)), 3, "permission"),
    ("NetCDF: disk full", "netcdf", ("xarray.Dataset.to_netcdf", _raiser(errno.ENOSPC)), 3, "cannot write: no space"),
    ("NetCDF: file too large", "netcdf", ("pipeline.io.os.fsync", _raiser(errno.EFBIG)), 3, "file too large"),
    ("NetCDF: read-only mount", "netcdf", ("pipeline.io.tempfile.mkstemp", _raiser(errno.EROFS)), 3, "read-only"),
    ("NetCDF: library error", "netcdf", ("xarray.Dataset.to_netcdf", None), 3, "cannot write: NetCDF: HDF error"),
    ("--out names a folder", "netcdf-folder", None, 2, "is a folder; give a file name"),
    ("--write names a folder", "validate-folder", None, 2, "--write"),
]


def _hdf_error(*args, **kwargs):
    raise RuntimeError("NetCDF: HDF error")


@pytest.mark.parametrize(("case", "target", "patch", "code", "fragment"), WRITE_CASES, ids=[c[0] for c in WRITE_CASES])
def test_write_failures(case, target, patch, code, fragment, tmp_path, capsys, monkeypatch):
    if patch is not None:
        monkeypatch.setattr(patch[0], patch[1] or _hdf_error)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    if target.startswith("validate"):
        out = out_dir if target.endswith("folder") else out_dir / "resolved.yaml"
        rc = validate.main(["--scene", str(DEFAULT_SCENE), "--write", str(out)])
    else:
        rc = _write_stage(out_dir if target.endswith("folder") else out_dir / "file.nc")
    err = capsys.readouterr().err
    assert rc == code, err
    assert fragment in err
    assert len(err.strip().splitlines()) == 1, err
    assert _leftovers(tmp_path, set()) == []


def test_file_size_limit_is_a_one_line_failure(tmp_path):
    """A real RLIMIT_FSIZE: SIGXFSZ is ignored, the write fails with EFBIG, exit 3, nothing left."""
    out = tmp_path / "resolved.yaml"

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (200, 200))

    proc = subprocess.run(
        [sys.executable, "-m", "pipeline.validate", "--scene", str(DEFAULT_SCENE), "--write", str(out)],
        capture_output=True,
        text=True,
        preexec_fn=limit,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=120,
    )
    assert proc.returncode == 3, proc.stderr
    assert "file too large" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert _leftovers(tmp_path, set()) == []


# ------------------------------------------------------------------ signals
_SIGNAL_SCRIPT = """
import os, signal, sys
import pipeline.io as io
real = io.publish
def publish(tmp, path):
    os.kill(os.getpid(), getattr(signal, sys.argv[1]))
    real(tmp, path)
io.publish = publish
if sys.argv[2] == "validate":
    from pipeline import validate
    sys.exit(validate.main(["--scene", sys.argv[3], "--write", sys.argv[4]]))
import numpy as np, xarray as xr
from pipeline import cli
ds = xr.Dataset({"a": ("n", np.arange(4.0), {"units": "m", "long_name": "a"})})
parser = cli.stage_parser("probe", "writes one file")
sys.exit(cli.stage_entry(lambda a: io.write_dataset(ds, a.out, stage="probe"), parser,
                         ["--scene", sys.argv[3], "--out", sys.argv[4]]))
"""

SIGNAL_CASES = [
    ("SIGTERM in validate --write", "SIGTERM", "validate", 128 + signal.SIGTERM),
    ("SIGHUP in validate --write", "SIGHUP", "validate", 128 + signal.SIGHUP),
    ("SIGINT in validate --write", "SIGINT", "validate", 128 + signal.SIGINT),
    ("SIGTERM in a NetCDF write", "SIGTERM", "netcdf", 128 + signal.SIGTERM),
    ("SIGHUP in a NetCDF write", "SIGHUP", "netcdf", 128 + signal.SIGHUP),
]


@pytest.mark.parametrize(("case", "sig", "target", "code"), SIGNAL_CASES, ids=[c[0] for c in SIGNAL_CASES])
def test_signals_leave_no_temporary_file(case, sig, target, code, tmp_path):
    out = tmp_path / ("resolved.yaml" if target == "validate" else "file.nc")
    proc = subprocess.run(
        [sys.executable, "-c", _SIGNAL_SCRIPT, sig, target, str(DEFAULT_SCENE), str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=120,
    )
    assert proc.returncode == code, proc.stderr
    assert f"interrupted by {sig}" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert _leftovers(tmp_path, set()) == []


# ------------------------------------------------------------------ checkpoints
@pytest.fixture(scope="module")
def fault_inputs(tmp_path_factory):
    """A small scene (test_fault_run's) and its lattice packing."""
    from pipeline.fault.lattice import lattice_packing

    from .test_fault_run import H, W, small_scene

    folder = tmp_path_factory.mktemp("fault")
    scene = scene_from_dict(small_scene(_base()))
    scene_path = folder / "scene.yaml"
    scene_path.write_text(scene.to_yaml())
    packing = folder / "packing.nc"
    write_dataset(lattice_packing(W, H, 1.0), packing, stage="pack", scene=scene, realization=0)
    return scene, scene_path, packing


def _runner(fault_inputs, ckpt: Path):
    from pipeline.fault import driver

    scene, _, packing_path = fault_inputs
    packing = driver.read_packing(packing_path, scene)
    return driver.FaultRun(scene, packing, "cpu", ckpt, key="k")


def _zero(p: Path) -> None:
    p.write_bytes(b"")


def _random(p: Path) -> None:
    p.write_bytes(np.random.default_rng(0).bytes(4096))


def _truncate(p: Path) -> None:
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])


def _flip(p: Path) -> None:
    with np.load(p) as f:
        entries = {k: f[k] for k in f.files}
    entries["engine/steps_done"] = entries["engine/steps_done"] + 1  # data changed, checksum kept
    with open(p, "wb") as fh:
        np.savez(fh, **entries)


def _old_version(p: Path) -> None:
    with np.load(p) as f:
        entries = {k: f[k] for k in f.files}
    entries["meta/version"] = np.array(1)
    with open(p, "wb") as fh:
        np.savez(fh, **entries)


def _other_engine(p: Path) -> None:
    from pipeline.fault.driver import checkpoint_checksum

    with np.load(p) as f:
        entries = {k: f[k] for k in f.files}
    entries["engine/perm"] = entries["engine/perm"][:-1]
    entries["meta/checksum"] = np.array(checkpoint_checksum(entries))
    with open(p, "wb") as fh:
        np.savez(fh, **entries)


CHECKPOINT_CASES = [
    ("zero bytes", _zero, "not a readable checkpoint"),
    ("random bytes", _random, "not a readable checkpoint"),
    ("truncated", _truncate, "not a readable checkpoint"),
    ("changed data, old checksum", _flip, "checksum mismatch"),
    ("another format version", _old_version, "format version 1"),
    ("arrays of another engine", _other_engine, "engine array 'perm'"),
]


@pytest.mark.parametrize(("case", "damage", "fragment"), CHECKPOINT_CASES, ids=[c[0] for c in CHECKPOINT_CASES])
def test_damaged_checkpoint_is_set_aside(case, damage, fragment, fault_inputs, tmp_path, caplog):
    ckpt = tmp_path / "dem.nc.checkpoint.npz"
    first = _runner(fault_inputs, ckpt)
    first.save_checkpoint()
    assert _runner(fault_inputs, ckpt).load_checkpoint()  # intact: resumed
    damage(ckpt)
    runner = _runner(fault_inputs, ckpt)
    with caplog.at_level("WARNING", logger="pipeline.fault"):
        assert runner.load_checkpoint() is False
    messages = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(messages) == 1 and fragment in messages[0] and "set aside" in messages[0], messages
    assert "\n" not in messages[0]
    assert not ckpt.exists() and ckpt.with_name(ckpt.name + ".corrupt").is_file()
    assert runner.phase == "settle" and runner.engine.steps_done == 0  # starts afresh
    assert _leftovers(tmp_path, {ckpt.name + ".corrupt"}) == []


def test_resume_over_a_zero_byte_checkpoint_runs(fault_inputs, tmp_path):
    """The workflow always passes --resume: a zero-byte checkpoint must not block the run."""
    _, scene_path, packing = fault_inputs
    out, ckpt = tmp_path / "dem.nc", tmp_path / "dem.ckpt.npz"
    ckpt.write_bytes(b"")
    proc = subprocess.run(
        [sys.executable, "-m", "pipeline.fault", "--scene", str(scene_path), "--input", str(packing)]
        + ["--out", str(out), "--checkpoint", str(ckpt), "--resume"],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if "checkpoint" in ln]
    assert len(lines) == 1 and "unusable" in lines[0] and "set aside" in lines[0]
    assert "CUDA" not in proc.stderr  # no Warp CUDA warning on a CPU machine
    assert out.is_file() and not ckpt.exists() and ckpt.with_name(ckpt.name + ".corrupt").is_file()


# ------------------------------------------------------------------ input files
def _scene(*pairs):
    return scene_from_dict(_set(*pairs)(_base()))


def _packing(scene, **changes) -> xr.Dataset:
    from pipeline.fault.lattice import lattice_packing

    ds = lattice_packing(scene.domain.width, scene.domain.height, 1.0)
    for name, (index, value) in changes.items():
        values = ds[name].values.copy()
        values[index] = value
        ds[name] = (ds[name].dims, values, ds[name].attrs)
    return ds


def _read_packing(path, scene):
    from pipeline.fault.driver import read_packing

    return read_packing(path, scene)


INPUT_CASES = [
    # (case, write scene edit, packing change, read scene edit, fragment or None when accepted)
    ("infinite x", (), {"x": (3, INF)}, (), "variable 'x' holds 1 infinite value(s)"),
    ("-inf mass", (), {"mass": (0, -INF)}, (), "variable 'mass' holds 1 infinite value(s)"),
    ("NaN z", (), {"z": (5, NAN)}, (), "variable 'z' holds 1 NaN value(s)"),
    ("radius outside the scene's range", (), {"radius": (2, 3.5)}, (), "'radius' holds 1 radius(es) outside"),
    ("centre outside the domain", (), {"x": (0, 500.0)}, (), "'x' holds 1 disc centre(s) outside the domain"),
    (
        "another scene's materials",
        (),
        {},
        (("materials.rock.friction_dynamic", 0.2),),
        "made with another 'materials' section",
    ),
    ("another scene's domain", (), {}, (("domain.width", 250.0),), "made with another 'domain' section"),
    ("another scene's seeds", (), {}, (("realizations.seeds", [5, 6]),), "made with another 'realizations' section"),
    ("only the description differs", (), {}, (("description", "new words"),), None),
    ("240 and 240.0 are one width", (("domain.width", 240),), {}, (("domain.width", 240.0),), None),
]


@pytest.mark.parametrize(
    ("case", "w_edit", "change", "r_edit", "fragment"), INPUT_CASES, ids=[c[0] for c in INPUT_CASES]
)
def test_input_files(case, w_edit, change, r_edit, fragment, tmp_path):
    writer = _scene(*w_edit)
    path = tmp_path / "packing.nc"
    write_dataset(_packing(writer, **change), path, stage="pack", scene=writer, realization=0)
    reader = _scene(*r_edit)
    if fragment is None:
        _read_packing(path, reader)
        return
    with pytest.raises(InputError) as info:
        _read_packing(path, reader)
    assert str(path) in str(info.value) and fragment in str(info.value)
    assert "\n" not in str(info.value)


def test_infinite_packing_refused_by_the_fault_stage(tmp_path, capsys):
    from pipeline.fault import driver

    scene = _scene()
    scene_path = tmp_path / "scene.yaml"
    scene_path.write_text(scene.to_yaml())
    packing = tmp_path / "packing.nc"
    write_dataset(_packing(scene, x=(3, INF)), packing, stage="pack", scene=scene, realization=0)
    rc = driver.main(["--scene", str(scene_path), "--input", str(packing), "--out", str(tmp_path / "dem.nc")])
    err = capsys.readouterr().err
    assert rc == 2 and "infinite value" in err and len(err.strip().splitlines()) == 1
    assert _leftovers(tmp_path, {"scene.yaml", "packing.nc"}) == []


def test_sections_recorded_are_the_stage_list_and_the_upstream_ones(tmp_path):
    """A file valid for its stage survives edits of sections neither it nor its inputs read."""
    scene = _scene()
    up = tmp_path / "up.nc"
    write_dataset(_tiny_dataset(), up, stage="pack", scene=scene, scene_sections=["domain", "particles"])
    down = tmp_path / "down.nc"
    write_dataset(_tiny_dataset(), down, stage="grid", scene=scene, inputs=[up], scene_sections=["grid"])
    digests = recorded_sections(xr.open_dataset(down))
    assert sorted(digests) == ["domain", "grid", "particles"]
    read_dataset(down, scene=scene.replace(**{"acquisition.record_length": 0.3}))  # unrelated edit: valid
    with pytest.raises(InputError, match="made with another 'particles' section"):
        read_dataset(down, scene=scene.replace(**{"particles.diameter_max": 3.0}))
    with pytest.raises(InputError, match=f"'{SECTIONS_ATTRIBUTE}' is not a JSON object"):
        ds = xr.open_dataset(down).load()
        ds.attrs[SECTIONS_ATTRIBUTE] = "not json"
        bad = tmp_path / "bad.nc"
        ds.to_netcdf(bad)
        read_dataset(bad, scene=scene)


def _values_file(tmp_path, name, values, units="1", **attrs) -> Path:
    ds = xr.Dataset({name: (("z", "x"), values, {"units": units, "long_name": name, **attrs})})
    path = tmp_path / f"{name}.nc"
    write_dataset(ds, path, stage="grid")
    return path


VALUE_CASES = [
    # (case, variable, values, spec, reader, fragment)
    ("infinite strain", "eps", [[0.0, INF]], VarSpec(allow_nan=True), "read_dataset", "1 infinite value(s)"),
    ("-inf traces", "traces", [[-INF, 1.0]], VarSpec(), "read_dataset", "1 infinite value(s)"),
    ("all-NaN field", "vp", [[NAN, NAN]], VarSpec(allow_nan=True), "read_dataset", "is NaN everywhere"),
    ("all-NaN field, report", "vp", [[NAN, NAN]], None, "read_product", "is NaN everywhere"),
    ("some NaN allowed", "vp", [[NAN, 1.0]], VarSpec(allow_nan=True), "read_dataset", None),
    ("infinity, report", "rho", [[INF, 1.0]], None, "read_product", "1 infinite value(s)"),
]


@pytest.mark.parametrize(
    ("case", "name", "values", "spec", "reader", "fragment"), VALUE_CASES, ids=[c[0] for c in VALUE_CASES]
)
def test_input_values(case, name, values, spec, reader, fragment, tmp_path):
    path = _values_file(tmp_path, name, np.array(values))
    call = (lambda: read_dataset(path, {name: spec})) if reader == "read_dataset" else (lambda: read_product(path))
    if fragment is None:
        call()
        return
    with pytest.raises(InputError) as info:
        call()
    assert f"{path}: variable '{name}'" in str(info.value) and fragment in str(info.value)


def test_report_reader_checks_units_and_stage(tmp_path):
    path = _values_file(tmp_path, "vp", np.ones((2, 2)), units="m s-1")
    read_product(path, stage="grid")
    with pytest.raises(InputError, match="written by stage 'grid', expected a rockphys file"):
        read_product(path, stage="rockphys")
    with pytest.raises(InputError, match="has units 'm s-1', expected 'km s-1'"):
        read_product(path, required={"vp": VarSpec("km s-1")})
    ds = xr.open_dataset(path).load()
    del ds["vp"].attrs["units"]
    bare = tmp_path / "bare.nc"
    ds.to_netcdf(bare)
    with pytest.raises(InputError, match="variable 'vp' has no 'units' attribute"):
        read_product(bare)


def _model(rho_rock: float = 2300.0, vp: float = 3000.0, vs: float = 1700.0) -> xr.Dataset:
    shape = (4, 6)
    vp_a = np.full(shape, vp)
    vp_a[0] = 0.0  # a row of air
    rho = np.where(vp_a > 0, 2300.0, 0.0)
    rho[2, 3] = rho_rock
    vs_a = np.where(vp_a > 0, vs, 0.0)
    return xr.Dataset(
        {
            "vp": (("z", "x"), vp_a, {"units": "m s-1", "long_name": "P velocity"}),
            "vs": (("z", "x"), vs_a, {"units": "m s-1", "long_name": "S velocity"}),
            "rho": (("z", "x"), rho, {"units": "kg m-3", "long_name": "density"}),
        }
    )


MODEL_CASES = [
    ("zero density in rock", {"rho_rock": 0.0}, "variable 'rho' is zero or negative in 1 rock cell(s)"),
    ("vp above the scene's bound", {"vp": 5000.0}, "variable 'vp' exceeds 3750 m/s"),
    ("vs above vp / sqrt(2)", {"vs": 2500.0}, "variable 'vs' exceeds vp / sqrt(2)"),
    ("a usable model", {}, None),
]


@pytest.mark.parametrize(("case", "change", "fragment"), MODEL_CASES, ids=[c[0] for c in MODEL_CASES])
def test_seismic_model_values_name_the_file(case, change, fragment, tmp_path):
    from pipeline.seismic.driver import check_model_values

    scene = _scene()
    if fragment is None:
        check_model_values("model.nc", _model(**change), scene)
        return
    with pytest.raises(InputError) as info:
        check_model_values("model.nc", _model(**change), scene)
    assert str(info.value).startswith("model.nc: ") and fragment in str(info.value)


# ------------------------------------------------------------------ provenance
def test_identical_runs_give_identical_input_digests(tmp_path):
    scene = _scene()
    digests, byte_digests, recorded = [], [], []
    for k in range(2):
        folder = tmp_path / f"run{k}"
        up = folder / "packing.nc"
        ds = _packing(scene)
        ds.attrs["packing_wall_time"] = 0.1 + k  # a wall-clock timing: differs between runs
        write_dataset(ds, up, stage="pack", scene=scene, realization=0)
        down = write_dataset(_tiny_dataset(), folder / "dem.nc", stage="fault", scene=scene, inputs=[up])
        digests.append(data_sha256(up))
        byte_digests.append(sha256_of(up))
        recorded.append(xr.open_dataset(down).attrs["inputs"])
        time.sleep(1.1)  # the next 'created' / 'history' differ
    assert digests[0] == digests[1]
    assert byte_digests[0] != byte_digests[1]  # the bytes do differ (timestamps)
    assert recorded[0] == recorded[1] and "packing.nc sha256:" in recorded[0]


def test_data_digest_sees_data_changes(tmp_path):
    scene = _scene()
    a, b = tmp_path / "a.nc", tmp_path / "b.nc"
    write_dataset(_packing(scene), a, stage="pack", scene=scene, realization=0)
    write_dataset(_packing(scene, x=(0, 1.5)), b, stage="pack", scene=scene, realization=0)
    assert data_sha256(a) != data_sha256(b)


# ------------------------------------------------------------------ stderr
def test_warp_initialises_quietly_without_cuda():
    proc = subprocess.run(
        [sys.executable, "-c", "from pipeline.devices import init_warp_quietly; init_warp_quietly()"],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=300,
    )
    assert proc.returncode == 0
    assert "CUDA warning" not in proc.stderr and "initialized" not in proc.stdout


def test_stage_logging_hides_library_info(capsys):
    import logging

    parser = cli.stage_parser("probe", "logs")

    def run(args):
        logging.getLogger("numexpr.utils").info("NumExpr defaulting to 2 threads.")
        logging.getLogger("pipeline.ensemble").debug("realization 0: strain=strain.nc")
        logging.getLogger("pipeline.probe").warning("a warning")

    root = logging.getLogger()
    saved = (root.handlers[:], root.level)
    root.handlers.clear()
    try:
        assert cli.stage_entry(run, parser, ["--scene", "s", "--out", "o.nc"]) == 0
    finally:
        root.handlers[:], root.level = saved[0], saved[1]
    err = capsys.readouterr().err
    assert err.strip() == "pipeline.probe: a warning"


def test_exit_codes_are_documented():
    readme = (ROOT / "README.md").read_text()
    for text in ("exit code 3", "snakemake --unlock", ".corrupt", "FAULTDEM_MAX_MEMORY_GB", "FAULTDEM_MAX_STEPS"):
        assert text in readme, text
    assert cli.EXIT_BAD_INPUT == 2 and cli.EXIT_OUTPUT_FAILED == 3


def test_config_error_is_one_line_for_every_case():
    for _case, edit, env, code, _fragment in SCENE_CASES:
        if code == 0 or env:
            continue
        with pytest.raises(ConfigError) as info:
            scene_from_dict(edit(_base()), source="s.yaml")
        assert "\n" not in str(info.value) and str(info.value).startswith("s.yaml: ")


def test_schema_numbers_are_numbers_for_plain_yaml():
    """Snakemake reads the schema with PyYAML (YAML 1.1): 1.0e6 would be a string there."""
    schema = yaml.safe_load((ROOT / "workflow" / "schemas" / "config.schema.yaml").read_text())
    bounds = []

    def walk(node):
        if isinstance(node, dict):
            for key, value in node.items():
                if key in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
                    bounds.append(value)
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    walk(schema)
    assert bounds and all(isinstance(b, int | float) for b in bounds), [b for b in bounds if isinstance(b, str)]


WORKFLOW_CASES = [
    ("NaN height", _DEFAULT_TEXT.replace("  height: 60.0", "  height: .nan"), 2, "domain.height: nan is not a finite"),
    ("duplicate key", _DEFAULT_TEXT + "\nname: other\n", 2, "duplicate key 'name'"),
    ("name ..", _DEFAULT_TEXT.replace("name: demo", "name: '..'"), 2, "name: '..' does not match"),
]


@pytest.mark.parametrize(("case", "text", "code", "fragment"), WORKFLOW_CASES, ids=[c[0] for c in WORKFLOW_CASES])
def test_snakefile_scene_error_is_one_line(case, text, code, fragment, tmp_path):
    """A Snakefile that takes its scene from :func:`workflow_scene`: one line, exit 2, under Snakemake."""
    (tmp_path / "scene.yaml").write_text(text)
    (tmp_path / "Snakefile").write_text(
        "from pipeline.config import workflow_scene\n"
        "SCENE = workflow_scene(config, workflow.configfiles)\n"
        "rule all:\n    output: 'x'\n    shell: 'touch x'\n"
    )
    proc = subprocess.run(
        [sys.executable, "-m", "snakemake", "-n", "--cores", "1", "--configfile", "scene.yaml"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=300,
    )
    lines = [ln for ln in (proc.stderr + proc.stdout).splitlines() if ln.strip()]
    assert proc.returncode == code, proc.stderr
    assert len(lines) == 1 and fragment in lines[0], lines
    assert not (tmp_path / "x").exists()


def test_ensemble_stage_is_silent_on_success(tmp_path):
    from pipeline.config import load_scene

    from .test_ensemble import write_realization

    scene = load_scene(DEFAULT_SCENE)
    files = [p for k, dip in enumerate((57.0, 60.0)) for p in write_realization(tmp_path, scene, k, dip)]
    scene_path = tmp_path / "scene.yaml"
    scene_path.write_text(scene.to_yaml())
    out = tmp_path / "ensemble.nc"
    proc = subprocess.run(
        [sys.executable, "-m", "pipeline.ensemble", "--scene", str(scene_path), "--out", str(out), *map(str, files)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "" and out.is_file()
