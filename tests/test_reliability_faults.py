"""Faults in the nightly run: SIGKILL in the middle of each stage, two runs at once, a folder added mid-run.

The real workflow runs (Snakemake, every stage, reports) over small customers (a low-resolution
scan of the sample head, one stroke, coarse carving) so a kill-and-recover cycle costs seconds.
After every kill: no file under a final name is truncated (every JSON parses, every PNG decodes,
every STL/PLY loads with as many triangles as its header says, every PDF ends), nothing links
to a ``.tmp-*`` file; the next ``wrinkleproc nightly`` recovers by itself (stale Snakemake lock,
incomplete jobs) and ends with every customer built.  The queue never changes by a byte.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import small_folder, small_scan_bytes, snapshot
from wrinkleproc.nightly import snakemake_env
from wrinkleproc.pipeline import OUTPUTS

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow
CUSTOMERS = ("kim-01", "lee-02")


@pytest.fixture(scope="module")
def scan_bytes() -> bytes:
    return small_scan_bytes()


def make_root(root: Path, scan_bytes: bytes, customers=CUSTOMERS) -> dict:
    queue, results = root / "queue", root / "results"
    for c in customers:
        small_folder(queue / c, scan_bytes)
    cfg = root / "config.yaml"
    cfg.write_text(f"queue: {queue}\nresults: {results}\ncarving:\n  k: 2\n  floor_mm: 0.5\nreport:\n  supersample: 1\n")
    return {"root": root, "queue": queue, "results": results, "cfg": cfg}


def start(env: dict, tag: str) -> subprocess.Popen:
    """`wrinkleproc nightly` in its own process group (so SIGKILL takes Snakemake and its jobs too)."""
    out = open(env["root"] / f"{tag}.out", "w")
    return subprocess.Popen([sys.executable, "-m", "wrinkleproc", "nightly", "--cores", "2", "--config",
                             str(env["cfg"]), "--workdir", str(env["root"])], stdout=out, stderr=subprocess.STDOUT,
                            start_new_session=True)


def run(env: dict, tag: str, timeout: float = 900) -> tuple[int, str]:
    p = start(env, tag)
    rc = p.wait(timeout=timeout)
    return rc, (env["root"] / f"{tag}.out").read_text()


def latest_log(results: Path) -> str:
    batches = sorted((results / "batches").iterdir()) if (results / "batches").is_dir() else []
    return (batches[-1] / "nightly.log").read_text() if batches else ""


def wait_for(pred, p: subprocess.Popen, what: str, timeout: float = 600, poll: float = 0.05) -> None:
    t0 = time.time()
    while not pred():
        if p.poll() is not None:
            raise AssertionError(f"the run ended (exit {p.returncode}) before {what}")
        if time.time() - t0 > timeout:
            os.killpg(p.pid, signal.SIGKILL)
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(poll)


def kill(p: subprocess.Popen) -> None:
    os.killpg(p.pid, signal.SIGKILL)
    p.wait(timeout=60)
    # the jobs (Snakemake's script processes) are in the same group; wait until none is left
    for _ in range(200):
        try:
            os.killpg(p.pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)


# --------------------------------------------------------------------------- completeness of outputs


def _ply_faces_in_header(path: Path) -> int:
    head = path.read_bytes()[:4096]
    return int(re.search(rb"element\s+face\s+(\d+)", head).group(1))


def assert_complete(path: Path) -> None:
    """``path`` (a final name) holds a whole file of its kind."""
    import trimesh
    from PIL import Image

    s = path.suffix.lower()
    data = path.read_bytes()
    assert data, f"{path} is empty"
    if s == ".json":
        json.loads(data)
    elif s == ".png":
        with Image.open(path) as im:
            im.load()
    elif s == ".stl":
        n = struct.unpack("<I", data[80:84])[0]
        assert n > 0 and len(data) == 84 + 50 * n, f"{path}: {len(data)} bytes for {n} facets"
        assert len(trimesh.load(path, process=False).faces) == n
    elif s == ".ply":
        m = trimesh.load(path, process=False)
        assert len(m.faces) == _ply_faces_in_header(path) > 0, path
    elif s == ".npy":
        np.load(path)
    elif s == ".pdf":
        assert data.startswith(b"%PDF-") and b"%%EOF" in data[-1024:], f"{path} is cut short"
    elif s == ".html":
        assert data.rstrip().endswith(b"</html>"), f"{path} is cut short"


def assert_nothing_truncated(results: Path) -> list[Path]:
    """Every final-named output is complete; no report or summary names a temporary file.  Returns the
    temporary files found (a killed write leaves them; nothing may read them)."""
    temps = []
    for p in sorted(results.rglob("*")):
        if not p.is_file() or ".snakemake" in p.parts:
            continue
        if p.name.startswith(".tmp-"):
            temps.append(p)
            continue
        if p.suffix in (".log", ".tsv", ".lock"):
            continue
        assert_complete(p)
    for html in [*results.glob("*/report.html"), *results.glob("batches/*/summary.html")]:
        for link in re.findall(r'(?:href|src)="([^"#?:]+)"', html.read_text()):
            target = (html.parent / link)
            assert ".tmp-" not in link, f"{html} links to a temporary file {link}"
            if target.exists() and target.is_file():
                assert_complete(target)
    for summ in results.glob("*/summary.json"):
        outputs = json.loads(summ.read_text()).get("outputs", {})
        assert not any(".tmp-" in str(k) + str(v) for k, v in outputs.items()), summ
    return temps


def stale_snakemake_lock(root: Path) -> bool:
    locks = root / ".snakemake" / "locks"
    return locks.is_dir() and any(locks.iterdir())


# --------------------------------------------------------------------------- kill in every stage


def _fresh(path: Path, t0_ns: int) -> bool:
    """``path`` exists and was written by the run started at ``t0_ns`` (not left by an earlier one)."""
    try:
        return path.stat().st_mtime_ns >= t0_ns
    except FileNotFoundError:
        return False


def _run_log(results: Path, t0: int) -> Path | None:
    """This run's nightly.log (its batch folder is new; an earlier run's log is older than ``t0``)."""
    batches = sorted((results / "batches").iterdir()) if (results / "batches").is_dir() else []
    return next((b / "nightly.log" for b in reversed(batches) if _fresh(b / "nightly.log", t0)), None)


def _log_job(results: Path, t0: int, rule: str, customer: str | None = None) -> bool:
    """This run's Snakemake log shows ``rule`` started (for ``customer``)."""
    log = _run_log(results, t0)
    jobs = re.split(r"^(?=(?:local)?rule \w+:$)", log.read_text(), flags=re.M) if log else []
    return any(re.match(rf"(?:local)?rule {rule}:", j) and (customer is None or f"customer={customer}\n" in j)
               for j in jobs)


