# Schema of a regime-map study (config/studies/regime_map.yaml), read by pipeline.regime.
$schema: "https://json-schema.org/draft/2020-12/schema"
type: object
additionalProperties: false
required: [name, scene, seeds, pi, friction_dynamic]
properties:
  name: {type: string, minLength: 1}
  description: {type: string}
  scene: {type: string, description: "base scene, relative to the study file"}
  material: {type: string, description: "material whose strength is swept (default: the top layer's)"}
  seeds:
    type: array
    minItems: 1
    uniqueItems: true
    items: {type: integer, minimum: 0}
  pi:
    type: array
    minItems: 1
    items: {type: number, exclusiveMinimum: 0}
    description: "Pi = (K r0 / 2 R_mean) / (rho_p g H), set through dem.bond_range_factor"
  friction_dynamic:
    type: array
    minItems: 1
    items: {type: number, minimum: 0}
  overrides:
    type: object
    description: "dotted scene keys changed for every point (for example a larger domain)"
