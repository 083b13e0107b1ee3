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
  print:
    type: object
    properties:
      height_mm: {type: number, exclusiveMinimum: 0}
      base: {enum: [none, flat, plinth, relief]}
      hollow: {type: boolean}
      repair:
        type: object
        properties:
          hole_max_mm: {type: number, exclusiveMinimum: 0}
          neck_min_mm: {type: number, exclusiveMinimum: 0}
          debris_frac: {type: number, minimum: 0, maximum: 1}
          base_margin_mm: {type: number, minimum: 0}
          self_intersection_rounds: {type: integer, minimum: 0}
          min_area_kept: {type: number, minimum: 0, maximum: 1}
          min_vertices_kept: {type: number, minimum: 0, maximum: 1}
          min_bbox_kept: {type: number, minimum: 0, maximum: 1}
          keep_tol_frac: {type: number, exclusiveMinimum: 0, maximum: 1}
          face_rim_min_mm: {type: number, exclusiveMinimum: 0}
          face_rim_max_mm: {type: number, exclusiveMinimum: 0}
          face_rim_depth_ratio: {type: number, exclusiveMinimum: 0}
          relief_depth_mm: {type: [number, "null"], exclusiveMinimum: 0}
          relief_back_mm: {type: number, minimum: 0}
          relief_plate_mm: {type: number, minimum: 0}
  budgets:
    type: object
    properties:
      repair_s: {type: [number, "null"], minimum: 0}
      carve_s: {type: [number, "null"], minimum: 0}
      inspect_s: {type: [number, "null"], minimum: 0}
      per_triangles: {type: integer, minimum: 1}
