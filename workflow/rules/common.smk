# Shared definitions: the validated scene, the job table and the helpers every stage rule uses.
#
# Every per-stage job is registered in JOBS under the file it writes, with the resolved scene
# it reads (--scene), the scene slice that triggers it (an input: the values of the key paths
# the stage and its upstream stages read, the seed, the code versions; pipeline.stages) and its
# upstream files. Slices are written here, at parse time, and only when their content changes,
# so that a job re-runs exactly when something its result depends on changed. The scene reaches
# the rules as files only (never as text Snakemake would expand in a shell command).
import os
import re
import sys
from dataclasses import dataclass, field

from pipeline import stages
from pipeline.config import ConfigError, read_yaml, scene_from_dict


def scene_source():
    """Name of the scene for messages: the --configfile given, else the default file."""
    files = [str(f) for f in workflow.overwrite_configfiles] or ["config/config.yaml"]
    return files[-1]


try:
    if os.path.isfile(scene_source()):
        # the file once more with the strict loader: UTF-8, duplicate keys refused (Snakemake's
        # own loader lets the last duplicate win)
        read_yaml(scene_source())
    SCENE = scene_from_dict(config, source=scene_source())
except ConfigError as exc:  # one line, exit code 2, before any job (docs/design.md §3)
    print(f"error: {exc}", file=sys.stderr)
    sys.exit(2)

RESULTS = f"results/{SCENE.name}"

if SCENE.uncalibrated_materials:
    # materials stated as rock properties: the rock laboratory derives their stiffnesses once
    # (minutes), cached in results/<scene>/calibration/; later parses read the cache
    from pipeline.calibrate.inversion import resolve_scene

    print(f"calibrating {', '.join(SCENE.uncalibrated_materials)} in the rock laboratory", file=sys.stderr)
    SCENE = resolve_scene(SCENE, cache_dir=f"{RESULTS}/calibration")


@dataclass
class Job:
    """One job of a stage: what it reads and what triggers it."""

    stage: str
    scene_file: str
    trigger: str
    realization: int | None = None
    inputs: dict = field(default_factory=dict)
    options: str = ""
    #: the scene to write to scene_file when the job is first planned, if it is not there
    #: (a study job's: its folder is named by what it depends on, so the file never changes)
    scene_to_write: object = None


#: Output file (under results/) -> its job, for every stage.
JOBS = {}


def register(stage_name, out_dir, scene_file, trigger, realization=None, inputs=None, options="", scene=None):
    """Add the job of `stage_name` writing into `out_dir` (`options`: extra options of the stage;
    `scene`: written to `scene_file` when the job is first planned, if it is not there); return
    its output file."""
    out = f"{out_dir}/{stages.stage(stage_name).filename}"
    JOBS[out] = Job(stage_name, scene_file, trigger, realization, dict(inputs or {}), options, scene)
    return out


def can_run(scene, stage_name):
    """Whether the scene has what the stage needs (seismic and image need `acquisition`)."""
    return scene.acquisition is not None or "seismic" not in stages.chain_to(stage_name, scene)


def register_scene(scene, root):
    """Register the chain of every realization of `scene` under `root`, writing its slices."""
    scene_file = f"{root}/scene.yaml"
    stages.write_if_changed(scene_file, stages.resolved_scene_text(scene))
    files = {}  # product -> [file per realization]
    for k in range(len(scene.realizations.seeds)):
        for st in stages.PER_REALIZATION:
            if not can_run(scene, st.name):
                continue
            trigger = f"{root}/scene/r{k}/{st.name}.yaml"
            stages.write_if_changed(trigger, stages.slice_text(scene, st.name, k))
            inputs = {stages.stage(u).product: f"{root}/r{k}/{stages.stage(u).filename}" for u in st.upstream}
            files.setdefault(st.product, []).append(register(st.name, f"{root}/r{k}", scene_file, trigger, k, inputs))
    for st in stages.STAGES:  # per-scene stages (image ensemble, ensemble, report): one job each
        if st.per_realization or not can_run(scene, st.name):
            continue
        trigger = f"{root}/scene/{st.name}.yaml"
        stages.write_if_changed(trigger, stages.slice_text(scene, st.name))
        ups = [stages.stage(u) for u in stages.inputs_of(st.name, scene)]
        inputs = {u.product: files[u.product] for u in ups if u.product in files}
        out_dir = f"{root}/{st.folder}" if st.folder else root
        files[st.product] = register(st.name, out_dir, scene_file, trigger, None, inputs)
    return files


SCENE_FILES = register_scene(SCENE, RESULTS)


def job_of(stage_name, wildcards):
    """The registered job of `stage_name` whose output lies in results/{run}/."""
    return JOBS[f"results/{wildcards.run}/{stages.stage(stage_name).filename}"]


def stage_inputs(stage_name):
    """Input function: the job's slice (its trigger) and upstream files, by product. Writes the
    job's scene file first where the job was registered with a scene to write (study jobs):
    only the jobs a run plans pay for it."""

    def inputs(wildcards):
        job = job_of(stage_name, wildcards)
        if job.scene_to_write is not None:
            if not os.path.isfile(job.scene_file):
                stages.write_if_changed(job.scene_file, stages.resolved_scene_text(job.scene_to_write))
            job.scene_to_write = None
        return {"slice": job.trigger, **job.inputs}

    return inputs


def job_param(stage_name, attribute):
    """Params function: an attribute of the job (scene_file, realization, options)."""
    return lambda wildcards: getattr(job_of(stage_name, wildcards), attribute)


def upstream_files(stage_name, exclude=()):
    """Params function: every upstream file of the job, flattened (for stages taking FILE...),
    but for the named inputs in `exclude` (passed by their own option)."""

    def files(wildcards):
        out = []
        for name, value in job_of(stage_name, wildcards).inputs.items():
            if name not in exclude:
                out += value if isinstance(value, list) else [value]
        return out

    return files


def runs_of(stage_name, exclude=()):
    """Regex of the {run} folders (relative to results/) where `stage_name` has a job (but for
    the output files in `exclude`, written by another rule)."""
    filename = stages.stage(stage_name).filename  # results/{run}/{filename}
    runs = [
        out[len("results/") : -len(filename) - 1]
        for out, job in JOBS.items()
        if job.stage == stage_name and out not in exclude
    ]
    return "|".join(re.escape(r) for r in sorted(runs)) or "(?!)"


def final_targets():
    """What the scene's `outputs` ask for (and the stages they bring: the image ensemble with
    `image`), and nothing else."""
    targets = []
    for product in stages.requested_products(SCENE):
        value = SCENE_FILES[product]
        targets += value if isinstance(value, list) else [value]
    return targets
