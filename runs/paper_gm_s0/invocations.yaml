- time: '2026-12-24T18:18:22'
  resume: false
  overrides:
  - scheme=gait_material
  - preset=paper
  - mesh=low
  - seed=0
  - run_dir=runs/paper_gm_s0
  - checkpoint.every=1
- time: '2026-12-24T21:29:38'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s0
- time: '2026-12-25T00:28:20'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s0
- time: '2026-12-25T03:23:14'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s0
