rule fault:
    input:
        scene=rules.scene.output.scene,
        packing=f"{RESULTS}/r{{k}}/packing.nc",
    output:
        dem=f"{RESULTS}/r{{k}}/dem.nc",
    params:
        device=DEM_DEVICE,
        checkpoint=f"{RESULTS}/r{{k}}/dem.checkpoint.npz",
    log:
        f"{LOGS}/r{{k}}/fault.log",
    benchmark:
        f"{RESULTS}/r{{k}}/benchmark/fault.tsv"
    resources:
        gpu=1,
    shell:
        "python -m pipeline.fault --scene {input.scene} --input {input.packing} "
        "--out {output.dem} --device {params.device} --resume "
        "--checkpoint {params.checkpoint} > {log} 2>&1"
