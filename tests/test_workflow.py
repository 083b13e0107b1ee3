"""The nightly batch end to end: Snakemake over a copied queue with a broken and a waiting folder.

One module-scoped run serves several assertions (the run is the expensive part).
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import subprocess
import sys
from html import escape as html_escape
from pathlib import Path

import pytest

from tests.helpers import need_tool, snapshot, write_manifest
from wrinkleproc.nightly import may_use_slurm, snakemake_env

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow
# Each sample's status today (pinned: a change shows here). Whoever changes a status on purpose updates the pin
# and says why in the commit. bruno-turned was ok since print preparation (relief gain makes its wrinkles show);
# since the lifelike sample heads (issue 13) it is warn, for two true input warnings: its right nose wing (alare_r)
# is hidden behind the nose at 25 degrees (not in landmarks.json: automatic), and crowsfeet-r-1, drawn near the
# silhouette of the turned head, is partly off the scan under the fitted camera (clipped); every wrinkle shows.
SAMPLE_STATUS = {"alice-frontal": "warn", "bruno-turned": "warn", "chen-close": "warn"}


def _config(root: Path, queue: Path, results: Path) -> Path:
    cfg = root / "config.yaml"
    cfg.write_text(f"queue: {queue}\nresults: {results}\n")
    return cfg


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
    for c, expected in SAMPLE_STATUS.items():
        assert status[c]["status"] == expected, status[c]
        assert (batch["results"] / c / "figurine.stl").exists()
    html = (sorted((batch["results"] / "batches").iterdir())[-1] / "summary.html").read_text()
    assert "dora-invalid" in html and "waiting" in html
    # a `warn` shows why in the table, also when it rests on warnings alone (bruno-turned: an automatic
    # landmark and a clipped stroke; the table showed its reasons only, an empty cell)
    for c in data["customers"]:
        if c["status"] == "warn":
            assert c["reasons"] or c["warnings"], c
            for line in (c["reasons"] + [w.removeprefix("[warning] ") for w in c["warnings"]])[:6]:
                assert html_escape(line) in html, line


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


@pytest.mark.debian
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
    assert r.returncode == 1, r.stdout + r.stderr  # dora is still rejected
    assert "Nothing to be done" in text, text[-3000:]
    assert all((results / c / "summary.json").stat().st_mtime_ns == t for c, t in stamp.items())
    # the operator marks the waiting folder ready: only that customer runs
    src = batch["queue"] / "chen-close" / "READY"
    shutil.copyfile(src, batch["queue"] / "eve-waiting" / "READY")
    r = nightly(cfg, root)
    text = (sorted((results / "batches").iterdir())[-1] / "nightly.log").read_text()
    assert r.returncode == 1, r.stdout + r.stderr
    assert (results / "eve-waiting" / "summary.json").exists(), text[-3000:]
    assert all((results / c / "summary.json").stat().st_mtime_ns == t for c, t in stamp.items())
    assert _phase1_builds(text) == ["eve-waiting"], text[-3000:]  # phase 1 built exactly that customer
    assert json.loads((results / "eve-waiting" / "summary.json").read_text())["status"] == SAMPLE_STATUS["chen-close"]


def build_jobs(text: str) -> list[str]:
    """Customers of the build jobs in Snakemake's output (a run's log or a dry run's listing)."""
    jobs = re.split(r"^(?=(?:local)?rule \w+:$)", text, flags=re.M)
    return sorted({m.group(1) for j in jobs if re.match(r"(?:local)?rule build:", j)
                   for m in [re.search(r"wildcards: customer=([^\s,]+)", j)] if m})


def _phase1_builds(log: str) -> list[str]:
    """Customers whose build job phase 1 of a nightly run started (nightly.log holds a Snakemake call per
    phase, and `--unlock` first after a killed run: phase 1 is the one with --keep-going)."""
    return build_jobs(next(p for p in re.split(r"^\+ ", log, flags=re.M) if "--keep-going" in p.split("\n", 1)[0]))


