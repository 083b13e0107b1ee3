# Printer profiles: the design rules wrinkleproc checks a figurine against.
# All lengths in millimetres (at print scale). `wrinkleproc inspect --printer NAME` reads these.
#
# Keys of a profile:
#   label, process          what the shop calls it
#   min_wall_mm             thinnest wall that prints (fail below)
#   warn_wall_mm            walls below this print but are fragile (warn)
#   min_engraved_width_mm   narrowest engraved (recessed) detail that shows
#   min_engraved_depth_mm   shallowest engraved detail that shows
#   build_volume_mm         [x, y, z] envelope; a part fits in any axis order
#   max_triangles, max_file_mb   upload limits
#   hollow                  allowed / recommended, wall_mm, escape_holes, escape_hole_mm, sealed_voids_ok
#   max_overhang_deg        overhangs steeper than this (from vertical) get a warning (processes with supports)
#   layer_mm                typical layer height
#   source                  where the numbers come from (see docs/printing.md)
#   colour_format           colour processes only: the colour file written beside figurine.stl
#                           (3mf: figurine.3mf with a Materials-extension colour group; ply: figurine_colour.ply)
#   colour_gamut            colour processes only: the printed-preview transform (saturation about the
#                           luma, gamma, then the tone range between black and white, sRGB 0..1); unverified
# Numbers marked "unverified" in ../shared/docs/printing.md are starting points, not vendor-confirmed.

printers:
  sandstone_color:
    label: Full-colour sandstone (gypsum binder jet)
    process: binder_jet
    min_wall_mm: 2.0
    warn_wall_mm: 3.0            # 3 mm on protrusions (noses, ears)
    min_engraved_width_mm: 0.5   # unverified
    min_engraved_depth_mm: 0.5   # unverified
    build_volume_mm: [380, 250, 200]   # unverified
    max_triangles: 1000000
    max_file_mb: 64
    hollow: {allowed: true, recommended: true, wall_mm: 3.0, escape_holes: 2, escape_hole_mm: 5.0, sealed_voids_ok: false}
    max_overhang_deg: null       # powder-supported: no overhang limit
    layer_mm: 0.1
    colour_format: 3mf
    colour_gamut: {saturation: 0.80, gamma: 1.10, black: [0.16, 0.15, 0.15], white: [0.90, 0.89, 0.86]}   # unverified: binder-jet colour is dull and dark-limited
    source: "Shapeways full-colour sandstone design guide (walls, 2 escape holes, upload limits); detail and build volume unverified (shared/docs/printing.md §1)"

  mjf_pa12:
    label: HP Multi Jet Fusion PA12
    process: powder_bed_fusion
    min_wall_mm: 0.5             # unsupported; 0.4 supported
    warn_wall_mm: 1.0
    min_engraved_width_mm: 0.2
    min_engraved_depth_mm: 0.2
    build_volume_mm: [380, 284, 380]
    max_triangles: 1000000
    max_file_mb: 64
    hollow: {allowed: true, recommended: false, wall_mm: 2.0, escape_holes: 1, escape_hole_mm: 4.0, sealed_voids_ok: false}
    max_overhang_deg: null
    layer_mm: 0.08
    source: "HP MJF design guide (walls, details, build volume 380x284x380, escape hole 1x4 mm or 2x2 mm); Shapeways upload limits"

  sla_resin:
    label: SLA resin (Formlabs class)
    process: vat_photopolymerisation
    min_wall_mm: 0.6             # unsupported; 0.4 supported
    warn_wall_mm: 1.0            # Materialise: 1 mm below x+y+z 200 mm
    min_engraved_width_mm: 0.4
    min_engraved_depth_mm: 0.4
    build_volume_mm: [200, 125, 210]   # Form 4
    max_triangles: 1000000
    max_file_mb: 64
    hollow: {allowed: true, recommended: false, wall_mm: 2.0, escape_holes: 1, escape_hole_mm: 3.5, sealed_voids_ok: false}
    max_overhang_deg: 60
    layer_mm: 0.05
    source: "Formlabs design guide (walls 0.6/0.4, engraved 0.4, drain >= 3.5 mm, Form 4 volume); Materialise size-scaled walls"

  polyjet_color:
    label: PolyJet colour (Stratasys J-series)
    process: material_jetting
    min_wall_mm: 0.6
    warn_wall_mm: 1.0
    min_engraved_width_mm: 0.3
    min_engraved_depth_mm: 0.3
    build_volume_mm: [490, 390, 200]
    max_triangles: 1000000
    max_file_mb: 64
    hollow: {allowed: false, recommended: false, wall_mm: 2.0, escape_holes: 0, escape_hole_mm: 0.0, sealed_voids_ok: false}
    max_overhang_deg: null       # gel support everywhere
    layer_mm: 0.027
    colour_format: 3mf
    colour_gamut: {saturation: 0.95, gamma: 1.0, black: [0.06, 0.06, 0.07], white: [0.95, 0.95, 0.94]}   # unverified
    source: "Stratasys Direct PolyJet design guideline (features >= 0.6 mm, no sealed hollows, J-series tray)"

  fdm_pla:
    label: FDM PLA, 0.4 mm nozzle (Prusa class)
    process: material_extrusion
    min_wall_mm: 0.8             # two perimeters
    warn_wall_mm: 1.2
    min_engraved_width_mm: 0.5
    min_engraved_depth_mm: 0.4
    build_volume_mm: [250, 210, 210]
    max_triangles: 1000000
    max_file_mb: 64
    hollow: {allowed: false, recommended: false, wall_mm: 1.6, escape_holes: 0, escape_hole_mm: 0.0, sealed_voids_ok: false}
    max_overhang_deg: 45
    layer_mm: 0.2
    source: "PrusaSlicer knowledge base (perimeters, MK4 build volume 250x210x220, 45 degree overhangs)"
