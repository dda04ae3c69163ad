# torchrl_varcur training app: `python examples/train.py variant=evad`.
# The schema (typed keys, checked as Hydra composes) is torchrl_varcur/trainers/schema.py;
# the variant and form tables are Python (torchrl_varcur/objectives/variants.py), stored
# in Hydra's ConfigStore: `python examples/train.py --help` lists every group's options.
defaults:
  - train_config           # the schema: TrainConfig
  - variant: original      # original | original_entropy | absolute | noise | tv | tvad | tvad_abs | ev | evad | evad_abs (spec section 6) | tdv | tdvad | rnd (section 10)
  - form: effective        # effective | paper | thesis_as_run (spec section 1)
  - env: panda_reach       # panda_reach | panda_push | panda_reach_sparse | panda_push_sparse | panda_reach_decoy | panda_reach_decoy_sparse
  - ppo: fast              # fast (ours, 2 CPU cores) | angorapy (the thesis' PPO)
  - logger: csv            # csv | tensorboard | wandb | none
  - _self_

seed: 0                    # seeds torch, the env copies, the evaluation env, the noise and the variance network
seeds: 1                   # K > 1 packs seeds seed .. seed+K-1 into one process, one run directory each (seed=<s>/)
processes: 1               # P > 1 splits a pack's seeds into P parts, one process each (the numbers do not change)
# cycles and num_envs come from the ppo preset; override them here (cycles=N num_envs=K).
eval_every: 5              # evaluate the deterministic policy every k cycles (and at the end)
eval_episodes: 32          # fresh evaluation episodes per evaluation
checkpoint_every: 5        # checkpoint every k cycles (and at the end), atomically
resume: false              # true: continue the run in hydra.run.dir; or a run directory path
torch_threads: 1           # torch intra-op threads (1 = deterministic and fastest for 64-64 MLPs); training runs on the CPU
progress: true             # tqdm progress bar

hydra:
  run:
    # resume=<run dir> continues that run there (Hydra's .hydra/ included); else a new one.
    dir: ${resume_dir:${resume},outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${variant.name}_${env.name}_s${seed}}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    # One directory per job, named by its overrides (variant=tv,seed=3): re-running the
    # same sweep into the same hydra.sweep.dir finds, skips or resumes each job.
    subdir: ${hydra.job.override_dirname}
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [progress, resume, hydra.launcher.n_jobs, env.num_threads, processes]
