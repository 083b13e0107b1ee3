"""The nightly batch on a real SLURM cluster (issue 17).

``tests/cluster/slurm-up.sh`` installs (Debian packages) and starts a one-node cluster on this
machine: munge, MariaDB + slurmdbd (the accounting that ``sacct`` reads), slurmctld and slurmd.
Then ``wrinkleproc nightly -- --profile profiles/slurm`` runs the sample queue through
snakemake-executor-plugin-slurm, and the tests check, from SLURM's own accounting:

- every customer's jobs (validate, build) ran as SLURM jobs and ended COMPLETED in ``sacct``;
- the results equal the local run's (statuses, triangle counts, measured wrinkle depths);
- the batch summary is written, and a second run submits nothing;
- each job's measured peak memory (``sacct`` MaxRSS, Snakemake's benchmark file) fits what it asks for;
- faults, on two small customers: a build cancelled with ``scancel`` mid-run is an error in the batch
  summary and the next nightly rebuilds exactly that customer; when the node goes down
  (``scontrol update state=down``) under a running job, the batch waits (the job is requeued, nothing
  is truncated) and finishes once the node is back.

Select with ``-m slurm``.  Skips with the reason when not root, not Debian, or the packages cannot be
installed.  ``.ci/run`` brings the cluster up before pytest and down after; run alone, the fixture
brings it up and, if it was not up before, down again.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from datetime import datetime, timedelta
from pathlib import Path

import pytest
import trimesh

from tests.test_reliability_faults import CUSTOMERS, assert_nothing_truncated, make_root, wait_for
from wrinkleproc.fileio import folder_fingerprint
from wrinkleproc.synthetic import HeadParams, head_mesh

REPO = Path(__file__).resolve().parents[1]
UP, DOWN = REPO / "tests" / "cluster" / "slurm-up.sh", REPO / "tests" / "cluster" / "slurm-down.sh"
PROFILE = REPO / "profiles" / "slurm"
SAMPLES = ("alice-frontal", "bruno-turned", "chen-close")
# the profile waits 20 s before the first sacct poll (kind to a big cluster's slurmdbd); tests poll sooner
FAST = ["--slurm-init-seconds-before-status-checks", "5"]
DOWN_S = 20  # how long the node stays down under a running job
pytestmark = [pytest.mark.slurm, pytest.mark.slow]


def show(config, text: str) -> None:
    """Print to the terminal, past pytest's capture: the CI log shows the cluster and the sacct lines."""
    capman = config.pluginmanager.getplugin("capturemanager")
    with capman.global_and_fixture_disabled():
        print(text, flush=True)


def _run(cmd, timeout=120, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kw)


# --------------------------------------------------------------------------- the cluster and its accounting

@pytest.fixture(scope="module")
def cluster(request):
    if os.geteuid() != 0:
        pytest.skip("needs root: tests/cluster/slurm-up.sh installs SLURM from Debian packages and starts its daemons")
    if not shutil.which("apt-get") and not shutil.which("sbatch"):
        pytest.skip("needs a Debian machine (apt-get) to install SLURM")
    was_up = bool(shutil.which("scontrol")) and "UP" in _run(["scontrol", "ping"], timeout=30).stdout
    t0 = time.time()
    r = _run(["bash", str(UP)], timeout=900)
    if r.returncode == 77:  # this machine cannot have the cluster: the script says why
        pytest.skip(r.stderr.strip().splitlines()[-1])
    assert r.returncode == 0, r.stdout + r.stderr
    show(request.config, f"\n{r.stdout.strip()}\n(slurm-up.sh from the test: {time.time() - t0:.1f} s)")
    node = _run(["sinfo", "-h", "-p", "cpu", "-o", "%N"]).stdout.strip()
    yield {"node": node, "since": datetime.now() - timedelta(minutes=5)}
    _run(["scontrol", "update", f"nodename={node}", "state=resume"])  # whatever a failed test left
    if not was_up:
        _run(["bash", str(DOWN)], timeout=300)


