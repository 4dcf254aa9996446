# Differs from the paper in ONE value, the bond range: dem.bond_range_factor = 0.0015 instead
# of the printed 0.05 (r0 = 0.94 mm instead of 31 mm). With K = 7.8 GPa the bonds then break
# at a tensile stress T = K r0 / (2 R_mean) = 3.9 MPa, a sandstone's tensile strength (a few
# MPa), and Pi = T / (rho_p g H) = 0.32: in the shear-fault regime of the regime map
# (Pi <= 0.45 faults along a closed inclined band with the hanging wall following its base;
# README "Failure regimes", docs/regime_map_ramp.csv). With the printed r0 (T = 130 MPa, Pi = 10.6)
# the cover hangs as a cantilever and does not fault (paper_homogeneous_mu03_as_printed.yaml). The
# stiffness, and with it the Young's modulus (~9 GPa) and the time step, are the paper's.
# The paper's homogeneous scene (figure 2): mu_d = 0.3. Full size: GPU.
# Coordinates: x right, z up (height above the base). Loading rate 1 m/s (quasi-static:
# << the P speed of the assembly, ~1.7 km/s); the paper does not state its rate.
name: paper_homogeneous_mu03
description: Paper homogeneous scene, mu_d = 0.3, 60-degree normal fault, 100 m throw.
domain:
  width: 2000.0
  height: 500.0
particles:
  distribution: uniform
  diameter_min: 1.25
  diameter_max: 2.5
materials:
  rock:
    stiffness_repulsion: 7.8e9
    stiffness_attraction: 7.8e9
    stiffness_tangential: 7.8e9
    friction_static: 0.8
    friction_dynamic: 0.3
    particle_density: 2500.0
    vp0: 3000.0
    rho0: 2300.0
layers:
  - material: rock
    top: 500.0
fault:
  x0: 800.0
  dip: 60.0
  dip_direction: right
  direction: normal
  throw: 100.0
  rate: 1.0
snapshots:
  throws: [15.0, 30.0, 45.0, 60.0, 75.0, 90.0, 100.0]
dem:
  gravity: 9.81
  damping: 100.0
  bond_range_factor: 0.0015       # the paper prints 0.05: see the header
  bonds: true
  friction: true
  wall_friction: 0.3
numerics:
  dt_safety: 0.1
  mass_scaling: 1.0
  precision: float64
  skin: 0.2
  neighbour_capacity: 16
  settle_ke_tolerance: 1.0e-4
  settle_max_time: 60.0
  checkpoint_every: 200000
grid:
  spacing: 4.0
  window: {x_min: 0.0, x_max: 2000.0, z_min: 0.0, z_max: 500.0}
rockphys:
  vp_law: paper_quadratic
  density_law: mass_conservation
  fill_above_surface: air
acquisition:
  shots: {first: 500.0, last: 1500.0, count: 5}
  source_depth: 5.0
  receivers: {first: 20.0, last: 1980.0, spacing: 10.0, depth: 5.0}
  peak_frequency: 20.0
  record_length: 1.0
  components: [pressure]
  physics: acoustic
  dx: 4.0
  space_order: 8
  min_points_per_wavelength: 5.0
  absorbing_width: 200.0
  top: free_surface
realizations:
  seeds: [11, 12, 13, 14]
ensemble:
  quantiles: [0.05, 0.5, 0.95]
  fault_zone_threshold: {max_shear_strain: 0.05, volumetric_strain: 0.02}
outputs: [packing, dem, strain, model, shots, ensemble, report]
