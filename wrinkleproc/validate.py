"""Stage 1: the customer-folder contract (``wrinkleproc check``).

A folder in the queue is one customer; its name is the customer id.  :func:`check_folder`
reads a folder without changing it and returns every problem found, each naming the
customer, the file, what is wrong and how to fix it.  :func:`load_customer` is the same
check for the pipeline: it returns the parsed inputs (defaults applied, scan units known)
or raises :class:`~wrinkleproc.errors.InputError`.
"""

from __future__ import annotations

import json
import re
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError

from wrinkleproc import shape
from wrinkleproc.config import load_config, load_printers, section
from wrinkleproc.errors import InputError, Problem, ProblemList
from wrinkleproc.fileio import sha256_file
from wrinkleproc.jsonfiles import read_json, schema_problems
from wrinkleproc.repair import face_only_rim, repair_settings
from wrinkleproc.folder import (
    CUSTOMER_ID,
    LANDMARKS,
    ORDER,
    PHOTO_NAMES,
    READY,
    SCAN_NAMES,
    STROKES,
    UNITS_MM,
    customer_id,
    oriented_size,
)
from wrinkleproc.folder import entries as list_entries
from wrinkleproc.landmarks import EYE_PAIR, MIRROR, NAMES
from wrinkleproc.meshio import MeshFileError, load_scan, obj_missing_files

# --------------------------------------------------------------------------- results


@dataclass
class Customer:
    """A validated customer folder, parsed.  Coordinates are as in the files;
    ``mm_per_unit`` converts scan units to millimetres."""

    id: str
    path: Path
    ready: bool
    photo: Path
    scan: Path
    photo_size: tuple[int, int]
    landmarks: dict
    wrinkles: list[dict]
    order: dict
    mm_per_unit: float
    warnings: list[Problem] = field(default_factory=list)
    mesh: Any = None  # the loaded trimesh (scan units), when kept
    scan_colour: Any = None  # the scan file's own colour when kept: (points mm, rgb uint8, kind), see meshio.load_scan

    def to_json(self) -> dict:
        return {
            "customer": self.id, "path": str(self.path), "ready": self.ready,
            "photo": self.photo.name, "scan": self.scan.name, "photo_size": list(self.photo_size),
            "order": self.order, "mm_per_unit": self.mm_per_unit,
            "wrinkles": [w["id"] for w in self.wrinkles],
            "warnings": [p.to_json() for p in self.warnings],
        }


@dataclass
class CheckResult:
    """Outcome of :func:`check_folder` for one folder."""

    customer: str
    path: Path
    ready: bool
    problems: list[Problem]
    customer_data: Customer | None = None

    @property
    def valid(self) -> bool:
        return not any(p.severity == "error" for p in self.problems)

    def to_json(self) -> dict:
        return {
            "customer": self.customer, "path": str(self.path), "valid": self.valid, "ready": self.ready,
            "problems": [p.to_json() for p in self.problems],
        }


# --------------------------------------------------------------------------- helpers


def _finite(values) -> bool:
    try:
        return bool(np.isfinite(np.asarray(values, dtype=float)).all())
    except (TypeError, ValueError, OverflowError):
        return False


# --------------------------------------------------------------------------- files


def _pick_one(pl: ProblemList, folder: Path, entries: dict[str, Path], names: tuple[str, ...], what: str) -> Path | None:
    present = [n for n in names if n in entries]
    kind = what.split()[0]
    if len(present) > 1:
        pl.error(", ".join(present), f"there are {len(present)} {kind} files; exactly one is allowed.",
                 f"keep one of {', '.join(present)} and move the others out of the folder.", f"duplicate-{kind}")
        return None
    if not present:
        near = [n for n in entries if (k := "".join(n.lower().split())) in names or k.startswith(kind + ".")]
        if near:
            suffix = Path("".join(near[0].lower().split())).suffix
            if suffix in {Path(n).suffix for n in names}:  # only the case or a space is off
                pl.error(near[0], f"is not a recognised {what} name.",
                         f"rename it to one of {', '.join(names)} (lower case).", f"misnamed-{kind}")
            else:  # another format (an iPhone's HEIC photo, a LiDAR app's USDZ scan): renaming would not do
                pl.error(near[0], f"is a {suffix.lstrip('.').upper() or 'typeless'} file, a format that is not read.",
                         f"export the {what} as one of {', '.join(names)} (a renamed file is still the old format).",
                         f"unsupported-{kind}-format")
        else:
            pl.error(names[0], f"the {what} is missing.", f"add the {what} as one of {', '.join(names)}.",
                     f"missing-{kind}")
        return None
    path = entries[present[0]]
    if not path.is_file():
        pl.error(present[0], "is not a regular file.", f"replace it with the {what} file.", f"missing-{kind}")
        return None
    return path


