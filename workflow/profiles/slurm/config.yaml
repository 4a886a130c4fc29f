# Snakemake profile: every job of the workflow as a Slurm job, through
# snakemake-executor-plugin-slurm (pip install snakemake-executor-plugin-slurm).
#
#   snakemake --profile workflow/profiles/slurm --configfile config/my_state.yaml
#
# Run it from the repository root on a login node (or in a small, long-lived job: the
# Snakemake process submits and watches, it computes nothing itself). Edit the
# placeholders marked EDIT for your cluster; README.md beside this file explains each key.
# Every rule sets its own `threads` (-> sbatch --cpus-per-task) and `resources: mem_mb`
# (-> sbatch --mem), sized from the job's grid and tile (hydrorisk_gis/io/job_resources.py,
# docs/workflow.md "Threads and memory"); this file adds only what Slurm needs besides.

executor: slurm

# At most this many Slurm jobs queued or running at once (a split: run has ~15 jobs per part).
jobs: 100

# Shared file systems show a job's outputs to the login node late: wait this long (s).
latency-wait: 60

# A job killed by Slurm (time limit, node failure, preemption) leaves incomplete files:
# rerun them instead of stopping.
rerun-incomplete: true

# Try a failed job once more; the rules' `attempt`-free resources stay the same, so this
# covers transient failures (node loss, file-system hiccups), not a too-small mem_mb.
retries: 1

# Print each job's shell command and the reason it runs.
printshellcmds: true
show-failed-logs: true

# Defaults for every job that does not set its own. The rules set threads and mem_mb;
# these are the Slurm placement keys they do not know.
default-resources:
  slurm_partition: "EDIT_partition"   # EDIT: sinfo -s lists your partitions
  slurm_account: "EDIT_account"       # EDIT: sacctmgr show assoc user=$USER; or remove with no accounts
  runtime: 60                         # minutes (sbatch --time); the heavy rules below get more

# The heavy stages of a part or corridor: the tiled solves (route, wft) and the
# potential stage run on `threads` cores each (config keys threads.solve and
# threads.potential; mem_mb follows the threads). Raise threads here for wide nodes;
# raise runtime for parts larger than ~20 M grid cells (benchmarks/README.md has the
# per-stage cells per second).
set-threads:
  route: 4
  wft: 4
  potential: 4

set-resources:
  route:
    runtime: 120
  wft:
    runtime: 240
  potential:
    runtime: 120
  risk:
    runtime: 120
  package:
    runtime: 120
  merge:
    runtime: 120
