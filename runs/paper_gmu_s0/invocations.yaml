- time: '2026-12-24T19:18:49'
  resume: false
  overrides:
  - scheme=gait_muscle
  - preset=paper
  - seed=0
  - run_dir=runs/paper_gmu_s0
  - checkpoint.every=1
- time: '2026-12-25T16:40:03'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gmu_s0