def check_photo(pl: ProblemList, path: Path, limits: dict) -> tuple[int, int] | None:
    """Open the photo's header (size limit before decoding), then decode it fully."""

    name = path.name
    max_mp = float(limits.get("max_megapixels", 60))
    size_mb = path.stat().st_size / 1e6
    if path.stat().st_size == 0:
        pl.error(name, "is empty (0 bytes).", "copy the photo again; the transfer failed.", "empty-photo")
        return None
    if size_mb > float(limits.get("max_photo_mb", 200)):
        pl.error(name, f"is {size_mb:.0f} MB, over the {limits.get('max_photo_mb')} MB limit.",
                 "export the photo as a JPEG of at most 60 megapixels.", "photo-too-large")
        return None
    old = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = None  # our own limit below, checked from the header before decoding
    try:
        with Image.open(path) as im:
            w, h = oriented_size(im)  # as displayed: landmarks and strokes are drawn on that image
            if w * h > max_mp * 1e6:
                pl.error(name, f"has {w * h / 1e6:.1f} megapixels ({w}x{h}), over the {max_mp:g} MP limit.",
                         f"downscale the photo to at most {max_mp:g} megapixels.", "photo-too-large")
                return None
            fmt = im.format
            im.load()
    except UnidentifiedImageError:
        pl.error(name, "is not an image file (it does not decode as JPEG or PNG).",
                 "export the portrait again as JPEG or PNG.", "photo-undecodable")
        return None
    except (OSError, ValueError, SyntaxError, struct.error, Image.DecompressionBombError) as exc:
        pl.error(name, f"does not decode: {exc}.", "export the portrait again; the file is damaged or truncated.",
                 "photo-undecodable")
        return None
    finally:
        Image.MAX_IMAGE_PIXELS = old
    expected = {"photo.png": "PNG"}.get(name, "JPEG")
    if fmt != expected:
        pl.warn(name, f"holds a {fmt} image although its name says {expected}.",
                f"rename it to photo.{'png' if fmt == 'PNG' else 'jpg'} if that is what it is.", "photo-format")
    if min(w, h) < 200:
        pl.error(name, f"is only {w}x{h} pixels: too small to place landmarks and strokes.",
                 "use a photo of at least 1000 pixels on its short side.", "photo-too-small")
        return None
    return w, h


def estimate_triangles(path: Path) -> int | None:
    """Triangle count read from the file header (or a fast byte count), without loading the mesh."""
    suffix = path.suffix.lower()
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
    if suffix == ".ply":
        end = head.find(b"end_header")
        m = re.search(rb"element\s+face\s+(\d+)", head[: end if end > 0 else None])
        return int(m.group(1)) if m else None
    if suffix == ".stl":
        if head[:5].lower() == b"solid" and b"facet" in head[:4096]:
            return size // 200  # ASCII: ~ 200-260 bytes per facet
        if size >= 84:
            return struct.unpack("<I", head[80:84])[0]
        return None
    if suffix == ".off":
        lines = [ln for ln in head.decode("latin-1").splitlines() if ln.strip() and not ln.startswith("#")]
        if lines and lines[0].strip().upper().endswith("OFF"):
            rest = lines[0].strip()[3:].split() or (lines[1].split() if len(lines) > 1 else [])
            return int(rest[1]) if len(rest) >= 2 and rest[1].isdigit() else None
        return None
    if suffix == ".obj":
        count = 0
        with open(path, "rb") as fh:
            prev = b"\n"
            while block := fh.read(1 << 24):
                count += (prev[-1:] + block).count(b"\nf ")
                prev = block
        return count + (1 if head.startswith(b"f ") else 0)
    if suffix == ".glb" and head[:4] == b"glTF" and len(head) >= 20:
        try:
            (chunk_len,) = struct.unpack("<I", head[12:16])
            with open(path, "rb") as fh:
                fh.seek(20)
                gltf = json.loads(fh.read(chunk_len))
            total = 0
            for mesh in gltf.get("meshes", []):
                for prim in mesh.get("primitives", []):
                    if "indices" in prim:
                        total += gltf["accessors"][prim["indices"]]["count"] // 3
            return total
        except Exception:
            return None
    return None


