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
    # One OpenMP thread per job: parallelism comes from running realizations side by side
    # (OpenMP with 2 threads has stalled erratically on 2-core machines).
    threads: 1
    shell:
        "python -m pipeline.seismic --scene {input.scene} --input {input.model} "
        "--out {output.shots} --threads {threads} --realization {wildcards.k} > {log} 2>&1"