def test_changed_folder_reruns_only_that_customer_and_a_stale_manifest_is_rejected(batch):
    """README: "a new or changed folder reruns only that customer"; "A READY that lists sha256 checksums
    protects against a copy that is still in progress". eve-waiting (READY with checksums, built above) gets
    a changed strokes.json without a new READY: the next run rebuilds eve alone and rejects it, naming the
    file; with a READY written again, eve is the only customer Snakemake would build."""
    cfg, root, results, queue = batch["cfg"], batch["root"], batch["results"], batch["queue"]
    eve = queue / "eve-waiting"
    assert (results / "eve-waiting" / "summary.json").exists(), "runs after the test that builds eve"
    others = ("alice-frontal", "bruno-turned", "chen-close")
    stamp = {c: (results / c / "summary.json").stat().st_mtime_ns for c in others}
    doc = json.loads((eve / "strokes.json").read_text())
    doc["wrinkles"][0]["depth_mm"] = 0.35
    (eve / "strokes.json").write_text(json.dumps(doc))
    r = nightly(cfg, root)
    batch_dir = sorted((results / "batches").iterdir())[-1]
    text = (batch_dir / "nightly.log").read_text()
    assert r.returncode == 1, r.stdout + r.stderr
    assert _phase1_builds(text) == ["eve-waiting"], text[-3000:]
    assert all((results / c / "summary.json").stat().st_mtime_ns == t for c, t in stamp.items())
    s = json.loads((results / "eve-waiting" / "summary.json").read_text())
    assert s["status"] == "rejected" and s["failed_stage"] == "validate"
    assert any("eve-waiting/strokes.json: does not match the checksum in READY" in x for x in s["reasons"]), s["reasons"]
    assert not (results / "eve-waiting" / "figurine.stl").exists()  # the old figurine is not left as if current
    rows = {c["customer"]: c for c in json.loads((batch_dir / "summary.json").read_text())["customers"]}
    assert rows["eve-waiting"]["status"] == "rejected" and "eve-waiting" in json.loads(
        (batch_dir / "summary.json").read_text())["needs_operator"]
    # the operator marks it ready again (checksums of the files as they are now): only eve is to be built
    write_manifest(eve)
    dry = subprocess.run([sys.executable, "-m", "snakemake", "--snakefile", str(REPO / "Snakefile"), "--configfile",
                          str(cfg), "-n", "--cores", "1"], cwd=root, capture_output=True, text=True, timeout=300,
                         env=snakemake_env([]))
    assert re.search(r"^build\s+1$", dry.stdout, flags=re.M), dry.stdout[-2000:]
    assert build_jobs(dry.stdout) == ["eve-waiting"], dry.stdout[-2000:]


def test_batch_summary_tsv_and_snakemake_report(batch):
    """Phase 2's summary.tsv (one row per queue folder, the same statuses and reasons as summary.json) and
    Snakemake's own report, for the first run."""
    first = sorted((batch["results"] / "batches").iterdir())[0]
    data = json.loads((first / "summary.json").read_text())
    with open(first / "summary.tsv", newline="") as fh:
        rows = list(csv.DictReader(fh, delimiter="\t"))
    assert [r["customer"] for r in rows] == sorted(p.name for p in batch["queue"].iterdir())
    by = {r["customer"]: r for r in rows}
    for c in data["customers"]:
        r = by[c["customer"]]
        assert r["status"] == c["status"]
        assert r["reasons"] == "; ".join(c["reasons"])
        assert r["warnings"] == "; ".join(c["warnings"])
        for col in ("report", "stl"):
            assert (r[col] == "") == (c[col] is None) and (not r[col] or Path(r[col]).is_file()), (c["customer"], col)
    assert by["dora-invalid"]["status"] == "rejected" and "A = 30 is greater than B = 0" in by["dora-invalid"]["reasons"]
    assert {by[c]["status"] for c in SAMPLE_STATUS} == set(SAMPLE_STATUS.values())
    rep = first / "snakemake-report.html"
    html = rep.read_text(errors="replace")
    assert rep.stat().st_size > 50_000 and html.rstrip().endswith("</html>"), rep.stat().st_size
    assert "batch_summary" in html and "summary.html" in html  # the rule graph and the batch summary it holds


