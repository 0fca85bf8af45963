"""The softjax Hydra app: `python -m experiments.main` (see docs/app.md, "The app").

`experiments.config` holds the structured configs and turns a composed config into the
library's plain objects; `main` runs a scheme: `devices` sets up JAX and the devices,
`resume` finds the run folder and what a resume runs with, `records` writes the folder's
config, invocations and log, and `runner` evolves the run with checkpoints (`checkpoint`),
metrics and progress (`progress`) and finishes it, exporting the best (`export`);
`outputs`, `render` and `robots` write the plots, genome listings, STL, GIF, viewers and
ParaView files. `reproductions` runs the paper's Table 1 and Figures 14 and 17 at a chosen
scale, `registry` lists them (one entry each: scheme, run, statistics), and `stats` reports
a sweep of one over seeds (`statistics` and `stats_<experiment>`).
"""

__all__: list[str] = []  # the app is its modules (`python -m experiments.<module>`)
