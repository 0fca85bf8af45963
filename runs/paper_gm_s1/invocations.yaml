- time: '2026-12-24T22:42:20'
  resume: false
  overrides:
  - scheme=gait_material
  - preset=paper
  - mesh=low
  - seed=1
  - run_dir=runs/paper_gm_s1
  - checkpoint.every=1
- time: '2026-12-25T01:17:22'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s1
- time: '2026-12-25T03:23:13'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s1
- time: '2026-12-25T06:22:43'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s1
- time: '2026-12-25T09:11:05'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s1
- time: '2026-12-25T11:35:33'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s1
- time: '2026-12-25T12:23:36'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s1
- time: '2026-12-25T12:56:39'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s1
- time: '2026-12-25T13:36:00'
  resume: true
  overrides:
  - resume=true
  - run_dir=runs/paper_gm_s1
  - devices.cpu_devices=2
