"""wrinkleproc: face scan + portrait photo -> print-ready figurine with real wrinkles.

Stages, in the order data flows (one module each):

    validate   -> customer folder contract (inputs)
    alignment  -> camera / pose of the scan in the photo
    projection -> 2D strokes onto the 3D surface
    shape      -> the paper's shape functions (cross-section, attenuation)
    carving    -> influence region, adaptive subdivision, displacement
    repair     -> watertight manifold solid (pymeshlab calls live in meshlab.py)
    layout     -> print scale, orientation, base, hollowing
    inspect    -> printability checks against a printer profile
    render     -> headless ray-cast previews
    report     -> per-customer HTML/PDF report
    pipeline   -> all stages for one customer (``wrinkleproc process``)
    batch      -> batch summary; nightly runner
"""

__version__ = "0.1.0"
