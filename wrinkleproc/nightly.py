"""``wrinkleproc nightly``: the shop's nightly run.

1. one run at a time: an exclusive ``flock`` on ``<results>/.nightly.lock``; a second run
   started meanwhile exits at once (exit 75) saying who holds the lock;
2. recovery: ``snakemake --unlock`` when a killed run left Snakemake's lock files (safe: we
   hold the only lock), then
3. phase 1: build every READY customer with ``--keep-going --rerun-incomplete``;
4. phase 2: the batch summary over what exists, then Snakemake's own report — both even
   when some customers failed (workflow.md, trap 1).

Exit 0 when no customer needs an operator, 1 when any is rejected, unprintable or in
error (or a phase failed), 75 when another run holds the lock.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import yaml

from wrinkleproc.config import REPO_ROOT, load_config

EXIT_BUSY = 75

#: the profile Snakemake loads by itself when run from the repository (local runs)
DEFAULT_PROFILE = REPO_ROOT / "profiles" / "default"

#: phase 1's job-rate limit on a large queue.  Snakemake's default (100/1s) makes its scheduler
#: loop wake every second after each job event, and the wake-ups add up (each one schedules the
#: next, a threading.Timer per wake): with a queue of 100 customers its main process spent 5 of
#: the first 16 minutes of CPU re-reading every ready job's inputs (JobScheduler.update_input_sizes).
#: A longer timespan wakes it that much less often (30 small customers, 1000/60s: Snakemake's CPU
#: 26.5 -> 8.6 s) but Snakemake's exit waits for its last timer (they are not daemon threads):
#: up to one timespan more per run.  So 1000/10s, and only from RATE_LIMIT_QUEUE ready folders on,
#: where 10 s is nothing against the night (README "Running nightly").  Arguments after ``--`` win.
RATE_LIMIT = ["--max-jobs-per-timespan", "1000/10s"]
RATE_LIMIT_QUEUE = 20


def rate_limit_args(ready: int) -> list[str]:
    """Phase 1's job-rate arguments for a queue with ``ready`` READY folders (see RATE_LIMIT)."""
    return list(RATE_LIMIT) if ready >= RATE_LIMIT_QUEUE else []


def may_use_slurm(args: list[str], environ=None, cwd: Path | None = None) -> bool:
    """Whether a Snakemake started with ``args`` (in ``cwd``) may submit to SLURM: a SLURM executor
    on its command line or in its profile (``--profile``, ``$SNAKEMAKE_PROFILE``, else the workflow's
    ``profiles/default``, which Snakemake loads when no profile is named).  A profile that is not a
    readable folder here (a name Snakemake looks up elsewhere) may."""
    env = os.environ if environ is None else environ
    executor = profile = None
    for i, a in enumerate(args):
        value = args[i + 1] if i + 1 < len(args) else ""
        if a in ("-e", "--executor") or a.startswith("--executor="):
            executor = a.split("=", 1)[1] if "=" in a else value
        elif a == "--profile" or a.startswith("--profile="):
            profile = a.split("=", 1)[1] if "=" in a else value
    if executor is not None:
        return executor.startswith("slurm")
    profile = profile or env.get("SNAKEMAKE_PROFILE")
    folder = Path(cwd or ".", profile) if profile else DEFAULT_PROFILE
    try:
        settings = yaml.safe_load((folder / "config.yaml").read_text()) or {}
    except (OSError, yaml.YAMLError):
        return profile is not None  # a profile we cannot read may choose SLURM; no default profile: local
    return str(settings.get("executor", "")).startswith("slurm") if isinstance(settings, dict) else True


def snakemake_env(args: list[str], environ=None, cwd: Path | None = None) -> dict:
    """The environment of a Snakemake start: for one that cannot use SLURM, ``SLURM_CONF`` is an
    empty file.  Snakemake imports every installed executor plugin as it starts, and the SLURM one
    (snakemake-executor-plugin-slurm 2.8, installed for profiles/slurm) runs ``scontrol show
    config`` then, for a help text (job_status_query.get_min_job_age, timeout 10 s): where SLURM's
    client is installed and no controller answers, every start waited those 10 s (`snakemake
    --version`: 11.0 s wall, 1.8 s CPU).  With an empty configuration scontrol fails at once
    (3 ms) and the plugin's help text says so; nothing else in a local run asks SLURM anything."""
    env = dict(os.environ if environ is None else environ)
    if not may_use_slurm(args, env, cwd):
        env["SLURM_CONF"] = os.devnull
    return env


