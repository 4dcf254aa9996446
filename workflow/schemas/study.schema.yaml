$schema: "https://json-schema.org/draft/2020-12/schema"
title: Speed-against-accuracy study
description: >
  A sweep of the knobs that buy speed with accuracy (docs/design.md §6) on one scene, each
  setting against the finest (reference) setting of the same scene, with several seeds
  per setting. Overrides are dotted scene keys (e.g. numerics.dt_safety).
type: object
additionalProperties: false
required: [name, scene, seeds, reference, knobs]
properties:
  name: {type: string, pattern: "^[A-Za-z0-9_.-]+$"}
  description: {type: string, default: ""}
  scene: {type: string, description: "base scene YAML, relative to the study file"}
  seeds:
    type: array
    minItems: 2
    uniqueItems: true
    items: {type: integer, minimum: 0}
  upto:
    enum: [strain, model, shots, image]
    default: model
    description: last stage of the chain each setting runs
  reference:
    type: object
    description: overrides that make the finest setting
  knobs:
    type: object
    minProperties: 1
    additionalProperties:
      type: object
      additionalProperties: false
      required: [settings]
      properties:
        settings:
          type: array
          minItems: 1
          items: {type: object, minProperties: 1}
