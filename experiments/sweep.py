"""A table across a sweep's jobs: `python -m experiments.main -m seed=0,1,2 ...` ends by
writing `multirun.csv` and `multirun.png` (best fitness per job) at the sweep's root.

`SweepSummary` is a Hydra callback (`hydra.callbacks` in `conf/config.yaml`); `summarise`
does the work and can be run on any sweep folder afterwards.
"""

from __future__ import annotations

import csv
import json
import logging
from pathlib import Path

from hydra.experimental.callback import Callback

__all__ = ["COLUMNS", "SweepSummary", "summarise"]

log = logging.getLogger("experiments")

COLUMNS = ("job", "overrides", "scheme", "seed", "status", "best_fitness",
           "best_found_in_generation", "best_fitness_last_generation", "generations_done",
           "compute_seconds", "run_dir")


def summarise(sweep_dir) -> list[dict]:
    """Write `multirun.csv` and `multirun.png` for the job folders under `sweep_dir`.

    A job folder is a numbered sub-folder (Hydra's `hydra.job.num`); one without a readable
    `summary.json` (a job that failed to start) is listed with status "missing".

    Returns:
        The rows written, in job order.
    """
    import yaml

    sweep_dir = Path(sweep_dir)
    rows = []
    jobs = sorted((p for p in sweep_dir.iterdir() if p.is_dir() and p.name.isdigit()),
                  key=lambda p: int(p.name))
    for folder in jobs:
        overrides = []
        recorded = folder / ".hydra" / "overrides.yaml"
        if recorded.exists():
            overrides = yaml.safe_load(recorded.read_text()) or []
        try:
            summary = json.loads((folder / "summary.json").read_text())
        except (OSError, json.JSONDecodeError):
            summary = {"status": "missing"}
        row = {k: summary.get(k) for k in COLUMNS}
        row.update(job=int(folder.name), overrides=" ".join(overrides), run_dir=folder.name)
        rows.append(row)
    with open(sweep_dir / "multirun.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    _plot(rows, sweep_dir / "multirun.png")
    return rows


def _plot(rows, path: Path) -> None:
    from experiments.outputs import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(max(4.0, 0.6 * len(rows) + 2), 3.2))
    values = [100 * (r["best_fitness"] or 0.0) for r in rows]
    labels = [r["overrides"] or str(r["job"]) for r in rows]
    ax.bar(range(len(rows)), values, color="tab:blue")
    ax.set_xticks(range(len(rows)), labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("best fitness of the run (cm)")
    ax.set_title(f"sweep: {len(rows)} jobs")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


class SweepSummary(Callback):
    """Hydra callback: `summarise` the sweep folder when a multirun ends."""

    def on_multirun_end(self, config, **kwargs) -> None:
        folder = Path(config.hydra.sweep.dir)
        if folder.is_dir():
            rows = summarise(folder)
            log.info("sweep of %d jobs: wrote %s", len(rows), folder / "multirun.csv")
