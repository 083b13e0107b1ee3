"""The report's images: previews ray-cast headless (:mod:`wrinkleproc.render`) in print
coordinates (z up, the face looking towards -y): front and three-quarter views before and after
carving under a raking light, a close-up of each wrinkle lit across it, the thin-wall heat maps
(and those before thickening), the colour figurine as designed and as printed, and per wrinkle
a cross-section plot of the analytic profile against the one measured on the final STL
(:class:`Previews`, started while the inspection runs; :func:`write_previews` at once).
:mod:`wrinkleproc.report` puts them into ``report.html`` and ``report.pdf``.
"""

from __future__ import annotations

import io
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: before pyplot is imported
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np
import trimesh

from wrinkleproc.camera import look_at
from wrinkleproc.colour import apply_gamut
from wrinkleproc.config import section
from wrinkleproc.embree import intersector
from wrinkleproc.fileio import write_bytes
from wrinkleproc.inspect import MIN_WALL
from wrinkleproc.layout import apply_transform, mesh_in_print
from wrinkleproc.meshio import drop_caches
from wrinkleproc.meshops import vertex_normals
from wrinkleproc.proximity import closest_point_near
from wrinkleproc.render import PNG_COMPRESS_LEVEL, cast, first_hits, png_bytes, shade, vertex_colour_fn
from wrinkleproc.shape import cross_section, depth_attenuation, width_attenuation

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
        # (image key, cast key, shading) in report order: the views and heat maps, the colour, the close-ups
        self.jobs: list[tuple[str, tuple, dict]] = []
        self.colour: list[tuple[str, tuple, dict]] = []
        self.closeups: list[tuple[str, tuple, dict]] = []
        self.sections: list = []
        self.png: dict[str, bytes] = {}  # image key -> PNG bytes, written by finish()
        self.futures: list = []
        self.before = None  # the solid before thickening, when it was thickened (its heat maps)
        self.pool = None
        self._go, self._cancelled = threading.Event(), False
        if self.printed is None or lay is None:
            return
        printed = self.printed
        self.M, self.scale = np.asarray(lay.scan_to_print), lay.scale
        reference = (run.reference_print() if hasattr(run, "reference_print")  # the pipeline's, its scene built
                     else mesh_in_print(run.solid, self.M))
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
            self.before = mesh_in_print(th.mesh_before, self.M)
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
                self.view(f"colour_{tag}", printed, self.rmi_p, yaw, 480, 620, ss, into=self.colour, raking=0.3,
                          colors=vertex_colour_fn(printed, rgb))
                self.view(f"colour_printed_{tag}", printed, self.rmi_p, yaw, 480, 620, ss, into=self.colour,
                          raking=0.3, colors=vertex_colour_fn(printed, printed_rgb))
        for mesh in {id(m[0]): m[0] for m in self.casts.values()}.values():  # trimesh's caches filled before the threads
            # shaded with area-weighted normals: trimesh weighs each face by its corner's angle, so a
            # simplifier's sliver (a corner near 180 degrees) sets its vertices' normals, and a
            # decimated surface showed a speckle of bright and dark triangles in the raking light
            mesh.vertex_normals = vertex_normals(mesh.vertices, mesh.faces)
            _ = (mesh.triangles, mesh.face_normals)
            drop_caches(mesh, "triangles_cross")  # the face normals' intermediate (30 MB at 1M faces)
        self.pool = ThreadPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1)))
        try:
            self._start(run, printed, reference, rmi_r)
        except BaseException:
            self.cancel()  # no thread left waiting
            raise

    def _start(self, run, printed, reference, rmi_r) -> None:
        """Submit the casts (heat maps last) and measure the cross-sections meanwhile."""
        self.futures = [self.pool.submit(self._cast_and_shade, k) for k in list(self.casts) if k not in self.pending]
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
            k = ("closeup", w.id)  # after the heat maps in the report, cast before them
            self.casts[k] = (printed, cam, self.rmi_p, 1)
            self.closeups.append((f"closeup_{w.id}", k, dict(raking=1.3, rake=rake, key=key)))
            self.futures.append(self.pool.submit(self._cast_and_shade, k))
        self.futures += [self.pool.submit(self._cast_and_shade, k) for k in self.pending]

    @staticmethod
    def view_key(mesh, yaw: float, w: int, h: int, supersample: int = 1) -> tuple:
        return (id(mesh), yaw, w, h, supersample)

    def view(self, image_key: str, mesh, rmi, yaw: float, w: int, h: int, supersample: int = 1, *,
             into: list | None = None, **shading) -> None:
        """A view framed on the printed figurine (the same camera for every mesh), listed in
        ``into`` (default: the views)."""
        k = self.view_key(mesh, yaw, w, h, supersample)
        self.casts.setdefault(k, (mesh, _view(self.printed, yaw, w, h), rmi, supersample))
        (self.jobs if into is None else into).append((image_key, k, shading))

    def _images(self) -> list[tuple[str, tuple, dict]]:
        """Every image (image key, cast key, shading), in report order."""
        return self.jobs + self.colour + self.closeups

    def _cast_and_shade(self, cast_key: tuple) -> None:
        mesh, cam, rmi, ss = self.casts[cast_key]
        if self._cancelled:
            return
        hits = cast(mesh, cam, rmi=rmi, supersample=ss, adaptive=self.adaptive)
        if cast_key in self.pending:  # its shading needs the inspection
            self._go.wait()
            if self._cancelled:
                return
        for image_key, k, shading in self._images():
            if k == cast_key:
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
        for image_key, _, _ in self._images():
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
