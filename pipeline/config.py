"""Scene configuration: validated, typed, one place for defaults and units.

The JSON schema ``workflow/schemas/config.schema.yaml`` is the single source of the keys,
their types, ranges and defaults; this module fills the defaults from it, adds the checks
a schema cannot express (mu_d <= mu_s, layer order, snapshots within the throw ...) and
builds frozen dataclasses. Units: metres, seconds, degrees, Pa, kg/m3 (see the schema).
Coordinates: x to the right, z upward (height above the model base).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jsonschema
import yaml

SCHEMA_PATH = Path(__file__).resolve().parent.parent / "workflow" / "schemas" / "config.schema.yaml"

#: Products a scene may request, in chain order.
PRODUCTS = ("packing", "dem", "strain", "model", "shots", "image", "ensemble", "report", "vtk")


class ConfigError(ValueError):
    """A scene that cannot be used; the message is one line and names the key path."""


@dataclass(frozen=True)
class Domain:
    width: float
    height: float


@dataclass(frozen=True)
class Particles:
    distribution: str
    diameter_min: float
    diameter_max: float

    @property
    def radius_min(self) -> float:
        return 0.5 * self.diameter_min

    @property
    def radius_max(self) -> float:
        return 0.5 * self.diameter_max


@dataclass(frozen=True)
class Material:
    name: str
    stiffness_repulsion: float
    stiffness_attraction: float
    stiffness_tangential: float
    friction_static: float
    friction_dynamic: float
    particle_density: float
    vp0: float
    rho0: float


@dataclass(frozen=True)
class Layer:
    material: str
    material_index: int
    bottom: float
    top: float


@dataclass(frozen=True)
class Fault:
    x0: float
    dip: float
    dip_direction: str
    direction: str
    throw: float
    rate: float

    @property
    def slip_vector(self) -> tuple[float, float]:
        """Unit vector (ux, uz) of the hanging wall's motion.

        A normal fault moves the hanging wall down-dip, towards the side it lies on; a
        reverse fault moves it up-dip. The vertical component is -sin(dip) (normal).
        """
        dip = math.radians(self.dip)
        side = 1.0 if self.dip_direction == "right" else -1.0
        sense = 1.0 if self.direction == "normal" else -1.0
        ux = sense * side * math.cos(dip)
        uz = -sense * math.sin(dip)
        # cos(90 deg) is 6e-17, not 0: keep a vertical fault exactly vertical.
        return (0.0 if abs(ux) < 1e-15 else ux, uz)

    def slip_for_throw(self, throw: float) -> float:
        """Displacement along the fault [m] that gives a vertical ``throw`` [m]."""
        return throw / math.sin(math.radians(self.dip))


@dataclass(frozen=True)
class Snapshots:
    throws: tuple[float, ...]


@dataclass(frozen=True)
class Dem:
    gravity: float
    damping: float
    bond_range_factor: float
    bonds: bool
    friction: bool
    wall_friction: float


@dataclass(frozen=True)
class Numerics:
    dt_safety: float
    mass_scaling: float
    precision: str
    skin: float
    neighbour_capacity: int
    settle_ke_tolerance: float
    settle_max_time: float
    checkpoint_every: int
    settle_force_ratio: float
    settle_damping_ratio: float


@dataclass(frozen=True)
class Window:
    x_min: float
    x_max: float
    z_min: float
    z_max: float


@dataclass(frozen=True)
class Grid:
    spacing: float
    window: Window
    marker_bands: int
    neighbour_factor: float
    min_neighbours: int
    min_isotropy: float


@dataclass(frozen=True)
class RockPhys:
    vp_law: str
    density_law: str
    gardner_a: float
    gardner_b: float
    fill_above_surface: str
    min_volume_ratio: float


@dataclass(frozen=True)
class Acquisition:
    shot_x: tuple[float, ...]
    source_depth: float
    receiver_x: tuple[float, ...]
    receiver_depth: float
    peak_frequency: float
    record_length: float
    components: tuple[str, ...]
    physics: str
    dx: float
    space_order: int
    min_points_per_wavelength: float
    absorbing_width: float
    top: str


@dataclass(frozen=True)
class Image:
    """Reverse-time migration settings (stage ``image``; see the schema's ``image`` section)."""

    migration_velocity: str
    smoothing_length: float
    laplacian_filter: bool
    illumination_epsilon: float
    direct_wave_mute: bool
    memory_limit: float


@dataclass(frozen=True)
class Realizations:
    seeds: tuple[int, ...]


@dataclass(frozen=True)
class Ensemble:
    quantiles: tuple[float, ...]
    threshold_max_shear_strain: float
    threshold_volumetric_strain: float


@dataclass(frozen=True)
class Scene:
    """A validated scene. Build it with :func:`load_scene` or :func:`scene_from_dict`."""

    name: str
    description: str
    domain: Domain
    particles: Particles
    materials: dict[str, Material]
    layers: tuple[Layer, ...]
    fault: Fault
    snapshots: Snapshots
    dem: Dem
    numerics: Numerics
    grid: Grid
    rockphys: RockPhys
    acquisition: Acquisition | None
    realizations: Realizations
    ensemble: Ensemble
    outputs: tuple[str, ...]
    image: Image
    raw: dict[str, Any] = dataclasses.field(repr=False, compare=False)

    @property
    def material_names(self) -> tuple[str, ...]:
        """Material names; a material's index is its position here (YAML order)."""
        return tuple(self.materials)

    @property
    def bond_range(self) -> float:
        """Bond breakage gap r0 = bond_range_factor * R_min [m]."""
        return self.dem.bond_range_factor * self.particles.radius_min

    def seed_of(self, realization: int) -> int:
        """Random seed of realization ``realization`` (0-based)."""
        seeds = self.realizations.seeds
        if not 0 <= realization < len(seeds):
            raise ConfigError(f"realizations.seeds: realization {realization} out of range 0..{len(seeds) - 1}")
        return seeds[realization]

    def to_yaml(self) -> str:
        """The resolved scene (defaults filled) as YAML."""
        return yaml.safe_dump(self.raw, sort_keys=False)

    @property
    def sha256(self) -> str:
        """SHA-256 of the resolved scene's canonical YAML."""
        return hashlib.sha256(yaml.safe_dump(self.raw, sort_keys=True).encode()).hexdigest()

    def wants(self, product: str) -> bool:
        """Whether the scene requests ``product`` (one of :data:`PRODUCTS`)."""
        return product in self.outputs

    def replace(self, **changes: Any) -> Scene:
        """A re-validated copy with dotted keys changed, e.g. ``{"numerics.dt_safety": 0.05}``."""
        raw = copy.deepcopy(self.raw)
        for dotted, value in changes.items():
            node = raw
            *parents, leaf = dotted.split(".")
            for key in parents:
                node = node.setdefault(key, {})
            node[leaf] = value
        return scene_from_dict(raw, source=f"{self.name} (modified)")


class SceneLoader(yaml.SafeLoader):
    """YAML loader that reads ``7.8e9`` as a float (PyYAML's YAML 1.1 wants ``7.8e+9``)."""


_FLOAT_PATTERN = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                   |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                   |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                   |[-+]?\.(?:inf|Inf|INF)
                   |\.(?:nan|NaN|NAN))$""",
    re.X,
)
SceneLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_PATTERN, list("-+0123456789."))


def coerce_yaml11_floats(data: Any) -> Any:
    """Turn strings such as ``"7.8e9"`` (read by a plain YAML 1.1 loader) into floats, in place.

    Snakemake reads config files with PyYAML's default loader, which keeps ``7.8e9`` as a
    string; the scene schema wants a number. Only strings that are floats under YAML 1.2
    are converted; every other value is left alone.
    """
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    for key, value in list(items):
        if isinstance(value, str) and _FLOAT_PATTERN.match(value) and any(c.isdigit() for c in value):
            data[key] = float(value.replace("_", ""))
        elif isinstance(value, dict | list):
            coerce_yaml11_floats(value)
    return data


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file with :class:`SceneLoader`."""
    with open(path) as fh:
        return yaml.load(fh, Loader=SceneLoader)  # noqa: S506 - SafeLoader subclass