def check_scan(pl: ProblemList, path: Path, limits: dict, *, colour: bool = False):
    """Size limits from the header, then load; returns (the mesh or None, the file's own
    colour when ``colour`` and it has one, in file units, see meshio.load_scan)."""

    name = path.name
    size = path.stat().st_size
    if size == 0:
        pl.error(name, "is empty (0 bytes).", "copy the scan again; the transfer failed.", "empty-scan")
        return None, None
    max_tris = int(limits.get("max_triangles", 5_000_000))
    if size / 1e6 > float(limits.get("max_scan_mb", 1024)):
        pl.error(name, f"is {size / 1e6:.0f} MB, over the {limits.get('max_scan_mb')} MB limit.",
                 f"decimate the scan to at most {max_tris:,} triangles.", "scan-too-large")
        return None, None
    try:
        est = estimate_triangles(path)
    except (OSError, ValueError, struct.error):
        est = None
    if est is not None and est > max_tris:
        pl.error(name, f"has about {est:,} triangles, over the limit of {max_tris:,}.",
                 f"decimate the scan to at most {max_tris:,} triangles in the scanner software.", "scan-too-large")
        return None, None
    try:
        mesh, scan_colour = load_scan(path, colour=colour)
    except MeshFileError as exc:
        what = exc.what or "cannot be read."
        code = ("scan-no-faces" if "no triangles" in what else
                "scan-nonfinite" if "NaN" in what or "infinite" in what else
                "scan-bad-index" if "bad indices" in what else "scan-unreadable")
        pl.error(name, what[0].lower() + what[1:], exc.fix, code)
        return None, None
    except IndexError:  # the loader's welding indexes the faces: a face names a vertex that does not exist
        pl.error(name, "has faces that refer to vertices that do not exist.",
                 "re-export the scan; the file is damaged.", "scan-bad-index")
        return None, None
    except Exception as exc:  # any loader failure is bad input, not a crash
        pl.error(name, f"could not be read as a mesh ({type(exc).__name__}: {exc}).",
                 "re-export the scan from the scanner software as PLY or OBJ.", "scan-unreadable")
        return None, None
    v = np.asarray(mesh.vertices)
    f = np.asarray(mesh.faces)
    if len(f) == 0:
        pl.error(name, "has no faces (a point cloud or empty mesh).",
                 "export the scan as a triangle mesh, not a point cloud.", "scan-no-faces")
        return None, None
    if len(f) > max_tris:
        pl.error(name, f"has {len(f):,} triangles, over the limit of {max_tris:,}.",
                 f"decimate the scan to at most {max_tris:,} triangles.", "scan-too-large")
        return None, None
    if not np.isfinite(v).all():
        bad = int((~np.isfinite(v).all(axis=1)).sum())
        pl.error(name, f"has {bad:,} vertices with non-finite coordinates (NaN or infinity).",
                 "re-export the scan; the file is damaged.", "scan-nonfinite")
        return None, None
    if f.min() < 0 or f.max() >= len(v):
        pl.error(name, "has faces that refer to vertices that do not exist.",
                 "re-export the scan; the file is damaged.", "scan-bad-index")
        return None, None
    if path.suffix.lower() == ".obj":
        check_obj_texture(pl, path)
    return mesh, scan_colour


