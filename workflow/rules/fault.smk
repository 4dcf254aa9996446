# The DEM stage's device: FAULTDEM_DEVICE if set (cpu, cuda, cuda:N), else `auto`: each
# DEM job locks a free GPU of its own (pipeline.devices), or runs on the CPU without one.
# With N GPUs run `snakemake --cores C --resources gpu=N`. Read by the shell, so that a
# change of device re-runs nothing.
rule fault:
    input:
        unpack(stage_inputs("fault")),
    output:
        dem="results/{run}/dem.nc",
    params:
        scene=job_param("fault", "scene_file"),
        checkpoint="results/{run}/dem.checkpoint.npz",
    wildcard_constraints:
        run=runs_of("fault", exclude=BATCHED_DEM),
    log:
        "logs/{run}/fault.log",
    benchmark:
        "results/{run}/benchmark/fault.tsv"
    resources:
        gpu=1,
    shell:
        "python -m pipeline.fault --scene {params.scene} --input {input.packing} "
        "--out {output.dem} --device ${{FAULTDEM_DEVICE:-auto}} --resume "
        "--checkpoint {params.checkpoint} > {log} 2>&1"
