# Batched seismic jobs (README "Seismic stage"): with `acquisition.realizations_per_process`
# above 1 (default 8), one job per group of consecutive realizations of the scene
# (pipeline.seismic.batching.realization_batches) runs their shots in one process, which pays
# the imports, the scene read and the solver's build or cache load once for the group. Each
# shots.nc holds the same data as the per-realization rule `seismic` writes (which keeps the
# scene's other runs: study variants, and groups of one). Each job depends on the slices of
# its realizations. Groups are fixed (consecutive, of the key's size), so a new seed re-runs
# the seismic jobs of its group only. Threads and resources: those given to the rule
# `seismic` (`--set-threads seismic=8`, a profile's set-resources; OpenMP threads of the
# Operator, one by default), the runtime times the group's size; a batch rule's own
# `--set-threads seismic_batch_0=N` wins.
from pipeline.seismic.batching import realization_batches



def _plain(value):
    """A --set-threads / --set-resources value as a number or string (Snakemake wraps them)."""
    value = getattr(value, "value", value)
    return value if isinstance(value, int | float | str) and not isinstance(value, bool) else None


_settings = workflow.resource_settings
SEISMIC_THREADS = int(_plain((_settings.overwrite_threads or {}).get("seismic", 1)) or 1)
SEISMIC_RESOURCES = {
    name: _plain(value)
    for name, value in dict((_settings.overwrite_resources or {}).get("seismic", {})).items()
    if _plain(value) is not None
}


def batch_resources(size):
    """The rule `seismic`'s resources for a job of `size` realizations (runtime scaled)."""
    out = dict(SEISMIC_RESOURCES)
    if isinstance(out.get("runtime"), int | float):
        out["runtime"] = out["runtime"] * size
    return out


SEISMIC_BATCHES = realization_batches(SCENE) if SCENE.acquisition is not None and "shots" in SCENE_FILES else []
#: shots.nc files written by a batched job (the rule `seismic` leaves them alone).
BATCHED_SHOTS = {f"{RESULTS}/r{k}/shots.nc" for ks in SEISMIC_BATCHES if len(ks) > 1 for k in ks}

for _b, _ks in enumerate(ks for ks in SEISMIC_BATCHES if len(ks) > 1):
    _outs = [f"{RESULTS}/r{k}/shots.nc" for k in _ks]

    rule:
        name:
            f"seismic_batch_{_b}"
        input:
            slices=[JOBS[o].trigger for o in _outs],
            models=[JOBS[o].inputs["model"] for o in _outs],
        output:
            shots=_outs,
        params:
            scene=JOBS[_outs[0]].scene_file,
            realizations=[JOBS[o].realization for o in _outs],
            options=JOBS[_outs[0]].options,
        log:
            f"logs/{SCENE.name}/seismic_batch_{_b}.log",
        benchmark:
            f"{RESULTS}/benchmark/seismic_batch_{_b}.tsv"
        threads: SEISMIC_THREADS
        resources:
            **batch_resources(len(_ks)),
        shell:
            "OMP_NUM_THREADS={threads} python -m pipeline.seismic --batch --scene {params.scene} "
            "--input {input.models} --out {output.shots} --threads {threads} "
            "--realization {params.realizations} {params.options} > {log} 2>&1"
