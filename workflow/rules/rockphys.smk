rule rockphys:
    input:
        unpack(stage_inputs("rockphys")),
    output:
        model="results/{run}/model.nc",
    params:
        scene=job_param("rockphys", "scene_file"),
    wildcard_constraints:
        run=runs_of("rockphys"),
    log:
        "logs/{run}/rockphys.log",
    benchmark:
        "results/{run}/benchmark/rockphys.tsv"
    shell:
        "python -m pipeline.rockphys --scene {params.scene} --input {input.strain} --out {output.model} > {log} 2>&1"
