"""The nightly batch end to end: Snakemake over a copied queue with a broken and a waiting folder.

One module-scoped run serves several assertions (the run is the expensive part).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import need_tool
from tests.test_validate import snapshot

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def nightly(cfg: Path, root: Path, *extra, timeout=1200, **kw):
    return subprocess.run([sys.executable, "-m", "wrinkleproc", "nightly", "--cores", "2", "--config", str(cfg),
                           "--workdir", str(root), *extra], capture_output=True, text=True, timeout=timeout, **kw)


@pytest.fixture(scope="module")
def batch(sample_batch):
    """The local nightly run over the samples + a rejected and a waiting folder (tests/conftest.py: shared
    with tests/test_slurm.py, which compares the SLURM run with it)."""
    return sample_batch


def _batch_json(results: Path) -> dict:
    latest = sorted((results / "batches").iterdir())[-1]
    return json.loads((latest / "summary.json").read_text())


def test_first_run_statuses(batch):
    r = batch["run"]
    assert r.returncode == 1, r.stdout + r.stderr  # dora is rejected: the run says someone needs an operator
    data = _batch_json(batch["results"])
    status = {c["customer"]: c for c in data["customers"]}
    assert status["dora-invalid"]["status"] == "rejected"
    assert any("A = 30 is greater than B = 0" in x for x in status["dora-invalid"]["reasons"])
    assert status["eve-waiting"]["status"] == "waiting"
    for c in ("alice-frontal", "bruno-turned", "chen-close"):
        assert status[c]["status"] in ("ok", "warn", "unprintable"), status[c]
        assert (batch["results"] / c / "figurine.stl").exists()
    html = (sorted((batch["results"] / "batches").iterdir())[-1] / "summary.html").read_text()
    assert "dora-invalid" in html and "waiting" in html


def test_inputs_untouched(batch):
    assert snapshot(batch["queue"]) == batch["before"]


def test_summary_json_fields(batch):
    s = json.loads((batch["results"] / "alice-frontal" / "summary.json").read_text())
    for key in ("customer", "status", "reasons", "alignment", "wrinkles", "mesh", "checks", "scan_to_print",
                "timings_s", "versions"):
        assert key in s
    assert {"method", "rms_px", "rms_pct_eye"} <= set(s["alignment"])
    for w in s["wrinkles"]:
        assert {"id", "length_mm", "depth_mm", "width_mm", "printed_depth_mm", "printed_width_mm", "visible"} <= set(w)
    assert {"triangles", "watertight", "volume_mm3", "bbox_mm"} <= set(s["mesh"])
    assert all({"name", "status", "value", "limit"} <= set(c) for c in s["checks"])
    assert len(s["scan_to_print"]) == 4 and all(len(r) == 4 for r in s["scan_to_print"])


def test_stls_slice_in_prusaslicer(batch, tmp_path):
    exe = need_tool("prusa-slicer")
    for c in ("alice-frontal", "bruno-turned", "chen-close"):
        stl = batch["results"] / c / "figurine.stl"
        info = subprocess.run([exe, "--info", str(stl)], capture_output=True, text=True, timeout=300)
        assert "manifold = yes" in info.stdout, info.stdout + info.stderr
        out = tmp_path / f"{c}.gcode"
        sl = subprocess.run([exe, "--export-gcode", "--output", str(out), str(stl)], capture_output=True, text=True,
                            timeout=600)
        assert sl.returncode == 0 and out.stat().st_size > 1000, sl.stdout + sl.stderr


def test_second_run_does_nothing_then_new_customer_only(batch):
    cfg, root, results = batch["cfg"], batch["root"], batch["results"]
    stamp = {c: (results / c / "summary.json").stat().st_mtime_ns for c in ("alice-frontal", "chen-close")}
    r = nightly(cfg, root)
    log = sorted((results / "batches").iterdir())[-1] / "nightly.log"
    text = log.read_text()
    assert "Nothing to be done" in text, text[-3000:]
    assert all((results / c / "summary.json").stat().st_mtime_ns == t for c, t in stamp.items())
    # the operator marks the waiting folder ready: only that customer runs
    src = batch["queue"] / "alice-frontal" / "READY"
    shutil.copyfile(src, batch["queue"] / "eve-waiting" / "READY")
    r = nightly(cfg, root)
    text = (sorted((results / "batches").iterdir())[-1] / "nightly.log").read_text()
    assert (results / "eve-waiting" / "summary.json").exists(), text[-3000:]
    assert all((results / c / "summary.json").stat().st_mtime_ns == t for c, t in stamp.items())
    import re

    builds = [int(n) for n in re.findall(r"^build\s+(\d+)", text, flags=re.M)]
    assert builds and builds[0] == 1, text[-3000:]  # phase 1 built exactly one customer


def test_second_nightly_refused_while_one_runs(batch):
    import fcntl

    lock = batch["results"] / ".nightly.lock"
    with open(lock, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        r = nightly(batch["cfg"], batch["root"], timeout=60)
    assert r.returncode == 75
    assert "another nightly run is active" in r.stderr


def test_snakemake_lint():
    r = subprocess.run([sys.executable, "-m", "snakemake", "--lint"], cwd=REPO, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr


def test_cluster_generic_profile_runs_jobs_through_the_scheduler(tmp_path):
    """The committed cluster-generic profile, with its fake scheduler, runs a customer's jobs."""
    queue, results = tmp_path / "queue", tmp_path / "results"
    queue.mkdir()
    shutil.copytree(REPO / "samples" / "bad" / "dora-invalid", queue / "dora-invalid")  # quick: rejected early
    env = {**os.environ, "FAKE_SCHEDULER_DIR": str(tmp_path / "sched")}
    r = subprocess.run([sys.executable, "-m", "snakemake", "--profile", "profiles/cluster-generic",
                        "--config", f"queue={queue}", f"results={results}"], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    s = json.loads((results / "dora-invalid" / "summary.json").read_text())
    assert s["status"] == "rejected"
    jobs = list((tmp_path / "sched").glob("*.status"))
    assert len(jobs) == 2 and all(p.read_text().strip() == "success" for p in jobs)  # validate + build
