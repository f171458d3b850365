# Run the same workflow on a SLURM cluster with the official executor plugin:
#   pip install -e ".[slurm]"        # snakemake-executor-plugin-slurm
#   snakemake --workflow-profile workflow/profiles/slurm
# Every rule declares threads, mem_mb and runtime (minutes), which the plugin maps to
# sbatch --cpus-per-task, --mem and --time. Set your account/partition below or with
# --default-resources slurm_account=... slurm_partition=...
executor: slurm
jobs: 50
latency-wait: 60
retries: 1
default-resources:
  slurm_partition: "standard"
  mem_mb: 1000
  runtime: 20
set-resources:
  acquire:
    cpus_per_task: 2
# as profiles/default (which this profile replaces): a dataset a job refuses is skipped, the others run
keep-going: true
