#!/usr/bin/env bash
# Status of a fake-submit.sh job: running | success | failed
dir="${FAKE_SCHEDULER_DIR:-.snakemake/fake-scheduler}"
cat "$dir/$1.status" 2>/dev/null || echo failed
