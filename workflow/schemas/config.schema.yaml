$schema: "https://json-schema.org/draft/2020-12/schema"
description: >
  wrinkleproc configuration (config/config.yaml holds every default; every key is documented
  in config/README.md). Checked by the workflow at start-up and by every command
  (wrinkleproc.config.load_config); unknown keys are refused so that a typo never falls back
  to a default silently.
type: object
additionalProperties: false
required: [queue, results, printer, limits, wrinkle_defaults, alignment, projection, carving, print]
$defs:
  pos: {type: number, exclusiveMinimum: 0}
  nonneg: {type: number, minimum: 0}
  frac: {type: number, minimum: 0, maximum: 1}
  range2:
    type: array
    items: {type: number}
    minItems: 2
    maxItems: 2
  bulge: {enum: [both, left, right]}
  profile: {enum: [paper, balanced]}
  suggest_cues:
    type: object
    additionalProperties: false
    properties:
      max_bend_deg_per_10mm: {type: [number, "null"], exclusiveMinimum: 0}
      max_clutter: {type: [number, "null"], exclusiveMinimum: 0}
      min_coherence: {type: [number, "null"], minimum: 0, maximum: 1}
      max_parallel: {type: [number, "null"], exclusiveMinimum: 0}
      max_colour_off: {type: [number, "null"], minimum: 0, maximum: 1}
      max_step: {type: [number, "null"], exclusiveMinimum: 0}
      min_furrow: {type: [number, "null"], minimum: 0, maximum: 1}
      min_aspect: {type: [number, "null"], minimum: 0}
  wrinkle_params:
    type: object
    properties:
      depth_mm: {$ref: "#/$defs/pos"}
      width_mm: {$ref: "#/$defs/pos"}
      alpha: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      A: {type: number, minimum: 0, maximum: 100}
      B: {type: number, minimum: 0, maximum: 100}
      bulge: {$ref: "#/$defs/bulge"}
      profile: {$ref: "#/$defs/profile"}
