- time: '2026-12-22T09:56:23'
  resume: false
  overrides:
  - scheme=gait_material
  - preset=paper
  - mesh=low
  - seed=0
  - run_dir=outputs/paper_gm
  - checkpoint.every=1
  - progress.bar=false