def sacct(since: datetime, after_id: int = 0, steps: bool = False) -> list[dict]:
    """Accounting records (``sacct -a``) of jobs with an id above ``after_id``; with ``steps`` also their steps."""
    cols = ["JobIDRaw", "JobID", "JobName", "Comment", "State", "Elapsed", "ReqMem", "MaxRSS", "NodeList"]
    cmd = ["sacct", "-a", "-P", "-n", "-S", since.strftime("%Y-%m-%dT%H:%M:%S"), "-o", ",".join(cols)]
    out = _run([*cmd] if steps else [*cmd, "-X"]).stdout
    rows = [dict(zip(cols, line.split("|"))) for line in out.splitlines() if line.strip()]
    for r in rows:
        r["job"] = int(r["JobIDRaw"].split(".")[0])  # a step (12.batch, 12.0) belongs to job 12
    return [r for r in rows if r["job"] > after_id]


def last_job_id(since: datetime) -> int:
    return max((r["job"] for r in sacct(since)), default=0)


def customer_jobs(rows: list[dict]) -> dict[tuple[str, str], dict]:
    """(rule, customer) -> job, from the comment the executor plugin gives each job (rule_<rule>_wildcards_<id>)."""
    jobs = {}
    for r in rows:
        m = re.fullmatch(r"rule_(\w+?)_wildcards_(.+)", r["Comment"])
        if m:
            jobs[m.group(1), m.group(2)] = r
    return jobs


def sacct_table(rows: list[dict]) -> str:
    return "\n".join(f"  {r['JobID']:<12} {r['JobName']:<38} {r['Comment']:<42} {r['State']:<12} {r['Elapsed']}"
                     for r in rows)


def settled(since: datetime, ids) -> None:
    """Accounting reaches slurmdbd a moment after a job ends: wait until no listed job is still active there."""
    for _ in range(150):
        states = {r["JobIDRaw"]: r["State"] for r in sacct(since)}
        if all(states.get(str(i), "") not in ("", "PENDING", "RUNNING", "COMPLETING", "REQUEUED") for i in ids):
            return
        time.sleep(0.2)


def nightly_cmd(env: dict) -> list[str]:
    return [sys.executable, "-m", "wrinkleproc", "nightly", "--cores", "2", "--config", str(env["cfg"]),
            "--workdir", str(env["root"]), "--", "--profile", str(PROFILE), *FAST]


def nightly(env: dict, timeout: float = 3600) -> subprocess.CompletedProcess:
    return _run(nightly_cmd(env), timeout=timeout)


def start(env: dict, tag: str) -> subprocess.Popen:
    out = open(env["root"] / f"{tag}.out", "w")
    return subprocess.Popen(nightly_cmd(env), stdout=out, stderr=subprocess.STDOUT, start_new_session=True)


def abandon(p: subprocess.Popen, customers) -> None:
    """After a failed wait: stop the nightly run (its process group) and cancel its jobs still in SLURM."""
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=60)
    ids = [j["id"] for c in customers for rule in ("validate", "build") for j in squeue(f"rule_{rule}_wildcards_{c}")]
    if ids:
        _run(["scancel", *ids])


def batches(results: Path) -> list[Path]:
    return sorted((results / "batches").iterdir())


def batch_json(batch_dir: Path) -> dict:
    return json.loads((batch_dir / "summary.json").read_text())


def phase1_log(batch_dir: Path) -> str:
    """The part of nightly.log written by phase 1 (the run that submits customer jobs)."""
    text = (batch_dir / "nightly.log").read_text()
    parts = text.split("\n+ ")
    return next(p for p in parts if "--keep-going" in p.splitlines()[0])


def squeue(comment: str) -> list[dict]:
    out = _run(["squeue", "-h", "-o", "%A|%T|%k|%r"]).stdout
    rows = [dict(zip(("id", "state", "comment", "reason"), line.split("|"))) for line in out.splitlines() if line]
    return [r for r in rows if r["comment"] == comment]


# --------------------------------------------------------------------------- the three samples through SLURM

