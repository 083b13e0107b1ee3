# Snakemake script: every stage for one customer. Exits non-zero only on an internal error.
import logging

from wrinkleproc.workflow_jobs import build_job

logging.basicConfig(filename=snakemake.log[0], level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
build_job(snakemake.params.folder, snakemake.params.out, snakemake.config)