def _load_schema() -> dict[str, Any]:
    return read_yaml(SCHEMA_PATH)


def _fill_defaults(validator_class: type) -> type:
    """A validator class that also fills ``default`` values into the instance."""
    validate_properties = validator_class.VALIDATORS["properties"]

    def set_defaults(validator, properties, instance, schema):
        if isinstance(instance, dict):
            for key, sub in properties.items():
                if isinstance(sub, dict) and "default" in sub and key not in instance:
                    instance[key] = copy.deepcopy(sub["default"])
        yield from validate_properties(validator, properties, instance, schema)

    return jsonschema.validators.extend(validator_class, {"properties": set_defaults})


def _path(error: jsonschema.ValidationError) -> str:
    parts = [str(p) for p in error.absolute_path]
    if error.validator == "required":
        missing = error.message.split("'")[1] if "'" in error.message else "?"
        parts.append(missing)
    if error.validator == "additionalProperties" and "'" in error.message:
        parts.append(error.message.split("'")[1])
    return ".".join(parts) if parts else "<scene>"


def _schema_errors(raw: dict[str, Any]) -> None:
    schema = _load_schema()
    validator = _fill_defaults(jsonschema.Draft202012Validator)(schema)
    # One pass fills the defaults and checks them: a default object (e.g. dem: {}) is
    # inserted before the validator descends into it, so its own defaults are filled too.
    errors = sorted(validator.iter_errors(raw), key=lambda e: list(e.absolute_path))
    if errors:
        err = errors[0]
        message = err.message.replace("\n", " ")
        if len(message) > 200:
            message = message[:200] + "..."
        raise ConfigError(f"{_path(err)}: {message}")


