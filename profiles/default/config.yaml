# Loaded automatically by `snakemake` run from the repository root (local runs).
cores: all
keep-going: true
rerun-incomplete: true
printshellcmds: true
show-failed-logs: true
latency-wait: 5
