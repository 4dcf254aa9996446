# `snakemake --cores 2 study`: the speed-against-accuracy sweeps of config/studies/*.yaml,
# each against the finest setting of its scene (pipeline.study). Not part of `all`.
rule study_sweep:
    input:
        study=os.path.join(STUDY_DIR, "{study}.yaml"),
    output:
        study="results/studies/{study}/study.nc",
    params:
        workdir=lambda wildcards, output: os.path.join(os.path.dirname(output.study), "work"),
        plots=lambda wildcards, output: os.path.join(os.path.dirname(output.study), "plots"),
        device=DEM_DEVICE,
    log:
        "logs/studies/{study}.log",
    benchmark:
        "results/studies/{study}/benchmark.tsv"
    resources:
        gpu=1,
    shell:
        "python -m pipeline.study --study {input.study} --out {output.study} --workdir {params.workdir} "
        "--plot {params.plots} --device {params.device} > {log} 2>&1"


rule study:
    input:
        expand("results/studies/{study}/study.nc", study=STUDIES),
