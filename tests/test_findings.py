"""RESULTS.md's findings of the developmental scheme (Figs. 14 and 17, toppling), asserted
as statistics over seeds (all `-m slow`).

Each test reruns the experiment RESULTS.md quotes, at its scale and through the same code
(the Hydra app for Figs. 14 and 17, `experiments.toppling` for toppling), and asserts the
finding as RESULTS states it over seeds, not one seed's number. Runs go to pytest's
temporary folders; nothing here writes docs.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


def _sweep(tmp_path: Path, seeds, *overrides: str, timeout: int) -> Path:
    """Run `python -m experiments.main -m seed=... *overrides` into `tmp_path/sweep`."""
    sweep = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "experiments.main", "-m",
           "seed=" + ",".join(map(str, seeds)), *overrides, "preset=quick",
           "progress.bar=false", f"hydra.sweep.dir={sweep}",
           f"outputs_root={tmp_path / 'outputs'}"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return sweep


# Fig. 14 at the quick scale (RESULTS.md, "Fig. 14 (growth iterations): more iterations go
# further, up to the capacity"): 3 growth iterations against 2, paired by seed, go further
# on 5 of 5 seeds; about 2-4 min a seed on one core.
ITERATION_SEEDS = (0, 1, 2, 3, 4)


def test_more_growth_iterations_go_further(tmp_path):
    from experiments import stats

    sweep = _sweep(tmp_path, ITERATION_SEEDS, "experiment=dev_iterations", timeout=3600)
    data = stats.dev_iterations(sweep)
    assert data["seeds"] == list(ITERATION_SEEDS), data["seeds"]
    two, three = (np.array(data["fitness"][n]) for n in (2, 3))
    diff = three - two
    low, _ = stats.bootstrap_interval(diff)
    # most seeds further, and the paired mean difference's 95 % interval above zero
    assert np.sum(diff > 0) >= 4 and low > 0, (two, three)


# Fig. 17 at the quick scale (RESULTS.md, "Fig. 17 (past the iteration limit): most grammars
# fall, a few keep going"): evolved at a limit of 3 iterations in 256 tets, then grown past
# it, the common case is a sharp fall one iteration past the limit. Seeds 0-2 and one stage
# past the limit (seeds 1 and 4 reach 1 000+ tets two stages past it).
TRAJECTORY_SEEDS = (0, 1, 2)


def test_most_grammars_fall_one_iteration_past_their_limit(tmp_path):
    from experiments import stats

    sweep = _sweep(tmp_path, TRAJECTORY_SEEDS, "experiment=dev_trajectory",
                   "scheme.max_tets=256", "scheme.iterations=3",
                   "experiment.trajectory_iterations=4", "experiment.trajectory_max_tets=2048",
                   timeout=3600)
    data = stats.dev_trajectory(sweep)
    assert data["seeds"] == list(TRAJECTORY_SEEDS), data["seeds"]
    past = stats.past_the_limit(data["runs"])
    one = np.array(past[1])
    # normalised at the limit, so each run's limit stage is 1 by construction
    assert all(r["normalised"][r["iteration_limit"] - 1] == pytest.approx(1.0)
               for r in data["runs"])
    assert np.median(one) < 0.5 and np.sum(one < 0.5) >= 2, one


# Toppling (RESULTS.md, "Toppling: the filter does not stop bodies tumbling, it stops paying
# for it"): with the median filter evolution selects bodies that move steadily, without it
# tumblers whose steady (filtered) motion is a fraction of their unfiltered distance; either
# way most evolved bodies tip more than 45 degrees. About 1 min a run on one core, two runs
# a seed. These bodies rock chaotically, so a seed's winner changes with anything that
# changes the sweep order: the findings are asserted on most of 5 seeds, not on every one.
TOPPLING_SEEDS = (0, 1, 2, 3, 4)


def test_the_filter_selects_steady_movers_not_upright_ones():
    from experiments import toppling

    rows = {(f, s): toppling.evolve(s, f) for s in TOPPLING_SEEDS for f in toppling.FILTERS}
    median = [rows[("median", s)] for s in TOPPLING_SEEDS]
    plain = [rows[("none", s)] for s in TOPPLING_SEEDS]
    n = len(TOPPLING_SEEDS)
    # paired by seed, the filtered run's winner moves further steadily, on most seeds (4 of 5)
    assert sum(m["median_distance"] > p["median_distance"]
               for m, p in zip(median, plain, strict=True)) >= n - 1, rows
    # the unfiltered winners' distance is mostly the burst: steady motion under a quarter of
    # it on most seeds (4 of 5; the fifth 25.2 %)
    assert sum(p["median_distance"] < 0.25 * p["unfiltered_distance"] for p in plain) >= n - 1, \
        plain
    # the filter does not keep bodies upright: most tip past 45 degrees under either filter
    for group in (median, plain):
        assert sum(r["toppled"] for r in group) >= n - 2, group
