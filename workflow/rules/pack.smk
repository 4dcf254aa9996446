rule pack:
    input:
        scene=rules.scene.output.scene,
    output:
        packing=f"{RESULTS}/r{{k}}/packing.nc",
    log:
        f"{LOGS}/r{{k}}/pack.log",
    benchmark:
        f"{RESULTS}/r{{k}}/benchmark/pack.tsv"
    shell:
        "python -m pipeline.pack --scene {input.scene} --realization {wildcards.k} "
        "--out {output.packing} > {log} 2>&1"
