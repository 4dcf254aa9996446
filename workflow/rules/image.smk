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


# Statistics and fault metrics of the images over the realizations, with the report panels.
# Not in `rule all`: request it by name, e.g. `snakemake --cores 2 results/demo/image_ensemble.nc`.
# (A target of its own, outside the stage registry: it re-runs when an image or strain file does.)
rule image_ensemble:
    input:
        images=lambda wildcards: SCENE_FILES["image"],
        strains=lambda wildcards: SCENE_FILES["strain"],
    output:
        ensemble=f"{RESULTS}/image_ensemble.nc",
        realizations=f"{RESULTS}/report/image/image_realizations.png",
        mean_std=f"{RESULTS}/report/image/image_mean_std.png",
    log:
        f"logs/{SCENE.name}/image_ensemble.log",
    benchmark:
        f"{RESULTS}/benchmark/image_ensemble.tsv"
    params:
        scene=f"{RESULTS}/scene.yaml",
        figures=f"{RESULTS}/report/image",
    shell:
        "python -m pipeline.image.ensemble --scene {params.scene} --images {input.images} "
        "--strains {input.strains} --out {output.ensemble} --figures {params.figures} > {log} 2>&1"
