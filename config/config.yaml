# wrinkleproc configuration: the Snakemake workflow's config and the package's defaults.
# Every key is documented in config/README.md. Command-line tools read this file too
# (override with --config PATH or the WRINKLEPROC_CONFIG environment variable).

# Where customer folders are discovered (one folder per customer, processed once READY exists).
queue: samples/queue
# Where outputs go: results/<customer>/..., results/batches/<timestamp>/...
results: results
# Printer profile used when a customer's order.yaml names none (see config/printers.yaml).
printer: sandstone_color

# Input size and plausibility limits, applied by `wrinkleproc check` and the first job.
limits:
  max_megapixels: 60          # photo width*height / 1e6
  max_triangles: 5000000      # scan triangle count (estimated from the header before loading)
  max_scan_mb: 1024           # scan file size
  max_photo_mb: 200           # photo file size
  eye_distance_mm: [85.0, 100.0]  # outer eye corners (exocanthion_r/l) on an adult face
  max_depth_mm: 5.0           # wrinkle depth on the face above which input is implausible
  max_width_mm: 20.0          # wrinkle width on the face above which input is implausible
  min_shared_landmarks: 6

# Defaults for any wrinkle parameter a stroke in strokes.json leaves out (paper defaults
# for alpha, A, B; depth and width are typical forehead-line values on a face, in mm).
wrinkle_defaults:
  depth_mm: 0.4
  width_mm: 1.2
  alpha: 0.5
  A: 20
  B: 80
  bulge: both
  profile: paper

alignment:
  method: auto                # auto | procrustes | weak_perspective | perspective
  max_rms_pct_eye: 6.0        # reject when landmark RMS exceeds this % of the eye distance
  auto_margin: 1.05           # no EXIF focal: perspective unless its RMS > this x weak-perspective RMS
  auto_margin_known_focal: 1.5  # EXIF focal known: same rule with this margin
  min_landmarks: 4            # fewer shared landmarks cannot fix a pose
  duplicate_px: 2.0           # two photo landmarks closer than this are the same spot (rejected)
  duplicate_mm: 1.0           # two scan landmarks closer than this are the same spot (rejected)
  min_spread_ratio: 0.05      # 2nd/1st singular value of the centred landmarks below this = collinear
  units_tolerance: 1.4        # warn on scan units when the scan eye distance is outside limits.eye_distance_mm widened by this factor
  max_landmark_pct_eye: 10.0  # reject when one landmark's residual exceeds this % of the eye distance
  estimate_focal: true        # no EXIF focal: estimate it from the landmarks when they determine it
  focal_max_ratio: 3.0        # ... i.e. its 1-sigma interval is bounded and hi/lo <= this
  focal_range: [0.25, 8.0]    # focal lengths searched, x max(width, height)
  robust_k: 3.0               # dense automatic correspondences: outliers beyond k x 1.4826 x median residual
  robust_floor_pct_eye: 1.0   # ... but never below this % of the eye distance
  robust_iterations: 5

# Automatic landmarks (docs/landmarks.md): used when landmarks.json is absent or incomplete.
autolandmarks:
  min_face_score: 0.5         # BlazeFace score below which no face is found
  min_presence: 0.5           # face-mesh presence below which the face is doubted (untrusted)
  photo_max_uncertainty_pct_eye: 5.0  # a photo landmark moving more than this between crops is untrusted
  views_yaw_deg: [0.0, -15.0, 15.0]   # scan views, turned about the face's up axis
  view_px: 192                # scan view size (the face-mesh crop is 192 px)
  search_px: 128              # views used to find the front of the scan
  max_view_disagreement_mm: 3.0  # a scan landmark on which no two views agree within this is untrusted
  frame_rounds: 2             # view rounds (the 2nd aimed with the 1st round's face frame)
  max_incidence_deg: 80.0     # a view meeting the surface more obliquely does not vote
  synthesis_iterations: 6     # dense alignment: passes re-detecting on the scan rendered from the photo's camera (4 with 224 px renders)
  synthesis_focal_relaxation: 2.5  # no EXIF: the next pass renders with the focal step x this (log focal; 1 = plain)
  synthesis_px: 448           # dense alignment: side (px) of the scan's render over the photo's face crop (224: pairs biased ~0.8 px)
  refine: [midline, canthi, cheilion, pronasale, subnasale, alare]  # scan landmarks refined from the geometry (scanrefine.py; midline: onto the face's mirror plane; canthi / cheilion: the eye / mouth corners where the lid / lip slit ends; also: eyes, pogonion)

