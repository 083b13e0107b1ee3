"""``summary.json``: the one document that says what happened to a customer.

:func:`build_summary` is the only place that turns a run (the pipeline's
``CustomerRun``: every stage's typed result) into the document; ``summary.json``
serialises it, the report renders it, and the batch summary reads it back with
:func:`read_summary`.  Keys are the product's interface (README "Outputs"): extend, never
rename.
"""

from __future__ import annotations

import importlib.metadata as md
import json
import platform
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from wrinkleproc.fileio import to_jsonable

if TYPE_CHECKING:  # the pipeline imports this module: no runtime cycle
    from wrinkleproc.pipeline import CustomerRun

#: packages whose versions every summary and the batch header list
VERSIONED = ("wrinkleproc", "numpy", "scipy", "trimesh", "manifold3d", "pymeshlab", "opencv-contrib-python-headless",
             "embreex", "snakemake")


def versions() -> dict:
    """Software versions for the summary and the batch header."""
    out: dict[str, Any] = {"wrinkleproc": None, "python": platform.python_version()}
    for pkg in VERSIONED:
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def _wrinkle_rows(run: CustomerRun) -> list[dict]:
    if run.inspection is None or run.carve is None:
        return []
    k = run.layout.scale
    by_id = {w.get("id"): w for w in run.inspection.wrinkles}
    sections = run.images.sections if run.images else {}
    rows = []
    gains = {g.id: g for g in run.relief.wrinkles} if run.relief else {}
    faces = {w.id: w for w in run.wrinkles_face}
    for w, st in zip(run.wrinkles3d, run.carve.wrinkles):
        iw = by_id.get(w.id, {})
        wf = faces.get(w.id, w)  # as measured on the face (before the relief gain)
        row = {
            "id": w.id, "length_mm": st.length_mm, "depth_mm": wf.depth_mm, "width_mm": wf.width_mm,
            "alpha": w.alpha, "A": w.A, "B": w.B, "bulge": w.bulge, "profile": w.profile,
            "printed_depth_mm": w.depth_mm * k, "printed_width_mm": w.width_mm * k,
            "measured_depth_mm": iw.get("measured_depth_mm"), "measured_width_mm": iw.get("measured_width_mm"),
            "visible": bool(iw.get("visible", iw.get("status") in ("pass", "warn"))),
            "detail_status": iw.get("status"), "deepest_carved_mm": st.deepest_mm,
            "net_volume_mm3": st.net_volume_mm3, "triangles_added": st.triangles_added,
            "folded_faces": st.folded_faces,
        }
        g = gains.get(w.id)
        if g is not None:  # issue 12: the gain and what it gave
            row.update({"gain": g.gain, "width_gain": g.width_gain, "carved_depth_mm": w.depth_mm,
                        "carved_width_mm": w.width_mm, "printed_depth_before_gain_mm": wf.depth_mm * k,
                        "printed_width_before_gain_mm": wf.width_mm * k, "gain_limited_by": g.limited_by or None,
                        "wall_mm": g.wall_mm, "shows_at_height_mm": g.shows_at_height_mm})
        s = sections.get(w.id)
        if s:
            row["section_measured_depth_mm"] = s["measured_depth_mm"]
            row["section_rms_error_mm"] = s["rms_error_mm"]
        rows.append(row)
    return rows


def print_prep(run: CustomerRun) -> dict:
    """summary["print_prep"]: the gain rule, the thickening, the decimation, and the one
    sentence the report leads with (issue 12)."""
    r, t, d = run.relief, run.thicken, run.decimate
    parts = [x for x in (r.summary(run.printer) if r else "", t.summary() if t else "", d.summary() if d else "") if x]
    sentence = ("Changed for printing: " + "; ".join(parts) + ".") if parts else "Nothing was changed for printing."
    return {"changed": sentence, "relief": r.to_json() if r else None, "thicken": t.to_json() if t else None,
            "decimate": d.to_json() if d else None}


def build_summary(run: CustomerRun, *, finished: bool = False) -> dict:
    """The summary.json document of a run (plain JSON types).  ``finished`` stamps the
    end time and lists the outputs (the last step of a build)."""
    al = run.alignment
    insp, lay = run.inspection, run.layout
    s: dict[str, Any] = {
        "customer": run.customer_id, "status": run.status, "reasons": list(run.reasons),
        "warnings": list(run.warnings), "printer": run.printer,
        "order": run.order.to_json() if run.order else {},
        "alignment": None if al is None else {
            "method": al.method, "reason": al.reason, "rms_px": al.rms_px, "rms_pct_eye": al.rms_pct_eye,
            "worst": al.worst(3), "landmarks": al.landmark_source},
        "wrinkles": _wrinkle_rows(run),
        "mesh": None, "checks": [], "verdict": None, "scan_to_print": None,
        "timings_s": dict(run.timer.timings), "versions": versions(), "outputs": {}, "started": run.started,
    }
    if run.failed_stage is not None:
        s["failed_stage"] = run.failed_stage
    if run.repair is not None:
        s["repair"] = run.repair.to_json()
        if run.repair.relief_back:
            s["printed_as"] = "relief"
    if run.carve is not None:
        s["carving"] = {k: v for k, v in run.carve.to_json().items() if k != "wrinkles"}
    if run.relief is not None or run.thicken is not None or run.decimate is not None:
        s["print_prep"] = print_prep(run)
    if lay is not None:
        s["scan_to_print"] = lay.scan_to_print
        s["layout"] = lay.to_json()
    if insp is not None:
        s["checks"] = [c.to_json() for c in insp.checks]
        s["verdict"] = insp.verdict
        s["mesh"] = {"triangles": int(len(run.printed.faces)), "watertight": insp.check("watertight").status == "pass",
                     "volume_mm3": float(lay.volume_mm3), "bbox_mm": [float(x) for x in lay.extents_mm],
                     "stl_bytes": run.stl_path.stat().st_size}
    if getattr(run, "colour", None) is not None:  # issue 19: colour profiles only
        s["colour"] = run.colour.to_json()
    if run.suggestions is not None:
        s["suggestions"] = [{"id": w["id"], "region": w.get("region"), "confidence": w.get("confidence"),
                             "depth_mm": w.get("depth_mm"), "width_mm": w.get("width_mm"), "A": w.get("A"),
                             "B": w.get("B")} for w in run.suggestions.wrinkles]
    images = {}
    for key, name in (("overlay", "overlay.png"), ("suggestions", "previews/suggestions.png")):
        if (run.out_dir / name).exists():
            images[key] = name
    if run.images is not None:
        s["sections"] = run.images.sections
        images.update(run.images.images)
    s["images"] = images
    s["outputs"] = {p.name: p.name for p in sorted(run.out_dir.iterdir()) if not p.name.startswith(".tmp-")}
    if finished:
        s["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        s["outputs"]["summary.json"] = "summary.json"
    return to_jsonable(s)


def read_summary(path: str | Path) -> dict | None:
    """A customer's summary.json, or None when it is missing or unreadable."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
