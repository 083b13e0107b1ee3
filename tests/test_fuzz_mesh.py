"""Fuzzed scans (issue 22): every mutation of a small real-looking head ends repaired (one
solid keeping the input's surface) or refused with a Problem, within each stage's time
budget — never a traceback, a hang or a fragment — and a repaired one carves, lays out
and inspects.  Few examples here (the suite stays fast); many in benchmarks/bench_fuzz.py.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import meshfuzz
from wrinkleproc import inspect, layout, repair
from wrinkleproc.budget import Budget
from wrinkleproc.carving import Wrinkle3D, carve_mesh
from wrinkleproc.config import load_printers, section
from wrinkleproc.errors import WrinkleprocError
from wrinkleproc.meshops import prove

STAGE_BUDGET_S = 90.0
HEAD = meshfuzz.small_head()

plans = st.lists(st.tuples(st.sampled_from(sorted(meshfuzz.MUTATIONS)), st.floats(0.0, 1.0)), min_size=1, max_size=4)
extremes = st.sampled_from(sorted(meshfuzz.EXTREMES)).map(lambda name: [(name, 1.0)])


def kept_share(v_in: np.ndarray, f_in: np.ndarray, solid: trimesh.Trimesh, n: int = 300) -> float:
    """Share of n area-weighted points of the input within 1 % of its diagonal of the
    solid's surface (exact closest points) or inside it — independent of repair's own
    comparison."""
    mesh = trimesh.Trimesh(v_in, f_in, process=False)
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=3)
    lo, hi = np.quantile(pts, [0.005, 0.995], axis=0)
    tol = 0.01 * float(np.linalg.norm(hi - lo))
    _, dist, _ = trimesh.proximity.closest_point(solid, pts)
    kept = dist <= tol
    if (~kept).any():
        kept[~kept] = solid.contains(pts[~kept])
    return float(kept.mean())


def _line_on(solid: trimesh.Trimesh) -> np.ndarray:
    """A 5-point line across the frontmost part of a solid, on its surface."""
    v = np.asarray(solid.vertices)
    ext = float(np.ptp(v, axis=0).max())
    p = v[np.argmax(v[:, 2])] - [0.0, 0.05 * ext, 0.02 * ext]
    raw = p + np.outer(np.linspace(-0.08, 0.08, 5) * ext, [1.0, 0.0, 0.0])
    pts, _, _ = trimesh.proximity.closest_point(solid, raw)
    return pts


def run_case(plan: list, seed: int) -> str:
    """Mutate, repair, and for a repaired solid carve, lay out and inspect, each stage
    under its budget.  Returns "repaired" or the refusal code; fails on anything else."""
    v, f = meshfuzz.mutate(HEAD, plan, seed)
    mesh = trimesh.Trimesh(v, f, process=False)
    try:
        solid, rep = Budget("repair", STAGE_BUDGET_S, "fuzz", "scan.ply").run(
            repair.repair_mesh, mesh, customer="fuzz", file="scan.ply")
    except WrinkleprocError as exc:  # a refusal: a Problem with a reason and a fix (OverBudget fails below)
        p = exc.problems[0]
        assert p.code != "over-budget", (plan, seed)
        assert p.message and p.fix and p.customer == "fuzz"
        return p.code
    proof = prove(solid.vertices, solid.faces)
    assert proof["status"] == "NoError" and proof["shells"] == 1 and proof["volume"] > 0, (plan, seed)
    assert kept_share(v, f, solid) >= section(None, "print.repair")["min_area_kept"] - 0.05, (plan, seed, rep.kept)
    ext = float(np.ptp(solid.vertices, axis=0).max())
    w = Wrinkle3D("fuzz-1", _line_on(solid), depth_mm=0.004 * ext, width_mm=0.012 * ext)
    carved, cres = Budget("carve", STAGE_BUDGET_S).run(carve_mesh, solid, [w], k=6.0, floor_mm=0.002 * ext)
    assert prove(carved.vertices, carved.faces)["status"] == "NoError", (plan, seed)
    printed, lay = layout.layout_for_print(carved, height_mm=80.0, base="flat")
    prof = load_printers()["sandstone_color"]
    report = Budget("inspect", STAGE_BUDGET_S).run(inspect.inspect_mesh, printed, prof, printer="sandstone_color")
    assert report.check("watertight").status == "pass" and report.check("shells").status == "pass", (plan, seed)
    return "repaired"


@pytest.mark.slow
@settings(max_examples=6, deadline=None, database=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(plan=plans, seed=st.integers(0, 2**31 - 1))
def test_fuzzed_head_is_repaired_or_refused(plan, seed):
    run_case(plan, seed)


@pytest.mark.parametrize("name", sorted(meshfuzz.EXTREMES))
def test_degenerate_extremes_are_refused_or_repaired(name):
    """One triangle, all vertices on one point, 10⁶× scale, 1e30 coordinates."""
    outcome = run_case([(name, 1.0)], 0)
    assert outcome in ("repaired", "no-surface", "empty-mesh", "bad-coordinates", "no-volume", "not-closable",
                       "large-holes", "lost-surface", "repair-failed")


@pytest.mark.slow
@pytest.mark.parametrize("plan", [[("nonmanifold_faces", 0.6)], [("far_offset", 0.5)], [("units_cm", 0.3)],
                                  [("duplicate_faces", 0.5), ("flip_faces", 0.5)], [("extra_shell", 0.8)]],
                         ids=lambda p: "+".join(n for n, _ in p))
def test_each_kind_of_damage(plan):
    assert run_case(plan, 5) in ("repaired", "large-holes", "separate-bodies", "bad-coordinates", "lost-surface")