def _fake_slurm_client(folder: Path) -> Path:
    """sinfo, sacct, squeue and an scontrol that records the SLURM_CONF it was started with: the SLURM
    client tools installed, whatever the machine has (snakemake-executor-plugin-slurm asks them as it loads)."""
    folder.mkdir()
    for tool in ("sinfo", "sacct", "squeue"):
        (folder / tool).write_text("#!/bin/sh\nexit 0\n")
    (folder / "scontrol").write_text(f'#!/bin/sh\necho "$*|$SLURM_CONF" >> {folder / "calls"}\nexit 1\n')
    for p in folder.iterdir():
        p.chmod(0o755)
    return folder


def test_nightly_passes_snakemake_args_after_double_dash(tmp_path):
    """`wrinkleproc nightly -- SNAKEMAKE_ARGS`: the arguments reach phase 1 (here `--until validate`: the
    customer is validated, not built) and only phase 1.  With SLURM's client tools on the PATH, none of the
    three local Snakemake starts lets the SLURM plugin ask a controller (each waited 10 s when none answered:
    nightly.snakemake_env)."""
    queue, results = tmp_path / "queue", tmp_path / "results"
    shutil.copytree(REPO / "samples" / "bad" / "dora-invalid", queue / "dora-invalid")
    cfg = _config(tmp_path, queue, results)
    fake = _fake_slurm_client(tmp_path / "slurm-client")
    r = nightly(cfg, tmp_path, "--", "--until", "validate", timeout=600,
                env={**os.environ, "PATH": f"{fake}{os.pathsep}{os.environ['PATH']}"})
    calls = (fake / "calls").read_text().splitlines()
    assert len(calls) == 3 and all(c == f"show config|{os.devnull}" for c in calls), calls
    batch_dir = sorted((results / "batches").iterdir())[-1]
    log = (batch_dir / "nightly.log").read_text()
    commands = [line for line in log.splitlines() if line.startswith("+ ")]
    assert len(commands) == 3, commands  # phase 1, phase 2, report (no stale lock: no --unlock)
    assert commands[0].endswith("--keep-going --rerun-incomplete --until validate"), commands[0]  # one folder: no rate limit
    assert not any("--until" in c for c in commands[1:]), commands
    assert (results / "dora-invalid" / "validation.json").is_file()
    assert not (results / "dora-invalid" / "summary.json").exists(), r.stdout + r.stderr
    assert (batch_dir / "summary.html").is_file()  # phase 2 ran as usual


def test_phase_one_rate_limit_only_for_a_large_queue():
    """nightly.RATE_LIMIT: a large queue gets the long job-rate timespan (Snakemake's scheduler wakes far
    less often); a small one keeps Snakemake's default (its exit waits up to one timespan)."""
    from wrinkleproc.nightly import RATE_LIMIT, RATE_LIMIT_QUEUE, rate_limit_args

    assert rate_limit_args(RATE_LIMIT_QUEUE - 1) == []
    assert rate_limit_args(RATE_LIMIT_QUEUE) == rate_limit_args(100) == RATE_LIMIT == ["--max-jobs-per-timespan",
                                                                                       "1000/10s"]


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
                       timeout=300, env=snakemake_env([]))
    assert r.returncode == 0, r.stdout + r.stderr


def test_cluster_generic_profile_runs_jobs_through_the_scheduler(tmp_path):
    """The committed cluster-generic profile, with its fake scheduler, runs a customer's jobs."""
    queue, results = tmp_path / "queue", tmp_path / "results"
    queue.mkdir()
    shutil.copytree(REPO / "samples" / "bad" / "dora-invalid", queue / "dora-invalid")  # quick: rejected early
    profile = ["--profile", "profiles/cluster-generic"]
    assert not may_use_slurm(profile, {}, REPO) and may_use_slurm(["--profile", "profiles/slurm"], {}, REPO)
    env = {**snakemake_env(profile, cwd=REPO), "FAKE_SCHEDULER_DIR": str(tmp_path / "sched")}
    # polled every second (Snakemake's default, 10 s, is kinder to a real scheduler)
    r = subprocess.run([sys.executable, "-m", "snakemake", *profile, "--seconds-between-status-checks", "1",
                        "--config", f"queue={queue}", f"results={results}"], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    s = json.loads((results / "dora-invalid" / "summary.json").read_text())
    assert s["status"] == "rejected"
    jobs = list((tmp_path / "sched").glob("*.status"))
    assert len(jobs) == 2 and all(p.read_text().strip() == "success" for p in jobs)  # validate + build