@pytest.fixture(scope="module")
def samples(cluster, tmp_path_factory, request):
    root = tmp_path_factory.mktemp("slurm-samples")
    queue, results = root / "queue", root / "results"
    for c in SAMPLES:
        shutil.copytree(REPO / "samples" / "queue" / c, queue / c)
    cfg = root / "config.yaml"
    cfg.write_text(f"queue: {queue}\nresults: {results}\n")
    env = {"root": root, "queue": queue, "results": results, "cfg": cfg}
    first_id = last_job_id(cluster["since"])
    t0 = time.time()
    r1 = nightly(env)
    seconds = time.time() - t0
    rows1 = sacct(cluster["since"], first_id)
    settled(cluster["since"], [r["JobIDRaw"] for r in rows1])
    rows1 = sacct(cluster["since"], first_id)
    show(request.config, f"\nsacct, first nightly run through SLURM ({seconds:.0f} s, "
                         f"load {os.getloadavg()[0]:.1f}):\n{sacct_table(rows1)}")
    stamps = {c: (results / c / "summary.json").stat().st_mtime_ns for c in SAMPLES
              if (results / c / "summary.json").exists()}
    second_id = last_job_id(cluster["since"])
    r2 = nightly(env)
    rows2 = sacct(cluster["since"], second_id)
    return {**env, "run1": r1, "run2": r2, "rows1": rows1, "rows2": rows2, "seconds": seconds, "stamps": stamps,
            "steps": sacct(cluster["since"], first_id, steps=True)}


def test_every_customer_job_ran_as_a_completed_slurm_job(samples):
    r = samples["run1"]
    assert r.returncode in (0, 1), r.stdout + r.stderr
    jobs = customer_jobs(samples["rows1"])
    for c in SAMPLES:
        for rule in ("validate", "build"):
            assert (rule, c) in jobs, f"no SLURM job for {rule} of {c}:\n{sacct_table(samples['rows1'])}"
            assert jobs[rule, c]["State"] == "COMPLETED", jobs[rule, c]
    assert len(samples["rows1"]) == 2 * len(SAMPLES), sacct_table(samples["rows1"])
    # one Snakemake run: the executor names every job of a run by the run's id
    assert len({row["JobName"] for row in samples["rows1"]}) == 1
    text = phase1_log(batches(samples["results"])[0])
    assert text.count("has been submitted with SLURM jobid") == 2 * len(SAMPLES), text[-3000:]


def test_results_equal_a_local_run(samples, sample_batch):
    for c in SAMPLES:
        here = json.loads((samples["results"] / c / "summary.json").read_text())
        local = json.loads((sample_batch["results"] / c / "summary.json").read_text())
        assert here["status"] == local["status"], c
        assert here["reasons"] == local["reasons"], c
        assert here["mesh"]["triangles"] == local["mesh"]["triangles"], c
        assert [w["id"] for w in here["wrinkles"]] == [w["id"] for w in local["wrinkles"]], c
        for w, v in zip(here["wrinkles"], local["wrinkles"]):
            for key in ("measured_depth_mm", "printed_depth_mm", "measured_width_mm"):
                assert w[key] == pytest.approx(v[key], rel=1e-9, abs=1e-9), (c, w["id"], key)
        stl = (samples["results"] / c / "figurine.stl").stat().st_size
        assert stl == 84 + 50 * here["mesh"]["triangles"], c


def test_batch_summary_written(samples):
    data = batch_json(batches(samples["results"])[0])
    status = {row["customer"]: row["status"] for row in data["customers"]}
    assert set(status) == set(SAMPLES)
    assert all(s in ("ok", "warn", "unprintable") for s in status.values()), status
    assert (batches(samples["results"])[0] / "summary.html").read_text().rstrip().endswith("</html>")
    assert samples["run1"].returncode == (1 if data["needs_operator"] else 0), samples["run1"].stdout


def test_second_run_submits_nothing(samples):
    assert samples["run2"].returncode == samples["run1"].returncode, samples["run2"].stdout + samples["run2"].stderr
    assert samples["rows2"] == [], sacct_table(samples["rows2"])
    text = phase1_log(batches(samples["results"])[-1])
    assert "Nothing to be done" in text and "submitted with SLURM jobid" not in text, text[-3000:]
    assert len(batches(samples["results"])) == 2
    for c, t in samples["stamps"].items():
        assert (samples["results"] / c / "summary.json").stat().st_mtime_ns == t, c


def _mb(value: str) -> float:
    """sacct sizes (``123456K``, ``6000M``, ``1.5G``) in MB."""
    m = re.fullmatch(r"([\d.]+)([KMGT]?)n?", value)
    if not m:
        return 0.0
    return float(m.group(1)) * {"K": 1 / 1024, "M": 1, "G": 1024, "T": 1024 * 1024, "": 1 / 1024 / 1024}[m.group(2)]


