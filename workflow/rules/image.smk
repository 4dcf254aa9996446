# Reverse-time migration of one realization's shots (stage `image`, scene output `image`).
rule image:
    input:
        unpack(stage_inputs("image")),
    output:
        image="results/{run}/image.nc",
    params:
        scene=job_param("image", "scene_file"),
    wildcard_constraints:
        run=runs_of("image"),
    log:
        "logs/{run}/image.log",
    benchmark:
        "results/{run}/benchmark/image.tsv"
    # one OpenMP thread per job, as the seismic stage: realizations run side by side
    threads: 1
    shell:
        "python -m pipeline.image --scene {params.scene} --input {input.shots} --model {input.model} "
        "--out {output.image} --threads {threads} > {log} 2>&1"