projection:
  max_step_px: 1.0            # strokes are resampled at this step (px) before ray casting
  samples_per_width: 4.0      # the 3D polyline is resampled at <= width_mm / this
  max_fraction_lost: 0.5      # a wrinkle losing more of its length off the scan is rejected
  warn_fraction_lost: 0.02    # warn (clipped) above this fraction
  max_jump_mm: 5.0            # neighbouring 1 px samples further apart on the scan = silhouette crossed
  max_hits: 8                 # surfaces passed through when looking for the first front-facing one

carving:
  k: 8                        # refine until every edge in the region is <= W(l')/k
  floor_mm: 0.02              # finest edge scale (on the face): where it binds, edges end in [floor/√2, √2 floor]
  target: graded              # graded: edges <= sqrt(W(l') w0)/k where |u| = 2l/W <= 2, growing outside
                              # (same sampling error as at |u| = 2; docs/carving.md); width: <= W(l')/k
                              # everywhere in the region (method.md §4 literally); error: sqrt(W w0)/k everywhere

print:
  height_mm: 100.0            # figurine height when order.yaml gives neither height_mm nor scale
  base: flat                  # none | flat | plinth | relief (face-only scans: flat back, see print.repair.relief_depth_mm)
  hollow: false               # hollow when the printer profile allows it (walls = profile hollow.wall_mm)
  flat_cut_frac: 0.03         # base "flat": cut this fraction of the height off a round bottom
  plinth_height_mm: 6.0       # base "plinth": cylinder height (print mm)
  plinth_margin_mm: 4.0       # plinth radius = base footprint radius + this
  hollow_pitch_mm: 0.5        # voxel size for the hollowing inner surface (print mm)
  flat_min_area_frac: 0.02    # a bottom already flat over this fraction of the footprint is kept as the base
  plinth_overlap_mm: 0.5      # the figurine sinks this far into the plinth (a solid union)
  thin_ignore_area_mm2: 1.0   # thin-wall readings over less than this area are sharp-edge artefacts
  repair:
    hole_max_mm: 25.0         # holes up to this size (equal-area diameter, scan mm) are closed; larger ones reject the scan
    neck_min_mm: 40.0         # the widest boundary loop at least this wide is the neck (becomes the flat base)
    debris_frac: 0.05         # loose parts smaller than this fraction of the main body are removed
    base_margin_mm: 1.0       # the neck is cut flat this far above its highest rim point
    self_intersection_rounds: 3
    min_shell_volume_frac: 0.001  # after the union, closed shells below this fraction of the main volume are dropped
    check_self_intersections: true
    # never return less than given: a repair result keeping less of its input is refused (lost-surface)
    min_area_kept: 0.9        # share of the input's surface within keep_tol_frac of the result (or inside it)
    min_vertices_kept: 0.9    # share of the input's points within keep_tol_frac of the result (or inside it)
    min_bbox_kept: 0.9        # smallest result/input extent ratio over the input's main axes
    keep_tol_frac: 0.01       # distance that counts as kept, as a fraction of the input's diagonal
    max_extent: 1000000.0     # a scan body larger than this (scan units; 1 km in mm) is refused as a unit or export error
    face_rim_min_mm: 130.0    # face-only scan: widest opening at least this wide (a neck is 90-130 mm) ...
    face_rim_max_mm: 400.0    # ... at most this wide ...
    face_rim_depth_ratio: 1.0 # ... and the scan less deep behind it than this x its width
    relief_depth_mm: null     # base: relief (order.yaml relief_depth_mm wins): flat back this far behind the frontmost point (scan mm); null: just behind the scan's rim
    relief_back_mm: 5.0       # ... the automatic back: walls built this far behind the rim, the back at the widest cross-section
    relief_plate_mm: 8.0      # the relief stands on a plate this thick (scan mm) with the outline of its back: square edges

# Time budget per stage (seconds, for scans up to per_triangles triangles, proportionally more above):
# the stage runs in a child process that is killed when its budget is spent (the customer is
# rejected with the reason). 0 or null: no limit, run in-process.
budgets:                      # stop a stage that hangs (wall clock, so generous: a loaded node is slow, not broken)
  repair_s: 600
  carve_s: 600
  inspect_s: 600
  per_triangles: 1000000

