rule seismic:
    input:
        unpack(stage_inputs("seismic")),
    output:
        shots="results/{run}/shots.nc",
    params:
        scene=job_param("seismic", "scene_file"),
        realization=job_param("seismic", "realization"),
        options=job_param("seismic", "options"),
    wildcard_constraints:
        run=runs_of("seismic"),
    log:
        "logs/{run}/seismic.log",
    benchmark:
        "results/{run}/benchmark/seismic.tsv"
    # One OpenMP thread per job: parallelism comes from running realizations side by side
    # (OpenMP with 2 threads has stalled erratically on 2-core machines).
    threads: 1
    shell:
        "python -m pipeline.seismic --scene {params.scene} --input {input.model} "
        "--out {output.shots} --threads {threads} --realization {params.realization} {params.options} > {log} 2>&1"
