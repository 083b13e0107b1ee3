"""The wrinkles to carve: ``strokes3d.json`` (the projection stage's output) as typed records.

:class:`Wrinkle3D` is one wrinkle line on the scan with the paper's parameters; missing
parameters come from the configuration's ``wrinkle_defaults`` (config/config.yaml);
the method's rules on them live in :func:`wrinkleproc.shape.parameter_errors`.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wrinkleproc import shape
from wrinkleproc.config import section
from wrinkleproc.errors import InputError, Problem

DEFAULTS = section(None, "wrinkle_defaults")  # config/config.yaml: the one home of the defaults


@dataclass
class Wrinkle3D:
    """One wrinkle line on the scan.

    points   : (n, 3) float64, scan units, drawing order (first point is l' = -L/2)
    depth_mm, width_mm : d0 and w0 in mm on the face; ``mm_per_unit`` converts to scan units
    """

    id: str
    points: np.ndarray
    depth_mm: float = DEFAULTS["depth_mm"]
    width_mm: float = DEFAULTS["width_mm"]
    alpha: float = DEFAULTS["alpha"]
    A: float = DEFAULTS["A"]
    B: float = DEFAULTS["B"]
    bulge: str = DEFAULTS["bulge"]
    profile: str = DEFAULTS["profile"]
    mm_per_unit: float = 1.0

    @property
    def depth(self) -> float:
        """d0 in scan units."""
        return self.depth_mm / self.mm_per_unit

    @property
    def width(self) -> float:
        """w0 in scan units."""
        return self.width_mm / self.mm_per_unit

    def reach_mm(self, k: float = 1.0) -> float:
        """The carving's influence radius at the full width (``shape.influence_radius``, method.md
        §3), in mm on the face times ``k`` (the print scale: mm as printed)."""
        return float(shape.influence_radius(self.width_mm * k, self.width_mm * k, self.alpha))

    @classmethod
    def from_json(cls, d: dict, defaults: dict | None = None, *, mm_per_unit: float = 1.0,
                  customer: str = "", file: str = "strokes3d.json") -> "Wrinkle3D":
        """Build from one ``strokes3d.json`` wrinkle; missing parameters from ``defaults``
        (config ``wrinkle_defaults``).  Raises InputError naming the wrinkle and the fix."""
        dflt = section({"wrinkle_defaults": defaults or {}}, "wrinkle_defaults")
        wid = str(d.get("id", "?"))

        def bad(msg: str, fix: str, code: str = "bad-wrinkle") -> InputError:
            return InputError(Problem(customer, file, f"wrinkle {wid!r}: {msg}", fix, code))

        try:
            pts = np.asarray(d["points3d"], dtype=np.float64)
        except KeyError:
            raise bad("has no points3d.", "re-run the projection stage (wrinkleproc align).") from None
        except (TypeError, ValueError):
            raise bad("points3d is not a list of [x, y, z].", "re-run the projection stage.") from None
        if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
            raise bad("points3d is not a list of finite [x, y, z].", "re-run the projection stage.")
        if len(pts) >= 2:
            keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 0]
            pts = pts[keep]
        if len(pts) < 2:
            raise bad("has fewer than two distinct points.", "redraw the stroke longer, or delete it.")
        vals = {}
        for key in ("depth_mm", "width_mm", "alpha", "A", "B"):
            v = d.get(key, dflt[key])
            try:
                vals[key] = float(v)
            except (TypeError, ValueError):
                raise bad(f"{key} = {v!r} is not a number.", f"set {key} to a number.") from None
            if not math.isfinite(vals[key]):
                raise bad(f"{key} = {v!r} is not finite.", f"set {key} to a number.")
        if vals["depth_mm"] < 0:
            raise bad(f"depth_mm = {vals['depth_mm']} is negative.", "give the depth as a positive number of mm.")
        if vals["width_mm"] <= 0:
            raise bad(f"width_mm = {vals['width_mm']} must be > 0.", "give the width as a positive number of mm.")
        A, B = vals["A"], vals["B"]
        for code, what, fix in shape.parameter_errors(vals["alpha"], A, B):
            raise bad(what, fix, code)
        bulge = d.get("bulge", dflt["bulge"])
        if bulge not in shape.BULGES:
            raise bad(f"bulge = {bulge!r} is not one of {', '.join(shape.BULGES)}.", "use both, left or right.")
        profile = d.get("profile", dflt["profile"])
        if profile not in shape.PROFILES:
            raise bad(f"profile = {profile!r} is not one of {', '.join(shape.PROFILES)}.", "use paper or balanced.")
        return cls(wid, pts, vals["depth_mm"], vals["width_mm"], vals["alpha"], A, B, bulge, profile,
                   float(mm_per_unit))


def load_strokes3d(path_or_dict, defaults: dict | None = None, *, customer: str = "") -> list[Wrinkle3D]:
    """Read ``strokes3d.json`` (a path or the parsed dict) into wrinkles.

    ``defaults`` are config ``wrinkle_defaults`` (loaded from the configuration when None).
    Unknown keys (``view_dir``, ``normals3d``, ``source``, ...) are ignored.
    """
    file = "strokes3d.json"
    if isinstance(path_or_dict, (str, os.PathLike)):
        p = Path(path_or_dict)
        file = p.name
        customer = customer or p.parent.name
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError(Problem(customer, file, "the 3D wrinkle file does not exist.",
                                     "run the projection stage (wrinkleproc align) first.", "missing-file")) from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(Problem(customer, file, f"is not valid JSON ({exc}).",
                                     "re-run the projection stage to rewrite it.", "bad-json")) from None
    else:
        data = path_or_dict
    defaults = section({"wrinkle_defaults": defaults or {}}, "wrinkle_defaults")
    if not isinstance(data, dict) or not isinstance(data.get("wrinkles"), list):
        raise InputError(Problem(customer, file, "has no 'wrinkles' list.",
                                 "re-run the projection stage to rewrite it.", "bad-strokes3d"))
    mpu = data.get("mm_per_unit", 1.0)
    try:
        mpu = float(mpu)
    except (TypeError, ValueError):
        mpu = float("nan")
    if not (math.isfinite(mpu) and mpu > 0):
        raise InputError(Problem(customer, file, f"mm_per_unit = {data.get('mm_per_unit')!r} is not a positive number.",
                                 "remove it (scan in mm) or give the scan's mm per unit.", "bad-units"))
    units = data.get("units", "mm")
    if units != "mm":
        raise InputError(Problem(customer, file, f"units = {units!r}; depths and widths must be given in mm.",
                                 "write the wrinkle parameters in mm and set units to 'mm'.", "bad-units"))
    out = []
    seen = set()
    for i, d in enumerate(data["wrinkles"]):
        if not isinstance(d, dict):
            raise InputError(Problem(customer, file, f"wrinkle #{i} is not an object.",
                                     "re-run the projection stage.", "bad-wrinkle"))
        d = dict(d)
        d.setdefault("id", f"w{i}")
        w = Wrinkle3D.from_json(d, defaults, mm_per_unit=mpu, customer=customer, file=file)
        if w.id in seen:
            w.id = f"{w.id}#{i}"
        seen.add(w.id)
        out.append(w)
    return out
