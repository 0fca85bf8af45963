hydra:
  run:
    dir: ${outputs_root}/${softjax_group:${experiment.name},${scheme.name}}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${outputs_root}/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  launcher:
    _target_: hydra._internal.core_plugins.basic_launcher.BasicLauncher
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params: null
  help:
    app_name: softjax
    header: 'softjax: evolve soft robots (Rieffel et al. 2014) -- python -m experiments.main
      [group=option] [key=value ...]

      '
    footer: 'README.md, "The app" and "Config reference", describes every key.

      '
    template: "${hydra.help.header}\nChoose (group=option):\n  scheme=developmental|gait_muscle|gait_material\
      \   which co-design scheme (default developmental)\n  preset=smoke|quick|paper\
      \                          run size: seconds, minutes, the paper's scale\n \
      \ mesh=low|medlow|med|high|max                      the caterpillar's resolution\
      \ (gait schemes)\n  experiment=none|resolution_scaling|dev_iterations|dev_trajectory\n\
      \                                                    a reproduction of Table\
      \ 1, Fig. 14 or Fig. 17\n  hydra/launcher=local|slurm                      \
      \  with -m: where a sweep's jobs run\n\nCommon settings (key=value):\n  seed=0\
      \                    the run's seed\n  run_dir=PATH              where the outputs\
      \ go (default outputs/<scheme or experiment>/<time>)\n  resume=true        \
      \       continue a run from its latest checkpoint (with run_dir=PATH, or the\n\
      \                            latest run of the same kind); the run's own config.yaml\
      \ is used, and\n                            only what you state here changes\
      \ it (e.g. scheme.generations=40)\n  scheme.<field>=...        any field of\
      \ the scheme's config (population, generations, steps, ...)\n  sim.<field>=...\
      \           simulator settings (substeps, dt, muscle_force, ...); unset = the\
      \ scheme's\n  mesh.resolution=... mesh.switches=N mesh.switch_every=N   gait-material's\
      \ resolution schedule\n  checkpoint.every=10 checkpoint.keep=3\n  render.enabled=true\
      \ render.frames=50 render.steps=N   export of the best robot\n  devices.count=N\
      \ devices.cpu_devices=N devices.distributed=true   where populations run\n \
      \ progress.bar=true|false   a tqdm bar or one log line per generation\n  compile_cache=PATH|null\
      \   JAX's persistent compilation cache (default ~/.cache/softjax/jax)\n\nExamples:\n\
      \  python -m experiments.main                                   the developmental\
      \ quick run\n  python -m experiments.main scheme=gait_muscle preset=smoke run_dir=runs/x\n\
      \  python -m experiments.main resume=true run_dir=runs/x scheme.generations_each=20\n\
      \  python -m experiments.main -m seed=0,1,2 scheme=gait_material preset=smoke\n\
      \nThis command's full config (every key; --cfg job prints it alone):\n\n$CONFIG\n\
      ${hydra.help.footer}\n"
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
  mode: RUN
  searchpath: []
  callbacks:
    sweep_summary:
      _target_: experiments.sweep.SweepSummary
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra.mode=RUN
    task:
    - scheme=gait_material
    - preset=paper
    - mesh=low
    - seed=2
    - run_dir=runs/paper_gm_s2
    - checkpoint.every=1
  job:
    name: main
    chdir: false
    override_dirname: checkpoint.every=1,mesh=low,preset=paper,run_dir=runs/paper_gm_s2,scheme=gait_material,seed=2
    id: ???
    num: ???
    config_name: config
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys: []
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /work/main
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /work/main/experiments/conf
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: /work/main/outputs/gait_material/2026-12-25_05-56-05
    choices:
      experiment: none
      mesh: low
      preset: paper
      scheme: gait_material
      experiment_preset: none_paper
      scheme_preset: gait_material_paper
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: basic
      hydra/launcher: basic
      hydra/output: default
  verbose: false