def _check(condition: bool, key: str, message: str) -> None:
    if not condition:
        raise ConfigError(f"{key}: {message}")


def _semantic_checks(raw: dict[str, Any]) -> None:
    d = raw["domain"]
    p = raw["particles"]
    _check(
        p["diameter_min"] <= p["diameter_max"],
        "particles.diameter_min",
        f"{p['diameter_min']} exceeds particles.diameter_max {p['diameter_max']}",
    )
    _check(
        p["diameter_max"] < min(d["width"], d["height"]),
        "particles.diameter_max",
        f"{p['diameter_max']} m does not fit the domain {d['width']} x {d['height']} m",
    )
    for name, m in raw["materials"].items():
        _check(
            m["friction_dynamic"] <= m["friction_static"],
            f"materials.{name}.friction_dynamic",
            f"mu_d = {m['friction_dynamic']} exceeds mu_s = {m['friction_static']}",
        )
    previous = 0.0
    for i, layer in enumerate(raw["layers"]):
        _check(
            layer["material"] in raw["materials"],
            f"layers.{i}.material",
            f"unknown material '{layer['material']}' (known: {', '.join(raw['materials'])})",
        )
        _check(
            layer["top"] > previous,
            f"layers.{i}.top",
            f"{layer['top']} must be above the previous layer's top {previous}",
        )
        previous = layer["top"]
    _check(
        previous >= d["height"],
        f"layers.{len(raw['layers']) - 1}.top",
        f"the layers end at {previous} m, below the domain height {d['height']} m",
    )
    f = raw["fault"]
    _check(0.0 < f["x0"] < d["width"], "fault.x0", f"{f['x0']} m is outside the domain (0, {d['width']})")
    throws = raw["snapshots"]["throws"]
    _check(
        all(b > a for a, b in zip(throws[:-1], throws[1:], strict=True)),
        "snapshots.throws",
        f"{throws} must be strictly increasing",
    )
    _check(
        throws[-1] <= f["throw"],
        "snapshots.throws",
        f"largest snapshot {throws[-1]} m exceeds fault.throw {f['throw']} m",
    )
    g = raw["grid"]
    w = g.setdefault("window", {"x_min": 0.0, "x_max": d["width"], "z_min": 0.0, "z_max": d["height"]})
    _check(w["x_min"] < w["x_max"], "grid.window.x_max", f"{w['x_max']} must exceed x_min {w['x_min']}")
    _check(w["z_min"] < w["z_max"], "grid.window.z_max", f"{w['z_max']} must exceed z_min {w['z_min']}")
    _check(
        g["spacing"] <= min(w["x_max"] - w["x_min"], w["z_max"] - w["z_min"]),
        "grid.spacing",
        f"{g['spacing']} m is larger than the grid window",
    )
    wants_shots = "shots" in raw["outputs"]
    _check(not wants_shots or "acquisition" in raw, "acquisition", "required when outputs include 'shots'")
    wants_image = "image" in raw["outputs"]
    _check(not wants_image or "acquisition" in raw, "acquisition", "required when outputs include 'image'")
    if "acquisition" in raw:
        a = raw["acquisition"]
        _check("shots" in a, "acquisition.shots", "is required")
        _check("receivers" in a, "acquisition.receivers", "is required")
        s, r = a["shots"], a["receivers"]
        _check(s["first"] <= s["last"], "acquisition.shots.last", f"{s['last']} is before first {s['first']}")
        _check(
            s["count"] == 1 or s["last"] > s["first"],
            "acquisition.shots.count",
            f"{s['count']} shots need last > first",
        )
        _check(r["first"] < r["last"], "acquisition.receivers.last", f"{r['last']} is before first {r['first']}")
        for key, x in (
            ("shots.first", s["first"]),
            ("shots.last", s["last"]),
            ("receivers.first", r["first"]),
            ("receivers.last", r["last"]),
        ):
            _check(
                w["x_min"] <= x <= w["x_max"],
                f"acquisition.{key}",
                f"{x} m is outside the grid window [{w['x_min']}, {w['x_max']}]",
            )
        _check(
            a["source_depth"] < d["height"],
            "acquisition.source_depth",
            f"{a['source_depth']} m is below the model base",
        )
        if a["physics"] == "acoustic":
            _check(
                set(a["components"]) <= {"pressure"},
                "acquisition.components",
                f"{a['components']} need physics: elastic (acoustic records pressure only)",
            )
        _check(
            a["dx"] <= g["spacing"] * 4,
            "acquisition.dx",
            f"{a['dx']} m is coarser than four model cells ({g['spacing']} m)",
        )


