# Loaded automatically by `snakemake` run from the repository root (local runs).
cores: all
keep-going: true
rerun-incomplete: true
printshellcmds: true
show-failed-logs: true
latency-wait: 5
# Snakemake's default job-rate limit (100/1s) wakes its scheduler loop every second after each
# job event and the wake-ups add up (wrinkleproc/nightly.py RATE_LIMIT): once a minute instead
max-jobs-per-timespan: "1000/60s"
