rule pack:
    input:
        unpack(stage_inputs("pack")),
    output:
        packing="results/{run}/packing.nc",
    params:
        scene=job_param("pack", "scene_file"),
        realization=job_param("pack", "realization"),
    wildcard_constraints:
        run=runs_of("pack"),
    log:
        "logs/{run}/pack.log",
    benchmark:
        "results/{run}/benchmark/pack.tsv"
    shell:
        "python -m pipeline.pack --scene {params.scene} --realization {params.realization} "
        "--out {output.packing} > {log} 2>&1"
