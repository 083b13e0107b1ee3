"""What the Snakemake jobs run (workflow/scripts/*.py are thin wrappers around these)."""

from __future__ import annotations

import logging
import sys

from wrinkleproc.config import load_config
from wrinkleproc.fileio import write_json

log = logging.getLogger("wrinkleproc")


def _config(snakemake_config: dict) -> dict:
    return load_config(overrides=dict(snakemake_config))


def validate_job(folder: str, output: str, snakemake_config: dict) -> None:
    """Check one folder; write validation.json. Bad input is a result, not a failure."""
    from wrinkleproc.validate import check_folder  # local: the validate job must not import the whole pipeline

    r = check_folder(folder, _config(snakemake_config))
    for p in r.problems:
        log.info(p.line())
    log.info("%s: %s", r.customer, "valid" if r.valid else "rejected")
    write_json(output, r.to_json())


def build_job(folder: str, out_dir: str, snakemake_config: dict) -> None:
    """Every stage for one customer. Exit 1 only for an internal error (Snakemake then
    discards the outputs and the next nightly run retries the customer)."""
    from wrinkleproc.pipeline import process_customer  # local: see validate_job

    s = process_customer(folder, out_dir, config=_config(snakemake_config))
    log.info("%s: %s; %s", s["customer"], s["status"], " | ".join(s["reasons"]))
    log.info("timings: %s", s["timings_s"])
    if s["status"] == "error":
        sys.exit(1)
