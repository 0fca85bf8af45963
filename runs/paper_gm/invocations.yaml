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
- time: '2026-12-22T12:44:40'
  resume: true
  overrides:
  - resume=true
  - run_dir=outputs/paper_gm
- time: '2026-12-22T15:36:56'
  resume: true
  overrides:
  - resume=true
  - run_dir=outputs/paper_gm
- time: '2026-12-23T14:49:17'
  resume: true
  overrides:
  - resume=true
  - run_dir=outputs/paper_gm
