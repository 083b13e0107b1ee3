"""Per-customer quality report: previews, plots, ``report.html`` (screen) and ``report.pdf`` (A4).

Previews are ray-cast headless (:mod:`wrinkleproc.render`) in print coordinates (z up, the
face looking towards -y): front and three-quarter views before and after carving under a
raking light, a close-up of each wrinkle lit across it, a thin-wall heat map, and per
wrinkle a cross-section plot of the analytic profile against the one measured on the
final STL.
"""

from __future__ import annotations

import hashlib
import html
import io
import os
import struct
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: before pyplot is imported
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np
import trimesh
from reportlab import rl_config
from reportlab.lib import colors
from reportlab.lib.pagesizes import A4
from reportlab.lib.styles import getSampleStyleSheet
from reportlab.lib.units import mm
from reportlab.pdfbase.pdfdoc import PDFDictionary, PDFImageXObject, PDFName, PDFStream
from reportlab.platypus import Image, Paragraph, SimpleDocTemplate, Spacer, Table, TableStyle

from wrinkleproc.camera import look_at
from wrinkleproc.colour import apply_gamut
from wrinkleproc.config import section
from wrinkleproc.fileio import write_bytes, write_text
from wrinkleproc.inspect import MIN_WALL
from wrinkleproc.layout import apply_transform
from wrinkleproc.meshops import closest_point_near
from wrinkleproc.render import PNG_COMPRESS_LEVEL, cast, first_hits, intersector, png_bytes, shade, vertex_colour_fn
from wrinkleproc.shape import cross_section, depth_attenuation, width_attenuation

STATUS_COLOURS = {"ok": "#1e8e3e", "warn": "#e37400", "rejected": "#c5221f", "unprintable": "#a142f4",
                  "error": "#5f6368", "waiting": "#1a73e8"}
STATUS_TEXT = {"ok": "Ready to print", "warn": "Ready to print, with warnings", "rejected": "Rejected: input needs fixing",
               "unprintable": "Unprintable: fails the printer's checks", "error": "Internal error",
               "waiting": "Waiting (no READY)"}


# --------------------------------------------------------------------------- geometry helpers


def _view(mesh: trimesh.Trimesh, yaw_deg: float, w: int, h: int, pitch_deg: float = 8.0, margin: float = 1.06):
    """Camera orbiting a part in print coordinates (z up, face towards -y), framing it tightly."""
    lo, hi = mesh.bounds
    c = 0.5 * (lo + hi)
    ext = hi - lo
    size = float(ext.max())
    a, b = np.radians(yaw_deg), np.radians(pitch_deg)
    d = np.array([np.sin(a) * np.cos(b), -np.cos(a) * np.cos(b), np.sin(b)])
    dist = 4.0 * size
    across = float(np.hypot(ext[0], ext[1]))  # any yaw
    f = min(w / (margin * across / dist), h / (margin * (ext[2] + 0.15 * across) / dist))
    return look_at(c + dist * d, c, [0, 0, 1], f, w, h)


def _closeup(mesh, centre, normal, tangent, length, w=420, h=280):
    n = normal / np.linalg.norm(normal)
    up = np.cross(n, tangent)
    up /= np.linalg.norm(up)
    dist = max(8.0 * length, 40.0)
    f = 0.75 * w * dist / max(length, 1e-3)
    cam = look_at(centre + dist * n, centre, up, f, w, h)
    # raking light across the wrinkle: grazing along +-up (perpendicular to the tangent)
    rake = np.cos(np.radians(78)) * n + np.sin(np.radians(78)) * up
    key = 0.85 * n + 0.5 * up
    return cam, rake, key


def _polyline_point(points: np.ndarray, frac: float):
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.r_[0, np.cumsum(seg)]
    t = frac * s[-1]
    c = np.array([np.interp(t, s, points[:, i]) for i in range(3)])
    dt = 0.01 * s[-1]
    t0 = np.array([np.interp(t - dt, s, points[:, i]) for i in range(3)])
    t1 = np.array([np.interp(t + dt, s, points[:, i]) for i in range(3)])
    tan = t1 - t0
    return c, tan / np.linalg.norm(tan), float(s[-1])


