"""Statistics over the seeds of a reproduction: is an effect larger than the seed-to-seed
spread?

A sweep over seeds (`python -m experiments.main -m seed=0,1,2,3,4
experiment=resolution_scaling preset=quick hydra.sweep.dir=DIR`) leaves one numbered job
folder per seed, each with the sub-runs of the reproduction. `python -m experiments.stats
resolution_scaling DIR` reads them and writes `DIR/resolution_scaling_stats.md` and
`DIR/resolution_scaling_stats.png`:

* per Table 1 cell: the last generation's best fitness and the wall time, mean ± sd over the
  seeds;
* the switch effect, paired by seed: each run with switches against the static run that ends
  on the same mesh (fitness on different meshes does not compare), the mean difference with
  a 95 % bootstrap interval over the seeds, how many seeds went each way, and the exact
  two-sided sign-flip (permutation) p-value of the paired differences;
* Figs. 9/11, the fitness at a switch: for every switch of every run, the best fitness of the
  first generation on the finer mesh over that of the last on the coarser one; how often it
  drops, and the median ratio with a bootstrap interval.

With `--replay K` the best robot of every sub-run is also replayed alone at its own
substeps and at K times them (`DIR/resolution_scaling_replays.jsonl`, one row a sub-run; a
rerun replays only what is missing), and the report says per cell how far the replays move
and how many keep `KEEP` of their distance at K x: whether the cell's fitness is converged
in the time step.

`python -m experiments.stats dev_iterations DIR` does the same for a Fig. 14 sweep
(`experiment=dev_iterations`): per iteration count, the last generation's best fitness
(mean ± sd), the bodies' size and overflow; and every pair of counts, paired by seed.
`python -m experiments.stats dev_trajectory DIR` gathers a Fig. 17 sweep: each grammar's
normalised fitness per stage, and how many stay ahead of or fall behind the limit.
`python -m experiments.stats run RUN_DIR [--replay K]` reads one run folder (a long,
paper-scale run; it may still be going): the best fitness at milestone generations, the
compute time, the switches, Fig. 10's fitness jumps against material changes, and with
`--replay K` the last generation's best replayed alone at 1x and K x the substeps; with
`--motion`, how far that best is from its start along its horizon, against the same body
with its muscles off (`RUN_DIR/run_stats.md`; the best's material per generation over the
fitness in `RUN_DIR/run_stats.png`, the motion in `RUN_DIR/run_stats_motion.png`).

The generic statistics and measurements live in `experiments.statistics`, each experiment's
reading, report and plot in `experiments.stats_<experiment>`; this module is the command
line, and names them all.

Choices: the bootstrap resamples seeds (the independent unit), 10 000 times, percentile
intervals; the sign-flip test is exact (all 2^n sign patterns) for n <= 16 seeds. With 5 seeds
the smallest two-sided p is 2 / 32 = 0.0625, so a p below 0.05 needs 6 or more.
"""


from __future__ import annotations

import argparse
from pathlib import Path

from experiments import outputs
from experiments.registry import STATS
from experiments.statistics import (
    BOOTSTRAP,
    JUMP,
    MATERIAL_CHANGE,
    MATERIAL_PREFIX,
    bootstrap_interval,
    jump_sources,
    material_report,
    material_transitions,
    paired,
    replay_best,
    seed_runs,
    sign_flip_p,
    switch_ratios,
)
from experiments.stats_dev_iterations import (
    dev_iterations,
    dev_iterations_report,
    plot_dev_iterations,
)
from experiments.stats_dev_trajectory import (
    dev_trajectory,
    dev_trajectory_report,
    past_the_limit,
    plot_dev_trajectory,
)
from experiments.stats_resolution_scaling import (
    KEEP,
    REPLAYS,
    add_replays,
    plot_resolution_scaling,
    resolution_scaling,
    resolution_scaling_report,
)
from experiments.stats_run import (
    MILESTONES,
    MOTION_STEPS,
    add_run_motion,
    add_run_replay,
    best_motion,
    motion_report,
    plot_run,
    plot_run_motion,
    run_report,
    single_run,
)

__all__ = [
    "BOOTSTRAP", "JUMP", "KEEP", "MATERIAL_CHANGE", "MATERIAL_PREFIX",
    "MILESTONES", "REPLAYS", "STATS", "MOTION_STEPS", "add_replays", "add_run_replay",
    "add_run_motion", "best_motion", "bootstrap_interval", "dev_iterations",
    "dev_iterations_report", "dev_trajectory", "dev_trajectory_report", "jump_sources", "main",
    "material_report", "material_transitions", "paired", "past_the_limit", "plot_dev_iterations",
    "plot_dev_trajectory", "plot_resolution_scaling", "plot_run", "plot_run_motion",
    "replay_best", "resolution_scaling", "resolution_scaling_report", "run_report", "seed_runs",
    "sign_flip_p", "single_run", "switch_ratios", "motion_report",
]


def _which(option: str) -> list[str]:
    """The names whose `Stats` has `option` (`replay`, `motion`)."""
    return [name for name, entry in STATS.items() if getattr(entry, option) is not None]


def _option_help(option: str) -> str:
    return "; ".join(f"{name}: {getattr(STATS[name], f'{option}_help')}"
                     for name in _which(option))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("experiment", choices=sorted(STATS))
    parser.add_argument("sweep_dir", type=Path)
    parser.add_argument("--replay", type=int, metavar="K", default=None,
                        help=_option_help("replay"))
    parser.add_argument("--motion", action="store_true", help=_option_help("motion"))
    args = parser.parse_args(argv)
    entry = STATS[args.experiment]
    if args.motion and entry.motion is None:
        parser.error(f"--motion is for {' and '.join(_which('motion'))}, not "
                     f"{args.experiment}")
    if args.replay is not None and entry.replay is None:
        parser.error(f"--replay is for {' and '.join(_which('replay'))}, not {args.experiment}")
    data = entry.collect(args.sweep_dir)
    if not data["seeds"]:
        raise SystemExit(f"{args.sweep_dir}: no seed has every sub-run complete yet")
    if args.replay is not None:
        data = entry.replay(data, args.sweep_dir, args.replay)
    if args.motion:
        data = entry.motion(data)
    report = entry.report(data)
    outputs.write_text(args.sweep_dir / f"{args.experiment}_stats.md", report)
    entry.plot(data, args.sweep_dir / f"{args.experiment}_stats.png")
    print(report)


if __name__ == "__main__":
    main()
