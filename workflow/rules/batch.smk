# Phase 2 of the nightly run: the batch summary over whatever phase 1 produced.


rule batch_summary:
    input:
        existing_summaries,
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
        results=RESULTS,
    log:
        f"{RESULTS}/logs/batch-{{batch}}.log",
    benchmark:
        f"{RESULTS}/benchmarks/batch-{{batch}}.tsv"
    conda:
        "../envs/wrinkleproc.yaml"
    script:
        "../scripts/batch.py"