def check_obj_texture(pl: ProblemList, path: Path) -> None:
    """A warning for each material file or texture an OBJ names that is not in the folder
    (:func:`meshio.obj_missing_files`): the scan's colour is lost, and a colour print is then
    coloured from the photo and a skin tone."""
    for named_in, what, name, other in obj_missing_files(path):
        fix = (f"rename {other} to {name} (the names must match exactly)" if other else
               f"copy {name} into the customer folder beside {path.name}")
        pl.warn(path.name, f"{named_in} names {what} {name}, which is not in the folder: the scan's colour is "
                "lost (a colour print is then coloured from the photo and a skin tone).", fix, "missing-texture")


# --------------------------------------------------------------------------- content


def check_landmarks(pl: ProblemList, data: Any, photo_size, min_shared: int) -> dict | None:
    fix = "place the landmarks again in the annotation page (wrinkleproc annotate) and save."
    if not schema_problems(pl, LANDMARKS, data, "landmarks", fix):
        return None
    ok = True
    for half in ("photo", "scan"):
        for name, xy in data[half].items():
            if not _finite(xy):
                pl.error(LANDMARKS, f"{half}.{name} has a non-finite coordinate {xy}.", fix, "nonfinite")
                ok = False
    photo, scan = data["photo"], data["scan"]
    known = set(NAMES)
    for name in sorted(set(photo) | set(scan)):
        if name not in known:
            pl.warn(LANDMARKS, f"'{name}' is not a standard landmark name; it is used only if it is in both halves.",
                    "use the names of the guide (e.g. exocanthion_r) if this is a standard point.", "unknown-landmark")
        elif (name in photo) != (name in scan):
            half = "photo" if name in photo else "scan"
            other = "scan" if half == "photo" else "photo"
            pl.warn(LANDMARKS, f"'{name}' is placed on the {half} but not on the {other}; the {other} point is "
                    "automatic (or, without automatic landmarks, the name is ignored).",
                    f"place '{name}' on the {other} too, or remove it.", "unpaired-landmark")
    shared = [n for n in photo if n in scan]
    missing13 = [n for n in NAMES[:13] if n not in photo or n not in scan]
    if missing13 and len(shared) >= min_shared:
        pl.warn(LANDMARKS, f"places {13 - len(missing13)} of the 13 recommended landmarks on both sides; the others "
                f"({', '.join(missing13)}) will be automatic where the detector finds them.",
                "place them in the annotation page to fix them by hand.", "landmarks-partial")
    if len(shared) < min_shared:
        pl.error(LANDMARKS, f"only {len(shared)} landmark names are on both the photo and the scan; "
                 f"at least {min_shared} are needed.", "place the missing landmarks on both the photo and the scan "
                 f"(recommended: {', '.join(NAMES[:13])}).", "too-few-landmarks")
        ok = False
    if not ok:
        return None
    if photo_size:
        w, h = photo_size
        for name, (x, y) in photo.items():
            if not (0 <= x <= w and 0 <= y <= h):
                pl.error(LANDMARKS, f"photo.{name} = [{x:g}, {y:g}] lies outside the {w}x{h} photo.",
                         "move the point onto the photo (pixels, origin top-left, y down).", "landmark-outside")
                ok = False
    for half in ("photo", "scan"):
        items = [(n, tuple(np.round(np.asarray(p, float), 6))) for n, p in data[half].items()]
        seen: dict[tuple, str] = {}
        for n, p in items:
            if p in seen:
                pl.error(LANDMARKS, f"{half}.{n} is at the same position as {half}.{seen[p]}.",
                         f"place {n} at its own point.", "duplicate-landmark")
                ok = False
            seen.setdefault(p, n)
    # mirrored set: the subject's right must appear on the viewer's left of a photo (smaller x)
    pairs_lr = [(n, MIRROR[n]) for n in photo if n.endswith("_r") and MIRROR.get(n) in photo]
    if len(pairs_lr) >= 2 and all(photo[r][0] > photo[l][0] for r, l in pairs_lr):
        pl.error(LANDMARKS, "every _r landmark is right of its _l partner on the photo: left and right look swapped "
                 "(the subject's right eye appears on the viewer's left of a portrait).",
                 "swap the _r and _l names on the photo, or check the photo is not mirrored.", "mirrored-landmarks")
        ok = False
    return data if ok else None


