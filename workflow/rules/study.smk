# `snakemake --cores 2 study`: the speed-against-accuracy studies of config/studies/*.yaml (of
# the workflow and, if present, of the working directory), each setting against the finest one
# of its scene (pipeline.study). Every setting's stages are jobs of the rules above, in folders
# results/studies/runs/<stage>-<key> named by what their results depend on, so settings (and
# studies) that differ only downstream share the upstream runs. Not part of `all`; each study
# job's scene.yaml is written (once) when a run first plans the job (common.smk, stage_inputs),
# so a dry run of `study` shows the plan and a run of other targets writes none of them.
from pathlib import Path

from pipeline.study import RUNS_DIR, find_study_files, load_study, plan_study

# Study name -> file, from config/studies of the workflow and of the working directory.
try:
    STUDY_FILES = find_study_files([Path(workflow.basedir) / "config" / "studies", Path("config/studies").resolve()])
except ConfigError as exc:
    print(f"error: {exc}", file=sys.stderr)
    sys.exit(2)
# Coarse seismic settings are the point of a dx / space-order sweep.
STUDY_OPTIONS = {"seismic": "--allow-coarse"}
STUDY_PLANS = {}
for _name, _path in STUDY_FILES.items():
    try:
        STUDY_PLANS[_name] = plan_study(load_study(_path), RUNS_DIR)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    for _job in STUDY_PLANS[_name].jobs.values():
        # The job's scene is its trigger: the folder is named by the digest of what the job
        # depends on, so its content never needs to change.
        if str(_job.output) not in JOBS:
            register(_job.stage, str(_job.folder), str(_job.scene_file), str(_job.scene_file), _job.realization,
                     _job.inputs, options=STUDY_OPTIONS.get(_job.stage, ""), scene=_job.scene)


rule study_sweep:
    input:
        study=lambda wildcards: STUDY_FILES[wildcards.study],
        files=lambda wildcards: [str(p) for p in STUDY_PLANS[wildcards.study].outputs()],
    output:
        study="results/studies/{study}/study.nc",
    params:
        runs=str(RUNS_DIR),
        plots=lambda wildcards, output: os.path.join(os.path.dirname(output.study), "plots"),
    log:
        "logs/studies/{study}.log",
    shell:
        "python -m pipeline.study --study {input.study} --runs {params.runs} --out {output.study} "
        "--plot {params.plots} > {log} 2>&1"


rule study:
    input:
        expand("results/studies/{study}/study.nc", study=STUDY_PLANS),
