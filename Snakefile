# wrinkleproc nightly batch: the table of contents is workflow/Snakefile (see README.md).
include: "workflow/Snakefile"


# Snakemake ignores the default target of an included file (snakemake issues #2056, #2773),
# so the repository root names it here: every READY customer's summary.json.
rule default:
    input:
        rules.all.input,
    default_target: True
