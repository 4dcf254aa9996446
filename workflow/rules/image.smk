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


# Statistics and fault metrics of the images over the realizations, with the report panels.
# Not in `rule all` (common.smk's final targets know only the chain's products): request it
# by name, e.g. `snakemake --cores 2 results/demo/image_ensemble.nc`.
rule image_ensemble:
    input:
        scene=rules.scene.output.scene,
        images=expand(f"{RESULTS}/r{{k}}/image.nc", k=REALIZATIONS),
        strains=expand(f"{RESULTS}/r{{k}}/strain.nc", k=REALIZATIONS),
    output:
        ensemble=f"{RESULTS}/image_ensemble.nc",
        realizations=f"{RESULTS}/report/image/image_realizations.png",
        mean_std=f"{RESULTS}/report/image/image_mean_std.png",
    log:
        f"{LOGS}/image_ensemble.log",
    benchmark:
        f"{RESULTS}/benchmark/image_ensemble.tsv"
    params:
        figures=f"{RESULTS}/report/image",
    shell:
        "python -m pipeline.image.ensemble --scene {input.scene} --images {input.images} "
        "--strains {input.strains} --out {output.ensemble} --figures {params.figures} > {log} 2>&1"
