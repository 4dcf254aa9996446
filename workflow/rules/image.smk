# Reverse-time migration of one realization's shots (stage `image`, scene output `image`).
# Self-contained: it registers its product with the per-realization targets of common.smk,
# so `rule all` plans image.nc only when the scene's outputs request `image`.
PER_REALIZATION["image"] = "image.nc"


rule image:
    input:
        scene=rules.scene.output.scene,
        shots=f"{RESULTS}/r{{k}}/shots.nc",
        model=f"{RESULTS}/r{{k}}/model.nc",
    output:
        image=f"{RESULTS}/r{{k}}/image.nc",
    log:
        f"{LOGS}/r{{k}}/image.log",
    benchmark:
        f"{RESULTS}/r{{k}}/benchmark/image.tsv"
    # one OpenMP thread per job, as the seismic stage: realizations run side by side
    threads: 1
    shell:
        "python -m pipeline.image --scene {input.scene} --input {input.shots} --model {input.model} "
        "--out {output.image} --threads {threads} > {log} 2>&1"