def _exists(path):
    return lambda: path.exists()


def _batch_html(results: Path, t0: int) -> bool:
    log = _run_log(results, t0)
    return bool(log) and (log.parent / "summary.html").exists()


# (stage, trigger, begun, finished), each ``f(results, c, t0)``: ``trigger`` says when to stop the run (the test
# waits for it), ``begun`` is the evidence, looked at once everything has stopped, that the stage has started,
# ``finished`` that it has ended (its own last output exists); c is the first customer's result folder, t0 the
# run's start (files older than it are left from an earlier run).  A kill counts as inside its stage only when
# ``begun`` holds and ``finished`` does not at the moment of the stop, so a trigger that fires too early (in the
# stage before) or too late is a miss, not a pass.  ``begun`` is an output the stage itself writes where it
# writes one before its last (align: alignment.json before strokes3d.json; the report: any preview of its own
# before report.pdf), else the output the stage before writes as its very last statement (carved.ply is stage_carve's
# last line, figurine.stl stage_decimate's, thickness.npy stage_inspect's).  Not ``previews/suggestions.png``
# for the report: suggest writes it, and decide() and the first seconds of rendering come before the report
# writes anything.  Stages in the order pipeline.py runs them (pipeline.STAGES); repair, thicken and relief
# write nothing of their own, so they share carve's window, and decimate (which writes the STL) layout's.
_VALIDATE_JOB = lambda r, c, t0: _log_job(r, t0, "validate", c.name)  # noqa: E731
_ALIGNMENT = lambda r, c, t0: _fresh(c / "alignment.json", t0)  # noqa: E731
_STROKES3D = lambda r, c, t0: _fresh(c / "strokes3d.json", t0)  # noqa: E731
_CARVED = lambda r, c, t0: _fresh(c / "carved.ply", t0)  # noqa: E731
_STL = lambda r, c, t0: _fresh(c / "figurine.stl", t0)  # noqa: E731
_THICKNESS = lambda r, c, t0: _fresh(c / "thickness.npy", t0)  # noqa: E731
_SUGGESTIONS = lambda r, c, t0: _fresh(c / "previews" / "suggestions.png", t0)  # noqa: E731
_FIRST_PREVIEW = lambda r, c, t0: _fresh(c / "previews" / "front_before.png", t0)  # noqa: E731
_REPORT_PREVIEW = lambda r, c, t0: any(_fresh(p, t0) for p in (c / "previews").glob("*.png")  # noqa: E731
                                       if p.name != "suggestions.png")
