# The app's primary config: python -m experiments.main [key=value ...]
# The schema (types, defaults, every key) is experiments/config.py's AppConfig; the scheme
# nodes mirror softjax.coevo's Config dataclasses. `scheme_preset` is picked from the scheme
# and the preset (e.g. developmental_quick.yaml); do not choose it by hand.
defaults:
  - app_schema
  - scheme: developmental
  - preset: quick
  - scheme_preset: ${scheme}_${preset}
  - mesh: default
  - experiment: none
  - optional experiment_preset: ${experiment}_${preset}
  - _self_

hydra:
  run:
    dir: ${outputs_root}/${softjax_group:${experiment.name},${scheme.name}}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${outputs_root}/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  callbacks:
    sweep_summary:
      _target_: experiments.sweep.SweepSummary
  help:
    app_name: softjax
    header: |
      softjax: evolve soft robots (Rieffel et al. 2014) -- python -m experiments.main [group=option] [key=value ...]
    footer: |
      README.md, "The app" and "Config reference", describes every key.
    template: |
      ${hydra.help.header}
      Choose (group=option):
        scheme=developmental|gait_muscle|gait_material   which co-design scheme (default developmental)
        preset=smoke|quick|paper                          run size: seconds, minutes, the paper's scale
        mesh=low|medlow|med|high|max                      the caterpillar's resolution (gait schemes)
        experiment=none|resolution_scaling|dev_iterations|dev_trajectory
                                                          a reproduction of Table 1, Fig. 14 or Fig. 17
        hydra/launcher=local|slurm                        with -m: where a sweep's jobs run

      Common settings (key=value):
        seed=0                    the run's seed
        run_dir=PATH              where the outputs go (default outputs/<scheme or experiment>/<time>)
        resume=true               continue a run from its latest checkpoint (with run_dir=PATH, or the
                                  latest run of the same kind); the run's own config.yaml is used, and
                                  only what you state here changes it (e.g. scheme.generations=40)
        scheme.<field>=...        any field of the scheme's config (population, generations, steps, ...)
        sim.<field>=...           simulator settings (substeps, dt, muscle_force, ...); unset = the scheme's
        mesh.resolution=... mesh.switches=N mesh.switch_every=N   gait-material's resolution schedule
        checkpoint.every=10 checkpoint.keep=3
        render.enabled=true render.frames=50 render.steps=N   export of the best robot
        devices.count=N devices.cpu_devices=N devices.distributed=true   where populations run
        progress.bar=true|false   a tqdm bar or one log line per generation
        compile_cache=PATH|null   JAX's persistent compilation cache (default ~/.cache/softjax/jax)

      Examples:
        python -m experiments.main                                   the developmental quick run
        python -m experiments.main scheme=gait_muscle preset=smoke run_dir=runs/x
        python -m experiments.main resume=true run_dir=runs/x scheme.generations_each=20
        python -m experiments.main -m seed=0,1,2 scheme=gait_material preset=smoke

      This command's full config (every key; --cfg job prints it alone):

      $CONFIG
      ${hydra.help.footer}
