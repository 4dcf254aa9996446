rule grid:
    input:
        scene=rules.scene.output.scene,
        dem=f"{RESULTS}/r{{k}}/dem.nc",
    output:
        strain=f"{RESULTS}/r{{k}}/strain.nc",
    log:
        f"{LOGS}/r{{k}}/grid.log",
    benchmark:
        f"{RESULTS}/r{{k}}/benchmark/grid.tsv"
    shell:
        "python -m pipeline.grid --scene {input.scene} --input {input.dem} "
        "--out {output.strain} > {log} 2>&1"
