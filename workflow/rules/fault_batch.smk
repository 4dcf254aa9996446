# Batched faulting (docs/contracts.md, dem.nc; README "On a GPU"): one DEM job per group of
# realizations, groups of `numerics.realizations_per_gpu` (an integer, or `auto`: about 1e5
# discs per job) from pipeline.fault.batch_run.realization_batches. Each dem.nc holds the
# same data as the single-realization rule `fault` writes; include this file instead of
# fault.smk when the scene asks for more than one realization per GPU.
from pipeline.fault.batch_run import realization_batches

FAULT_BATCHES = realization_batches(SCENE)

for _b, _ks in enumerate(FAULT_BATCHES):

    rule:
        name:
            f"fault_batch_{_b}"
        input:
            scene=rules.scene.output.scene,
            packings=[f"{RESULTS}/r{k}/packing.nc" for k in _ks],
        output:
            dems=[f"{RESULTS}/r{k}/dem.nc" for k in _ks],
        params:
            device=DEM_DEVICE,
            checkpoints=[f"{RESULTS}/r{k}/dem.checkpoint.npz" for k in _ks],
        log:
            f"{LOGS}/fault_batch_{_b}.log",
        benchmark:
            f"{RESULTS}/benchmark/fault_batch_{_b}.tsv"
        resources:
            gpu=1,
        shell:
            "python -m pipeline.fault --batch --scene {input.scene} --input {input.packings} "
            "--out {output.dems} --device {params.device} --resume "
            "--checkpoint {params.checkpoints} > {log} 2>&1"