def check_scale(pl: ProblemList, landmarks: dict, mesh, mm_per_unit: float, units_given: bool, limits: dict) -> None:
    """Outer eye corners should be 85-100 mm apart; otherwise suggest the likely units."""
    lo, hi = limits.get("eye_distance_mm", [85.0, 100.0])
    scan = landmarks.get("scan", {})
    a, b = EYE_PAIR
    if a in scan and b in scan:
        d = float(np.linalg.norm(np.subtract(scan[a], scan[b])))
        what = f"the outer eye corners on the scan are {d:g} scan units apart"
    elif mesh is not None:
        d = float(np.ptp(np.asarray(mesh.vertices), axis=0).max()) * 93.0 / 240.0  # head ~240 mm tall
        what = f"the scan's largest extent suggests an eye distance of {d:.3g} scan units"
    else:
        return
    if d <= 0:
        return
    d_mm = d * mm_per_unit
    if lo * 0.8 <= d_mm <= hi * 1.2:
        return
    guesses = [u for u, f in UNITS_MM.items() if lo * 0.8 <= d * f <= hi * 1.2]
    unit_now = {v: k for k, v in UNITS_MM.items()}.get(mm_per_unit, f"{mm_per_unit} mm")
    if guesses:
        fix = f"the scan is most likely in {guesses[0]}: set `scan_units: {guesses[0]}` in order.yaml."
    else:
        fix = "check the scan's scale in the scanner software (expected 85-100 mm between the outer eye corners)."
    file = ORDER if units_given else LANDMARKS
    pl.error(file, f"{what} = {d_mm:.4g} mm in {unit_now}, outside the plausible {lo:g}-{hi:g} mm.", fix,
             "implausible-scale")


def check_face_only(pl: ProblemList, name: str, mesh, mm_per_unit: float, config: dict) -> None:
    """A face-only scan (open behind the ears) can only be printed as a relief."""
    rim = face_only_rim(np.asarray(mesh.vertices, dtype=np.float64) * mm_per_unit, np.asarray(mesh.faces),
                        settings=repair_settings(config))
    if rim is not None:
        pl.error(name, f"is a face-only scan: it is open behind (one opening {rim['size']:.0f} mm across, the scan "
                 f"{rim['depth']:.0f} mm deep behind it), so it cannot be closed into a bust.",
                 "set `base: relief` in order.yaml to print a relief, or rescan the whole head.", "face-only")


