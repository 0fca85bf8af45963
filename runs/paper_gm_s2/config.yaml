scheme:
  name: gait_material
  population: 40
  generations: 100
  swap_every: 10
  steps: 8000
  period_min: 20.0
  period_max: 200.0
  duty_min: 0.1
  duty_max: 0.9
  mutation_rate: 0.1
  mutation_scale: 0.1
  boundary: reflect
  crossover_rate: 0.5
  num_elites: 2
  selection: tournament
  tournament_size: 3
  fitness: distance
  refine: none
  refine_every: 10
  refine_elites: 2
  refine_steps: 3
  refine_learning_rate: 0.1
  refine_window: 0
  shape: caterpillar
  swap_rule: paper
sim:
  dt: 0.016666666666666666
  substeps: 32
  gravity: 9.81
  density: 1000.0
  muscle_model: contract
  contraction: 0.3
  contraction_radius: 0.05
  muscle_force: 1.0
  young_max: 280000.0
  young_soft: 20000.0
  poisson: 0.4
  damping_rate: 30.0
  viscosity: 0.5
  static_friction_scale: 1.0
  omega: 1.0
  ground: true
  smooth_wave: true
  wave_temperature: 2.0
  solver: auto
  fail_on_inversion: false
  muscle_radius: 0.0
mesh:
  resolution: low
  switches: null
  switch_every: null
preset:
  name: paper
seed: 2
resume: true
run_dir: runs/paper_gm_s2
outputs_root: outputs
compile_cache: ~/.cache/softjax/jax
checkpoint:
  every: 1
  keep: 3
render:
  enabled: true
  frames: 50
  steps: null
  fps: 12
  width: 480
  height: 300
  paraview: true
progress:
  bar: null
experiment:
  name: none
  grid:
  - low:0
  - medlow:0
  - medlow:1
  - med:0
  - med:1
  - med:2
  - max:0
  - max:4
  iterations:
  - 20
  - 40
  - 100
  trajectory_iterations: null
  trajectory_max_tets: null
  source_run: null
  export_best: false
devices:
  count: null
  distributed: false
  coordinator_address: null
  num_processes: null
  process_id: null
  cpu_devices: 1
