# The rock laboratory: macro-properties of the scene's materials (target `calibrate`; not part
# of `all`). Reads the resolved scene, writes results/<scene>/calibration.nc and a figure per
# material beside it.
rule calibrate:
    input:
        scene=f"{RESULTS}/scene.yaml",
    output:
        calibration=f"{RESULTS}/calibration.nc",
    log:
        f"logs/{SCENE.name}/calibrate.log",
    benchmark:
        f"{RESULTS}/benchmark/calibrate.tsv"
    shell:
        "python -m pipeline.calibrate --scene {input.scene} --out {output.calibration} > {log} 2>&1"