_PDF = lambda r, c, t0: _fresh(c / "report.pdf", t0)  # noqa: E731
_BATCH_JOB = lambda r, c, t0: _log_job(r, t0, "batch_summary")  # noqa: E731
_BATCH_HTML = lambda r, c, t0: _batch_html(r, t0)  # noqa: E731
KILL_POINTS = [
    ("validate job", _VALIDATE_JOB, _VALIDATE_JOB, lambda r, c, t0: _fresh(c / "validation.json", t0)),
    ("align", _ALIGNMENT, _ALIGNMENT, _STROKES3D),
    ("repair + thicken + relief + carve", _STROKES3D, _STROKES3D, _CARVED),
    ("layout + decimate", _CARVED, _CARVED, _STL),
    ("inspect", _STL, _STL, _THICKNESS),
    ("suggest", _THICKNESS, _THICKNESS, _SUGGESTIONS),
    ("report", _FIRST_PREVIEW, _REPORT_PREVIEW, _PDF),
    ("batch summary (phase 2)", _BATCH_JOB, _BATCH_JOB, _BATCH_HTML),
]
ATTEMPTS = 4  # a stage can be shorter than one poll under load: try again (the restart rebuilds from scratch)
#: the final names a temporary file (``.tmp-<stem>-<random><suffix>``, fileio.atomic_path) may stand for
FINAL_NAMES = {*OUTPUTS, "validation.json", "summary.html", "summary.tsv", "snakemake-report.html"}


def kill_inside(env: dict, stage: str, trigger, begun, finished, first: Path) -> dict:
    """Start a nightly run, SIGSTOP its process group as soon as ``trigger`` holds, look whether ``stage`` is
    running (``begun`` holds, ``finished`` does not), SIGKILL the group."""
    t0 = time.time_ns()
    p = start(env, f"kill-{stage.split()[0]}-{t0}")
    wait_for(lambda: trigger(env["results"], first, t0), p, f"the {stage} stage", timeout=600, poll=0.01)
    os.killpg(p.pid, signal.SIGSTOP)
    time.sleep(0.1)  # every process of the group has stopped: what is on disk now is what the kill leaves
    inside = begun(env["results"], first, t0) and not finished(env["results"], first, t0)
    kill(p)
    return {"inside": inside, "t0": t0}


def _final_name(tmp: Path) -> str:
    m = re.fullmatch(r"\.tmp-(.+)-[A-Za-z0-9_]{6,}(\.[A-Za-z0-9]+)", tmp.name)
    return (m.group(1) + m.group(2)) if m else tmp.name


@pytest.fixture(scope="module")
def killed(tmp_path_factory, scan_bytes):
    """One queue; a nightly run killed inside each stage in turn (each kill followed by a restart); then a run
    to the end."""
    env = make_root(tmp_path_factory.mktemp("kill"), scan_bytes)
    before = snapshot(env["queue"])
    first = env["results"] / CUSTOMERS[0]
    after_kill = []
    for stage, trigger, begun, finished in KILL_POINTS:
        for attempt in range(1, ATTEMPTS + 1):
            k = kill_inside(env, stage, trigger, begun, finished, first)
            temps = assert_nothing_truncated(env["results"]) if env["results"].exists() else []
            after_kill.append({"stage": stage, "attempt": attempt, "inside": k["inside"], "temps": temps,
                               "stale_lock": stale_snakemake_lock(env["root"]),
                               "queue_same": snapshot(env["queue"]) == before,
                               "summary_of_first": (first / "summary.json").exists()})
            if k["inside"]:
                break
    # a write cut short by a kill leaves a temporary file: plant two in each result folder, as a kill mid-write
    # would (the kills above may or may not have hit a write)
    for c in CUSTOMERS:
        (env["results"] / c / ".tmp-figurine-k1ll3d.stl").write_bytes(b"\0" * 80 + struct.pack("<I", 1000) + b"\0" * 100)
        (env["results"] / c / ".tmp-summary-k1ll3d.json").write_text('{"status": "ok", "reas')
    # the kill in phase 2 came after phase 1 had finished; make the final run rebuild one customer as well
    (env["results"] / CUSTOMERS[1] / "summary.json").unlink()
    rc, out = run(env, "final")
    return {**env, "before": before, "after_kill": after_kill, "rc": rc, "out": out,
            "log": latest_log(env["results"])}


