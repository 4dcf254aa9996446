# Figures of the HTML report (its figure catalog, which imports no plotting library), also
# registered for `snakemake --report`.
from pipeline.report.catalog import workflow_figures

REPORT_FIGURES = workflow_figures(SCENE)


rule report:
    input:
        unpack(stage_inputs("report")),
    output:
        index="results/{run}/index.html",
        figures=[
            report(
                f"results/{{run}}/{name}.png",
                caption=f"../report/{name}.rst",
                category=SCENE.name,
                labels={"figure": name},
            )
            for name in REPORT_FIGURES
        ],
    params:
        scene=job_param("report", "scene_file"),
        folder=lambda wildcards, output: os.path.dirname(output.index),
        files=upstream_files("report", exclude=("ensemble", "image_ensemble")),
        images=lambda wildcards: " ".join(
            f"--image-ensemble {f}" for f in [job_of("report", wildcards).inputs.get("image_ensemble")] if f
        ),
    wildcard_constraints:
        run=runs_of("report"),
    log:
        "logs/{run}/report.log",
    shell:
        "python -m pipeline.report --scene {params.scene} --input {input.ensemble} --out {params.folder} "
        "{params.images} {params.files} > {log} 2>&1"