# Print preparation (issue 12, docs/printing.md): each stage on by default; order.yaml's
# `relief:` / `thicken:` switch the first two per customer.
relief:                       # wrinkles deepened and widened so they show at print scale
  mode: auto                  # auto | off | a number >= 1 (the same fixed gain for every wrinkle)
  max_gain: 5.0               # cap of the automatic gain (why 5: docs/printing.md "Relief gain")
  margin: 0.15                # aim this fraction above the printer's engraved minimum depth / width
  wall_share: 0.30            # never carve deeper than this share of the wall under the wrinkle
  clear_ratio: 1.5            # printed width >= this x printed depth (powder / resin clears the groove)
thicken:                      # walls thinner than the printer's minimum grown locally, the rest untouched
  mode: auto                  # auto | off
  margin: 0.15                # thicken to min_wall_mm x (1 + margin)
  pitch_frac: 0.125           # voxel size of the added slabs = this x the target thickness
  max_voxels: 6000000         # per region grid; a larger region gets a coarser grid
  probe_area_mm2: 0.25        # meshes above probe_above faces: one probe ray per this much print surface first
  probe_above: 300000
  passes: 8                   # later rounds fix slivers where a slab meets the old surface
decimate:                     # the final mesh brought under the profile's triangle / file-size limits
  mode: auto                  # auto | off
  margin: 0.05                # aim this fraction below the binding limit
  deviation_frac: 0.5         # the simplifier's bound, this x the layer height (its error is an estimate); the measured deviation is held below the layer height
  protect_edges: 2.0          # wrinkle regions locked: influence radius + this many local edge lengths
report:                       # report.html / report.pdf
  supersample: 2              # rays per preview pixel along each axis in the large previews (2: 4 rays, smooth edges)
  adaptive: true              # the s x s rays only where a pixel's centre ray meets an edge (silhouette, crease, groove wall)
colour:                       # colour figurines (issue 19, docs/colour.md): profiles with colour_format only
  grazing_deg: [10.0, 35.0]   # photo weight 0 at this angle above the surface's tangent plane, 1 from the second
  visibility_tol_mm: 1.5      # a vertex is seen when the camera's ray hits the scan within this of it (scan mm)
  smooth_iterations: 6        # one-ring erosion + smoothing rounds of the photo weight (the seam to the fill)
  far_mm: 6.0                 # vertices farther than this from the scan (scan mm: the plinth) get base_rgb
  base_rgb: [0.62, 0.60, 0.57]  # plinth colour (sRGB 0..1)
  shade_wrinkles: false       # default of order.yaml shade_wrinkles (wrinkles too fine to carve, shaded)
  shade_strength: 0.35        # darkening at a shaded wrinkle's centre line (0..1)

annotate:
  port: 8765                  # wrinkleproc annotate listens on 127.0.0.1:<port> (--port 0 = any free port)
  view_width: 600             # rendered scan views for placing scan landmarks (px)
  view_height: 750
  front: "+z"                 # scan axis the face looks along (the page lets the operator change it)
  up: "+y"                    # scan axis that is up
  turned_yaw_deg: 35.0        # the second ("turned") scan view, degrees towards the subject's left
  drag_deg_per_px: 0.5        # dragging a scan view turns it by this many degrees per screen pixel (yaw and pitch)
  check_delay_ms: 250         # the live alignment check and print preview run this long after the last edit
  presets:                    # the stroke form's presets (any wrinkle parameter; label shown in the menu)
    forehead: {label: "forehead line", depth_mm: 0.4, width_mm: 1.2, alpha: 0.5, A: 30, B: 70, bulge: both, profile: paper}
    crows_feet: {label: "crow's foot (start the stroke at the eye)", depth_mm: 0.3, width_mm: 0.8, alpha: 0.5, A: 0, B: 30, bulge: both, profile: paper}
    nasolabial: {label: "nasolabial fold (bulge on the cheek side only)", depth_mm: 0.6, width_mm: 2.0, alpha: 0.5, A: 20, B: 80, bulge: cheek, profile: paper}

