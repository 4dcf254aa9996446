rule seismic:
    input:
        scene=rules.scene.output.scene,
        model=f"{RESULTS}/r{{k}}/model.nc",
    output:
        shots=f"{RESULTS}/r{{k}}/shots.nc",
    log:
        f"{LOGS}/r{{k}}/seismic.log",
    benchmark:
        f"{RESULTS}/r{{k}}/benchmark/seismic.tsv"
    # OpenMP threads of the job's Operator: one by default (realizations run side by side,
    # one process each; OpenMP with 2 threads has stalled erratically on 2-core machines);
    # on a many-core machine with few realizations: `snakemake --set-threads seismic=8`.
    # One job per realization: a new seed adds a job and re-runs nobody else's shots. A later
    # job loads the Operator the first one built from the on-disk operator cache
    # (FAULTDEM_OPERATOR_CACHE, default a per-user directory in the temp dir).
    threads: 1
    shell:
        "python -m pipeline.seismic --scene {input.scene} --input {input.model} "
        "--out {output.shots} --threads {threads} --realization {wildcards.k} > {log} 2>&1"
