$schema: "https://json-schema.org/draft/2020-12/schema"
title: Fault-zone scene
description: >
  One scene of the DEM-to-seismic workflow. Lengths in metres, times in seconds, angles in
  degrees, stiffnesses in Pa (force per metre thickness per metre), densities in kg/m3.
  Coordinates: x to the right, z upward (height above the model base). Every number must be
  finite (NaN and infinities are refused), integers are written without a decimal point, and
  pipeline/config.py refuses a scene whose estimated memory or DEM step count exceeds
  FAULTDEM_MAX_MEMORY_GB (default 64) or FAULTDEM_MAX_STEPS (default 1e+9).
type: object
additionalProperties: false
required: [name, domain, particles, materials, layers, fault, snapshots, grid, realizations, outputs]
$defs:
  positive: {type: number, exclusiveMinimum: 0}
  nonnegative: {type: number, minimum: 0}
  length: {type: number, exclusiveMinimum: 0, maximum: 1.0e+6, description: "a positive length up to 1000 km [m]"}
  coordinate: {type: number, minimum: -1.0e+6, maximum: 1.0e+6, description: "a position within 1000 km [m]"}
  stiffness: {type: number, minimum: 0, maximum: 1.0e+14, description: "[Pa]"}
  friction: {type: number, minimum: 0, maximum: 10}
  material:
    type: object
    additionalProperties: false
    # either the micro-parameters (stiffness_*) or rock_properties, from which the rock
    # laboratory (pipeline.calibrate) derives K and the bond range r0
    required: [friction_static, friction_dynamic, particle_density, vp0, rho0]
    properties:
      rock_properties:
        type: object
        additionalProperties: false
        required: [youngs_modulus]
        description: "target macro-properties (2D, per metre of thickness), measured in the rock laboratory"
        properties:
          youngs_modulus: {$ref: "#/$defs/positive", description: "E [Pa]"}
          tensile_strength: {$ref: "#/$defs/positive", description: "direct tensile strength [Pa]"}
          cohesion: {$ref: "#/$defs/positive", description: "Mohr-Coulomb cohesion [Pa]"}
      stiffness_repulsion: {$ref: "#/$defs/stiffness", exclusiveMinimum: 0, description: "K_r^- [Pa]"}
      stiffness_attraction: {$ref: "#/$defs/stiffness", description: "K_r^+ [Pa]"}
      stiffness_tangential: {$ref: "#/$defs/stiffness", description: "K_t [Pa]"}
      friction_static: {$ref: "#/$defs/friction", description: "mu_s"}
      friction_dynamic: {$ref: "#/$defs/friction", description: "mu_d <= mu_s"}
      particle_density: {$ref: "#/$defs/positive", maximum: 1.0e+5, description: "rho_p [kg/m3]"}
      vp0: {$ref: "#/$defs/positive", maximum: 2.0e+4, description: "reference P velocity [m/s]"}
      rho0: {$ref: "#/$defs/positive", maximum: 1.0e+5, description: "reference bulk density [kg/m3]"}
