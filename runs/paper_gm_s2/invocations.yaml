- time: '2026-12-25T05:56:07'
  resume: false
  overrides:
  - scheme=gait_material
  - preset=paper
  - mesh=low
  - seed=2
  - run_dir=runs/paper_gm_s2
  - checkpoint.every=1
- time: '2026-12-25T06:22:43'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s2
- time: '2026-12-25T11:35:34'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s2
- time: '2026-12-25T14:30:40'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s2
  - devices.cpu_devices=2
- time: '2026-12-25T15:17:15'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s2
  - devices.cpu_devices=2
- time: '2026-12-25T15:35:45'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s2
  - devices.cpu_devices=1
