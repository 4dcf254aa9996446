rule grid:
    input:
        unpack(stage_inputs("grid")),
    output:
        strain="results/{run}/strain.nc",
    params:
        scene=job_param("grid", "scene_file"),
    wildcard_constraints:
        run=runs_of("grid"),
    log:
        "logs/{run}/grid.log",
    benchmark:
        "results/{run}/benchmark/grid.tsv"
    shell:
        "python -m pipeline.grid --scene {params.scene} --input {input.dem} --out {output.strain} > {log} 2>&1"
