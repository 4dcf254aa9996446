rule ensemble:
    input:
        unpack(ensemble_inputs),
        scene=rules.scene.output.scene,
    output:
        ensemble=f"{RESULTS}/ensemble.nc",
    params:
        files=lambda wildcards, input: [f for product in ensemble_inputs(wildcards) for f in input[product]],
    log:
        f"{LOGS}/ensemble.log",
    benchmark:
        f"{RESULTS}/benchmark/ensemble.tsv"
    shell:
        "python -m pipeline.ensemble --scene {input.scene} --out {output.ensemble} {params.files} > {log} 2>&1"
