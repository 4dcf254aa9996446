rule report:
    input:
        unpack(ensemble_inputs),
        scene=rules.scene.output.scene,
        ensemble=rules.ensemble.output.ensemble,
    output:
        index=f"{RESULTS}/report/index.html",
        figures=[
            report(
                f"{RESULTS}/report/{name}.png",
                caption=f"../report/{name}.rst",
                category=SCENE.name,
                labels={"figure": name},
            )
            for name in REPORT_FIGURES
        ],
    params:
        folder=lambda wildcards, output: os.path.dirname(output.index),
        files=lambda wildcards, input: [f for product in ensemble_inputs(wildcards) for f in input[product]],
    log:
        f"{LOGS}/report.log",
    shell:
        "python -m pipeline.report --scene {input.scene} --input {input.ensemble} --out {params.folder} "
        "{params.files} > {log} 2>&1"
