"""Per-customer quality report: ``report.html`` (screen) and ``report.pdf`` (A4) from the
``summary.json`` document and the images :mod:`wrinkleproc.previews` rendered (the PDF embeds
the same PNG bytes, no re-encoding).
"""

from __future__ import annotations

import functools
import hashlib
import html
import io
import struct
from pathlib import Path

import matplotlib
from reportlab import rl_config
from reportlab.lib import colors
from reportlab.lib.pagesizes import A4
from reportlab.lib.styles import getSampleStyleSheet
from reportlab.lib.units import mm
from reportlab.lib.fonts import addMapping
from reportlab.pdfbase import pdfmetrics
from reportlab.pdfbase.pdfdoc import PDFDictionary, PDFImageXObject, PDFName, PDFStream
from reportlab.pdfbase.ttfonts import TTFont
from reportlab.platypus import Image, Paragraph, SimpleDocTemplate, Spacer, Table, TableStyle

from wrinkleproc.fileio import write_bytes, write_text

STATUS_COLOURS = {"ok": "#1e8e3e", "warn": "#e37400", "rejected": "#c5221f", "unprintable": "#a142f4",
                  "error": "#5f6368", "waiting": "#1a73e8"}
STATUS_TEXT = {"ok": "Ready to print", "warn": "Ready to print, with warnings", "rejected": "Rejected: input needs fixing",
               "unprintable": "Unprintable: fails the printer's checks", "error": "Internal error",
               "waiting": "Waiting (no READY)"}


# --------------------------------------------------------------------------- documents


def _e(x) -> str:
    return html.escape(str(x))


def _num(v, nd=3):
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{nd}g}"
    if isinstance(v, (list, tuple)):
        return " × ".join(_num(x, nd) for x in v)
    if isinstance(v, dict):
        return ", ".join(f"{k.replace('_mm', '')} {_num(x, nd)}" for k, x in v.items())
    return str(v)


