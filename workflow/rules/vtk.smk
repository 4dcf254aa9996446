# Optional output `vtk`: each realization's DEM snapshots as a VTK time series (.vtu per
# snapshot, particles.pvd index) for ParaView; per-particle strain with strain.nc's options.
# The stage writes the folder whole (a temporary folder renamed when complete).
rule vtk:
    input:
        unpack(stage_inputs("vtk")),
    output:
        series="results/{run}/vtk/particles.pvd",
    params:
        scene=job_param("vtk", "scene_file"),
        folder=lambda wildcards, output: os.path.dirname(output.series),
    wildcard_constraints:
        run=runs_of("vtk"),
    log:
        "logs/{run}/vtk.log",
    benchmark:
        "results/{run}/benchmark/vtk.tsv"
    shell:
        "python -m pipeline.vtk --scene {params.scene} --input {input.dem} --strain {input.strain} "
        "--out {params.folder} > {log} 2>&1"