def test_every_kill_landed_inside_its_stage_and_left_no_truncated_output(killed):
    """Each kill came while its stage was running (begun, its last output not yet written); after each, every
    final-named file was whole (assert_nothing_truncated, in the fixture) and the queue unchanged."""
    landed = {}
    for k in killed["after_kill"]:
        print(f"{k['stage']:<34} attempt {k['attempt']}: {'inside' if k['inside'] else 'missed'}, "
              f"{len(k['temps'])} temporary file(s), stale lock {k['stale_lock']}")  # shown with -rP
        landed[k["stage"]] = landed.get(k["stage"], False) or k["inside"]
    missed = [s for s, ok in landed.items() if not ok]
    assert not missed, f"no kill landed inside {missed} in {ATTEMPTS} attempts: {killed['after_kill']}"
    assert all(k["queue_same"] for k in killed["after_kill"])
    # a kill inside any phase-1 stage leaves no summary.json (written last): the build counts as not done
    for k in killed["after_kill"]:
        if k["inside"] and k["stage"] not in ("validate job", "batch summary (phase 2)"):
            assert not k["summary_of_first"], k


def test_temporary_files_left_by_the_kills_stand_for_outputs_and_are_cleared(killed):
    """What a kill mid-write leaves is a ``.tmp-<name>-*`` next to the output it was becoming (never under a
    final name); the rebuild of that customer clears it."""
    seen = [t for k in killed["after_kill"] for t in k["temps"]]
    for t in seen:
        assert _final_name(t) in FINAL_NAMES or t.parent.name == "previews", t
    results = killed["results"]
    in_customers = [t for t in seen if t.parent.name in CUSTOMERS or t.parent.parent.name in CUSTOMERS]
    assert not [t for t in in_customers if t.exists()], "a customer's rebuild left a killed write's temporary file"
    # and the ones planted in the customer rebuilt by the final run are gone too
    assert not list((results / CUSTOMERS[1]).glob(".tmp-*")) and not list((results / CUSTOMERS[1]).glob("*/.tmp-*"))


def test_kills_left_a_stale_snakemake_lock_that_the_next_run_cleared(killed):
    # a kill during a Snakemake run leaves its lock: without `--unlock` the next run would refuse to start
    assert any(k["stale_lock"] for k in killed["after_kill"])
    assert killed["rc"] in (0, 1), killed["out"] + killed["log"][-3000:]
    assert "LockException" not in killed["log"]
    assert not stale_snakemake_lock(killed["root"])
    # the final run unlocks exactly when the last kill left a lock (a Snakemake start costs seconds)
    assert (" --unlock" in killed["log"]) == killed["after_kill"][-1]["stale_lock"], killed["log"][:2000]


def test_recovery_rebuilds_and_every_customer_is_complete(killed):
    results = killed["results"]
    data = json.loads((sorted((results / "batches").iterdir())[-1] / "summary.json").read_text())
    rows = {c["customer"]: c for c in data["customers"]}
    for c in CUSTOMERS:
        assert rows[c]["status"] in ("ok", "warn"), rows[c]
        s = json.loads((results / c / "summary.json").read_text())
        for name in ("figurine.stl", "report.html", "report.pdf", "carved.ply", "alignment.json", "inspection.json"):
            assert (results / c / name).is_file(), name
        assert set(s["outputs"]) <= {p.name for p in (results / c).iterdir()}
    # the deleted summary.json was rebuilt, so lee-02 was built again in the final run
    assert re.search(r"^(local)?rule build:", killed["log"], flags=re.M), killed["log"][-3000:]
    assert_nothing_truncated(results)


def test_temporary_files_of_a_killed_write_are_never_trusted_and_are_cleared(killed):
    for c in CUSTOMERS:
        s = json.loads((killed["results"] / c / "summary.json").read_text())
        assert not any(n.startswith(".tmp-") for n in s["outputs"])
        assert ".tmp-" not in (killed["results"] / c / "report.html").read_text()
    # the customer rebuilt in the final run starts by clearing what a killed write left
    assert not list((killed["results"] / CUSTOMERS[1]).glob(".tmp-*"))


