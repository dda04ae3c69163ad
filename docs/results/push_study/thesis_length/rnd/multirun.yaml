hydra:
  run:
    dir: ${resume_dir:${resume},outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${variant.name}_${env.name}_s${seed}}
  sweep:
    dir: /work/runs/push_thesis_length/thesis_length/rnd
    subdir: ${hydra.job.override_dirname}
  launcher:
    _target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
    n_jobs: 2
    backend: null
    prefer: processes
    require: null
    verbose: 0
    timeout: null
    pre_dispatch: 2*n_jobs
    batch_size: auto
    temp_folder: null
    max_nbytes: null
    mmap_mode: r
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params: null
  help:
    app_name: ${hydra.job.name}
    header: '${hydra.help.app_name} is powered by Hydra.

      '
    footer: 'Powered by Hydra (https://hydra.cc)

      Use --hydra-help to view Hydra specific help

      '
    template: '${hydra.help.header}

      == Configuration groups ==

      Compose your configuration from those groups (group=option)


      $APP_CONFIG_GROUPS


      == Config ==

      Override anything in the config (foo.bar=value)


      $CONFIG


      ${hydra.help.footer}

      '
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers:
      - console
      - file
    disable_existing_loggers: false
  env: {}
  mode: MULTIRUN
  searchpath: []
  callbacks: {}
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra/launcher=joblib
    - hydra.launcher.n_jobs=2
    - hydra.sweep.dir=/work/runs/push_thesis_length/thesis_length/rnd
    - hydra.mode=MULTIRUN
    task:
    - env=panda_push
    - ppo=angorapy
    - form=effective
    - eval_every=50
    - eval_episodes=32
    - checkpoint_every=10
    - progress=false
    - cycles=500
    - variant=rnd
    - variant.c_int=1
    - seed=range(350,355)
    - env.num_threads=1
  job:
    name: train
    chdir: false
    override_dirname: checkpoint_every=10,cycles=500,env=panda_push,eval_episodes=32,eval_every=50,form=effective,ppo=angorapy,seed=range(350,355),variant.c_int=1,variant=rnd
    id: ???
    num: ???
    config_name: config
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys:
        - progress
        - resume
        - hydra.launcher.n_jobs
        - env.num_threads
        - processes
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /work/study22
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /work/study22/conf
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: ???
    choices:
      logger: csv
      ppo: angorapy
      env: panda_push
      form: effective
      variant: rnd
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: basic
      hydra/launcher: joblib
      hydra/output: default
  verbose: false
variant:
  name: rnd
  entropy_coeff: 0.0
  variance_coeff: 0.0
  signal: rnd
  division: none
  c_int: 1.0
form:
  name: effective
  placement: advantage
  tv_trace_decay: none
  division_override: null
  ev_targets: remaining
  network_loss_scale: none
  network_loss: mse
  truncation_as_termination: false
  objective_sign: -1.0
  bonus_norm: none
env:
  name: PandaPushDense
  num_threads: 1
  delta: null
  delta_sparse: null
  decoy_distance: null
  goal_distance: null
  min_angle: null
ppo:
  name: angorapy
  frames_per_cycle: 6144
  epochs: 3
  minibatch_size: 64
  lr: 0.001
  adam_eps: 1.0e-05
  gamma: 0.99
  lmbda: 0.95
  kappa: 0.99
  clip_epsilon: 0.2
  critic_coeff: 0.5
  clip_value: 0.2
  max_grad_norm: null
  normalize_advantage: true
  advantage_norm_scope: worker
  reset_per_cycle: true
  obs_norm: true
  obs_norm_every_step: true
  obs_norm_raw_reset: true
  reward_scaling: true
  policy: beta
  policy_out_gain: 1.0
  num_cells:
  - 64
  - 64
  eval_action: mode
logger:
  backend: csv
  project: torchrl_varcur
  offline: true
seed: 0
seeds: 1
processes: 1
cycles: 500
num_envs: 12
eval_every: 50
eval_episodes: 32
checkpoint_every: 10
resume: false
torch_threads: 1
progress: false