def check_strokes(pl: ProblemList, data: Any, photo_size, defaults: dict, limits: dict) -> list[dict] | None:
    fix = "edit the stroke in the annotation page (wrinkleproc annotate) and save."
    if not schema_problems(pl, STROKES, data, "strokes", fix):
        return None
    ok = True
    out = []
    ids: set[str] = set()
    max_d, max_w = float(limits.get("max_depth_mm", 5.0)), float(limits.get("max_width_mm", 20.0))
    all_ok = True
    for i, wr in enumerate(data["wrinkles"]):
        all_ok = all_ok and ok
        ok = True
        wid = wr["id"]
        tag = f"wrinkle '{wid}'"
        if wid in ids:
            pl.error(STROKES, f"two wrinkles share the id '{wid}'.", "give every wrinkle its own id.", "duplicate-id")
            ok = False
        ids.add(wid)
        p = {**defaults, **wr}
        if not _finite(p["points"]):  # before np.asarray: an int beyond float range would raise
            pl.error(STROKES, f"{tag} has a non-finite point.", fix, "nonfinite")
            ok = False
            continue
        pts = np.asarray(p["points"], dtype=float)
        if photo_size:
            w, h = photo_size
            out_of = (pts[:, 0] < 0) | (pts[:, 0] > w) | (pts[:, 1] < 0) | (pts[:, 1] > h)
            if out_of.any():
                pl.error(STROKES, f"{tag} has {int(out_of.sum())} of {len(pts)} points outside the {w}x{h} photo.",
                         "redraw the stroke on the face, inside the photo.", "stroke-outside")
                ok = False
        if np.linalg.norm(np.diff(pts, axis=0), axis=1).sum() < 1.0:
            pl.error(STROKES, f"{tag} has length zero (all its points coincide).",
                     "draw the stroke along the wrinkle, or delete it.", "stroke-degenerate")
            ok = False
        for key in ("depth_mm", "width_mm", "alpha", "A", "B"):
            if not _finite(p[key]):
                pl.error(STROKES, f"{tag}: {key} = {p[key]} is not a finite number.", fix, "nonfinite")
                ok = False
        if not ok:
            continue
        for code, what, fix_ in shape.parameter_errors(p["alpha"], p["A"], p["B"]):
            pl.error(STROKES, f"{tag}: {what}", fix_, code)
            ok = False
        for key, limit in (("depth_mm", max_d), ("width_mm", max_w)):
            val = p[key]
            if val <= 0:
                pl.error(STROKES, f"{tag}: {key} = {val:g} must be greater than 0.",
                         f"give the {key[:-3]} on the face in mm (typical: depth 0.1-1, width 0.5-3).", f"{key}-range")
                ok = False
            elif val > limit:
                pl.error(STROKES, f"{tag}: {key} = {val:g} mm is implausibly large for a wrinkle (limit {limit:g} mm).",
                         f"give the {key[:-3]} on the face in mm (typical: depth 0.1-1, width 0.5-3).", f"{key}-range")
                ok = False
        out.append(p)
    return out if (all_ok and ok) else None


def _order_loader():
    """A safe YAML loader without anchors and aliases: order.yaml is a flat list of keys, and an
    alias "bomb" (a few lines expanding to billions of items) would hang the schema messages."""

    class OrderLoader(yaml.SafeLoader):
        def compose_node(self, parent, index):
            if self.check_event(yaml.AliasEvent) or getattr(self.peek_event(), "anchor", None):
                event = self.peek_event()
                raise yaml.composer.ComposerError(None, None, "anchors and aliases (& and *) are not allowed",
                                                  event.start_mark)
            return super().compose_node(parent, index)

    return OrderLoader


def check_order(pl: ProblemList, folder: Path, printers: dict | None) -> tuple[dict, bool] | None:
    _OrderLoader = _order_loader()

    path = folder / ORDER
    fix = ("correct order.yaml (keys: printer, height_mm or scale, base, relief_depth_mm, hollow, scan_units, "
           "reference, notes).")
    try:
        text = path.read_bytes().decode("utf-8-sig")
        data = yaml.load(text, Loader=_OrderLoader) if text.strip() else {}
    except UnicodeDecodeError:
        pl.error(ORDER, "is not UTF-8 text.", "save order.yaml as UTF-8.", "bad-encoding")
        return None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        pl.error(ORDER, f"is not valid YAML: {exc.problem or exc}{where}.", fix, "invalid-yaml")
        return None
    except (yaml.YAMLError, RecursionError) as exc:
        pl.error(ORDER, f"is not valid YAML: {exc}.", fix, "invalid-yaml")
        return None
    if data is None:
        data = {}
    if not schema_problems(pl, ORDER, data, "order", fix):
        return None
    for key in ("height_mm", "scale"):
        if key in data and not _finite(data[key]):
            pl.error(ORDER, f"{key} = {data[key]} is not a finite number.", fix, "nonfinite")
            return None
    if printers is not None and "printer" in data and data["printer"] not in printers:
        pl.error(ORDER, f"printer '{data['printer']}' is not a known printer profile.",
                 f"use one of: {', '.join(sorted(printers))}.", "unknown-printer")
        return None
    return data, "scan_units" in data


def folder_order(folder: Path) -> dict:
    """A customer folder's ``order.yaml`` as the check reads it: {} when it is absent or does
    not pass the check (``wrinkleproc check`` says why).  For the commands that need only its
    scan units (align, suggest, the annotation page)."""
    folder = Path(folder)
    if not (folder / ORDER).is_file():
        return {}
    got = check_order(ProblemList(customer_id(folder)), folder, None)
    return got[0] if got else {}