def cross_section_data(printed, reference, wrinkle, M, scale, rmi_p=None, rmi_r=None, face=None):
    """Analytic vs measured cross-section of one wrinkle at its deepest section (print mm);
    ``face``: the wrinkle as measured on the face (before the relief gain), whose profile
    at print scale is returned too (``face_mm``)."""

    P = apply_transform(wrinkle.points, M)
    frac = 0.5 * (wrinkle.A + wrinkle.B) / 100.0
    c, t, L = _polyline_point(P, frac)
    lp = (frac - 0.5) * L
    W = float(width_attenuation(np.array([lp]), L, wrinkle.width_mm * scale, wrinkle.A, wrinkle.B)[0])
    D = float(depth_attenuation(np.array([lp]), L, wrinkle.depth_mm * scale, wrinkle.A, wrinkle.B)[0])
    near = closest_point_near(reference.vertices, reference.faces, c, radius=max(2.0 * wrinkle.width_mm * scale, 1.0))
    if near is None:
        raise ValueError(f"wrinkle {wrinkle.id} is not near the reference surface")
    closest, tri = near[0][None], near[1]
    n = reference.face_normals[tri]
    t = t - np.dot(t, n) * n
    t /= np.linalg.norm(t)
    left = -np.cross(t, n)  # viewer's left of the walking direction (side convention)
    offs = np.linspace(-3.0 * W, 3.0 * W, 121)
    h0 = 3.0 * D + 0.5 * W + 0.5
    origins = closest[0] + offs[:, None] * left + n * h0
    dirs = np.tile(-n, (len(offs), 1))
    fp, pp, _ = first_hits(printed, origins, dirs, rmi_p)
    fr, pr, _ = first_hits(reference, origins, dirs, rmi_r)
    meas = np.where((fp >= 0) & (fr >= 0), (pp - closest[0]) @ n - (pr - closest[0]) @ n, np.nan)
    side = np.sign(offs)
    analytic = cross_section(np.abs(offs), W, D, wrinkle.alpha, wrinkle.bulge, wrinkle.profile, side=side)
    face_mm = None
    if face is not None and (face.depth_mm != wrinkle.depth_mm or face.width_mm != wrinkle.width_mm):
        Wf = float(width_attenuation(np.array([lp]), L, face.width_mm * scale, face.A, face.B)[0])
        Df = float(depth_attenuation(np.array([lp]), L, face.depth_mm * scale, face.A, face.B)[0])
        face_mm = cross_section(np.abs(offs), Wf, Df, face.alpha, face.bulge, face.profile, side=side)
    return {"offsets_mm": offs, "analytic_mm": analytic, "measured_mm": meas, "W_mm": W, "D_mm": D,
            "frac": frac, "centre": closest[0], "normal": n, "tangent": t, "face_mm": face_mm}


