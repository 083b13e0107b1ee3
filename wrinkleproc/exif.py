"""The photo's focal length from its EXIF block (camera metadata), in pixels of the photo
as delivered (resized since capture or not).  exifread reads it; PIL is the fallback."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import exifread
import numpy as np
from PIL import ExifTags, Image

from wrinkleproc import folder


def exif_focal_px(photo_path: str | Path, image_size: tuple[int, int] | None = None) -> float | None:
    """Focal length in px from the photo's EXIF, or None.

    Uses FocalLength with FocalPlaneX/YResolution (exact sensor pixel pitch) when present,
    otherwise FocalLengthIn35mmFilm scaled by the image diagonal (a 35 mm frame's diagonal
    is 43.27 mm).  ``image_size`` (w, h) defaults to the image's own size.
    """
    tags = _read_exif(photo_path)
    if not tags:
        return None
    if image_size is None:
        image_size = folder.photo_size(photo_path)
    w, h = image_size

    def num(key):
        v = tags.get(key)
        if v is None:
            return None
        try:
            v = getattr(v, "values", v)
            while isinstance(v, (list, tuple)):  # exifread nests values in lists (and tuples)
                v = v[0]
            if hasattr(v, "num") and hasattr(v, "den"):
                return float(v.num) / float(v.den) if float(v.den) else None
            return float(v)
        except (TypeError, ValueError, ZeroDivisionError):
            return None

    f_mm = num("FocalLength")
    xres = num("FocalPlaneXResolution")
    unit = num("FocalPlaneResolutionUnit")
    px_w = num("ExifImageWidth")
    if f_mm and xres and unit in (2, 3, 4, 5):
        per_mm = {2: 1 / 25.4, 3: 0.1, 4: 1.0, 5: 1e3}[int(unit)]  # pixels per unit -> per mm (5 = um)
        f = f_mm * xres * per_mm
        px_h = num("ExifImageHeight") or num("ExifImageLength")  # exifread's name / PIL's name
        if px_w and px_w > 0:
            f *= max(w, h) / max(px_w, px_h or 0)  # photo resized since capture
        if f > 0:
            return float(f)
    f35 = num("FocalLengthIn35mmFilm")
    if f35 and f35 > 0:
        return float(f35 * np.hypot(w, h) / 43.27)
    return None


def _read_exif(photo_path) -> dict:
    """EXIF tags by plain name (exifread, PIL as fallback)."""
    out: dict[str, Any] = {}
    try:
        logging.getLogger("exifread").setLevel(logging.ERROR)  # "no EXIF" is not news
        with open(photo_path, "rb") as fh:
            tags = exifread.process_file(fh, details=False)
        for k, v in tags.items():
            out[k.split(" ", 1)[-1]] = v
        if out:
            return out
    except Exception:  # noqa: BLE001 - a broken EXIF block only means "no focal length"
        pass
    try:
        with Image.open(photo_path) as im:
            exif = im.getexif()
            sub = exif.get_ifd(ExifTags.IFD.Exif)
        for k, v in list(exif.items()) + list(sub.items()):
            out[ExifTags.TAGS.get(k, str(k))] = v
    except Exception:  # noqa: BLE001
        pass
    return out
