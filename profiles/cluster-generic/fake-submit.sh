#!/usr/bin/env bash
# A stand-in scheduler for tests: runs the job script in the background, prints a job id.
# The status is kept in $FAKE_SCHEDULER_DIR (default .snakemake/fake-scheduler).
set -euo pipefail
jobscript="${@: -1}"
dir="${FAKE_SCHEDULER_DIR:-.snakemake/fake-scheduler}"
mkdir -p "$dir"
id="fake-$(date +%s%N)-$$"
echo "running" > "$dir/$id.status"
( if bash "$jobscript" > "$dir/$id.out" 2>&1; then echo success; else echo failed; fi > "$dir/$id.status.tmp"
  mv "$dir/$id.status.tmp" "$dir/$id.status" ) </dev/null >/dev/null 2>&1 &
echo "$id"
