rule rockphys:
    input:
        scene=rules.scene.output.scene,
        strain=f"{RESULTS}/r{{k}}/strain.nc",
    output:
        model=f"{RESULTS}/r{{k}}/model.nc",
    log:
        f"{LOGS}/r{{k}}/rockphys.log",
    shell:
        "python -m pipeline.rockphys --scene {input.scene} --input {input.strain} "
        "--out {output.model} > {log} 2>&1"
