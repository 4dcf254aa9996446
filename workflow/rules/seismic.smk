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
        run=runs_of("seismic", exclude=BATCHED_SHOTS),
    log:
        "logs/{run}/seismic.log",
    benchmark:
        "results/{run}/benchmark/seismic.tsv"
    # OpenMP threads of the job's Operator: one by default (realizations run side by side,
    # one process each; OpenMP with 2 threads has stalled erratically on 2-core machines);
    # on a many-core machine with few realizations: `snakemake --set-threads seismic=8`.
    # One job per realization where no batched job (seismic_batch.smk) writes the file: study
    # runs, and every realization with `acquisition.realizations_per_process: 1` (then a new
    # seed adds a job and re-runs nobody else's shots). A later job loads the Operator the
    # first one built from the on-disk operator cache (FAULTDEM_OPERATOR_CACHE, default a
    # per-user directory in the temp dir).
    threads: 1
    shell:
        "OMP_NUM_THREADS={threads} python -m pipeline.seismic --scene {params.scene} --input {input.model} "
        "--out {output.shots} --threads {threads} --realization {params.realization} {params.options} > {log} 2>&1"