def test_queue_untouched_by_kills_and_recovery(killed):
    assert snapshot(killed["queue"]) == killed["before"]


# --------------------------------------------------------------------------- concurrency


@pytest.fixture(scope="module")
def concurrent(tmp_path_factory, scan_bytes):
    """Two nightly runs started together over one queue; during the run an operator moves a finished folder
    into the queue (staging + mv) and starts copying another (no READY yet)."""
    env = make_root(tmp_path_factory.mktemp("conc"), scan_bytes, customers=("ann-01",))
    before = snapshot(env["queue"])
    staging = env["root"] / "staging"
    a, b = start(env, "a"), start(env, "b")
    t0 = time.time()
    # the loser exits at once; which one loses is up to the kernel
    while a.poll() is None and b.poll() is None and time.time() - t0 < 120:
        time.sleep(0.05)
    loser, winner = (a, b) if a.poll() is not None else (b, a)
    loser_rc, loser_out = loser.wait(), (env["root"] / ("a.out" if loser is a else "b.out")).read_text()
    wait_for(_exists(env["results"] / "logs" / "ann-01" / "build.log"), winner, "the build")
    small_folder(staging / "new-02", scan_bytes)
    os.rename(staging / "new-02", env["queue"] / "new-02")  # atomic on one filesystem
    partial = env["queue"] / "copying-03"
    partial.mkdir()
    shutil.copyfile(REPO / "samples" / "queue" / "alice-frontal" / "photo.jpg", partial / "photo.jpg")
    added = {"new-02": snapshot(env["queue"] / "new-02"), "copying-03": snapshot(partial)}
    winner_rc = winner.wait(timeout=900)
    return {**env, "before": before, "added": added, "loser_rc": loser_rc, "loser_out": loser_out,
            "winner_rc": winner_rc, "log": latest_log(env["results"])}


def test_second_run_exits_at_once_with_a_message(concurrent):
    assert concurrent["loser_rc"] == 75
    assert "another nightly run is active (pid" in concurrent["loser_out"]
    assert "exits without doing anything" in concurrent["loser_out"]


def test_folder_added_during_the_run_does_not_break_it(concurrent):
    results = concurrent["results"]
    assert concurrent["winner_rc"] == 0, concurrent["log"][-3000:]
    data = json.loads((sorted((results / "batches").iterdir())[-1] / "summary.json").read_text())
    rows = {c["customer"]: c for c in data["customers"]}
    assert rows["ann-01"]["status"] in ("ok", "warn")
    # the newcomers are not failures: one is queued for the next run, the other is still being copied
    assert rows["new-02"]["status"] == "waiting" and "next nightly run" in rows["new-02"]["reasons"][0]
    assert rows["copying-03"]["status"] == "waiting"
    assert data["needs_operator"] == []
    assert_nothing_truncated(results)
    # the next run would build exactly the newcomer
    dry = subprocess.run([sys.executable, "-m", "snakemake", "--snakefile", str(REPO / "Snakefile"), "--configfile",
                          str(concurrent["cfg"]), "-n", "--cores", "1"], cwd=concurrent["root"], capture_output=True,
                         text=True, timeout=300, env=snakemake_env([]))
    assert re.search(r"^build\s+1$", dry.stdout, flags=re.M), dry.stdout[-2000:]
    assert "new-02" in dry.stdout and "copying-03" not in dry.stdout


def test_queue_untouched_by_concurrent_runs(concurrent):
    queue = concurrent["queue"]
    assert {k: v for k, v in snapshot(queue).items() if k.split("/")[0] == "ann-01"} == concurrent["before"]
    assert snapshot(queue / "new-02") == concurrent["added"]["new-02"]
    assert snapshot(queue / "copying-03") == concurrent["added"]["copying-03"]


# --------------------------------------------------------------------------- a write interrupted on purpose

QUICK = {"carving": {"k": 2, "floor_mm": 0.5}, "suggest": {"in_report": False}}

# A build that SIGKILLs itself in the middle of writing one output: when fileio.atomic_path syncs the
# temporary file of ``target``, half of its bytes are cut off and the process is killed (as a power cut or
# the OOM killer would, between write and rename).
KILL_MID_WRITE = r"""
import json, os, signal, sys
folder, out, target, quick = sys.argv[1:5]
stem, suffix = os.path.splitext(target)
real_fsync = os.fsync

def fsync(fd):
    name = os.path.basename(os.readlink(f"/proc/self/fd/{fd}"))
    if name.startswith(f".tmp-{stem}-") and name.endswith(suffix):
        os.ftruncate(fd, os.fstat(fd).st_size // 2)
        os.kill(os.getpid(), signal.SIGKILL)
    return real_fsync(fd)

os.fsync = fsync
from wrinkleproc.config import load_config
from wrinkleproc.pipeline import process_customer
process_customer(folder, out, config=load_config(overrides=json.loads(quick)), render_previews=False)
"""


