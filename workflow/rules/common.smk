# Shared definitions: the validated scene, result paths and the final targets.
import os

from pipeline.config import scene_from_dict

SCENE = scene_from_dict(config, source="config")
RESULTS = f"results/{SCENE.name}"
LOGS = f"logs/{SCENE.name}"
REALIZATIONS = list(range(len(SCENE.realizations.seeds)))
# The DEM stage's device: FAULTDEM_DEVICE if set (cpu, cuda, cuda:N), else `auto`: each
# DEM job locks a free GPU of its own (pipeline.devices), or runs on the CPU without one.
# With N GPUs run `snakemake --cores C --resources gpu=N`.
DEM_DEVICE = os.environ.get("FAULTDEM_DEVICE", "auto")
# Per-realization products, in chain order, and the file each is written to.
PER_REALIZATION = {
    "packing": "packing.nc",
    "dem": "dem.nc",
    "strain": "strain.nc",
    "model": "model.nc",
    "shots": "shots.nc",
}
# Speed-against-accuracy studies shipped with the project (target `study`).
STUDY_DIR = os.path.join(workflow.basedir, "config", "studies")
STUDIES = sorted(os.path.splitext(f)[0] for f in os.listdir(STUDY_DIR) if f.endswith(".yaml"))
# Figures of the HTML report, also registered for `snakemake --report`.
REPORT_FIGURES = ["strain_panels", "shear_panels", "vp_realizations", "ensemble_maps",
                  "fault_zone_probability", "metric_histograms", "metrics_vs_throw", "sem_decay"]
if SCENE.wants("shots"):
    REPORT_FIGURES += ["shot_gathers", "shot_spread"]


wildcard_constraints:
    k=r"\d+",


def realization_files(product):
    """The file of `product` for every realization."""
    return expand(f"{RESULTS}/r{{k}}/{PER_REALIZATION[product]}", k=REALIZATIONS)


def final_targets():
    """What the scene's `outputs` ask for, and nothing else."""
    targets = []
    for product in PER_REALIZATION:
        if SCENE.wants(product):
            targets += realization_files(product)
    if SCENE.wants("ensemble"):
        targets.append(f"{RESULTS}/ensemble.nc")
    if SCENE.wants("report"):
        targets.append(f"{RESULTS}/report/index.html")
    if SCENE.wants("vtk"):
        targets += expand(f"{RESULTS}/r{{k}}/vtk", k=REALIZATIONS)
    return targets


def ensemble_inputs(wildcards):
    """Per-realization files the ensemble and report read: dem, strain, model, and shots if asked."""
    products = ["dem", "strain", "model"] + (["shots"] if SCENE.wants("shots") else [])
    return {product: realization_files(product) for product in products}
