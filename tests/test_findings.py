"""RESULTS.md's findings of Table 1 (with Figs. 9-11) and of the developmental scheme
(Figs. 14 and 17, toppling), asserted as statistics over seeds (all `-m slow`).

Each test reruns the experiment RESULTS.md quotes, at its scale and through the same code
(the Hydra app for Table 1 and Figs. 14 and 17, `experiments.toppling` for toppling), and
asserts
the finding as RESULTS states it over seeds, not one seed's number. Runs go to pytest's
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


# Fig. 14 at the quick scale (RESULTS "Fig. 14"): 3 growth iterations against 2, paired by
# seed, went further on 5 of 5 seeds (+11.1 mm [5.3, 16.1] without the viscosity; +5.4 mm
# [2.2, 9.3] at the developmental default's 1 m²/s); about 2-4 min a seed on one core.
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


# Fig. 17 at the quick scale (RESULTS "Fig. 17"): evolved at a limit of 3 iterations in 256
# tets, then grown past it; one iteration past the limit the median normalised fitness was
# 0.21 over 5 seeds (0.03 / 0.41 / 0.05 on seeds 0-2), and 0.18 after the grown-body colour
# change (0.03 / 0.18 / 2.03), 0.09 at the developmental viscosity of 1 m²/s (0.05 / 0.50 /
# 0.05), the common case a sharp fall. Seeds
# 0-2 and one stage past the limit (seeds 1 and 4 reach 1 000+ tets two stages past it).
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


# Toppling (RESULTS "Toppling"): with the median filter evolution selects bodies that move
# steadily, without it tumblers whose steady (filtered) motion is a fraction of their
# unfiltered distance; either way most evolved bodies tip more than 45 degrees. About 1 min
# a run on one core, two runs a seed. These bodies rock chaotically, so a seed's winner
# changes with anything that changes the sweep order (the grown bodies' colouring did on
# 2026-12-22: seed 0's unfiltered winner then moved 3.3 cm steadily against the filtered
# one's 1.9): the findings are asserted on most of 5 seeds, not on every one. (At the
# developmental viscosity of 1 m²/s they held on 5 of 5: RESULTS "Toppling".)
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


# Table 1 at the quick scale (RESULTS "Table 1"): 5 seeds of the resolution-scaling sweep at
# the gait default (smoothed edges, 2 cm muscle patches), each best replayed at 4x; about 70
# min on one core.
TABLE1_SEEDS = (0, 1, 2, 3, 4)


def assert_table1_findings(data: dict):
    """RESULTS' Table 1 findings on a `stats.resolution_scaling` sweep with 4x replays."""
    from scipy.stats import fisher_exact

    replays = {c: np.array(v, float) for c, v in data["replays"].items()}
    keeps = lambda cells: sum(int(np.sum(replays[c][:, 1] >= 0.8 * replays[c][:, 0]))
                              for c in cells)
    n = len(data["seeds"])
    # converged in the step on every mesh (29 of 30 keep 80 % at 4x), med included
    for mesh in ("low", "medlow", "med"):
        cells = [c for c in data["cells"] if c[0] == mesh]
        assert keeps(cells) >= 0.8 * n * len(cells), (mesh, replays)
    # scaling the resolution saves time: two switches ending on med take under 2/3 of static
    seconds = {c: np.mean(v) for c, v in data["seconds"].items()}
    assert seconds[("med", 2)] < (2 / 3) * seconds[("med", 0)], seconds
    # on medlow a switch costs fitness: switched below static on most seeds
    diff = np.array(data["fitness"][("medlow", 1)]) - np.array(data["fitness"][("medlow", 0)])
    assert np.sum(diff < 0) >= 0.8 * n, diff
    # Figs. 9/11: most switches raise the best fitness, and some lower it (4 of 20)
    ratios = np.array(data["ratios"])
    assert ratios.size == n * 4, ratios
    assert np.sum(ratios > 1) >= 0.6 * ratios.size and np.any(ratios < 1), ratios
    # Fig. 10: fitness jumps come with new materials more often than other steps (p < 0.05)
    t = np.array(data["transitions"], bool)
    table = [[np.sum(t[:, 0] & t[:, 1]), np.sum(t[:, 0] & ~t[:, 1])],
             [np.sum(~t[:, 0] & t[:, 1]), np.sum(~t[:, 0] & ~t[:, 1])]]
    assert table[0][0] / sum(table[0]) > table[1][0] / sum(table[1]), table
    assert fisher_exact(table)[1] < 0.05, table


def test_resolution_scaling_findings(tmp_path):
    from experiments import stats

    sweep = _sweep(tmp_path, TABLE1_SEEDS, "experiment=resolution_scaling", timeout=3 * 3600)
    data = stats.add_replays(stats.resolution_scaling(sweep), sweep, 4)
    assert data["seeds"] == list(TABLE1_SEEDS), data["seeds"]
    assert_table1_findings(data)