def check_ready(pl: ProblemList, folder: Path, entries: dict[str, Path]) -> bool:
    """READY present? When it holds a manifest, every listed checksum must match."""

    if READY not in entries:
        return False
    path = entries[READY]
    try:
        text = path.read_bytes().decode("utf-8-sig").strip()
    except (OSError, UnicodeDecodeError):
        pl.error(READY, "cannot be read as text.", "delete READY and mark the folder ready again.", "ready-invalid")
        return True
    if not text:
        return True
    data = read_json(pl, folder, READY, "write READY again (empty, or {\"files\": {name: sha256}}).")
    if data is None:
        return True
    if not schema_problems(pl, READY, data, "ready", "write READY again: {\"files\": {\"photo.jpg\": \"<sha256>\"}}."):
        return True
    for name, digest in data["files"].items():
        if name not in entries or not entries[name].is_file():
            pl.error(READY, f"lists '{name}', which is not in the folder.",
                     f"copy '{name}' into the folder, or mark the folder ready again.", "manifest-missing-file")
        elif sha256_file(entries[name]) != digest.lower():
            pl.error(name, "does not match the checksum in READY: it changed (or is still being copied) after the "
                     "folder was marked ready.", "wait for the copy to finish, or mark the folder ready again.",
                     "checksum-mismatch")
    return True


# --------------------------------------------------------------------------- driver


def check_folder(folder: str | Path, config: dict | None = None, *, keep_mesh: bool = False,
                 printers: dict | None = None) -> CheckResult:
    """Validate one customer folder without modifying anything in it."""

    config = config or load_config()
    folder = Path(folder)
    cid = customer_id(folder)
    pl = ProblemList(cid)
    limits = config.get("limits", {})
    if not CUSTOMER_ID.match(cid):
        pl.error("", f"the folder name '{cid}' is not a valid customer id.",
                 "rename the folder using letters, digits, '.', '_' or '-' (at most 64, starting with a letter or "
                 "digit).", "bad-customer-id")
    if not folder.is_dir():
        pl.error("", "the customer folder does not exist or is not a folder.", "check the path.", "no-folder")
        return CheckResult(cid, folder, False, pl.problems)
    try:
        entries = list_entries(folder)
    except OSError as exc:
        pl.error("", f"the folder cannot be listed ({exc.strerror}).", "check its permissions.", "unreadable")
        return CheckResult(cid, folder, False, pl.problems)
    root = folder.resolve()
    for name, p in list(entries.items()):
        if p.is_symlink():
            try:
                target = p.resolve()
            except (RuntimeError, OSError):  # a link loop (Python 3.11 raises RuntimeError)
                pl.error(name, "is a symbolic link that loops back on itself.",
                         "replace the link with the real file.", "symlink-loop")
                del entries[name]
                continue
            if root not in target.parents:
                pl.error(name, f"is a symbolic link pointing outside the customer folder ({target}).",
                         "copy the real file into the folder instead of linking to it.", "symlink-outside")
                del entries[name]
    ready = check_ready(pl, folder, entries)

    if printers is None:
        try:
            printers = load_printers()
        except (OSError, ValueError):
            printers = None
    order, units_given = {}, False
    if ORDER in entries:
        got = check_order(pl, folder, printers)
        if got:
            order, units_given = got
    mm_per_unit = UNITS_MM[order.get("scan_units", "mm")]

    photo_path = _pick_one(pl, folder, entries, PHOTO_NAMES, "photo")
    photo_size = check_photo(pl, photo_path, limits) if photo_path else None
    scan_path = _pick_one(pl, folder, entries, SCAN_NAMES, "scan")
    mesh, scan_colour = check_scan(pl, scan_path, limits, colour=keep_mesh) if scan_path else (None, None)

    landmarks = None
    parsed_landmarks = None
    if LANDMARKS not in entries:
        # optional (issue 13): the landmarks are then found automatically on both sides
        pl.warn(LANDMARKS, "is absent: the landmarks will be placed automatically on the photo and the scan "
                "(landmarks.auto.json in the results).", "to correct them, place them in the annotation page "
                "(wrinkleproc annotate); its names override the automatic ones.", "landmarks-automatic")
        landmarks = {"photo": {}, "scan": {}}
    else:
        data = read_json(pl, folder, LANDMARKS, "fix the JSON syntax or place the landmarks again (wrinkleproc annotate).")
        if data is not None:
            landmarks = check_landmarks(pl, data, photo_size, int(limits.get("min_shared_landmarks", 6)))
            if landmarks is None and not any(p.code in ("schema", "nonfinite") for p in pl.problems
                                             if p.file == LANDMARKS):
                parsed_landmarks = data
    if LANDMARKS in entries and (landmarks is not None or parsed_landmarks is not None):
        check_scale(pl, landmarks or parsed_landmarks, mesh, mm_per_unit, units_given, limits)
    if mesh is not None and order.get("base", section(config, "print")["base"]) != "relief":
        check_face_only(pl, scan_path.name, mesh, mm_per_unit, config)

    wrinkles = None
    if STROKES not in entries:
        pl.error(STROKES, "is missing.", "draw the wrinkle strokes in the annotation page (wrinkleproc annotate).",
                 "missing-strokes")
    else:
        data = read_json(pl, folder, STROKES, "fix the JSON syntax or draw the strokes again (wrinkleproc annotate).")
        if data is not None:
            wrinkles = check_strokes(pl, data, photo_size, config.get("wrinkle_defaults", {}), limits)

    if not ready:
        pl.warn(READY, "is missing: the folder is waiting and will not be processed.",
                "when the folder is complete, mark it ready (wrinkleproc annotate, or write READY last).", "waiting")
    result = CheckResult(cid, folder, ready, pl.problems)
    if result.valid:
        result.customer_data = Customer(
            id=cid, path=folder, ready=ready, photo=photo_path, scan=scan_path, photo_size=photo_size,
            landmarks=landmarks, wrinkles=wrinkles, order=order, mm_per_unit=mm_per_unit,
            warnings=pl.warnings, mesh=mesh if keep_mesh else None,
            scan_colour=None if scan_colour is None else (scan_colour[0] * mm_per_unit,
                                                          np.round(scan_colour[1] * 255).astype(np.uint8), scan_colour[2]),
        )
    return result


