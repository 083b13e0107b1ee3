"""The report reads the run; its thin-wall heat map colours by the printer's own minimum wall."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import trimesh
from PIL import Image

from wrinkleproc.inspect import MIN_WALL, Check, InspectionReport
from wrinkleproc.report import write_previews

RED = np.array([0.85, 0.10, 0.10]) * 255


def _run(thickness_mm: float, min_wall_mm: float):
    ball = trimesh.creation.icosphere(subdivisions=3, radius=20.0)
    ball.apply_translation([0.0, 0.0, 20.0])
    insp = InspectionReport("p", [Check(MIN_WALL, "fail", thickness_mm, min_wall_mm, "")], "fail",
                            np.full(len(ball.faces), thickness_mm))
    lay = SimpleNamespace(scan_to_print=np.eye(4).tolist(), scale=1.0)
    return SimpleNamespace(printed=ball, layout=lay, solid=ball, inspection=insp, wrinkles3d=[])


def _red_share(path) -> float:
    px = np.asarray(Image.open(path).convert("RGB"), float)
    lit = (px.sum(axis=2) > 60) & (px.min(axis=2) < 235)  # the lit part, not the white background
    # shaded red: red channel dominates, green and blue low relative to it
    red = (px[..., 0] > 2.5 * px[..., 1]) & (px[..., 0] > 2.5 * px[..., 2]) & lit
    return float(red.sum() / max(lit.sum(), 1))


@pytest.mark.parametrize("min_wall,expect_red", [(2.0, True), (1.0, False)])
def test_heat_map_uses_the_profiles_minimum_wall(tmp_path, min_wall, expect_red):
    """Walls of 1.5 mm are below sandstone's 2.0 mm minimum (red) but above a 1.0 mm one.
    The map used a 1.0 mm fallback for every printer (it looked up a check name that does
    not exist), so sandstone's thin walls were never red."""
    out = write_previews(tmp_path, _run(1.5, min_wall))
    share = _red_share(tmp_path / out.images["thickness_front"])
    assert (share > 0.5) == expect_red, share


def test_previews_of_a_carved_wrinkle_measure_its_depth(tmp_path):
    """The close-up and cross-section of a wrinkle are drawn, and the section measured on
    the carved mesh finds the carved depth (the report's own number in summary.json)."""
    from wrinkleproc.carving import Wrinkle3D, carve_mesh

    ball = trimesh.creation.icosphere(subdivisions=5, radius=40.0)
    ang = np.linspace(-0.35, 0.35, 12)
    line = np.column_stack([40.0 * np.sin(ang), np.zeros_like(ang), 40.0 * np.cos(ang)])
    w = Wrinkle3D("f1", line, depth_mm=0.8, width_mm=2.5, A=0, B=100)
    carved, _ = carve_mesh(ball, [w], k=8)
    lay = SimpleNamespace(scan_to_print=np.eye(4).tolist(), scale=1.0)
    run = SimpleNamespace(printed=carved, layout=lay, solid=ball, inspection=None, wrinkles3d=[w])
    out = write_previews(tmp_path, run)
    for key in ("closeup_f1", "section_f1", "front_after", "front_before"):
        assert (tmp_path / out.images[key]).stat().st_size > 1000, key
    assert out.sections["f1"]["measured_depth_mm"] == pytest.approx(0.8, rel=0.1)
