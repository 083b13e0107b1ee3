"""Stage time budgets (wrinkleproc/budget.py): a stage stuck in C code is stopped at its
deadline with a refusal; results and errors come back from the child as they were."""

from __future__ import annotations

import ctypes
import os
import time

import numpy as np
import pytest
import trimesh

from wrinkleproc import repair
from wrinkleproc.budget import Budget, OverBudget, StageCrashed, alongside, budget_seconds
from wrinkleproc.errors import MeshRejected


def _stuck_in_c(seconds: float) -> None:
    """A C call that ignores Python signals for ``seconds`` (libc sleep)."""
    ctypes.CDLL("libc.so.6").sleep(int(seconds))


def test_a_stage_stuck_in_c_code_is_stopped_at_its_budget():
    t0 = time.monotonic()
    with pytest.raises(OverBudget) as exc:
        Budget("repair", 1.5, "c1", "scan.ply").run(_stuck_in_c, 60)
    took = time.monotonic() - t0
    p = exc.value.problems[0]
    assert p.code == "over-budget" and p.customer == "c1" and p.file == "scan.ply"
    assert "repair stage did not finish within its time budget of 2 s" in p.message and "budgets" in p.fix
    assert took < 30  # stopped, not waited out (60 s)
    assert exc.value.status == "rejected"


def test_results_and_refusals_come_back_from_the_child():
    s = trimesh.creation.icosphere(3, radius=30.0)
    solid, rep = Budget("repair", 60.0).run(repair.repair_mesh, s, customer="c2")
    assert len(solid.faces) == len(s.faces) and rep.proof["status"] == "NoError"
    with pytest.raises(MeshRejected) as exc:
        Budget("repair", 60.0).run(repair.repair_mesh, trimesh.Trimesh(np.zeros((3, 3)), [[0, 1, 2]]), customer="c2")
    assert exc.value.problems[0].code in ("no-surface", "empty-mesh") and exc.value.problems[0].customer == "c2"
    with pytest.raises(ValueError) as exc:
        Budget("carve", 60.0).run(int, "not a number")
    assert "invalid literal" in str(exc.value) and "Traceback" in exc.value.child_traceback


def _die():
    os.kill(os.getpid(), 9)


def test_a_child_that_dies_is_an_internal_error_not_a_hang():
    with pytest.raises(StageCrashed, match="SIGKILL"):
        Budget("inspect", 60.0).run(_die)


def test_budget_seconds_scale_with_triangles():
    cfg = {"budgets": {"repair_s": 90, "per_triangles": 1_000_000}}
    assert budget_seconds("repair", 200_000, cfg) == 90
    assert budget_seconds("repair", 3_000_000, cfg) == 270
    assert budget_seconds("repair", 10, {"budgets": {"repair_s": 0}}) is None
    assert Budget("repair", None).run(sum, [1, 2]) == 3  # no budget: in-process


def _sleep_then(seconds: float, value):
    time.sleep(seconds)
    return value, os.getpid()


def test_a_started_stage_runs_while_this_process_works_and_times_itself():
    t0 = time.monotonic()
    with Budget("repair", 30.0).start(_sleep_then, 1.0, "solid") as job:
        time.sleep(1.0)  # this process's own work meanwhile (the pipeline: suggestions, colour, previews)
        value, pid = job.result()
    took = time.monotonic() - t0
    assert value == "solid" and pid != os.getpid()  # done in the child
    assert took < 1.8  # the two seconds of sleep overlapped (2.0 s in sequence)
    assert 0.9 < job.seconds < 1.6  # the child's own time, not this process's wait


def test_a_started_stage_is_killed_when_the_work_meanwhile_fails():
    with pytest.raises(RuntimeError, match="colour failed"):
        with Budget("inspect", 60.0).start(_stuck_in_c, 60) as job:
            raise RuntimeError("colour failed")
    assert not job.child.is_alive() and job.child.exitcode == -9


def test_a_started_stages_deadline_counts_from_its_start():
    t0 = time.monotonic()
    with Budget("inspect", 2.0).start(_stuck_in_c, 60) as job:
        time.sleep(1.5)
        with pytest.raises(OverBudget):
            job.result()
    assert time.monotonic() - t0 < 4.0  # 2 s from the start, not 2 s from result()
    with Budget("inspect", None).start(int, "x") as job:  # no budget: run at start, raised by result()
        with pytest.raises(ValueError):
            job.result()


def _pid_after(seconds: float) -> int:
    time.sleep(seconds)
    return os.getpid()


def _fails() -> None:
    raise ValueError("the child's own error")


def test_work_alongside_runs_in_a_child_at_the_same_time_and_its_errors_come_back():
    """``alongside``: the function runs in another process while this one works (the repair
    builds its manifold3d solid, which holds the GIL, while a child runs the crossing test)."""
    t0 = time.monotonic()
    with alongside("repair", "c5", "scan.ply", _pid_after, 1.0) as job:
        time.sleep(1.0)  # this process's own work, at the same time
        pid = job.result()
    assert pid != os.getpid() and time.monotonic() - t0 < 1.9
    with pytest.raises(ValueError, match="the child's own error"):
        with alongside("repair", "c5", "scan.ply", _fails) as job:
            job.result()
