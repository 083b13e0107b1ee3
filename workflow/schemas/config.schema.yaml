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
      max_landmark_pct_eye: {type: number, exclusiveMinimum: 0}
      estimate_focal: {type: boolean}
      focal_max_ratio: {type: number, minimum: 1}
      focal_range: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 2, maxItems: 2}
      robust_k: {type: number, exclusiveMinimum: 0}
      robust_floor_pct_eye: {type: number, minimum: 0}
      robust_iterations: {type: integer, minimum: 1}
  autolandmarks:
    type: object
    properties:
      min_face_score: {type: number, minimum: 0, maximum: 1}
      min_presence: {type: number, minimum: 0, maximum: 1}
      photo_max_uncertainty_pct_eye: {type: number, exclusiveMinimum: 0}
      views_yaw_deg: {type: array, items: {type: number, minimum: -60, maximum: 60}, minItems: 2}
      view_px: {type: integer, minimum: 96}
      search_px: {type: integer, minimum: 96}
      max_view_disagreement_mm: {type: number, exclusiveMinimum: 0}
      frame_rounds: {type: integer, minimum: 1}
      max_incidence_deg: {type: number, exclusiveMinimum: 0, maximum: 90}
      synthesis_iterations: {type: integer, minimum: 0}
      refine: {type: array, items: {enum: [pronasale, subnasale, pogonion]}}
  carving:
    type: object
    properties:
      k: {type: number, minimum: 1}
      floor_mm: {type: number, exclusiveMinimum: 0}
  print:
    type: object
    properties:
      height_mm: {type: number, exclusiveMinimum: 0}
      base: {enum: [none, flat, plinth]}
      hollow: {type: boolean}