suggest:                      # wrinkleproc suggest: wrinkle lines from the photo (docs/suggest.md)
  in_report: true             # the nightly report shows suggestions over the photo (never written to the folder)
  eye_distance_mm: 92.0       # outer eye corners, for the px -> mm scale when landmarks.json has no scan eye corners
  widths_mm: [0.6, 0.9, 1.3, 1.9, 2.8, 4.0]  # wrinkle widths on the face the filter scales are matched to
  sigma_per_width: 0.3        # Hessian scale (px) per wrinkle width (px)
  max_px_per_mm: 6.0          # a photo finer than this (px per mm of face, from the eye distance) is searched shrunk to it
  method: hessian             # hessian (hybrid Sato magnitude x Frangi blob suppression) | sato | frangi
  beta: 0.5                   # blob suppression (Frangi's beta)
  flatten_mm: 6.0             # local-mean window (Gaussian sigma, mm) for relative contrast
  high: 0.012                 # hysteresis thresholds (relative contrast), raised to the region's noise floor:
  low: 0.006
  noise_k_high: 6.0           #   median + k x robust sigma of the region's response
  noise_k_low: 3.0
  gap_mm: 3.0                 # link line pieces whose ends are this close and aligned
  link_angle_deg: 30.0        # ... and whose end directions differ by less than this
  track_low: 0.35             # end tracking continues while the response > this x the line's median
  track_turn_deg: 40.0        # ... and while its direction stays within this of the end's (no tracking round a corner)
  corner_deg: 45.0            # a traced line is cut where its direction over corner_mm before and after a point
  corner_mm: 1.5              #   differs by more than corner_deg (two lines meeting at an angle: crow's feet at the eye corner)
  step_px: 4.0                # suggested stroke points every this many px
  merge_widths: 0.75          # a weaker line whose centre runs within this many groove widths of a stronger one is the same groove: merged
  duplicate_widths: 2.0       # a weaker line this many widths from a stronger parallel one is a duplicate (a shoulder): dropped
  parallel_deg: 20.0          # ... where the two run within this angle of each other (lines meeting at an angle are not one groove)
  center_pairs: true          # centre a dark line on the dark/bright pair of a lit furrow wall
  max_tortuosity: 1.25        # path length / chord above this: not a wrinkle
  width_per_sigma: 2.25       # width_mm = this x best scale x mm/px (calibrated by benchmarks/bench_suggest.py)
  depth_gain: 1.75            # depth_mm = this x contrast x width_mm (calibrated on raking-light renders)
  skin_mask: true             # keep only pixels coloured like the cheeks (CIE Lab) ...
  skin_mask_regions: [forehead]  # ... in these regions (hair meets skin there; eye sockets are too shaded)
  skin_chroma_tol: 14.0       # a*b* distance to the cheeks' median colour
  skin_dark_tol: 22.0         # L* darker than the cheeks by more than this is not skin
  cues:                       # hair and skin texture are not wrinkles (docs/suggest.md); a line is dropped when
                              # (null: the cue is off; set per region under regions.<name>.cues)
    max_bend_deg_per_10mm: null #   it turns more than this (degrees per 10 mm, on the line smoothed over 2 mm)
    max_clutter: null           #   the response around it is more than this x its own ...
    min_coherence: null         #   ... and less aligned than this (null: clutter alone decides)
    max_parallel: null          #   this many parallel dark lines within four widths (strands, texture)
    max_colour_off: null        #   more than this fraction of its flanks is not skin-coloured
    max_step: null              #   its two flanks differ by more than this x its depth (an edge, not a furrow;
                                #   forehead only: a nasolabial fold is one-sided by nature, the cheek bulges)
    min_furrow: null            #   its cross-profile fits one furrow worse than this (R^2 x physical fits)
    min_aspect: null            #   it is shorter than this many groove widths (a dent, a curl's shadow, the foot of an edge)
  accept_confidence: 0.5      # --write merges suggestions at least this confident
  regions:
    forehead: {tol_deg: 25.0, min_length_mm: 12.0, alpha: 0.5, bulge: both,  # where hair meets skin: strict cues
               cues: {max_bend_deg_per_10mm: 75.0, max_clutter: 1.0, max_parallel: 2, max_step: 0.8,
                      max_colour_off: 0.5, min_furrow: 0.4, min_aspect: 10.0},
               beside_widths: 3.0,  # a line this many widths beside a longer, more confident line these cues rejected
               beside_cues: [bend, clutter, periodic, colour]}  # is part of it (hair, a headdress's rim)
    periorbital: {tol_deg: 30.0, min_length_mm: 5.0, alpha: 0.5, bulge: both,
                  max_width_mm: 2.0,  # crow's feet are fine lines: the filter's broader scales are left out here
                  min_orient: 0.6,    # ... and radiate from the eye corner (mean prior weight; default 0.35)
                  cues: {max_bend_deg_per_10mm: 90.0, max_parallel: 3, min_aspect: 4.0}}
    nasolabial: {tol_deg: 30.0, min_length_mm: 10.0, alpha: 0.4, bulge: lateral,
                 corner_deg: 180.0}  # not cut at corners: a fold turns round the mouth corner
