# @package hydra.launcher
# Slurm through submitit (pip install -e ".[sweep]"): `-m hydra/launcher=slurm ...`.
# One job per run: PPO here is CPU-bound and single-threaded (torch_threads=1, env copies
# stepped in one process), so 2 CPUs and 4 GB are plenty; set partition/account for your site.
defaults:
  - submitit_slurm

# submitit's launcher; its jobs hold Slurm's warning until the trainer's next cycle (see the class).
_target_: hydra_plugins.torchrl_varcur_launcher.slurm_launcher.SlurmLauncher
timeout_min: 120            # ppo=fast: minutes; ppo=angorapy: 15.5-70 min here; a pack: hours (README)
cpus_per_task: 2
mem_gb: 4
tasks_per_node: 1
nodes: 1
partition: null             # e.g. hydra.launcher.partition=cpu
account: null
array_parallelism: 64       # at most this many array tasks at once
max_num_timeout: 3          # requeue a timed-out job (it resumes from its checkpoint)
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
