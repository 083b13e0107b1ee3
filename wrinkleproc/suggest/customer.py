"""The customer folder: ``strokes.suggested.json``, and ``--write`` into strokes.json.

Nothing changes ``strokes.json`` unless the operator asks (``--write``): the accepted
suggestions are merged after the existing strokes, validated by the same
``check_strokes`` as ``wrinkleproc check``, with a backup first and READY withdrawn.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from wrinkleproc import folder as folder_rules
from wrinkleproc.config import load_config, section
from wrinkleproc.errors import InputError, Problem, ProblemList
from wrinkleproc.fileio import write_json
from wrinkleproc.landmarks import eye_distance
from wrinkleproc.suggest.detect import SuggestResult, suggest_strokes
from wrinkleproc.suggest.draw import suggestions_png
from wrinkleproc.suggest.face import point
from wrinkleproc.synthetic import densify
from wrinkleproc.jsonfiles import read_json
from wrinkleproc.validate import check_strokes, folder_order

SUGGESTED, STROKES, BACKUP_DIR = folder_rules.SUGGESTED, folder_rules.STROKES, folder_rules.BACKUP_DIR

def _photo_path(folder: Path, pl: ProblemList) -> Path | None:
    photo = folder_rules.find_inputs(folder)["photo"]
    if photo is None:
        pl.error(folder_rules.PHOTO_NAMES[0], "there is no single photo in the folder.",
                 "run `wrinkleproc check` on the folder and fix what it reports.", "photo")
    return photo


def _scan_eye_mm(landmarks: dict, folder: Path, limits: dict) -> float | None:
    """The subject's outer eye corner distance in mm from the scan half of landmarks.json
    (scan units from order.yaml), or None when absent or implausible."""
    d = eye_distance(landmarks.get("scan", {}) or {})
    if not d:
        return None
    d_mm = d * folder_rules.mm_per_unit(folder_order(folder))
    lo, hi = limits.get("eye_distance_mm", [85.0, 100.0])
    return d_mm if 0.8 * lo <= d_mm <= 1.2 * hi else None


def suggest_customer(folder: str | Path, config: dict | None = None, *, out: str | Path | None = None,
                     png: str | Path | None = None) -> tuple[SuggestResult, Path]:
    """Run :func:`suggest_strokes` on a customer folder and write the suggestions.

    Reads the photo and landmarks.json (photo half; the scan half's eye distance sets the
    mm scale when present).  Writes ``out`` (default ``<folder>/strokes.suggested.json``),
    the only file written into the folder, and the overlay ``png`` when given.
    Raises InputError (customer, file, what, fix) on unusable input.
    """

    config = config or load_config()
    folder = Path(folder)
    cid = folder_rules.customer_id(folder)
    pl = ProblemList(cid)
    if not folder.is_dir():
        raise InputError(Problem(cid, "", "the customer folder does not exist.", "check the path.", "no-folder"))
    photo = _photo_path(folder, pl)
    lm = None
    if not (folder / "landmarks.json").is_file():
        pl.error("landmarks.json", "is missing: suggestions need at least the outer eye corners.",
                 "place the landmarks in the annotation page (wrinkleproc annotate).", "missing-landmarks")
    else:
        lm = read_json(pl, folder, "landmarks.json", "fix the JSON or place the landmarks again (wrinkleproc annotate).")
    pl.raise_if_errors()
    photo_lm = (lm or {}).get("photo") if isinstance(lm, dict) else None
    if not isinstance(photo_lm, dict):
        raise InputError(Problem(cid, "landmarks.json", "has no 'photo' landmarks.",
                                 "place the landmarks on the photo (wrinkleproc annotate).", "schema"))
    missing = [n for n in ("exocanthion_r", "exocanthion_l") if point(photo_lm, n) is None]
    if missing:
        raise InputError(Problem(cid, "landmarks.json", f"photo landmark(s) {', '.join(missing)} missing or "
                                 "not [x, y] numbers: the face regions are built from the outer eye corners.",
                                 "place both outer eye corners on the photo (wrinkleproc annotate).",
                                 "missing-landmark"))
    try:
        rgb = folder_rules.load_photo(photo)  # as displayed (EXIF orientation): the landmarks are on that image
    except Exception as exc:  # noqa: BLE001 - any decoder failure is the file's fault
        raise InputError(Problem(cid, photo.name, f"cannot be decoded as an image ({exc}).",
                                 "export the photo again as JPEG or PNG.", "photo-unreadable")) from None
    eye_mm = _scan_eye_mm(lm, folder, config.get("limits", {}))
    try:
        res = suggest_strokes(rgb, photo_lm, config=config, eye_distance_mm=eye_mm)
    except ValueError as exc:
        raise InputError(Problem(cid, "landmarks.json", f"the photo landmarks cannot define the face ({exc}).",
                                 "check the outer eye corners on the photo (wrinkleproc annotate).",
                                 "bad-landmarks")) from None
    if eye_mm is None:
        res.notes.append(f"mm scale from the typical eye distance {res.eye_distance_mm:g} mm (no plausible scan "
                         "landmarks): depths and widths are rougher.")
    out = Path(out) if out else folder / SUGGESTED
    doc = res.strokes_json()
    if doc["wrinkles"]:
        write_json(out, doc)
    elif out.is_file():
        out.unlink()  # the strokes format needs >= 1 stroke; stale suggestions must not outlive this run
    if png:
        existing = None
        if (folder / STROKES).is_file():
            try:
                existing = json.loads((folder / STROKES).read_text(encoding="utf-8"))
            except (OSError, ValueError):
                existing = None
        suggestions_png(photo, doc, png, regions=res.regions, existing=existing)
    return res, out


def merge_suggestions(existing: dict | None, suggested: dict, min_confidence: float, *,
                      overlap_px: float = 3.0) -> tuple[dict, list[str], list[str]]:
    """strokes.json content with accepted suggestions appended.

    Keeps every existing stroke unchanged; appends suggestions with confidence >=
    ``min_confidence`` that do not retrace an existing stroke (over half of their points
    within ``overlap_px`` of it); ids made unique.  Returns (document, added ids, skipped
    ids with reasons).
    """

    base = [dict(w) for w in ((existing or {}).get("wrinkles") or [])]
    ids = {w.get("id") for w in base}
    trees = [cKDTree(densify(np.asarray(w["points"], float), 0.5)) for w in base
             if isinstance(w.get("points"), list) and len(w["points"]) >= 2]
    added, skipped = [], []
    for s in suggested.get("wrinkles", []):
        if float(s.get("confidence", 0.0)) < min_confidence:
            skipped.append(f"{s['id']}: confidence {s.get('confidence', 0):.2f} < {min_confidence:g}")
            continue
        pts = densify(np.asarray(s["points"], float), 0.5)
        if any(np.mean(np.isfinite(t.query(pts, distance_upper_bound=overlap_px)[0])) > 0.5 for t in trees):
            skipped.append(f"{s['id']}: retraces a stroke already in strokes.json")
            continue
        wid, n = s["id"], 2
        while wid in ids:
            wid, n = f"{s['id']}.{n}", n + 1
        w = dict(s)
        w["id"] = wid
        ids.add(wid)
        base.append(w)
        trees.append(cKDTree(pts))
        added.append(wid)
    return {"wrinkles": base}, added, skipped


def write_accepted(folder: str | Path, suggested: dict, config: dict, min_confidence: float) -> dict:
    """``--write``: merge accepted suggestions into strokes.json, validated by
    :func:`wrinkleproc.validate.check_strokes`, after a backup in ``.backup/``.

    A READY marker is withdrawn (backed up, then removed), as the annotation page does on
    save: its checksums no longer hold and the operator must review and mark ready again.
    Returns a summary dict; raises InputError (nothing written) when the merge is invalid.
    """

    folder = Path(folder)
    cid = folder_rules.customer_id(folder)
    pl = ProblemList(cid)
    existing = None
    if (folder / STROKES).is_file():
        existing = read_json(pl, folder, STROKES, "fix strokes.json (or move it away) before merging suggestions.")
        pl.raise_if_errors()
    merged, added, skipped = merge_suggestions(existing, suggested, min_confidence)
    summary = {"added": added, "skipped": skipped, "backups": [], "ready_withdrawn": False, "written": []}
    if not added:
        return summary
    photo = _photo_path(folder, pl)
    pl.raise_if_errors()
    if check_strokes(pl, merged, folder_rules.photo_size(photo), section(config, "wrinkle_defaults"),
                     section(config, "limits")) is None:
        raise InputError(pl.errors or [Problem(cid, STROKES, "the merged strokes are invalid.",
                                               "edit the suggestions in the annotation page.", "merge-invalid")])
    stamp = folder_rules.backup_stamp()
    try:
        rel = folder_rules.write_with_backup(folder, STROKES, merged, stamp)
        ready = folder_rules.withdraw_ready(folder, stamp)
    except folder_rules.BackupBlocked:
        raise InputError(Problem(cid, BACKUP_DIR, "is not a folder, so no backup can be kept.",
                                 f"move '{BACKUP_DIR}' out of the customer folder.", "backup-blocked")) from None
    summary["backups"] += [r for r in (rel, ready) if r]
    summary["written"].append(STROKES)
    summary["ready_withdrawn"] = ready is not None
    return summary

