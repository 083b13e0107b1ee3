# A generic batch scheduler (qsub, bsub, ...): Snakemake submits each job with
# `cluster-generic-submit-cmd <jobscript>` and polls `cluster-generic-status-cmd <jobid>`.
# As committed it points at a local fake scheduler (profiles/cluster-generic/fake-*.sh), which is how
# the tests prove the workflow runs under a scheduler; replace the two commands with your site's.
#   snakemake --profile profiles/cluster-generic
executor: cluster-generic
cluster-generic-submit-cmd: "profiles/cluster-generic/fake-submit.sh"
cluster-generic-status-cmd: "profiles/cluster-generic/fake-status.sh"
jobs: 4
keep-going: true
rerun-incomplete: true
latency-wait: 10
max-status-checks-per-second: 5
default-resources:
  mem_mb: 6000
  runtime: 30
