# The fault-zone workflow: one chain per realization (seed), then ensemble statistics and
# the report. `snakemake --cores 2` runs the default scene (config/config.yaml);
# `snakemake --cores 2 --configfile config/scenes/X.yaml` another scene (it replaces the
# default scene, it is not merged into it). Targets follow the scene's `outputs`.
import os
import sys

from snakemake.utils import min_version

min_version("8.0")

if not config:

    configfile: "config/config.yaml"


from pipeline.config import coerce_yaml11_floats

coerce_yaml11_floats(config)  # Snakemake's YAML loader reads 7.8e9 as a string
# validated (against workflow/schemas/config.schema.yaml and beyond) in workflow/rules/common.smk


# Stage commands call `python` of the environment Snakemake runs in.
shell.prefix(f"export PATH={os.path.dirname(sys.executable)}:$PATH; ")


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/study.smk"  # registers its jobs before the stage rules read JOBS
include: "workflow/rules/pack.smk"
include: "workflow/rules/fault_batch.smk"  # before fault.smk: it names the files it writes
include: "workflow/rules/fault.smk"
include: "workflow/rules/grid.smk"
include: "workflow/rules/rockphys.smk"
include: "workflow/rules/seismic_batch.smk"  # before seismic.smk: it names the files it writes
include: "workflow/rules/seismic.smk"
include: "workflow/rules/image.smk"
include: "workflow/rules/image_ensemble.smk"
include: "workflow/rules/vtk.smk"
include: "workflow/rules/ensemble.smk"
include: "workflow/rules/report.smk"
include: "workflow/rules/calibrate.smk"


rule all:
    input:
        final_targets(),
    default_target: True
