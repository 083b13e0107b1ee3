# Per customer: validate the folder (first job), then build everything else.


rule validate:
    input:
        customer_files,
    output:
        f"{RESULTS}/{{customer}}/validation.json",
    params:
        folder=lambda wc: f"{QUEUE}/{wc.customer}",
        limits=config["limits"],
    log:
        f"{RESULTS}/logs/{{customer}}/validate.log",
    benchmark:
        f"{RESULTS}/benchmarks/{{customer}}/validate.tsv"
    conda:
        "../envs/wrinkleproc.yaml"
    script:
        "../scripts/validate.py"


rule build:
    input:
        validation=f"{RESULTS}/{{customer}}/validation.json",
        files=customer_files,
    output:
        summary=f"{RESULTS}/{{customer}}/summary.json",
        html=f"{RESULTS}/{{customer}}/report.html",
        pdf=f"{RESULTS}/{{customer}}/report.pdf",
    params:
        folder=lambda wc: f"{QUEUE}/{wc.customer}",
        out=lambda wc: f"{RESULTS}/{wc.customer}",
        printer=config["printer"],
        stages={k: config.get(k) for k in ("wrinkle_defaults", "alignment", "projection", "carving", "print")},
    log:
        f"{RESULTS}/logs/{{customer}}/build.log",
    benchmark:
        f"{RESULTS}/benchmarks/{{customer}}/build.tsv"
    resources:
        mem_mb=6000,
        runtime=20,
    conda:
        "../envs/wrinkleproc.yaml"
    script:
        "../scripts/build.py"
