# Default scene: a small homogeneous normal fault that runs the whole chain on 2 CPU cores
# in a few minutes. Coordinates: x to the right, z upward (height above the model base);
# z = 0 is the base, z = domain.height the initial free surface. Lengths in metres.
name: demo
description: Small homogeneous 60-degree normal fault (shear-fault regime, Pi 0.32) for a quick look on a laptop CPU.
domain:
  width: 240.0
  height: 60.0
particles:
  distribution: uniform        # diameters uniform in [diameter_min, diameter_max]
  diameter_min: 2.0
  diameter_max: 4.0
# The material is in the shear-fault regime of the regime map (README "Failure regimes"):
# Pi = (K r0 / 2 R_mean) / (rho_p g H) = 0.47 MPa / 1.47 MPa = 0.32, the same Pi as the
# faulting paper scenes (config/scenes/paper_*.yaml: T = 3.9 MPa over a 500 m cover), so this
# 60 m cover fails as they do: a closed, inclined shear band with the hanging wall going down
# with its base. K / (rho g H) is the paper's (~640). With the paper's printed r0 = 0.05 R_min
# the bonds would hold 35 times more (Pi 11): the cover hangs as a cantilever.
# A rock this weak needs a slow loading: at fault.rate 2 m/s the loading's stress waves break
# the bonds all through the hanging wall (most of them by 1 m of throw), at 0.5 m/s they do
# not (measured on a 120 x 30 m cover, README "Failure regimes"). The loading also starts
# smoothly (fault.ramp_time 1 s, about 14 P-wave transit times of this cover): a sudden start
# at the full rate sends a stress wave through the cover (README "Failure regimes", the ramp).
materials:
  rock:
    stiffness_repulsion: 1.0e9   # K_r^- [Pa] (force per metre thickness per metre overlap)
    stiffness_attraction: 1.0e9  # K_r^+ [Pa]
    stiffness_tangential: 1.0e9  # K_t [Pa]
    friction_static: 0.8         # mu_s
    friction_dynamic: 0.3        # mu_d
    particle_density: 2500.0     # rho_p [kg/m3]
    vp0: 3000.0                  # reference P velocity of the undeformed rock [m/s]
    rho0: 2300.0                 # reference bulk density of the undeformed rock [kg/m3]
layers:                          # bottom to top; each layer's top height [m]
  - material: rock
    top: 60.0
fault:
  x0: 90.0                       # where the fault meets the model base [m]
  dip: 60.0                      # [degrees], in (0, 90]
  dip_direction: right           # the hanging wall lies on this side of the fault
  direction: normal              # normal | reverse
  throw: 12.0                    # the DEM run ends at this vertical throw [m] (always saved)
  rate: 0.5                      # loading velocity along the fault [m/s]: quasi-static for this rock (see below)
  ramp_time: 1.0                 # [s] the rate rises from 0 along a half cosine (see the note on materials)
snapshots:
  throws: [3.0, 6.0, 9.0, 12.0]  # vertical throws at which positions are saved [m]
dem:
  gravity: 9.81                  # [m/s2]; 0 switches gravity off
  damping: 100.0                 # nu [kg/s per metre thickness]
  bond_range_factor: 0.0014      # r0 = factor * R_min = 1.4 mm (Pi 0.32: see the note on materials)
  bonds: true
  friction: true
  wall_friction: 0.3             # friction of the rigid boundary segments
  rotation: false                # true: the discs rotate (the paper's do not; README "Rotating discs")
numerics:
  dt_safety: 0.1                 # C in tau = C * min sqrt(M/K)
  mass_scaling: 1.0              # multiply particle masses (speed for accuracy)
  precision: float64             # float64 | float32 positions
  skin: 0.2                      # neighbour skin as a fraction of R_min
  neighbour_capacity: 16         # contact slots per particle
  settle_ke_tolerance: 1.0e-4    # settling ends at KE / (M g H) below this
  settle_max_time: 20.0          # [s] settling fails past this
  checkpoint_every: 20000        # steps between checkpoints
grid:
  spacing: 2.0                   # [m]
  window: {x_min: 0.0, x_max: 240.0, z_min: 0.0, z_max: 60.0}
rockphys:
  vp_law: paper_quadratic
  density_law: mass_conservation # mass_conservation | gardner
  gardner: {a: 0.31, b: 0.25}    # rho[g/cc] = a * Vp[m/s]^b
  fill_above_surface: air        # air (free surface) | water | rock
acquisition:
  shots: {first: 60.0, last: 180.0, count: 2}
  source_depth: 2.0              # below the initial free surface [m]
  receivers: {first: 10.0, last: 230.0, spacing: 4.0, depth: 2.0}
  peak_frequency: 40.0           # Ricker [Hz]: ~70 m P wavelength, a few across the 60 m cover
  record_length: 0.25            # [s]
  components: [pressure]         # pressure | vx | vz
  physics: acoustic              # acoustic | elastic
  dx: 1.0                        # FD grid spacing [m]
  space_order: 4
  min_points_per_wavelength: 6.0
  absorbing_width: 40.0          # [m]
  top: free_surface              # free_surface | absorbing
realizations:
  seeds: [1, 2]
outputs: [packing, dem, strain, model, shots, ensemble, report]
ensemble:
  quantiles: [0.05, 0.5, 0.95]
  fault_zone_threshold: {max_shear_strain: 0.05, volumetric_strain: 0.02}
