rule ensemble:
    input:
        unpack(stage_inputs("ensemble")),
    output:
        ensemble="results/{run}/ensemble.nc",
    params:
        scene=job_param("ensemble", "scene_file"),
        files=upstream_files("ensemble"),
    wildcard_constraints:
        run=runs_of("ensemble"),
    log:
        "logs/{run}/ensemble.log",
    benchmark:
        "results/{run}/benchmark/ensemble.tsv"
    shell:
        "python -m pipeline.ensemble --scene {params.scene} --out {output.ensemble} {params.files} > {log} 2>&1"
