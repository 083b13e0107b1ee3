# Customer discovery and input functions.
import os
import re
from pathlib import Path

QUEUE = str(config["queue"]).rstrip("/")
RESULTS = str(config["results"]).rstrip("/")

# Trap 3 (workflow.md): the regex is inline so nested folders never match.
# A folder whose name is not a customer id (spaces, accents, ...) is left out here, or its
# target would match no rule and stop the whole batch; the batch summary lists it as rejected.
CUSTOMERS = sorted(
    c
    for c in glob_wildcards(f"{QUEUE}/{{customer,[^/]+}}/READY").customer
    if re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}", c)
)


wildcard_constraints:
    customer=r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}",
    batch=r"[0-9T:-]+",


def customer_files(wildcards):
    """Every regular file of the customer folder: a changed file reruns the customer."""
    folder = Path(QUEUE) / wildcards.customer
    return sorted(
        str(p)
        for p in folder.iterdir()
        if p.is_file() and not p.is_symlink() and not p.name.startswith(".")
    )


def scan_mb(files):
    """Size of the customer's scan file in MB: a job's memory and time grow with it (README "On a cluster")."""
    return sum(os.path.getsize(f) for f in files if Path(f).name.startswith("scan.")) / 1e6
