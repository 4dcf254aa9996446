# The resolved scene (defaults filled) that every stage reads.
rule scene:
    output:
        scene=f"{RESULTS}/scene.yaml",
    params:
        text=SCENE.to_yaml(),
    log:
        f"{LOGS}/scene.log",
    shell:
        "python -m pipeline.validate --scene-text {params.text:q} --write {output.scene} > {log} 2>&1"
