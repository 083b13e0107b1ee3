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
    resources:
        # measured peak (sacct MaxRSS, all steps): 0.4 GB for a 2.4 MB scan, 0.7 GB for 26 MB (1M triangles)
        mem_mb=lambda wc, input: int(1000 + 20 * scan_mb(input)),
        runtime=10,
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
        # measured peak (sacct MaxRSS, all steps): 1.3 GB for a 2.4 MB scan, 2.3 GB for 26 MB (1M triangles);
        # asked: 2 GB + 60 MB per MB of scan (GLB, the densest format, holds a triangle in ~18 bytes)
        mem_mb=lambda wc, input: int(2000 + 60 * scan_mb(input.files)),
        runtime=lambda wc, input: int(20 + scan_mb(input.files) / 4),
    conda:
        "../envs/wrinkleproc.yaml"
    script:
        "../scripts/build.py"
