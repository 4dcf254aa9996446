# The rock laboratory: macro-properties of the scene's materials (target `calibrate`).
# Self-contained: reads the resolved scene, writes results/<scene>/calibration.nc and a
# figure per material beside it.
rule calibrate:
    input:
        scene=rules.scene.output.scene,
    output:
        calibration=f"{RESULTS}/calibration.nc",
    log:
        f"{LOGS}/calibrate.log",
    benchmark:
        f"{RESULTS}/benchmark/calibrate.tsv"
    shell:
        "python -m pipeline.calibrate --scene {input.scene} --out {output.calibration} > {log} 2>&1"
