# Statistics and fault metrics of the images over the realizations (stage `image_ensemble`),
# made whenever the scene's `outputs` include `image`; the report draws its panels.
rule image_ensemble:
    input:
        unpack(stage_inputs("image_ensemble")),
    output:
        ensemble="results/{run}/image_ensemble.nc",
    params:
        scene=job_param("image_ensemble", "scene_file"),
    wildcard_constraints:
        run=runs_of("image_ensemble"),
    log:
        "logs/{run}/image_ensemble.log",
    benchmark:
        "results/{run}/benchmark/image_ensemble.tsv"
    shell:
        "python -m pipeline.image.ensemble --scene {params.scene} --images {input.image} "
        "--strains {input.strain} --out {output.ensemble} > {log} 2>&1"