def _png_bytes_from_fig(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    return buf.getvalue()


class SectionPlot:
    """The cross-section plots of one report, drawn on one figure and one axes: each plot only
    replaces the curves' data, the title and the legend's labels (a new figure per plot, or
    clearing it and adding the axes again, costs more than drawing it: 9 plots, 0.64 s of
    ``clf`` + ``add_subplot`` on a sample)."""

    def __init__(self):
        self.fig = plt.figure(figsize=(4.2, 2.4))
        ax = self.ax = self.fig.add_subplot()
        ax.axhline(0, color="#bbb", lw=0.8)
        self.face, = ax.plot([], [], color="#80868b", lw=1.2, ls="--", label="face at print scale (before gain)")
        self.carved, = ax.plot([], [], color="#1a73e8", lw=1.6)
        self.measured, = ax.plot([], [], color="#c5221f", lw=0, marker=".", ms=3, label="measured on figurine.stl")
        ax.set_xlabel("across the wrinkle, mm (+ = viewer's left)")
        ax.set_ylabel("height, mm")
        ax.tick_params(labelsize=7)
        # fixed margins, not tight_layout + a tight bounding box: each costs a full draw (9 plots: 2.9 -> 1.5 s)
        self.fig.subplots_adjust(left=0.15, right=0.97, bottom=0.19, top=0.89)
        self._legend_for = None

    def draw(self, data: dict, title: str, path: Path) -> None:
        """One cross-section plot into ``path``."""
        ax = self.ax
        x = data["offsets_mm"]
        has_face = data.get("face_mm") is not None
        self.face.set_data(x, data["face_mm"] if has_face else [])
        self.face.set_visible(has_face)
        self.carved.set_data(x, data["analytic_mm"])
        self.carved.set_label("carved, after gain" if has_face else "analytic D(l')·S(l)")
        self.measured.set_data(x, data["measured_mm"])
        if self._legend_for != has_face:  # the legend lists the visible curves
            ax.legend(handles=[h for h in (self.face, self.carved, self.measured) if h.get_visible()],
                      fontsize=7, loc="lower right")
            self._legend_for = has_face
        ax.relim(visible_only=True)
        ax.autoscale_view()
        ax.set_title(title, fontsize=9)
        write_bytes(path, _png_bytes_from_fig(self.fig))

    def close(self) -> None:
        plt.close(self.fig)


def _heat_colours(thickness: np.ndarray, limit: float) -> np.ndarray:
    t = np.nan_to_num(thickness, nan=np.inf)
    col = np.tile([0.80, 0.80, 0.80], (len(t), 1))
    col[t < 2 * limit] = [0.98, 0.80, 0.25]
    col[t < 1.25 * limit] = [0.95, 0.50, 0.15]
    col[t < limit] = [0.85, 0.10, 0.10]
    return col


@dataclass
class ReportImages:
    """What :func:`write_previews` made: image keys -> paths relative to the result folder,
    and per wrinkle the cross-section measured on the final STL (summary.json "sections")."""

    images: dict = field(default_factory=dict)
    sections: dict = field(default_factory=dict)


def write_previews(out_dir: Path, run) -> ReportImages:
    """Render the previews of a run (``pipeline.CustomerRun``, read only) into
    ``out_dir/previews``: :class:`Previews` started and finished at once."""
    return Previews(out_dir, run).finish(run)


class Previews:
    """The previews of a run in two steps, so that their ray casts can run while the
    inspection's child process works (the pipeline starts them once the final mesh and its
    colour exist, :meth:`finish` once the inspection has answered).

    Starting casts every view's rays in threads (Embree, numpy and zlib release the GIL)
    while this thread measures the wrinkles' cross-sections: one ray-casting scene per mesh
    (``mesh.ray``); views that differ only in light or colour (after carving, colour, colour
    as printed) share one ray cast (:func:`render.cast`), shaded and PNG-encoded by the thread
    that cast it.  Only the thin-wall heat maps need the inspection: their threads wait for
    :meth:`finish` with their rays (cast last, at most two at once).  Nothing is written
    before :meth:`finish`, which writes every image and draws the cross-section plots
    (matplotlib is not thread-safe: in this thread); :meth:`cancel` (a run that stopped
    before its report) writes nothing.  The threads start after the run's last fork
    (:mod:`wrinkleproc.budget` forks before them)."""

    def __init__(self, out_dir: Path, run):
        self.out_dir, self.out = out_dir, ReportImages()
        self.printed, lay = run.printed, run.layout
        self.casts: dict = {}  # cast key -> (mesh, camera, intersector, supersample)
        self.jobs: list[tuple[str, tuple, dict]] = []  # (image key, cast key, shading) in report order
        self.sections: list = []
        self.png: dict[str, bytes] = {}  # image key -> PNG bytes, written by finish()
        self.futures: list = []
        self.closeups: list[tuple[str, tuple, dict]] = []  # (image key, cast key, shading), after the views
        self.before = None  # the solid before thickening, when it was thickened (its heat maps)
        self.pool = None
        self._go, self._cancelled = threading.Event(), False
        if self.printed is None or lay is None:
            return
        printed = self.printed
        self.M, self.scale = np.asarray(lay.scan_to_print), lay.scale
        reference = trimesh.Trimesh(apply_transform(run.solid.vertices, self.M), run.solid.faces, process=False)
        self.rmi_p, rmi_r = intersector(printed), intersector(reference)
        rcfg = section(getattr(run, "config", None), "report")
        ss = int(rcfg["supersample"])  # the large previews' anti-aliasing
        self.adaptive = bool(rcfg["adaptive"])  # ... cast only where a pixel meets an edge (render.cast)
        for key, mesh, rmi in (("before", reference, rmi_r), ("after", printed, self.rmi_p)):
            for yaw, tag in ((0.0, "front"), (35.0, "three_quarter")):
                self.view(f"{tag}_{key}", mesh, rmi, yaw, 480, 620, ss, raking=0.9)
        # the thin-wall heat maps (shaded once the inspection has answered): their casts registered
        self.pending = [self.view_key(printed, yaw, 420, 540) for yaw in (35.0, 215.0)]
        for k, yaw in zip(self.pending, (35.0, 215.0)):
            self.casts[k] = (printed, _view(printed, yaw, 420, 540), self.rmi_p, 1)
        th = getattr(run, "thicken", None)  # issue 12: the thickness before thickening, on the solid it was measured on
        if th is not None and th.changed and th.mesh_before is not None and th.thickness_before is not None:
            self.before = trimesh.Trimesh(apply_transform(th.mesh_before.vertices, self.M), th.mesh_before.faces,
                                          process=False)
            rmi_b = intersector(self.before)
            for yaw in (35.0, 215.0):
                k = self.view_key(self.before, yaw, 420, 540)
                self.casts[k] = (self.before, _view(printed, yaw, 420, 540), rmi_b, 1)
                self.pending.append(k)
        col = getattr(run, "colour", None)  # issue 19: the colour figurine, as designed and as the profile prints it
        if col is not None:
            rgb = col.colors.astype(float) / 255.0
            printed_rgb = apply_gamut(rgb, run.profile.get("colour_gamut"))
            for yaw, tag in ((0.0, "front"), (35.0, "three_quarter")):
                self.view(f"colour_{tag}", printed, self.rmi_p, yaw, 480, 620, ss, raking=0.3,
                          colors=vertex_colour_fn(printed, rgb))
                self.view(f"colour_printed_{tag}", printed, self.rmi_p, yaw, 480, 620, ss, raking=0.3,
                          colors=vertex_colour_fn(printed, printed_rgb))
        for mesh in {id(m[0]): m[0] for m in self.casts.values()}.values():  # trimesh's caches filled before the threads
            _ = (mesh.triangles, mesh.face_normals, mesh.vertex_normals)
        self.pool = ThreadPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1)))
        try:
            self._start(run, printed, reference, rmi_r)
        except BaseException:
            self.cancel()  # no thread left waiting
            raise

    def _start(self, run, printed, reference, rmi_r) -> None:
        """Submit the casts (heat maps last) and measure the cross-sections meanwhile."""
        self.futures = [self.pool.submit(self._cast_and_shade, k) for k in list(self.casts) if k not in self.pending]
        closeups = []
        faces = {w.id: w for w in getattr(run, "wrinkles_face", [])}
        for w in run.wrinkles3d:  # the cross-sections measured while the views are cast
            try:
                data = cross_section_data(printed, reference, w, self.M, self.scale, self.rmi_p, rmi_r,
                                          face=faces.get(w.id))
            except Exception:  # noqa: BLE001 - a wrinkle off the final surface (e.g. trimmed away) has no plot
                continue
            self.sections.append((w, data))
            P = apply_transform(w.points, self.M)
            L = float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum())
            mid = 0.5 * (P.min(0) + P.max(0))
            cam, rake, key = _closeup(printed, mid, data["normal"], data["tangent"], L + 6 * data["W_mm"])
            closeups.append((f"closeup_{w.id}", ("closeup", w.id), printed, cam, dict(raking=1.3, rake=rake, key=key)))
        for image_key, k, mesh, cam, shading in closeups:  # after the heat maps in the report, cast before them
            self.casts[k] = (mesh, cam, self.rmi_p, 1)
            self.futures.append(self.pool.submit(self._cast_and_shade, k, [(image_key, shading)]))
        self.closeups = [(image_key, k, shading) for image_key, k, _, _, shading in closeups]
        self.futures += [self.pool.submit(self._cast_and_shade, k) for k in self.pending]

    @staticmethod
    def view_key(mesh, yaw: float, w: int, h: int, supersample: int = 1) -> tuple:
        return (id(mesh), yaw, w, h, supersample)

    def view(self, image_key: str, mesh, rmi, yaw: float, w: int, h: int, supersample: int = 1, **shading) -> None:
        """A view framed on the printed figurine (the same camera for every mesh)."""
        k = self.view_key(mesh, yaw, w, h, supersample)
        self.casts.setdefault(k, (mesh, _view(self.printed, yaw, w, h), rmi, supersample))
        self.jobs.append((image_key, k, shading))

    def _cast_and_shade(self, cast_key: tuple, images: list | None = None) -> None:
        mesh, cam, rmi, ss = self.casts[cast_key]
        if self._cancelled:
            return
        hits = cast(mesh, cam, rmi=rmi, supersample=ss, adaptive=self.adaptive)
        if cast_key in self.pending:  # its shading needs the inspection
            self._go.wait()
            if self._cancelled:
                return
        for image_key, shading in images or [(i, sh) for i, k, sh in self.jobs if k == cast_key]:
            self.png[image_key] = png_bytes(shade(hits, **shading).image)

    def cancel(self) -> None:
        """Stop: the casts under way finish, nothing is written."""
        self._cancelled = True
        self._go.set()
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)

    def finish(self, run) -> ReportImages:
        """Shade the heat maps (the inspection's thickness now known), write every preview and
        draw the cross-section plots; the images' names and the sections' measures."""
        out = self.out
        if self.pool is None:
            return out
        try:
            insp = run.inspection
            if insp is not None:
                limit = float(insp.check(MIN_WALL).limit)
                views = [("thickness", self.printed, insp.thickness)]
                if self.before is not None:
                    th = run.thicken
                    views.append(("thickness_before", self.before, th.thickness_before * (self.scale / th.scale)))
                for tag, mesh, thickness in views:
                    cols = _heat_colours(thickness, limit)
                    for yaw, side in ((35.0, "front"), (215.0, "back")):
                        self.view(f"{tag}_{side}", mesh, None, yaw, 420, 540, raking=0.2, colors=cols)
            self._go.set()  # the heat maps' threads shade now
            (self.out_dir / "previews").mkdir(exist_ok=True)
            plot = SectionPlot()
            for w, data in self.sections:
                plot.draw(data, f"{w.id}: section at {100 * data['frac']:.0f}% of its length",
                          self.out_dir / f"previews/section_{w.id}.png")
            plot.close()
            for f in self.futures:
                f.result()  # re-raises a render's exception here
        except BaseException:
            self.cancel()
            raise
        self.pool.shutdown(wait=True)
        colour = [j for j in self.jobs if j[0].startswith("colour_")]  # report order: after the heat maps
        for image_key, _, _ in [j for j in self.jobs if j not in colour] + colour + self.closeups:
            write_bytes(self.out_dir / f"previews/{image_key}.png", self.png[image_key])
            out.images[image_key] = f"previews/{image_key}.png"
        for w, data in self.sections:
            out.images[f"section_{w.id}"] = f"previews/section_{w.id}.png"
            fin = np.isfinite(data["measured_mm"])
            err = np.abs(data["measured_mm"][fin] - data["analytic_mm"][fin])
            out.sections[w.id] = {"W_mm": data["W_mm"], "D_mm": data["D_mm"],
                                  "measured_depth_mm": float(-np.nanmin(data["measured_mm"])) if fin.any() else None,
                                  "rms_error_mm": float(np.sqrt(np.mean(err ** 2))) if fin.any() else None,
                                  "max_error_mm": float(err.max()) if fin.any() else None}
        return out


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


def render_pdf(summary: dict, images: dict, out_dir: Path) -> bytes:
    """A4 PDF of the same content (reportlab)."""

    buf = io.BytesIO()
    doc = SimpleDocTemplate(buf, pagesize=A4, leftMargin=14 * mm, rightMargin=14 * mm, topMargin=12 * mm,
                            bottomMargin=12 * mm, title=f"{summary['customer']} report")
    ss = getSampleStyleSheet()
    small = ss["BodyText"].clone("small", fontSize=8, leading=10)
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
            data.append([c["name"], c["status"], _num(c["value"]), _num(c["limit"]), Paragraph(_e(c["message"]), small)])
        t = Table(data, colWidths=[40 * mm, 14 * mm, 24 * mm, 20 * mm, 84 * mm], repeatRows=1)
        style = [("GRID", (0, 0), (-1, -1), 0.3, colors.grey), ("FONTSIZE", (0, 0), (-1, -1), 7),
                 ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#f1f3f4"))]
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
