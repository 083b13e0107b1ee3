# SLURM via snakemake-executor-plugin-slurm (pip install snakemake-executor-plugin-slurm).
#   wrinkleproc nightly -- --profile profiles/slurm      or      snakemake --profile profiles/slurm
# The shared filesystem must hold the repository, the queue and results; the nodes need the
# project installed (pip install -e .) or --software-deployment-method conda.
executor: slurm
jobs: 50
keep-going: true
rerun-incomplete: true
latency-wait: 60
default-resources:
  slurm_partition: "cpu"        # your site's partition
  slurm_account: "figurines"    # your site's account
  mem_mb: 6000
  runtime: 30                   # minutes
set-resources:
  build:
    mem_mb: 8000
    cpus_per_task: 2
