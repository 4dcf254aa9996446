# Batched faulting (README "On a GPU"): with `numerics.realizations_per_gpu` above 1 (or
# `auto`: about 1e5 discs per job), one DEM job per group of the scene's realizations
# (pipeline.fault.batching.realization_batches) faults them in shared launches. Each dem.nc
# holds the same data as the per-realization rule `fault` writes, which keeps the scene's
# other runs (study variants). Each job depends on the slices of its realizations.
from pipeline.fault.batching import realization_batches, realizations_per_job

FAULT_BATCHES = realization_batches(SCENE) if realizations_per_job(SCENE) > 1 else []
#: dem.nc files written by a batched job (the rule `fault` leaves them alone).
BATCHED_DEM = {f"{RESULTS}/r{k}/dem.nc" for ks in FAULT_BATCHES if len(ks) > 1 for k in ks}

for _b, _ks in enumerate(ks for ks in FAULT_BATCHES if len(ks) > 1):
    _outs = [f"{RESULTS}/r{k}/dem.nc" for k in _ks]

    rule:
        name:
            f"fault_batch_{_b}"
        input:
            slices=[JOBS[o].trigger for o in _outs],
            packings=[JOBS[o].inputs["packing"] for o in _outs],
        output:
            dems=_outs,
        params:
            scene=JOBS[_outs[0]].scene_file,
            checkpoints=[o[: -len("dem.nc")] + "dem.checkpoint.npz" for o in _outs],
        log:
            f"logs/{SCENE.name}/fault_batch_{_b}.log",
        benchmark:
            f"{RESULTS}/benchmark/fault_batch_{_b}.tsv"
        resources:
            gpu=1,
        shell:
            "python -m pipeline.fault --batch --scene {params.scene} --input {input.packings} "
            "--out {output.dems} --device ${{FAULTDEM_DEVICE:-auto}} --resume "
            "--checkpoint {params.checkpoints} > {log} 2>&1"
