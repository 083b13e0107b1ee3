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
    cfg.write_text(f"queue: {queue}\nresults: {results}\ncarving:\n  k: 2\n  floor_mm: 0.5\n")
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


def wait_for(pred, p: subprocess.Popen, what: str, timeout: float = 600) -> None:
    t0 = time.time()
    while not pred():
        if p.poll() is not None:
            raise AssertionError(f"the run ended (exit {p.returncode}) before {what}")
        if time.time() - t0 > timeout:
            os.killpg(p.pid, signal.SIGKILL)
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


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

def _log_has(results, text):
    return lambda: text in latest_log(results)


def _exists(path):
    return lambda: path.exists()


def _any_png(folder):
    return lambda: folder.is_dir() and any(p.suffix == ".png" for p in folder.iterdir())


# (stage, condition that means the stage has started, given results and the first customer's result folder)
KILL_POINTS = [
    ("validate", lambda r, c: _log_has(r, "rule validate")),
    ("align", lambda r, c: _exists(r / "logs" / c.name / "build.log")),
    ("repair/carve/layout", lambda r, c: _exists(c / "alignment.json")),
    ("inspect", lambda r, c: _exists(c / "figurine.stl")),
    ("report", lambda r, c: _any_png(c / "previews")),
    ("batch summary (phase 2)", lambda r, c: _log_has(r, "rule batch_summary")),
]


@pytest.fixture(scope="module")
def killed(tmp_path_factory, scan_bytes):
    """One queue; a nightly run killed at each stage in turn, each kill followed by a restart; then a run to the end."""
    env = make_root(tmp_path_factory.mktemp("kill"), scan_bytes)
    before = snapshot(env["queue"])
    first = env["results"] / CUSTOMERS[0]
    after_kill = []
    for i, (stage, cond) in enumerate(KILL_POINTS):
        p = start(env, f"kill-{i}")
        wait_for(cond(env["results"], first), p, f"the {stage} stage")
        kill(p)
        temps = assert_nothing_truncated(env["results"]) if env["results"].exists() else []
        after_kill.append({"stage": stage, "stale_lock": stale_snakemake_lock(env["root"]), "temps": temps,
                           "queue_same": snapshot(env["queue"]) == before})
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


def test_every_kill_left_no_truncated_output(killed):
    stages = [k["stage"] for k in killed["after_kill"]]
    assert stages == [k[0] for k in KILL_POINTS]
    assert all(k["queue_same"] for k in killed["after_kill"])


def test_kills_left_a_stale_snakemake_lock_that_the_next_run_cleared(killed):
    # a kill during a Snakemake run leaves its lock: without `--unlock` the next run would refuse to start
    assert any(k["stale_lock"] for k in killed["after_kill"])
    assert killed["rc"] in (0, 1), killed["out"] + killed["log"][-3000:]
    assert "LockException" not in killed["log"]
    assert not stale_snakemake_lock(killed["root"])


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
                         text=True, timeout=300)
    assert re.search(r"^build\s+1$", dry.stdout, flags=re.M), dry.stdout[-2000:]
    assert "new-02" in dry.stdout and "copying-03" not in dry.stdout


def test_queue_untouched_by_concurrent_runs(concurrent):
    queue = concurrent["queue"]
    assert {k: v for k, v in snapshot(queue).items() if k.split("/")[0] == "ann-01"} == concurrent["before"]
    assert snapshot(queue / "new-02") == concurrent["added"]["new-02"]
    assert snapshot(queue / "copying-03") == concurrent["added"]["copying-03"]
