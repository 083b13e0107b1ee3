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

projection: {}

carving:
  k: 8                        # refine until every edge in the region is <= W(l')/k
  floor_mm: 0.02              # never refine edges below this length (on the face)

print:
  height_mm: 100.0            # figurine height when order.yaml gives neither height_mm nor scale
  base: flat                  # none | flat | plinth
  hollow: false
