# Phase 2 of the nightly run: the batch summary over whatever phase 1 produced.
# No inputs on purpose: it reads results/ as it is (trap 1), and it must never make
# Snakemake rebuild a customer in phase 2 (a declared summary.json input would, e.g. after
# a config change). Each batch has its own timestamped output, so it always runs.


rule batch_summary:
    output:
        html=report(
            f"{RESULTS}/batches/{{batch}}/summary.html",
            category="Batch",
            caption="../report/batch.rst",
        ),
        tsv=f"{RESULTS}/batches/{{batch}}/summary.tsv",
        json=f"{RESULTS}/batches/{{batch}}/summary.json",
    params:
        queue=QUEUE,
        results=lambda wildcards, output: str(Path(output.html).parents[2]),
    log:
        f"{RESULTS}/logs/batch-{{batch}}.log",
    benchmark:
        f"{RESULTS}/benchmarks/batch-{{batch}}.tsv"
    conda:
        "../envs/wrinkleproc.yaml"
    script:
        "../scripts/batch.py"