def test_each_job_fits_the_memory_it_asks_for(samples, request):
    """The requested memory (the rule's mem_mb, sbatch --mem) covers the measured peak: SLURM's MaxRSS of the
    job's steps (the jobstep Snakemake plus the job itself) and the rule's benchmark file (the job alone)."""
    jobs = customer_jobs(samples["rows1"])
    by_job: dict[int, float] = {}
    for step in samples["steps"]:
        by_job[step["job"]] = by_job.get(step["job"], 0.0) + _mb(step["MaxRSS"])
    lines = []
    for (rule, c), job in sorted(jobs.items()):
        asked = _mb(job["ReqMem"])
        peak = by_job.get(job["job"], 0.0)
        bench = samples["results"] / "benchmarks" / c / f"{rule}.tsv"
        rss = float(bench.read_text().splitlines()[1].split("\t")[2])
        lines.append(f"  {rule:<9} {c:<14} asks {asked:6.0f} MB   sacct MaxRSS (all steps) {peak:6.0f} MB   "
                     f"benchmark max_rss {rss:6.0f} MB   {job['Elapsed']}")
        assert peak > 0 and rss > 0, (rule, c, job)
        assert peak < asked and rss < asked, lines[-1]
    show(request.config, "\nmemory per job (asked vs measured):\n" + "\n".join(lines))


# --------------------------------------------------------------------------- faults, on small customers

@pytest.fixture(scope="module")
def scan_bytes() -> bytes:
    m = head_mesh(HeadParams(n_theta=96, n_face_rows=80, n_dome_rows=24))
    return trimesh.exchange.ply.export_ply(m, encoding="binary")


@pytest.fixture(scope="module")
def faults(cluster, tmp_path_factory, scan_bytes, request):
    """Run A: kim-01's build is cancelled (scancel) once it has started; lee-02 runs through.
    Run B: rebuilds kim-01; while its job runs the node goes down, stays down a while, then comes back."""
    env = make_root(tmp_path_factory.mktemp("slurm-faults"), scan_bytes)
    before = folder_fingerprint(env["queue"])
    results, since, node = env["results"], cluster["since"], cluster["node"]
    out = {"env": env}

    # run A: scancel mid-run
    first = last_job_id(since)
    p = start(env, "run-a")
    build_log = results / "logs" / "kim-01" / "build.log"

    def kim_build_running():
        running = [j for j in squeue("rule_build_wildcards_kim-01") if j["state"] == "RUNNING"]
        # mid-run: the job is running in SLURM and the build has begun writing its log
        return running[0]["id"] if running and build_log.exists() and build_log.stat().st_size > 0 else None

    try:
        wait_for(kim_build_running, p, "kim-01's build running in SLURM", timeout=1800)
        cancelled = kim_build_running()
        _run(["scancel", cancelled])
        out["a_rc"] = p.wait(timeout=1800)
    except BaseException:
        abandon(p, CUSTOMERS)
        raise
    out["a_out"] = (env["root"] / "run-a.out").read_text()
    out["a_batch"] = batch_json(batches(results)[-1])
    settled(since, [cancelled])
    out["a_rows"] = sacct(since, first)
    out["cancelled"] = cancelled
    out["a_summaries"] = {c: (results / c / "summary.json").stat().st_mtime_ns for c in ("kim-01", "lee-02")
                          if (results / c / "summary.json").exists()}

    # run B: the node goes down under kim-01's rebuild
    second = last_job_id(since)
    p = start(env, "run-b")
    try:
        wait_for(lambda: any(j["state"] == "RUNNING" for j in squeue("rule_build_wildcards_kim-01")), p,
                 "kim-01's rebuild running in SLURM", timeout=1800)
        job = squeue("rule_build_wildcards_kim-01")[0]["id"]
        down = _run(["scontrol", "update", f"nodename={node}", "state=down", "reason=wrinkleproc test: node down"])
        assert down.returncode == 0, down.stderr
        t_down = time.time()
        seen = []
        while time.time() - t_down < DOWN_S:  # the batch waits: Snakemake runs on, the job is back in the queue
            assert p.poll() is None, f"the nightly run ended (exit {p.returncode}) while the node was down"
            seen += [j["state"] + " " + j["reason"] for j in squeue("rule_build_wildcards_kim-01")]
            time.sleep(1)
        out["while_down"] = {
            "states": seen, "alive": p.poll() is None,
            "node": _run(["sinfo", "-h", "-n", node, "-o", "%T"]).stdout.strip(),
            "kim_summary": (results / "kim-01" / "summary.json").exists(),
            "temps": assert_nothing_truncated(results),
            "lee_same": (results / "lee-02" / "summary.json").stat().st_mtime_ns == out["a_summaries"].get("lee-02"),
        }
        _run(["scontrol", "update", f"nodename={node}", "state=resume"])
        # SLURM holds a requeued job for about 2 minutes (BeginTime) before it starts it again; the
        # operator who brought the node back releases it at once, as the README says
        _run(["scontrol", "update", f"jobid={job}", "starttime=now"])
        out["b_rc"] = p.wait(timeout=1800)
    except BaseException:
        _run(["scontrol", "update", f"nodename={node}", "state=resume"])
        abandon(p, CUSTOMERS)
        raise
    out["b_out"] = (env["root"] / "run-b.out").read_text()
    out["b_batch"] = batch_json(batches(results)[-1])
    rows = sacct(since, second)
    settled(since, [r["JobIDRaw"] for r in rows])
    out["b_rows"] = sacct(since, second)
    out["b_job"] = job
    out["queue_same"] = folder_fingerprint(env["queue"]) == before
    show(request.config, f"\nsacct, run A (scancel {cancelled}):\n{sacct_table(out['a_rows'])}"
                         f"\nsacct, run B (node {node} down for {DOWN_S} s under job {job}):\n{sacct_table(out['b_rows'])}"
                         f"\nsqueue while the node was down: {sorted(set(out['while_down']['states']))}")
    return out


