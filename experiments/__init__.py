"""The softjax Hydra app: `python -m experiments.main` (see docs/app.md, "The app").

`experiments.config` holds the structured configs and turns a composed config into the
library's plain objects; `main` runs a scheme with checkpoints, metrics and progress;
`outputs`, `render` and `robots` write the plots, genome listings, STL, GIF and ParaView
files; `reproductions` runs the paper's Table 1 and Figures 14 and 17 at a chosen scale.
"""

__all__: list[str] = []  # the app is its modules (`python -m experiments.<module>`)