def render_html(summary: dict, images: dict) -> str:
    st = summary["status"]
    col = STATUS_COLOURS.get(st, "#333")
    parts = [f"""<!doctype html><html lang="en"><head><meta charset="utf-8">
<title>{_e(summary['customer'])}: {_e(st)}</title>
<style>
body{{font:14px/1.45 system-ui,sans-serif;margin:24px auto;max-width:1100px;color:#202124;padding:0 16px}}
.banner{{background:{col};color:#fff;padding:14px 18px;border-radius:8px}}
.banner h1{{margin:0;font-size:22px}} table{{border-collapse:collapse;margin:8px 0 18px}}
td,th{{border:1px solid #dadce0;padding:4px 8px;text-align:left;font-size:13px}} th{{background:#f1f3f4}}
.pass{{color:#1e8e3e;font-weight:600}} .warn{{color:#e37400;font-weight:600}} .fail{{color:#c5221f;font-weight:600}}
img{{max-width:100%;border:1px solid #e0e0e0;border-radius:4px}} .grid{{display:flex;flex-wrap:wrap;gap:10px}}
.grid figure{{margin:0;flex:1 1 240px}} figcaption{{font-size:12px;color:#5f6368}}
@media print{{body{{margin:0;max-width:none}} .noprint{{display:none}} h2{{break-before:auto}} figure{{break-inside:avoid}}}}
</style></head><body>
<div class="banner"><h1>{_e(summary['customer'])} — {_e(STATUS_TEXT.get(st, st))}</h1>
<div>printer: {_e(summary.get('printer') or '—')} · order: {_e(_order_text(summary))}</div></div>"""]
    changed = (summary.get("print_prep") or {}).get("changed")
    if changed:
        parts.append(f"<p class='changed'><b>{_e(changed)}</b></p>")
    if summary.get("reasons"):
        parts.append("<h2>What needs attention</h2><ul>" + "".join(f"<li>{_e(r)}</li>" for r in summary["reasons"])
                     + "</ul>")
    if summary.get("warnings"):
        parts.append("<h3>Warnings</h3><ul>" + "".join(f"<li>{_e(r)}</li>" for r in summary["warnings"]) + "</ul>")
    links = [f'<a href="{_e(n)}">{_e(n)}</a>' for n in ("figurine.stl", "report.pdf", "summary.json", "carved.ply")
             if n in summary.get("outputs", {}) or n in ("report.pdf", "summary.json")]
    parts.append(f'<p class="noprint">Files: {" · ".join(links)}</p>')
    al = summary.get("alignment")
    if al:
        parts.append(f"""<h2>Alignment</h2><p>method <b>{_e(al['method'])}</b> ({_e(al.get('reason') or '')}); landmark
RMS {_num(al['rms_px'])} px = {_num(al['rms_pct_eye'])} % of the eye distance; largest residuals:
{_e(', '.join(f'{n} {v:.1f} px' for n, v in al.get('worst', [])))}</p>""")
        src = (al.get("landmarks") or {}).get("source")
        if src:
            parts.append("<p>Landmarks (" + _e(al["landmarks"].get("mode", "")) + "): " + _e(", ".join(
                f"{n} {src['photo'].get(n, '?')}/{src['scan'].get(n, '?')}" for n in src.get("photo", {})))
                + " (photo/scan source: operator = landmarks.json, auto = landmarks.auto.json)</p>")
    if "overlay" in images:
        parts.append(f'<figure><img src="{images["overlay"]}" style="max-width:560px" alt="photo overlay">'
                     '<figcaption>Photo with the operator\'s landmarks (green circles), automatic landmarks (orange '
                     'diamonds), reprojected scan landmarks (red), residuals, '
                     'strokes and the scan outline.</figcaption></figure>')
    views = [(k, v) for k, v in images.items() if k.startswith(("front_", "three_quarter_"))]
    if views:
        parts.append("<h2>Previews (raking light)</h2><div class='grid'>" + "".join(
            f"<figure><img src='{v}' alt='{k}'><figcaption>{_e(k.replace('_', ' '))}</figcaption></figure>"
            for k, v in sorted(views, key=lambda kv: (not kv[0].startswith("front"), kv[0].endswith("after"))))
            + "</div>")
    col = summary.get("colour")
    if col:
        parts.append(f"<h2>Colour ({_e(col.get('file'))})</h2><p>{_e(colour_sentence(col))}</p><div class='grid'>" + "".join(
            f"<figure><img src='{images[k]}' alt='{k}'><figcaption>{_e(cap)}</figcaption></figure>"
            for k, cap in (("colour_front", "colour, front"), ("colour_three_quarter", "colour, three-quarter"),
                           ("colour_printed_front", f"as {summary.get('printer')} prints it (gamut), front"),
                           ("colour_printed_three_quarter", "as printed, three-quarter")) if k in images) + "</div>")
    if summary.get("wrinkles"):
        rows = "".join(
            f"<tr><td>{_e(w['id'])}</td><td>{_num(w['length_mm'])}</td><td>{_num(w['depth_mm'])}</td>"
            f"<td>{_num(w['width_mm'])}</td><td>{_num(w.get('gain'), 2)}</td>"
            f"<td>{_num(w['printed_depth_mm'])}</td><td>{_num(w['printed_width_mm'])}</td>"
            f"<td>{_num(w.get('section_measured_depth_mm'))}</td><td>{_num(w.get('net_volume_mm3'))}</td>"
            f"<td class='{'pass' if w['visible'] else 'warn'}'>{'yes' if w['visible'] else 'NO'}</td></tr>"
            for w in summary["wrinkles"])
        parts.append("<h2>Wrinkles</h2><table><tr><th>id</th><th>length mm</th><th>depth mm</th><th>width mm</th>"
                     "<th>gain</th><th>printed depth mm</th><th>printed width mm</th><th>measured depth mm (STL)</th>"
                     "<th>net volume mm³ (face)</th><th>visible</th></tr>" + rows + "</table>")
        figs = []
        for w in summary["wrinkles"]:
            c, s = images.get(f"closeup_{w['id']}"), images.get(f"section_{w['id']}")
            if c or s:
                figs.append("<figure>" + (f"<img src='{c}' alt='close-up'>" if c else "")
                            + (f"<img src='{s}' alt='section'>" if s else "")
                            + f"<figcaption>{_e(w['id'])}: close-up and cross-section</figcaption></figure>")
        if figs:
            parts.append("<div class='grid'>" + "".join(figs) + "</div>")
    if summary.get("suggestions") is not None and "suggestions" in images:
        rows = "".join(f"<tr><td>{_e(w['id'])}</td><td>{_e(w.get('region') or '')}</td><td>{_num(w.get('confidence'), 2)}"
                       f"</td><td>{_num(w.get('depth_mm'), 2)}</td><td>{_num(w.get('width_mm'), 2)}</td>"
                       f"<td>{_num(w.get('A'), 2)}</td><td>{_num(w.get('B'), 2)}</td></tr>" for w in summary["suggestions"])
        parts.append("<h2>Suggested strokes (from the photo)</h2><p>Lines a ridge filter found on the photo, for the "
                     "operator to accept or reject in the annotation page (<code>wrinkleproc suggest DIR</code>); "
                     "they are not carved. Coloured by confidence; the drawn strokes in white.</p>"
                     f"<figure><img src='{images['suggestions']}' style='max-width:560px' alt='suggestions'></figure>"
                     "<table><tr><th>id</th><th>region</th><th>confidence</th><th>depth mm</th><th>width mm</th>"
                     "<th>A</th><th>B</th></tr>" + rows + "</table>")
    if summary.get("checks"):
        rows = "".join(f"<tr><td>{_e(c['name'])}</td><td class='{_e(c['status'])}'>{_e(c['status'])}</td>"
                       f"<td>{_e(_num(c['value']))}</td><td>{_e(_num(c['limit']))}</td><td>{_e(c['message'])}</td></tr>"
                       for c in summary["checks"])
        parts.append(f"<h2>Printability ({_e(summary.get('printer'))}): {_e(summary.get('verdict'))}</h2>"
                     "<table><tr><th>check</th><th>status</th><th>value</th><th>limit</th><th></th></tr>"
                     + rows + "</table>")
    heat = [(k, v) for k, v in images.items() if k.startswith("thickness")]
    if heat:
        th = (summary.get("print_prep") or {}).get("thicken") or {}
        note = (f" Before thickening (first) and after: {th['thickened_area_mm2']:.0f} mm² of wall replaced, "
                f"+{th['added_volume_mm3']:.0f} mm³." if th.get("changed") else "")
        parts.append("<h3>Wall thickness</h3><p>red: below the printer's minimum wall; orange: below 1.25×; "
                     "yellow: below 2×; grey: thicker (before thickening: or not measured)." + _e(note)
                     + "</p><div class='grid'>" + "".join(
                         f"<figure><img src='{v}' alt='{k}'><figcaption>{_e(k.replace('_', ' '))}</figcaption></figure>"
                         for k, v in sorted(heat, key=lambda kv: "before" not in kv[0])) + "</div>")
    if summary.get("mesh"):
        m = summary["mesh"]
        parts.append(f"<h2>Mesh</h2><p>{m['triangles']:,} triangles, watertight: {_num(m['watertight'])}, volume "
                     f"{m['volume_mm3']:.0f} mm³, size {_num(m['bbox_mm'])} mm</p>")
    parts.append("<h2>Timings and versions</h2><table>" + "".join(
        f"<tr><td>{_e(k)}</td><td>{v:.2f} s</td></tr>" for k, v in summary.get("timings_s", {}).items())
        + "</table><p style='font-size:12px;color:#5f6368'>" + _e(", ".join(
            f"{k} {v}" for k, v in summary.get("versions", {}).items() if v)) + "</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _order_text(summary: dict) -> str:
    o = summary.get("order") or {}
    bits = []
    if o.get("height_mm"):
        bits.append(f"height {o['height_mm']:g} mm")
    if o.get("scale"):
        bits.append(f"scale {o['scale']:g}")
    if o.get("base"):
        bits.append(f"base {o['base']}")
    if o.get("reference"):
        bits.append(f"ref {o['reference']}")
    return ", ".join(bits) or "—"


def png_size(png: bytes) -> tuple[int, int, bool]:
    """(width, height, embeddable) of PNG bytes; embeddable: 8-bit RGB, not interlaced, the
    kind :class:`PngFlowable` puts into a PDF as it is."""
    if png[:8] != b"\x89PNG\r\n\x1a\n" or png[12:16] != b"IHDR":
        raise ValueError("not a PNG file")
    w, h, depth, kind, _, _, interlace = struct.unpack(">IIBBBBB", png[16:29])
    return w, h, depth == 8 and kind == 2 and interlace == 0


def _png_idat(png: bytes) -> bytes:
    """The PNG's zlib stream (its IDAT chunks joined)."""
    parts, i = [], 8
    while i < len(png):
        n, kind = struct.unpack(">I4s", png[i:i + 8])
        if kind == b"IDAT":
            parts.append(png[i + 8:i + 8 + n])
        elif kind == b"IEND":
            break
        i += 12 + n
    return b"".join(parts)


class _PngXObject(PDFImageXObject):
    """An image XObject holding a PNG's zlib stream as it is: PDF's FlateDecode with the PNG
    predictors (DecodeParms /Predictor 15) undoes PNG's scanline filters, so the pixels
    are exactly the PNG's and nothing is decoded or compressed again."""

    def __init__(self, name: str, png: bytes):
        self.name = name
        self.width, self.height, _ = png_size(png)
        self.bitsPerComponent, self.colorSpace, self.mask = 8, "DeviceRGB", None
        self._filters = ("FlateDecode",)
        self.streamContent = _png_idat(png)

    def format(self, document):
        S = PDFStream(content=self.streamContent)
        d = S.dictionary
        d["Type"], d["Subtype"] = PDFName("XObject"), PDFName("Image")
        d["Width"], d["Height"], d["BitsPerComponent"] = self.width, self.height, 8
        d["ColorSpace"], d["Filter"] = PDFName("DeviceRGB"), PDFName("FlateDecode")  # one filter: DecodeParms a dictionary
        d["DecodeParms"] = PDFDictionary({"Predictor": 15, "Colors": 3, "BitsPerComponent": 8, "Columns": self.width})
        d["Length"] = len(self.streamContent)
        return S.format(document)


class PngFlowable(Image):
    """reportlab's ``Image`` (same size and placement) drawing an 8-bit RGB PNG embedded as
    it is (:class:`_PngXObject`; registered as ``Canvas.drawImage`` does, once per image)."""

    def __init__(self, png: bytes, width: float, height: float):
        super().__init__(io.BytesIO(png), width=width, height=height)
        self.png = png

    def draw(self):
        canv = self.canv
        name = hashlib.sha1(self.png).hexdigest()
        reg = canv._doc.getXObjectName(name)
        if canv._doc.idToObject.get(reg) is None:
            obj = _PngXObject(name, self.png)
            canv._setXObjects(obj)
            canv._doc.Reference(obj, reg)
            canv._doc.addForm(name, obj)
        canv._currentPageHasImages = 1
        canv.saveState()
        canv.translate(getattr(self, "_offs_x", 0), getattr(self, "_offs_y", 0))
        canv.scale(self.drawWidth, self.drawHeight)
        canv._code.append(f"/{reg} Do")
        canv.restoreState()
        canv._formsinuse.append(name)


@functools.lru_cache(maxsize=1)
def _pdf_font() -> tuple[str, str]:
    """(regular, bold) font names for the PDF's text: DejaVu Sans, the TrueType font
    matplotlib ships (embedded, only the glyphs used), so that what the summary says prints
    as it is (the base-14 Helvetica has no Δ, ≥ or →: "ΔE00" came out " E00"); Helvetica
    where that font is missing."""
    ttf = Path(matplotlib.get_data_path()) / "fonts" / "ttf"
    regular, bold = ttf / "DejaVuSans.ttf", ttf / "DejaVuSans-Bold.ttf"
    if not (regular.is_file() and bold.is_file()):
        return "Helvetica", "Helvetica-Bold"
    pdfmetrics.registerFont(TTFont("DejaVuSans", str(regular)))
    pdfmetrics.registerFont(TTFont("DejaVuSans-Bold", str(bold)))
    for italic in (0, 1):  # <b> (and <i>, upright) inside a paragraph
        addMapping("DejaVuSans", 0, italic, "DejaVuSans")
        addMapping("DejaVuSans", 1, italic, "DejaVuSans-Bold")
    return "DejaVuSans", "DejaVuSans-Bold"


def render_pdf(summary: dict, images: dict, out_dir: Path) -> bytes:
    """A4 PDF of the same content (reportlab)."""

    buf = io.BytesIO()
    doc = SimpleDocTemplate(buf, pagesize=A4, leftMargin=14 * mm, rightMargin=14 * mm, topMargin=12 * mm,
                            bottomMargin=12 * mm, title=f"{summary['customer']} report")
    font, bold = _pdf_font()
    ss = getSampleStyleSheet()
    ss["BodyText"].fontName = font
    ss["Heading3"].fontName, ss["Heading3"].keepWithNext = bold, 1  # a heading on its section's page
    small = ss["BodyText"].clone("small", fontSize=8, leading=10)
    cell = ss["BodyText"].clone("cell", fontSize=7, leading=8.5)  # a table cell's own text size, wrapped
    st = summary["status"]
    col = colors.HexColor(STATUS_COLOURS.get(st, "#333333"))
    story = []
    banner = Table([[Paragraph(f"<font color='white' size='15'><b>{_e(summary['customer'])} — "
                               f"{_e(STATUS_TEXT.get(st, st))}</b></font><br/><font color='white' size='9'>printer: "
                               f"{_e(summary.get('printer') or '—')} · {_e(_order_text(summary))}</font>", ss["BodyText"])]],
                   colWidths=[182 * mm])
    banner.setStyle(TableStyle([("BACKGROUND", (0, 0), (-1, -1), col), ("TOPPADDING", (0, 0), (-1, -1), 8),
                                ("BOTTOMPADDING", (0, 0), (-1, -1), 8)]))
    story += [banner, Spacer(1, 4 * mm)]
    changed = (summary.get("print_prep") or {}).get("changed")
    if changed:
        story += [Paragraph(f"<b>{_e(changed)}</b>", ss["BodyText"]), Spacer(1, 2 * mm)]
    for r in summary.get("reasons", []):
        story.append(Paragraph("• " + _e(r), ss["BodyText"]))
    for r in summary.get("warnings", []):
        story.append(Paragraph("! " + _e(r), small))

    def img(key, width_mm):
        """The preview's PNG bytes as they are (:class:`PngFlowable`: no decoding, no
        compressing again); a PNG the PDF cannot take as it is (alpha, palette) via reportlab."""
        if key not in images:
            return None
        path = out_dir / images[key]
        png = path.read_bytes()
        w, h, raw = png_size(png)
        if raw:
            return PngFlowable(png, width_mm * mm, width_mm * mm * h / w)
        return Image(str(path), width=width_mm * mm, height=width_mm * mm * h / w)

    al = summary.get("alignment")
    if al:
        story += [Spacer(1, 3 * mm), Paragraph("<b>Alignment</b>", ss["Heading3"]),
                  Paragraph(f"{_e(al['method'])} ({_e(al.get('reason') or '')}); RMS {_num(al['rms_px'])} px = "
                            f"{_num(al['rms_pct_eye'])} % of the eye distance", small)]
    row = [x for x in (img("overlay", 60), img("front_before", 42), img("front_after", 42), img("three_quarter_after", 42))
           if x]
    if row:
        story.append(Table([row]))
    col = summary.get("colour")
    if col:
        story += [Paragraph(f"<b>Colour</b> ({_e(col.get('file'))})", ss["Heading3"]), Paragraph(_e(colour_sentence(col)), small)]
        crow = [x for x in (img("colour_front", 42), img("colour_three_quarter", 42), img("colour_printed_front", 42),
                            img("colour_printed_three_quarter", 42)) if x]
        if crow:
            story.append(Table([crow]))
    if summary.get("wrinkles"):
        story.append(Paragraph("<b>Wrinkles</b>", ss["Heading3"]))
        data = [["id", "length", "depth", "width", "gain", "printed depth", "printed width", "measured (STL)", "visible"]]
        for w in summary["wrinkles"]:
            data.append([w["id"], _num(w["length_mm"]), _num(w["depth_mm"]), _num(w["width_mm"]), _num(w.get("gain"), 2),
                         _num(w["printed_depth_mm"]), _num(w["printed_width_mm"]),
                         _num(w.get("section_measured_depth_mm")), "yes" if w["visible"] else "NO"])
        t = Table(data, repeatRows=1)
        t.setStyle(TableStyle([("GRID", (0, 0), (-1, -1), 0.3, colors.grey), ("FONTSIZE", (0, 0), (-1, -1), 7),
                               ("FONTNAME", (0, 0), (-1, -1), font),
                               ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#f1f3f4"))]))
        story.append(t)
        pics = []
        for w in summary["wrinkles"]:
            for key in (f"closeup_{w['id']}", f"section_{w['id']}"):
                x = img(key, 43)
                if x:
                    pics.append(x)
        for i in range(0, len(pics), 4):
            story.append(Table([pics[i:i + 4]]))
    if summary.get("checks"):
        story.append(Paragraph(f"<b>Printability ({_e(summary.get('printer'))}): {_e(summary.get('verdict'))}</b>",
                               ss["Heading3"]))
        data = [["check", "status", "value", "limit", "note"]]
        for c in summary["checks"]:
            # value and limit wrap in their columns (a wrinkle's "depth 0.345, width 0.552" ran into the next)
            data.append([c["name"], c["status"], Paragraph(_e(_num(c["value"])), cell),
                         Paragraph(_e(_num(c["limit"])), cell), Paragraph(_e(c["message"]), small)])
        t = Table(data, colWidths=[40 * mm, 14 * mm, 24 * mm, 20 * mm, 84 * mm], repeatRows=1)
        style = [("GRID", (0, 0), (-1, -1), 0.3, colors.grey), ("FONTSIZE", (0, 0), (-1, -1), 7),
                 ("FONTNAME", (0, 0), (-1, -1), font), ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#f1f3f4"))]
        for i, c in enumerate(summary["checks"], start=1):
            style.append(("TEXTCOLOR", (1, i), (1, i), colors.HexColor(
                {"pass": "#1e8e3e", "warn": "#e37400", "fail": "#c5221f"}.get(c["status"], "#000000"))))
        t.setStyle(TableStyle(style))
        story.append(t)
        heat = [x for x in (img("thickness_before_front", 42), img("thickness_before_back", 42),
                            img("thickness_front", 42), img("thickness_back", 42)) if x]
        if heat:
            if len(heat) == 4:
                story.append(Paragraph("Wall thickness before thickening (left two) and after (right two).", small))
            story.append(Table([heat]))
    if summary.get("suggestions") is not None and "suggestions" in images:
        story.append(Paragraph(f"<b>Suggested strokes</b> ({len(summary['suggestions'])}, not carved; review in the "
                               "annotation page)", ss["Heading3"]))
        x = img("suggestions", 80)
        if x:
            story.append(x)
    story.append(Paragraph("Timings: " + _e(", ".join(f"{k} {v:.1f} s" for k, v in summary.get("timings_s", {}).items())),
                           small))
    story.append(Paragraph("Versions: " + _e(", ".join(f"{k} {v}" for k, v in summary.get("versions", {}).items() if v)),
                           small))
    use_a85, rl_config.useA85 = rl_config.useA85, 0  # binary streams: ASCII85 only makes the file larger and slower
    try:
        doc.build(story)
    finally:
        rl_config.useA85 = use_a85
    return buf.getvalue()


def colour_sentence(col: dict) -> str:
    """One line on where the colour came from (summary["colour"])."""
    sh = col.get("shares") or {}
    parts = [f"{100 * sh.get(k, 0):.0f} % {name}" for k, name in (
        ("scan", f"from the scan's {col.get('scan_colour') or 'colour'}"), ("photo", "from the photo"),
        ("fill", "skin-tone fill"), ("base", "plinth")) if sh.get(k)]
    text = "Surface coloured " + ", ".join(parts) + "."
    de = col.get("photo_vs_scan_delta_e")
    if de:
        text += (f" The photo agrees with the scan's colour to a median ΔE00 of {de['median_balanced']:.1f} after "
                 f"its exposure / white balance ({de['median_raw']:.1f} raw).")
    if col.get("shaded_wrinkles"):
        text += " Shaded into the colour (too fine to carve): " + ", ".join(col["shaded_wrinkles"]) + "."
    return text


def write_documents(out_dir: Path, summary: dict) -> None:
    """report.html and report.pdf from the summary document (read only; images are the
    summary's "images", relative to ``out_dir``)."""
    out_dir = Path(out_dir)
    images = summary.get("images") or {}
    write_text(out_dir / "report.html", render_html(summary, images))
    write_bytes(out_dir / "report.pdf", render_pdf(summary, images, out_dir))
