# Snakemake script: the batch summary (HTML, TSV, JSON) over the whole queue.
import logging

from wrinkleproc.batch import write_batch_summary

logging.basicConfig(filename=snakemake.log[0], level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
write_batch_summary(snakemake.params.queue, snakemake.params.results, snakemake.output.html)