properties:
  name:
    type: string
    pattern: "^[A-Za-z0-9_-][A-Za-z0-9_.-]{0,99}$"
    description: "names results/<name>/: one path component (no slash, not . or .., no leading dot)"
  description: {type: string, default: ""}
  domain:
    type: object
    additionalProperties: false
    required: [width, height]
    properties:
      width: {$ref: "#/$defs/length"}
      height: {$ref: "#/$defs/length"}
  particles:
    type: object
    additionalProperties: false
    required: [diameter_min, diameter_max]
    properties:
      distribution: {enum: [uniform], default: uniform, description: "diameters uniform in [min, max]"}
      diameter_min: {$ref: "#/$defs/length"}
      diameter_max: {$ref: "#/$defs/length"}
  calibration:
    type: object
    description: "written by the pipeline: rock properties and the micro-parameters derived from them, per material"
  materials:
    type: object
    minProperties: 1
    propertyNames: {pattern: "^[A-Za-z][A-Za-z0-9_]*$"}
    additionalProperties: {$ref: "#/$defs/material"}
  layers:
    type: array
    minItems: 1
    description: bottom to top; each layer reaches from the previous top to its own top
    items:
      type: object
      additionalProperties: false
      required: [material, top]
      properties:
        material: {type: string}
        top: {$ref: "#/$defs/length"}
  fault:
    type: object
    additionalProperties: false
    required: [x0, dip, throw, rate]
    properties:
      x0: {$ref: "#/$defs/coordinate", description: "where the fault meets the model base [m]"}
      dip: {type: number, exclusiveMinimum: 0, maximum: 90}
      dip_direction: {enum: [right, left], default: right}
      direction: {enum: [normal, reverse], default: normal}
      throw:
        $ref: "#/$defs/length"
        description: >
          vertical throw [m] at which the DEM run ends; its state there is always saved (as the
          last snapshot, added to snapshots.throws when they stop short of it)
      rate:
        $ref: "#/$defs/positive"
        maximum: 1000.0
        description: "loading velocity along the fault [m/s]; also refused where a time step moves the walls by more than 5% of the smallest radius"
      ramp_time:
        type: number
        minimum: 0
        maximum: 1000.0
        default: 1.0
        description: >-
          duration [s] of the start of the loading, over which the slip rate rises from 0 to
          fault.rate along a half cosine (continuous velocity and acceleration; 0: the full rate
          at once). A sudden start sends a stress wave of about rho c rate through the cover; a
          ramp of several P-wave transit times of the cover (H / c) avoids it. The slip during
          the ramp, rate ramp_time / 2, must not exceed the run's total slip
  snapshots:
    type: object
    additionalProperties: false
    required: [throws]
    properties:
      throws:
        type: array
        minItems: 1
        items: {$ref: "#/$defs/length"}
        description: vertical throws [m] at which positions are saved, increasing, none above fault.throw
  dem:
    type: object
    additionalProperties: false
    default: {}
    properties:
      gravity: {$ref: "#/$defs/nonnegative", maximum: 1000.0, default: 9.81}
      damping: {$ref: "#/$defs/nonnegative", maximum: 1.0e+12, default: 100.0}
      bond_range_factor: {$ref: "#/$defs/nonnegative", maximum: 10.0, default: 0.05}
      bonds: {type: boolean, default: true}
      friction: {type: boolean, default: true}
      rotation: {type: boolean, default: false}
      wall_friction: {$ref: "#/$defs/friction", default: 0.3}
  numerics:
    type: object
    additionalProperties: false
    default: {}
    properties:
      dt_safety: {$ref: "#/$defs/positive", maximum: 10.0, default: 0.1}
      mass_scaling: {$ref: "#/$defs/positive", maximum: 1.0e+6, default: 1.0}
      precision: {enum: [float64, float32], default: float64}
      skin: {$ref: "#/$defs/positive", maximum: 10.0, default: 0.2}
      neighbour_capacity: {type: integer, minimum: 1, maximum: 64, default: 16}
      settle_ke_tolerance: {$ref: "#/$defs/positive", maximum: 1.0, default: 1.0e-4}
      settle_force_ratio:
        type: number
        exclusiveMinimum: 0
        maximum: 1
        default: 1.0e-3
        description: >-
          settling, and the relaxation after bonding, end once the mean unbalanced force over
          the mean contact force is below this (with dem.rotation, the mean unbalanced torque
          over the radius too), and KE / (M g H) below settle_ke_tolerance
      settle_damping_ratio:
        type: number
        minimum: 0
        maximum: 1
        default: 0.1
        description: >-
          damping while settling and relaxing, as a fraction of the critical damping
          2 sqrt(K M) of a mean disc on one contact (faulting uses dem.damping); 0 uses dem.damping
      settle_max_time: {$ref: "#/$defs/positive", maximum: 1.0e+6, default: 20.0}
      checkpoint_every: {type: integer, minimum: 1, maximum: 2147483647, default: 20000}
      realizations_per_gpu:
        oneOf:
          - {type: integer, minimum: 1, maximum: 4096}
          - {const: auto}
        default: 1
        description: >-
          on a GPU, fault this many realizations of the scene in one batched DEM job
          (python -m pipeline.fault --batch): each launch advances all of them, which fills
          a GPU that one small scene leaves idle; every dem.nc holds the same data, bit for
          bit, as the realization's run alone. 1 runs each realization on its own; auto
          batches enough realizations for about 1e5 discs per job
          (pipeline.fault.batch_run.realizations_per_job)
  grid:
    type: object
    additionalProperties: false
    required: [spacing]
    properties:
      spacing: {$ref: "#/$defs/length"}
      window:
        type: object
        additionalProperties: false
        required: [x_min, x_max, z_min, z_max]
        description: must overlap the domain (0..width, 0..height)
        properties:
          x_min: {$ref: "#/$defs/coordinate"}
          x_max: {$ref: "#/$defs/coordinate"}
          z_min: {$ref: "#/$defs/coordinate"}
          z_max: {$ref: "#/$defs/coordinate"}
      marker_bands: {type: integer, minimum: 1, maximum: 10000, default: 10, description: "initial-height marker bands (the paper's artificial layering)"}
      neighbour_factor: {type: number, exclusiveMinimum: 1, maximum: 3, default: 1.2, description: "strain neighbourhood: reference neighbours within factor*(Ri+Rj)"}
      min_neighbours: {type: integer, minimum: 2, maximum: 1000, default: 3, description: "fewer neighbours flag a particle's strain as NaN"}
      min_isotropy: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.05, description: "neighbourhood eigenvalue ratio below this flags it (collinear)"}
  rockphys:
    type: object
    additionalProperties: false
    default: {}
    properties:
      vp_law: {enum: [paper_quadratic], default: paper_quadratic}
      density_law: {enum: [mass_conservation, gardner], default: mass_conservation}
      gardner:
        type: object
        additionalProperties: false
        default: {}
        properties:
          a: {$ref: "#/$defs/positive", maximum: 10.0, default: 0.31}
          b: {$ref: "#/$defs/positive", maximum: 1.0, default: 0.25}
      fill_above_surface: {enum: [air, water, rock], default: air}
      min_volume_ratio: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.5, description: "mass-conservation density uses max(1 + eps_v, this): rho <= rho0 / this; capped cells are counted"}
  acquisition:
    type: object
    additionalProperties: false
    properties:
      shots:
        type: object
        additionalProperties: false
        required: [first, last, count]
        properties:
          first: {$ref: "#/$defs/coordinate"}
          last: {$ref: "#/$defs/coordinate"}
          count: {type: integer, minimum: 1, maximum: 100000}
      source_depth: {$ref: "#/$defs/nonnegative", maximum: 1.0e+6, default: 2.0, description: "below the local free surface [m]"}
      receivers:
        type: object
        additionalProperties: false
        required: [first, last, spacing]
        properties:
          first: {$ref: "#/$defs/coordinate"}
          last: {$ref: "#/$defs/coordinate"}
          spacing: {$ref: "#/$defs/length"}
          depth: {$ref: "#/$defs/nonnegative", maximum: 1.0e+6, default: 2.0, description: "below the local free surface [m]"}
      peak_frequency: {$ref: "#/$defs/positive", maximum: 1.0e+5, default: 25.0}
      record_length: {$ref: "#/$defs/positive", maximum: 1.0e+4, default: 0.5, description: "[s]; samples x grid size is limited by FAULTDEM_MAX_MEMORY_GB"}
      components:
        type: array
        minItems: 1
        uniqueItems: true
        items: {enum: [pressure, vx, vz]}
        default: [pressure]
      physics: {enum: [acoustic, elastic], default: acoustic}
      dx: {$ref: "#/$defs/length", default: 1.0}
      space_order: {type: integer, enum: [2, 4, 6, 8, 10, 12], default: 4}
      min_points_per_wavelength: {$ref: "#/$defs/positive", maximum: 1000.0, default: 6.0}
      absorbing_width: {$ref: "#/$defs/nonnegative", maximum: 1.0e+6, default: 40.0}
      top: {enum: [free_surface, absorbing], default: free_surface}
      realizations_per_process:
        type: integer
        minimum: 1
        maximum: 4096
        default: 8
        description: >-
          the workflow runs the seismic stage for groups of this many consecutive realizations
          in one process (python -m pipeline.seismic --batch), which reads the scene and loads
          the solver once for the group; every shots.nc holds the same data, bit for bit, as
          the realization's run alone. 1: one process per realization. It groups jobs only:
          no result depends on it, and changing it re-runs nothing
  image:
    type: object
    additionalProperties: false
    default: {}
    description: reverse-time migration of the shots (stage `image`, output `image`)
    properties:
      migration_velocity: {enum: [smoothed, undeformed], default: smoothed, description: "smoothed: the true model smoothed over smoothing_length; undeformed: vp0 and rho0 of each layer"}
      smoothing_length: {type: number, exclusiveMinimum: 0, maximum: 1000, default: 10.0, description: "Gaussian sigma of the smoothed migration model [m] (slowness and density)"}
      laplacian_filter: {type: boolean, default: true, description: "apply -laplacian to the stacked image (suppresses low-wavenumber backscattering noise)"}
      illumination_epsilon: {type: number, minimum: 0, maximum: 1, default: 0.01, description: "image / (illumination + epsilon * max illumination)"}
      direct_wave_mute: {type: boolean, default: true, description: "zero the data before the direct arrival has passed (distance / v_source + 1.75 / f0, then a 0.5 / f0 cosine taper)"}
      dx: {type: number, minimum: 0, maximum: 1000, default: 0.0, description: "grid spacing of the migration [m] (the data are taken every k-th sample, k as large as that grid's time step allows); 0: the shots' grid (acquisition.dx)"}
      shots: {type: integer, minimum: 0, maximum: 100000, default: 0, description: "shots migrated, evenly spread over the acquisition's; 0: all"}
      memory_limit: {type: number, exclusiveMinimum: 0, maximum: 1000000, default: 2048.0, description: "memory budget of the source wavefield [MiB]: its snapshots over the whole record are stored if they fit, else it is checkpointed (segments recomputed from saved time levels: one more forward run, same image); a setup whose checkpoints do not fit either is refused with both sizes"}
  realizations:
    type: object
    additionalProperties: false
    required: [seeds]
    properties:
      seeds:
        type: array
        minItems: 1
        uniqueItems: true
        maxItems: 100000
        items: {type: integer, minimum: 0, maximum: 9223372036854775807, description: "below 2**63"}
  ensemble:
    type: object
    additionalProperties: false
    default: {}
    properties:
      quantiles:
        type: array
        items: {type: number, minimum: 0, maximum: 1}
        default: [0.05, 0.5, 0.95]
      fault_zone_threshold:
        type: object
        additionalProperties: false
        default: {}
        properties:
          max_shear_strain: {$ref: "#/$defs/positive", default: 0.05}
          volumetric_strain: {$ref: "#/$defs/positive", default: 0.02}
  outputs:
    type: array
    minItems: 1
    uniqueItems: true
    description: >
      Products to make. The allowed names are the products of the stage registry
      (pipeline/stages.py), which pipeline.config fills in as this array's enum.
    items: {type: string}