def _build(raw: dict[str, Any]) -> Scene:
    names = list(raw["materials"])
    materials = {n: Material(name=n, **m) for n, m in raw["materials"].items()}
    layers = []
    bottom = 0.0
    for layer in raw["layers"]:
        layers.append(Layer(layer["material"], names.index(layer["material"]), bottom, float(layer["top"])))
        bottom = float(layer["top"])
    acquisition = None
    if "acquisition" in raw:
        a = raw["acquisition"]
        s, r = a["shots"], a["receivers"]
        shots = (
            (s["first"],) if s["count"] == 1 else tuple(float(x) for x in _linspace(s["first"], s["last"], s["count"]))
        )
        n_rec = int(math.floor((r["last"] - r["first"]) / r["spacing"] + 1e-9)) + 1
        receivers = tuple(r["first"] + i * r["spacing"] for i in range(n_rec))
        acquisition = Acquisition(
            shot_x=shots,
            source_depth=a["source_depth"],
            receiver_x=receivers,
            receiver_depth=r["depth"],
            peak_frequency=a["peak_frequency"],
            record_length=a["record_length"],
            components=tuple(a["components"]),
            physics=a["physics"],
            dx=a["dx"],
            space_order=a["space_order"],
            min_points_per_wavelength=a["min_points_per_wavelength"],
            absorbing_width=a["absorbing_width"],
            top=a["top"],
        )
    rp = raw["rockphys"]
    ens = raw["ensemble"]
    return Scene(
        name=raw["name"],
        description=raw["description"],
        domain=Domain(**raw["domain"]),
        particles=Particles(**raw["particles"]),
        materials=materials,
        layers=tuple(layers),
        fault=Fault(**raw["fault"]),
        snapshots=Snapshots(tuple(float(t) for t in raw["snapshots"]["throws"])),
        dem=Dem(**raw["dem"]),
        numerics=Numerics(**raw["numerics"]),
        grid=Grid(**{**raw["grid"], "window": Window(**raw["grid"]["window"])}),
        rockphys=RockPhys(
            rp["vp_law"],
            rp["density_law"],
            rp["gardner"]["a"],
            rp["gardner"]["b"],
            rp["fill_above_surface"],
            rp["min_volume_ratio"],
        ),
        acquisition=acquisition,
        realizations=Realizations(tuple(raw["realizations"]["seeds"])),
        ensemble=Ensemble(
            tuple(ens["quantiles"]),
            ens["fault_zone_threshold"]["max_shear_strain"],
            ens["fault_zone_threshold"]["volumetric_strain"],
        ),
        outputs=tuple(p for p in PRODUCTS if p in raw["outputs"]),
        image=Image(**raw["image"]),
        raw=raw,
    )


def _linspace(first: float, last: float, count: int) -> list[float]:
    return [first + (last - first) * i / (count - 1) for i in range(count)]


def scene_from_dict(data: dict[str, Any], source: str = "<dict>") -> Scene:
    """Validate a scene given as a plain mapping and build it.

    Parameters
    ----------
    data : dict
        The scene, as read from YAML. It is not modified.
    source : str
        Name used in error messages (usually the file name).

    Raises
    ------
    ConfigError
        One line naming ``source`` and the offending key path.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: <scene>: expected a mapping, got {type(data).__name__}")
    raw = copy.deepcopy(data)
    try:
        _schema_errors(raw)
        _semantic_checks(raw)
        return _build(raw)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def read_yaml_file(path: str | Path, what: str) -> Any:
    """Read a user's YAML file (a scene, a study); ConfigError in one line if it cannot be."""
    try:
        return read_yaml(path)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {str(exc).splitlines()[0]}") from None


def load_scene(path: str | Path) -> Scene:
    """Read, validate and build the scene in YAML file ``path``."""
    return scene_from_dict(read_yaml_file(path, "scene"), source=str(path))
