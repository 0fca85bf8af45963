"""The paper's reproductions, one registry entry each, as `softjax.coevo.SCHEMES` is for the
schemes: `EXPERIMENTS` maps an `experiment=` name to its `Experiment`, which holds the scheme
it evolves, the function that runs it (`experiments.reproductions`) and what `python -m
experiments.stats NAME DIR` does with a sweep of it over seeds (`Stats`: its reading,
report, plot and options, from `experiments.stats_<name>`).

Everything that lists or dispatches on experiments derives from here: the app's accepted
`experiment.name` values (`NAMES`, with `experiments.config.ORDINARY_RUN` for an ordinary
run), `experiments.reproductions.run`, and the command line of `experiments.stats`
(`STATS`: the entries' `Stats` and `run`, one run folder). A new reproduction is its run
function, its stats module, its `experiment/` option in `experiments/conf/`, and one entry
below.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

from omegaconf import DictConfig

from experiments import config as app_config
from experiments import (
    reproductions,
    stats_dev_iterations,
    stats_dev_trajectory,
    stats_resolution_scaling,
    stats_run,
)
from experiments.records import RunRecords

__all__ = ["EXPERIMENTS", "NAMES", "SINGLE_RUN", "STATS", "Experiment", "Stats"]


class Stats(NamedTuple):
    """What `python -m experiments.stats NAME FOLDER` does.

    Attributes:
        collect: `collect(folder) -> data`, the folder read (`data["seeds"]`: the seeds
            that count; none stops the command).
        report: `report(data) -> str`, the markdown written to `FOLDER/NAME_stats.md`.
        plot: `plot(data, path)`, the figure written to `FOLDER/NAME_stats.png`.
        replay: `replay(data, folder, factor) -> data` with the replays of `--replay K`;
            None: the option does not apply.
        replay_help: what `--replay` does here (its `--help` line).
        motion: `motion(data) -> data` with the rollout of `--motion`; None: the
            option does not apply.
        motion_help: what `--motion` does here.
    """

    collect: Callable[[Path], dict]
    report: Callable[[dict], str]
    plot: Callable[[dict, Path], None]
    replay: Callable[[dict, Path, int], dict] | None = None
    replay_help: str = ""
    motion: Callable[[dict], dict] | None = None
    motion_help: str = ""


class Experiment(NamedTuple):
    """A reproduction of one of the paper's tables or figures (`experiment=NAME`).

    Attributes:
        name: the registry key: `experiment.name`, and the folder under `outputs_root` that
            its runs live in.
        scheme: the scheme its runs evolve (a `softjax.coevo.SCHEMES` key); `scheme=` must
            name it.
        run: `run(cfg, run_dir, records) -> headline number or None`, the reproduction
            (`experiments.reproductions`), its folders' records written through `records`.
        stats: what `python -m experiments.stats NAME DIR` does with a sweep of it over seeds.
    """

    name: str
    scheme: str
    run: Callable[[DictConfig, Path, RunRecords | None], Any]
    stats: Stats

    def start(self, cfg: DictConfig, run_dir: Path, records: RunRecords | None = None):
        """Run the reproduction for `cfg`, whose scheme must be this one's.

        Raises:
            ValueError: `cfg.scheme.name` is another scheme.
        """
        if cfg.scheme.name != self.scheme:
            raise ValueError(f"experiment={self.name} runs scheme={self.scheme}, got "
                             f"scheme={cfg.scheme.name}")
        return self.run(cfg, run_dir, records)


EXPERIMENTS = {e.name: e for e in (
    Experiment(
        "resolution_scaling", "gait_material", reproductions.resolution_scaling,
        Stats(stats_resolution_scaling.resolution_scaling,
              stats_resolution_scaling.resolution_scaling_report,
              stats_resolution_scaling.plot_resolution_scaling,
              replay=stats_resolution_scaling.add_replays,
              replay_help="also replay every sub-run's best alone at 1x and K x its substeps "
                          "(resumable)")),
    Experiment(
        "dev_iterations", "developmental", reproductions.dev_iterations,
        Stats(stats_dev_iterations.dev_iterations, stats_dev_iterations.dev_iterations_report,
              stats_dev_iterations.plot_dev_iterations)),
    Experiment(
        "dev_trajectory", "developmental", reproductions.dev_trajectory,
        Stats(stats_dev_trajectory.dev_trajectory, stats_dev_trajectory.dev_trajectory_report,
              stats_dev_trajectory.plot_dev_trajectory)),
)}
"""The reproductions by `experiment.name`."""

NAMES = (app_config.ORDINARY_RUN, *EXPERIMENTS)
"""Every `experiment.name` the app accepts: an ordinary run's, then the reproductions'."""

SINGLE_RUN = Stats(
    stats_run.single_run, stats_run.run_report, stats_run.plot_run,
    replay=stats_run.replay_last, replay_help="the last generation's best",
    motion=stats_run.add_run_motion,
    motion_help="also roll the last generation's best out over its horizon, with and "
                "without its muscles, and plot its distance over time")
"""`python -m experiments.stats run RUN_DIR`: one ordinary (long) run's folder."""

STATS = {**{name: e.stats for name, e in EXPERIMENTS.items()}, "run": SINGLE_RUN}
"""What `python -m experiments.stats NAME` reads, by NAME: each reproduction's sweep over
seeds, and `run`, one run folder."""