def test_scancel_mid_run_is_a_failed_customer_in_the_batch_summary(faults):
    status = {row["customer"]: row for row in faults["a_batch"]["customers"]}
    assert status["kim-01"]["status"] == "error", status["kim-01"]
    assert status["kim-01"]["log"] and "see the log" in status["kim-01"]["reasons"][0]
    assert "kim-01" in faults["a_batch"]["needs_operator"]
    assert status["lee-02"]["status"] in ("ok", "warn"), status["lee-02"]
    assert faults["a_rc"] == 1, faults["a_out"]
    assert "kim-01" not in faults["a_summaries"]
    jobs = customer_jobs(faults["a_rows"])
    assert jobs["build", "kim-01"]["State"].startswith("CANCELLED"), sacct_table(faults["a_rows"])
    assert jobs["build", "kim-01"]["JobIDRaw"] == faults["cancelled"]
    assert all(jobs[r, c]["State"] == "COMPLETED" for r, c in jobs if (r, c) != ("build", "kim-01"))


def test_next_nightly_rebuilds_exactly_the_cancelled_customer(faults):
    jobs = customer_jobs(faults["b_rows"])
    assert set(jobs) == {("build", "kim-01")}, sacct_table(faults["b_rows"])
    assert jobs["build", "kim-01"]["State"] == "COMPLETED"
    status = {row["customer"]: row["status"] for row in faults["b_batch"]["customers"]}
    assert status["kim-01"] in ("ok", "warn") and status["lee-02"] in ("ok", "warn"), status
    assert faults["b_rc"] == 0, faults["b_out"]
    results = faults["env"]["results"]
    assert (results / "lee-02" / "summary.json").stat().st_mtime_ns == faults["a_summaries"]["lee-02"]
    assert faults["queue_same"]


def test_node_down_leaves_the_batch_waiting_not_corrupt(faults):
    w = faults["while_down"]
    assert w["alive"], "the nightly run did not wait for the node"
    assert w["node"].startswith("down"), w
    assert any(s.startswith("PENDING") for s in w["states"]), w["states"]  # requeued, waiting for a node
    assert not w["kim_summary"], "kim-01 has a summary.json although its job never finished"
    assert w["lee_same"]
    # after the node came back the same job ran to the end, and nothing else was submitted
    assert faults["b_rows"] and {r["JobIDRaw"] for r in faults["b_rows"]} == {faults["b_job"]}
    assert_nothing_truncated(faults["env"]["results"])