@pytest.fixture(scope="module")
def quick_folder(tmp_path_factory, scan_bytes):
    return small_folder(tmp_path_factory.mktemp("midwrite") / "mid-01", scan_bytes)


@pytest.mark.parametrize("target", ["carved.ply", "figurine.stl", "summary.json"])
def test_write_interrupted_on_purpose_leaves_no_truncated_file_under_a_final_name(quick_folder, tmp_path, target):
    """README: a killed run never leaves a truncated file under a final name; summary.json is written last."""
    from wrinkleproc.config import load_config
    from wrinkleproc.pipeline import process_customer

    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-c", KILL_MID_WRITE, str(quick_folder), str(out), target, json.dumps(QUICK)],
                       capture_output=True, text=True, timeout=600)
    stem, suffix = os.path.splitext(target)
    assert r.returncode == -signal.SIGKILL, (
        f"no temporary file of {target} was synced (exit {r.returncode}): is it written under its final name "
        f"directly? {sorted(p.name for p in out.iterdir()) if out.is_dir() else []} {r.stderr[-1500:]}")
    temps = list(out.glob(f".tmp-{stem}-*{suffix}"))
    assert len(temps) == 1 and temps[0].stat().st_size > 0, list(out.iterdir())
    assert not (out / target).exists(), f"{target} exists under its final name after a kill mid-write"
    with pytest.raises(Exception):  # the temporary file really is cut short (it would not load whole)
        assert_complete(temps[0])
    # summary.json is written last: a kill in any write before it, or in its own, leaves none
    assert not (out / "summary.json").exists()
    # everything written before the kill is whole; the only temporary file is the one cut short
    assert assert_nothing_truncated(out) == temps
    assert len([p for p in out.iterdir() if p.is_file() and not p.name.startswith(".tmp-")]) >= 3
    if target == "figurine.stl":  # the rebuild (what the next nightly run does) clears what the kill left
        s = process_customer(quick_folder, out, config=load_config(overrides=QUICK), render_previews=False)
        assert s["status"] in ("ok", "warn"), s["reasons"]
        assert not list(out.glob(".tmp-*"))
        assert_complete(out / "figurine.stl")
        assert_complete(out / "summary.json")


def test_every_output_is_renamed_into_place_and_summary_json_last(quick_folder, tmp_path, monkeypatch):
    """README: every output is written under a temporary name and renamed; summary.json is written last.
    Every rename of the build is recorded: each file in the result folder arrived by a rename from a
    ``.tmp-`` name beside it, and the last rename is summary.json's."""
    import wrinkleproc.fileio as fileio
    from wrinkleproc.config import load_config
    from wrinkleproc.pipeline import process_customer

    renames, summary_seen_before = [], []
    real_replace = os.replace
    out = tmp_path / "out"

    def replace(src, dst, *a, **k):
        renames.append((Path(src), Path(dst)))
        if (out / "summary.json").exists():  # a summary.json already there while other outputs still arrive
            summary_seen_before.append(Path(dst).name)
        return real_replace(src, dst, *a, **k)

    monkeypatch.setattr(fileio.os, "replace", replace)
    s = process_customer(quick_folder, out, config=load_config(overrides=QUICK))  # with the report
    assert s["status"] in ("ok", "warn"), s["reasons"]
    assert renames and renames[-1][1] == out / "summary.json"
    assert not summary_seen_before, f"summary.json existed before these outputs were written: {summary_seen_before}"
    assert all(src.name.startswith(".tmp-") and src.parent == dst.parent for src, dst in renames), renames
    final = {p for p in out.rglob("*") if p.is_file()}
    assert final <= {dst for _, dst in renames}, sorted(map(str, final - {dst for _, dst in renames}))
    assert len([d for _, d in renames if d == out / "summary.json"]) == 1
    assert set(s["outputs"]) == {p.name for p in out.iterdir()}
    # the report (and its previews) came before the summary
    assert {out / "report.html", out / "report.pdf", out / "previews" / "front_before.png"} <= final
    assert not list(out.rglob(".tmp-*"))
