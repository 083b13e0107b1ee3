$schema: "https://json-schema.org/draft/2020-12/schema"
description: wrinkleproc configuration (config/config.yaml); every key is documented in config/README.md
type: object
required: [queue, results, printer, limits, wrinkle_defaults, alignment, carving, print]
properties:
  queue: {type: string, minLength: 1}
  results: {type: string, minLength: 1}
  printer: {type: string, minLength: 1}
  limits:
    type: object
    properties:
      max_megapixels: {type: number, exclusiveMinimum: 0}
      max_triangles: {type: integer, minimum: 1}
      max_scan_mb: {type: number, exclusiveMinimum: 0}
      max_photo_mb: {type: number, exclusiveMinimum: 0}
      eye_distance_mm: {type: array, items: {type: number}, minItems: 2, maxItems: 2}
      max_depth_mm: {type: number, exclusiveMinimum: 0}
      max_width_mm: {type: number, exclusiveMinimum: 0}
      min_shared_landmarks: {type: integer, minimum: 3}
  wrinkle_defaults:
    type: object
    properties:
      depth_mm: {type: number, exclusiveMinimum: 0}
      width_mm: {type: number, exclusiveMinimum: 0}
      alpha: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      A: {type: number, minimum: 0, maximum: 100}
      B: {type: number, minimum: 0, maximum: 100}
      bulge: {enum: [both, left, right]}
      profile: {enum: [paper, balanced]}
  alignment:
    type: object
    properties:
      method: {enum: [auto, procrustes, weak_perspective, perspective]}
      max_rms_pct_eye: {type: number, exclusiveMinimum: 0}
  carving:
    type: object
    properties:
      k: {type: number, minimum: 1}
      floor_mm: {type: number, exclusiveMinimum: 0}
  relief:
    type: object
    additionalProperties: false
    properties:
      mode: {anyOf: [{enum: [auto, "off", false]}, {type: number, minimum: 1}]}
      max_gain: {type: number, minimum: 1}
      margin: {type: number, minimum: 0, maximum: 1}
      wall_share: {type: number, exclusiveMinimum: 0, maximum: 1}
      clear_ratio: {type: number, minimum: 0}
  thicken:
    type: object
    additionalProperties: false
    properties:
      mode: {enum: [auto, "off", false]}
      margin: {type: number, minimum: 0, maximum: 1}
      pitch_frac: {type: number, exclusiveMinimum: 0, maximum: 0.5}
      max_voxels: {type: integer, minimum: 1000}
      probe_area_mm2: {type: number, exclusiveMinimum: 0}
      probe_above: {type: integer, minimum: 0}
      passes: {type: integer, minimum: 1, maximum: 10}
  decimate:
    type: object
    additionalProperties: false
    properties:
      mode: {enum: [auto, "off", false]}
      margin: {type: number, minimum: 0, maximum: 0.5}
      deviation_frac: {type: number, exclusiveMinimum: 0}
      protect_edges: {type: number, minimum: 0}
  print:
    type: object
    properties:
      height_mm: {type: number, exclusiveMinimum: 0}
      base: {enum: [none, flat, plinth]}
      hollow: {type: boolean}
