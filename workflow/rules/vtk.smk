# Optional output `vtk`: each realization's DEM snapshots as a VTK time series (.vtu per
# snapshot, particles.pvd index) for ParaView; per-particle strain with strain.nc's options.
rule vtk:
    input:
        scene=rules.scene.output.scene,
        dem=f"{RESULTS}/r{{k}}/dem.nc",
        strain=f"{RESULTS}/r{{k}}/strain.nc",
    output:
        series=directory(f"{RESULTS}/r{{k}}/vtk"),
    log:
        f"{LOGS}/r{{k}}/vtk.log",
    benchmark:
        f"{RESULTS}/r{{k}}/benchmark/vtk.tsv"
    shell:
        "python -m pipeline.vtk --scene {input.scene} --input {input.dem} --strain {input.strain} "
        "--out {output.series} > {log} 2>&1"