def _snakemake(args: list[str], cwd: Path, log) -> int:
    cmd = [sys.executable, "-m", "snakemake", *args]
    print("+ " + " ".join(cmd), file=log, flush=True)
    return subprocess.run(cmd, cwd=cwd, stdout=log, stderr=subprocess.STDOUT,
                          env=snakemake_env(args, cwd=cwd)).returncode


def stale_lock(workdir: Path) -> bool:
    """Snakemake's own lock files (``.snakemake/locks``) left in ``workdir`` by a run that was
    killed: with ours held, no other Snakemake runs here, so they are stale."""
    locks = workdir / ".snakemake" / "locks"
    return locks.is_dir() and any(locks.iterdir())


def nightly(*, cores: str = "all", configfile: str | None = None, workdir: Path = REPO_ROOT,
            extra: list[str] | None = None, quiet: bool = False) -> int:

    cfg = load_config(configfile)
    results = Path(workdir, cfg["results"])
    results.mkdir(parents=True, exist_ok=True)
    lock_path = results / ".nightly.lock"
    lock = open(lock_path, "a+")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.seek(0)
        holder = lock.read().strip() or "another process"
        print(f"another nightly run is active ({holder}); this one exits without doing anything.", file=sys.stderr)
        return EXIT_BUSY
    lock.seek(0)
    lock.truncate()
    lock.write(f"pid {os.getpid()} since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
    lock.flush()
    batch = time.strftime("%Y%m%dT%H%M%S")
    batch_dir = results / "batches" / batch
    batch_dir.mkdir(parents=True, exist_ok=True)
    common = ["--snakefile", str(REPO_ROOT / "Snakefile")]
    if configfile:
        common += ["--configfile", str(Path(configfile).resolve())]
    t0 = time.time()
    with open(batch_dir / "nightly.log", "a") as log:
        out = sys.stdout if not quiet else log
        if stale_lock(Path(workdir)):  # a killed run's; each Snakemake start costs seconds, so only then
            _snakemake([*common, "--unlock"], workdir, log)
        ready = sum(1 for _ in Path(workdir, cfg["queue"]).glob("*/READY"))
        rc1 = _snakemake([*common, "--cores", str(cores), "--keep-going", "--rerun-incomplete",
                          *rate_limit_args(ready), *(extra or [])],
                         workdir, log)
        target = str(Path(cfg["results"]) / "batches" / batch / "summary.html")
        rc2 = _snakemake([*common, "--cores", "1", "--rerun-incomplete", target], workdir, log)
        rc3 = _snakemake([*common, "--report", str(Path(cfg["results"]) / "batches" / batch / "snakemake-report.html"),
                          target], workdir, log)
    summary_json = batch_dir / "summary.json"
    if not summary_json.exists():
        print(f"the batch summary was not written; see {batch_dir / 'nightly.log'}", file=sys.stderr)
        return 1
    data = json.loads(summary_json.read_text())
    c = data["counts"]
    print(f"batch {batch}: " + ", ".join(f"{v} {k}" for k, v in c.items()) + f" in {time.time() - t0:.0f} s",
          file=out)
    print(f"summary: {batch_dir / 'summary.html'}", file=out)
    if data["needs_operator"]:
        print("needs an operator: " + ", ".join(data["needs_operator"]), file=out)
    if rc3 != 0:
        print(f"warning: snakemake --report failed (exit {rc3}); see {batch_dir / 'nightly.log'}", file=sys.stderr)
    failed = bool(data["needs_operator"]) or rc2 != 0
    if rc1 != 0 and not any(r["status"] == "error" for r in data["customers"]):
        failed = True
    return 1 if failed else 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cores", default="all", help="cores for phase 1 (default: all)")
    parser.add_argument("--config", help="configuration file merged over config/config.yaml")
    parser.add_argument("--workdir", default=str(REPO_ROOT), help="folder the queue and results paths are relative to")
    parser.add_argument("snakemake_args", nargs=argparse.REMAINDER,
                        help="extra Snakemake arguments after --, e.g. -- --executor slurm --jobs 50")


def run(args: argparse.Namespace) -> int:
    extra = [a for a in args.snakemake_args if a != "--"]
    return nightly(cores=args.cores, configfile=args.config, workdir=Path(args.workdir), extra=extra)
