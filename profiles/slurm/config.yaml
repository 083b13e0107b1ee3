# SLURM via snakemake-executor-plugin-slurm (a dependency of wrinkleproc).
#   wrinkleproc nightly -- --profile profiles/slurm      or      snakemake --profile profiles/slurm
# Tested against a real one-node cluster (tests/cluster/slurm-up.sh, tests/test_slurm.py; README
# "On a cluster"). For your site change the partition and the account below; memory and runtime
# come from each rule's `resources:` in workflow/rules/*.smk (measured peaks, see the README).
# The repository, the queue and results must be on a filesystem the nodes share, and the nodes
# need the same Python environment at the same path (jobs run Snakemake with the submitting
# interpreter and inherit its environment: sbatch --export=ALL).
executor: slurm
jobs: 50
keep-going: true
rerun-incomplete: true
latency-wait: 60
# Job states from squeue, not sacct: the plugin (2.8.0) takes sacct's "CANCELLED by <uid>" (a job
# cancelled with scancel) for a running job and would wait for it forever; squeue says "CANCELLED".
# squeue keeps a finished job for MinJobAge (SLURM's default 300 s), longer than the plugin's longest
# poll interval (180 s); on a cluster with MinJobAge < 3 x the interval below the plugin falls back
# to sacct by itself. Accounting (slurmdbd) is still needed: the account check (sacctmgr), a failed
# node's name, and `sacct` for the operator (and the tests).
slurm-status-command: squeue
# the first status poll this long after a submission, then more slowly while nothing finishes
slurm-init-seconds-before-status-checks: 20
# a job whose node fails (NODE_FAIL) is put back in the queue by SLURM and Snakemake waits for it
slurm-requeue: true
default-resources:
  slurm_partition: "cpu"        # your site's partition
  slurm_account: "figurines"    # your site's account
  runtime: 30                   # minutes, for a rule that declares none