def load_customer(folder: str | Path, config: dict | None = None, *, keep_mesh: bool = True) -> Customer:
    """The pipeline's first step: a validated :class:`Customer` or :class:`InputError`."""
    result = check_folder(folder, config, keep_mesh=keep_mesh)
    if not result.valid:
        raise InputError([p for p in result.problems if p.severity == "error"])
    return result.customer_data


# --------------------------------------------------------------------------- CLI


def add_arguments(parser) -> None:
    parser.add_argument("dirs", nargs="+", metavar="DIR", help="customer folder(s)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--config", help="configuration file (default: config/config.yaml)")


def run(args) -> int:
    config = load_config(args.config)
    results = []
    for d in args.dirs:
        try:
            results.append(check_folder(d, config))
        except Exception as exc:  # a bug must not hide the other folders' results
            cid = customer_id(d)
            results.append(CheckResult(cid, Path(d), False, [Problem(
                cid, "", f"internal error while checking ({type(exc).__name__}: {exc}).",
                "report this to the developers with the folder attached.", "internal-error")]))
    if args.json:
        print(json.dumps({"customers": [r.to_json() for r in results],
                          "valid": all(r.valid for r in results)}, indent=2))
    else:
        for r in results:
            for p in r.problems:
                print(p.line(), file=sys.stdout)
            n_err = sum(p.severity == "error" for p in r.problems)
            state = "ready" if r.ready else "waiting, no READY"
            print(f"{r.customer}: {'OK' if r.valid else f'REJECTED ({n_err} problem' + ('s' if n_err != 1 else '') + ')'}"
                  f" [{state}]")
    return 0 if all(r.valid for r in results) else 2
