# Snakemake script: validate one customer folder (never fails for bad input).
import logging

from wrinkleproc.workflow_jobs import validate_job

logging.basicConfig(filename=snakemake.log[0], level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
validate_job(snakemake.params.folder, snakemake.output[0], snakemake.config)
