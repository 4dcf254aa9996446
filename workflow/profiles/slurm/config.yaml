# Snakemake profile for a SLURM cluster with NVIDIA GPUs (snakemake-executor-plugin-slurm).
#
#   snakemake --workflow-profile workflow/profiles/slurm --configfile config/scenes/paper_homogeneous_mu03.yaml
#
# Site keys to edit: `slurm_account`, `slurm_partition` (default-resources), the GPU partition
# and model of the `fault` rule (set-resources), and `jobs` (how many jobs may be queued at once).
# For a cluster without GPUs use workflow/profiles/slurm-cpu (the same file without the GPU
# request; tests/test_cluster.py checks that the two differ only there).
#
# Requests come from measured stage costs (docs and README, "Running on a SLURM cluster"):
# on the paper scenes (286k discs, 2000 x 500 m, 100 m throw) packing takes ~25 s on one core,
# the DEM ~2.5 min on one H200 (~0.25 GB of GPU memory), gridding ~4 s per realization,
# the acoustic seismic ~1 min per shot on 2 cores; the ensemble and report read every
# realization (memory grows with the grid, not with their number).
executor: slurm
jobs: 100
latency-wait: 60
retries: 1
rerun-incomplete: true
seconds-between-status-checks: 10
slurm-status-command: squeue
slurm-init-seconds-before-status-checks: 5
default-resources:
  # slurm_account: my_account       # site key: the account to charge (or pass --slurm-no-account)
  # slurm_partition: cpu            # site key: the default partition
  runtime: 30
  mem_mb: 4000
  cpus_per_task: 1
set-threads:
  seismic: 8
set-resources:
  pack:
    runtime: 15
    mem_mb: 4000
  fault:
    # one GPU through SLURM's generic resources; the CPU cores feed it and write the checkpoint
    gpu: 1
    # gpu_model: h100               # site key: GPU type (sbatch --gpus=<model>:1)
    # slurm_partition: gpu          # site key: the GPU partition
    cpus_per_task: 2
    mem_mb: 8000
    runtime: 60
  grid:
    runtime: 15
    mem_mb: 8000
  rockphys:
    runtime: 10
    mem_mb: 4000
  seismic:
    cpus_per_task: 8                # = the rule's threads (set-threads below)
    mem_mb: 8000
    runtime: 120
  ensemble:
    runtime: 30
    mem_mb: 16000
  report:
    runtime: 30
    mem_mb: 16000