properties:
  queue: {type: string, minLength: 1}
  results: {type: string, minLength: 1}
  printer: {type: string, minLength: 1}
  limits:
    type: object
    additionalProperties: false
    properties:
      max_megapixels: {$ref: "#/$defs/pos"}
      max_triangles: {type: integer, minimum: 1}
      max_scan_mb: {$ref: "#/$defs/pos"}
      max_photo_mb: {$ref: "#/$defs/pos"}
      eye_distance_mm: {$ref: "#/$defs/range2"}
      max_depth_mm: {$ref: "#/$defs/pos"}
      max_width_mm: {$ref: "#/$defs/pos"}
      min_shared_landmarks: {type: integer, minimum: 3}
  wrinkle_defaults:
    allOf: [{$ref: "#/$defs/wrinkle_params"}]
    additionalProperties: false
    required: [depth_mm, width_mm, alpha, A, B, bulge, profile]
    properties: {depth_mm: {}, width_mm: {}, alpha: {}, A: {}, B: {}, bulge: {}, profile: {}}
  alignment:
    type: object
    additionalProperties: false
    properties:
      method: {enum: [auto, procrustes, weak_perspective, perspective]}
      max_rms_pct_eye: {$ref: "#/$defs/pos"}
      auto_margin: {type: number, minimum: 1}
      auto_margin_known_focal: {type: number, minimum: 1}
      min_landmarks: {type: integer, minimum: 3}
      duplicate_px: {$ref: "#/$defs/nonneg"}
      duplicate_mm: {$ref: "#/$defs/nonneg"}
      min_spread_ratio: {$ref: "#/$defs/frac"}
      units_tolerance: {type: number, minimum: 1}
      eye_distance_mm: {$ref: "#/$defs/range2"}
      max_landmark_pct_eye: {$ref: "#/$defs/pos"}
      estimate_focal: {type: boolean}
      focal_max_ratio: {type: number, minimum: 1}
      focal_range: {type: array, items: {$ref: "#/$defs/pos"}, minItems: 2, maxItems: 2}
      robust_k: {$ref: "#/$defs/pos"}
      robust_floor_pct_eye: {$ref: "#/$defs/nonneg"}
      robust_iterations: {type: integer, minimum: 1}
  autolandmarks:
    type: object
    additionalProperties: false
    properties:
      min_face_score: {$ref: "#/$defs/frac"}
      min_presence: {$ref: "#/$defs/frac"}
      photo_max_uncertainty_pct_eye: {$ref: "#/$defs/pos"}
      views_yaw_deg: {type: array, items: {type: number, minimum: -60, maximum: 60}, minItems: 2}
      view_px: {type: integer, minimum: 96}
      search_px: {type: integer, minimum: 96}
      max_view_disagreement_mm: {$ref: "#/$defs/pos"}
      frame_rounds: {type: integer, minimum: 1}
      max_incidence_deg: {type: number, exclusiveMinimum: 0, maximum: 90}
      synthesis_iterations: {type: integer, minimum: 0}
      synthesis_focal_relaxation: {type: number, minimum: 1, maximum: 4}
      synthesis_px: {type: integer, minimum: 64, maximum: 2048}
      refine: {type: array, items: {enum: [midline, eyes, canthi, cheilion, pronasale, subnasale, alare, pogonion]}}
  projection:
    type: object
    additionalProperties: false
    properties:
      max_step_px: {$ref: "#/$defs/pos"}
      samples_per_width: {$ref: "#/$defs/pos"}
      max_fraction_lost: {$ref: "#/$defs/frac"}
      warn_fraction_lost: {$ref: "#/$defs/frac"}
      max_jump_mm: {$ref: "#/$defs/pos"}
      max_hits: {type: integer, minimum: 1}
  carving:
    type: object
    additionalProperties: false
    properties:
      k: {type: number, minimum: 1}
      floor_mm: {$ref: "#/$defs/pos"}
      target: {enum: [graded, width, error]}
  print:
    type: object
    additionalProperties: false
    properties:
      height_mm: {$ref: "#/$defs/pos"}
      base: {enum: [none, flat, plinth, relief]}
      hollow: {type: boolean}
      flat_cut_frac: {type: number, minimum: 0, exclusiveMaximum: 0.5}
      flat_min_area_frac: {$ref: "#/$defs/frac"}
      plinth_height_mm: {$ref: "#/$defs/pos"}
      plinth_margin_mm: {$ref: "#/$defs/nonneg"}
      plinth_overlap_mm: {$ref: "#/$defs/nonneg"}
      hollow_pitch_mm: {$ref: "#/$defs/pos"}
      thin_ignore_area_mm2: {$ref: "#/$defs/nonneg"}
      repair:
        type: object
        additionalProperties: false
        properties:
          hole_max_mm: {$ref: "#/$defs/pos"}
          neck_min_mm: {$ref: "#/$defs/pos"}
          debris_frac: {$ref: "#/$defs/frac"}
          base_margin_mm: {$ref: "#/$defs/nonneg"}
          self_intersection_rounds: {type: integer, minimum: 0}
          min_shell_volume_frac: {$ref: "#/$defs/frac"}
          check_self_intersections: {type: boolean}
          min_area_kept: {$ref: "#/$defs/frac"}
          min_vertices_kept: {$ref: "#/$defs/frac"}
          min_bbox_kept: {$ref: "#/$defs/frac"}
          keep_tol_frac: {type: number, exclusiveMinimum: 0, maximum: 1}
          max_extent: {$ref: "#/$defs/pos"}
          face_rim_min_mm: {$ref: "#/$defs/pos"}
          face_rim_max_mm: {$ref: "#/$defs/pos"}
          face_rim_depth_ratio: {$ref: "#/$defs/pos"}
          relief_depth_mm: {oneOf: [{$ref: "#/$defs/pos"}, {type: "null"}]}
          relief_back_mm: {$ref: "#/$defs/nonneg"}
          relief_plate_mm: {$ref: "#/$defs/nonneg"}
  budgets:
    type: object
    additionalProperties: false
    description: seconds per stage for scans up to per_triangles triangles (0 or null - no limit)
    properties:
      repair_s: {oneOf: [{$ref: "#/$defs/nonneg"}, {type: "null"}]}
      carve_s: {oneOf: [{$ref: "#/$defs/nonneg"}, {type: "null"}]}
      inspect_s: {oneOf: [{$ref: "#/$defs/nonneg"}, {type: "null"}]}
      per_triangles: {type: integer, minimum: 1}
  relief:
    type: object
    additionalProperties: false
    properties:
      mode: {anyOf: [{enum: [auto, "off", false]}, {type: number, minimum: 1}]}
      max_gain: {type: number, minimum: 1}
      margin: {$ref: "#/$defs/frac"}
      wall_share: {type: number, exclusiveMinimum: 0, maximum: 1}
      clear_ratio: {$ref: "#/$defs/nonneg"}
  thicken:
    type: object
    additionalProperties: false
    properties:
      mode: {enum: [auto, "off", false]}
      margin: {$ref: "#/$defs/frac"}
      pitch_frac: {type: number, exclusiveMinimum: 0, maximum: 0.5}
      max_voxels: {type: integer, minimum: 1000}
      probe_area_mm2: {$ref: "#/$defs/pos"}
      probe_above: {type: integer, minimum: 0}
      passes: {type: integer, minimum: 1, maximum: 10}
  decimate:
    type: object
    additionalProperties: false
    properties:
      mode: {enum: [auto, "off", false]}
      margin: {type: number, minimum: 0, maximum: 0.5}
      deviation_frac: {$ref: "#/$defs/pos"}
      protect_edges: {$ref: "#/$defs/nonneg"}
  report:
    type: object
    additionalProperties: false
    properties:
      supersample: {type: integer, minimum: 1, maximum: 4}
      adaptive: {type: boolean}
  colour:
    type: object
    additionalProperties: false
    properties:
      grazing_deg: {$ref: "#/$defs/range2"}
      visibility_tol_mm: {$ref: "#/$defs/nonneg"}
      smooth_iterations: {type: integer, minimum: 0, maximum: 50}
      far_mm: {$ref: "#/$defs/pos"}
      base_rgb: {type: array, items: {$ref: "#/$defs/frac"}, minItems: 3, maxItems: 3}
      shade_wrinkles: {type: boolean}
      shade_strength: {$ref: "#/$defs/frac"}
  annotate:
    type: object
    additionalProperties: false
    properties:
      port: {type: integer, minimum: 0, maximum: 65535}
      view_width: {type: integer, minimum: 64}
      view_height: {type: integer, minimum: 64}
      front: {enum: ["+x", "-x", "+y", "-y", "+z", "-z"]}
      up: {enum: ["+x", "-x", "+y", "-y", "+z", "-z"]}
      turned_yaw_deg: {type: number}
      drag_deg_per_px: {type: number, exclusiveMinimum: 0, maximum: 10}
      check_delay_ms: {type: integer, minimum: 0, maximum: 10000}
      presets:
        type: object
        additionalProperties:
          type: object
          properties:
            label: {type: string}
            depth_mm: {$ref: "#/$defs/pos"}
            width_mm: {$ref: "#/$defs/pos"}
            alpha: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
            A: {type: number, minimum: 0, maximum: 100}
            B: {type: number, minimum: 0, maximum: 100}
            bulge: {enum: [both, left, right, cheek]}
            profile: {$ref: "#/$defs/profile"}
  suggest:
    type: object
    additionalProperties: false
    properties:
      in_report: {type: boolean}
      eye_distance_mm: {$ref: "#/$defs/pos"}
      widths_mm: {type: array, items: {$ref: "#/$defs/pos"}, minItems: 1}
      sigma_per_width: {$ref: "#/$defs/pos"}
      max_px_per_mm: {$ref: "#/$defs/pos"}
      method: {enum: [hessian, sato, frangi]}
      beta: {$ref: "#/$defs/pos"}
      flatten_mm: {$ref: "#/$defs/pos"}
      high: {$ref: "#/$defs/pos"}
      low: {$ref: "#/$defs/pos"}
      noise_k_high: {$ref: "#/$defs/nonneg"}
      noise_k_low: {$ref: "#/$defs/nonneg"}
      gap_mm: {$ref: "#/$defs/nonneg"}
      link_angle_deg: {$ref: "#/$defs/nonneg"}
      track_low: {$ref: "#/$defs/nonneg"}
      track_turn_deg: {$ref: "#/$defs/pos"}
      corner_deg: {$ref: "#/$defs/pos"}
      corner_mm: {$ref: "#/$defs/pos"}
      max_tortuosity: {type: number, minimum: 1}
      step_px: {$ref: "#/$defs/pos"}
      width_per_sigma: {$ref: "#/$defs/pos"}
      depth_gain: {$ref: "#/$defs/pos"}
      merge_widths: {$ref: "#/$defs/nonneg"}
      duplicate_widths: {$ref: "#/$defs/nonneg"}
      parallel_deg: {$ref: "#/$defs/pos"}
      center_pairs: {type: boolean}
      skin_mask: {type: boolean}
      skin_mask_regions: {type: array, items: {enum: [forehead, periorbital, nasolabial]}}
      skin_chroma_tol: {$ref: "#/$defs/pos"}
      skin_dark_tol: {$ref: "#/$defs/pos"}
      cues: {$ref: "#/$defs/suggest_cues"}
      accept_confidence: {$ref: "#/$defs/frac"}
      regions:
        type: object
        additionalProperties:
          type: object
          additionalProperties: false
          properties:
            cues: {$ref: "#/$defs/suggest_cues"}
            tol_deg: {$ref: "#/$defs/pos"}
            min_length_mm: {$ref: "#/$defs/nonneg"}
            max_width_mm: {$ref: "#/$defs/pos"}
            min_orient: {$ref: "#/$defs/frac"}
            beside_widths: {$ref: "#/$defs/nonneg"}
            corner_deg: {$ref: "#/$defs/pos"}
            beside_cues: {type: array, items: {enum: [bend, clutter, periodic, colour, step, furrow, aspect]}}
            alpha: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
            bulge: {enum: [both, left, right, lateral, medial]}
