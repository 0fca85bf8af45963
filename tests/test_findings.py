"""RESULTS.md's findings, asserted as statistics over seeds (all `-m slow`): the gait schemes
at the contractile default (the quick-scale crawl, Table 1 and the gait types of its sweep,
the paper-scale bests, Fig. 7's symmetry, the lozenge, gradients against evolution) and the
developmental scheme (Figs. 14 and 17, toppling).

Each test but the paper-scale one (which replays the committed runs' bests) reruns the
experiment RESULTS.md quotes, at its scale and through the same code (the Hydra app for
sweeps, the `experiments.*` module otherwise), and asserts the finding as RESULTS states it
over seeds, with the margins it claims, not one seed's number: runs are bitwise only on one
machine, so a seed's number can move on another CPU, the finding should not. Runs go to
pytest's temporary folders; nothing here writes docs.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


def _body_length() -> float:
    """The Gait-Material (low) caterpillar's length along its axis, m."""
    from softjax.coevo import gait_material

    return float(np.ptp(np.asarray(gait_material.body("low").vertices)[:, 0]))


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


# RESULTS.md, "Both gait schemes crawl, converged in the step (quick preset, 5 seeds each)":
# at the quick scale, Gait-Material's run bests (the hand-made wave on an evolved material)
# move 0.70-0.75 body lengths in 10 s on seeds 0-4, keep 98-100 % at 4x the substeps, are
# gaits (not transients), on stiff evolved materials (stretching stiffness 0.97-0.99). About
# 4 min a seed on one core.
GAIT_MATERIAL_SEEDS = (0, 1, 2, 3, 4)


def test_gait_material_bests_crawl_converged_in_the_step_on_stiff_materials(tmp_path):
    from experiments import outputs, statistics, stats_run
    from experiments.stats_resolution_scaling import KEEP

    sweep = _sweep(tmp_path, GAIT_MATERIAL_SEEDS, "scheme=gait_material", timeout=5400)
    runs = statistics.seed_runs(sweep)
    assert len(runs) == len(GAIT_MATERIAL_SEEDS), runs
    length = _body_length()
    rows = []
    for run in runs:
        best = max(outputs.read_rows(run / "generations.jsonl"), key=lambda r: r["fitness"])
        one, four = statistics.replay_best(run, 4, best)
        kind = stats_run.best_motion(run, best)["locomotion"]["kind"]
        rows.append((one / length, four / one, kind, best["material"]["stretching_stiffness"]))
    n = len(rows)
    # half a body length or more in 10 s on most seeds (RESULTS: 5 of 5, at 0.70 or more)
    assert sum(r[0] >= 0.5 for r in rows) >= n - 1, rows
    # every best converged in the step and a gait, on stiff evolved materials
    assert all(r[1] >= KEEP for r in rows), rows
    assert sum(r[2] == "gait" for r in rows) >= n - 1, rows
    assert sum(r[3] >= 0.9 for r in rows) >= n - 1, rows


# Table 1 and Figs. 9-11 at the quick scale (RESULTS.md, "Table 1 and Figs. 9-11: resolution
# scaling at the quick scale (5 seeds)") and the gait types of the same sweep's bests
# (RESULTS.md, "Gait types: no shared rhythm; on the med mesh the evolved gaits go
# sideways"). One sweep of seeds 0-4 serves both tests: about 40 min on one core.
SCALING_SEEDS = (0, 1, 2, 3, 4)


@pytest.fixture(scope="module")
def scaling_sweep(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("resolution_scaling")
    return _sweep(tmp_path, SCALING_SEEDS, "experiment=resolution_scaling", timeout=3 * 3600)


def test_one_mesh_switch_is_as_fit_as_static_for_less_compute_and_two_lose(scaling_sweep):
    from experiments import stats_resolution_scaling as scaling

    data = scaling.resolution_scaling(scaling_sweep)
    assert data["seeds"] == list(SCALING_SEEDS), data["seeds"]
    fit = {c: np.array(v) for c, v in data["fitness"].items()}
    seconds = {c: np.array(v) for c, v in data["seconds"].items()}
    # one switch: no measurable loss against the static run on the same end mesh (RESULTS:
    # -1.7 and -0.6 mm, p 0.50 and 0.88), for less wall time (0.78 and 0.71 of static's)
    for end in ("medlow", "med"):
        d = fit[(end, 1)] - fit[(end, 0)]
        assert abs(d.mean()) < 0.25 * fit[(end, 0)].mean(), (end, d)
        assert seconds[(end, 1)].mean() < 0.9 * seconds[(end, 0)].mean(), (end, seconds)
    # two switches, 4 generations a mesh: worse than static med on most seeds (RESULTS: 5 of
    # 5, -10 mm), and in the least wall time
    assert np.sum(fit[("med", 2)] < fit[("med", 0)]) >= 4, fit
    assert seconds[("med", 2)].mean() < seconds[("med", 1)].mean(), seconds
    # Figs. 9/11: most switches lower the best (RESULTS: 15 of 20, median ratio 0.78)
    ratios = np.array(data["ratios"])
    assert ratios.size >= 16 and np.median(ratios) < 1.0, ratios
    # every cell's bests are converged in the step (RESULTS: 30 of 30 keep 80 % at 4x)
    replays = scaling.add_replays(data, scaling_sweep, 4)["replays"]
    kept = [fine >= scaling.KEEP * coarse for pairs in replays.values() for coarse, fine in pairs]
    assert sum(kept) >= len(kept) - 1, replays


def test_sweep_bests_have_no_shared_rhythm_and_go_sideways_on_med(scaling_sweep):
    from scipy.stats import fisher_exact

    from experiments import gait_types

    rows = gait_types.sweep_rows(scaling_sweep)
    assert len(rows) == 6 * len(SCALING_SEEDS), len(rows)
    # the GA keeps the independent periods it drew (RESULTS: 30 of 30 of mixed rhythm)
    assert sum(r["rhythm"] != "common" for r in rows) >= len(rows) - 2, rows
    # the runs that end on med go sideways more often than those on low and medlow (RESULTS:
    # 9 of 15 against 1 of 15, one-sided p = 0.003)
    med = [r["direction"] == "sideways" for r in rows if r["cell"] == "med"]
    coarse = [r["direction"] == "sideways" for r in rows if r["cell"] != "med"]
    table = [[sum(med), len(med) - sum(med)], [sum(coarse), len(coarse) - sum(coarse)]]
    assert fisher_exact(table, alternative="greater")[1] < 0.05, table
    # and they are gaits, not transients (RESULTS: 29 of 30)
    assert sum(r["locomotion"] == "gait" for r in rows) >= len(rows) - 2, rows


# RESULTS.md's section on Gait-Material at the paper's scale: populations of 40, 100
# generations of 8000 steps, 3.5-10 h a seed, too long to rerun here; the runs are committed
# in runs/, and their bests are replayed instead. On each complete seed the last
# generation's best is an evolved gait of mixed rhythm that crawls 6.9-7.8 body lengths, tail
# first along the axis, and keeps 89-97 % at 4x the substeps; the hand-made wave the first
# swap threw away (generation 10's best) went further. About 3.5 min a seed on one core.
PAPER_RUNS = ("paper_gm_s0", "paper_gm_s1")


@pytest.mark.parametrize("name", PAPER_RUNS)
def test_paper_scale_bests_are_evolved_gaits_that_crawl_converged_in_the_step(name):
    from experiments import gait_types, outputs, robots, statistics
    from experiments.stats_resolution_scaling import KEEP

    run = ROOT / "runs" / name
    rows = outputs.read_rows(run / "generations.jsonl")
    assert len(rows) == 100, len(rows)
    length = _body_length()
    last, wave = rows[-1], rows[9]
    typed = gait_types.typed(run, last)
    one, four = statistics.replay_best(run, 4, last)
    assert one == pytest.approx(typed["fitness"], rel=1e-3)  # the replay scores as the run
    assert one > 5 * length and four >= max(KEEP, 0.85) * one, (one, four)
    assert typed["locomotion"] == "gait" and typed["rhythm"] != "common", typed
    assert typed["direction"] == "along the axis" and typed["heading"] == "tail first", typed
    # the wave of generations 1-10 (the reference gait on an evolved material) went further
    assert float(robots.rollout(statistics.run_robot(run, wave))[1]) > 1.2 * one


# Fig. 7 (RESULTS.md, "Fig. 7: Gait-Muscle attachments are not more symmetric than random
# ones"): over seeds 0-4 the evolved mirror error's mean (0.554) is not below random
# layouts' (0.584 ± 0.099), one-sided p = 0.26, while every run climbs. About 3 min a seed.
SYMMETRY_SEEDS = (0, 1, 2, 3, 4)


def test_gait_muscle_attachments_are_not_more_symmetric_than_random():
    from experiments import symmetry
    from softjax import mesh as meshlib
    from softjax.coevo import gait_muscle

    rows = [symmetry.evolve(seed) for seed in SYMMETRY_SEEDS]
    body = gait_muscle.body("low")
    random = np.array([meshlib.mirror_pairs_error(body.mesh, p)
                       for p in symmetry.random_layouts(body)])
    evolved = np.array([r["mirror_error"] for r in rows])
    assert all(r["best_fitness"] > r["first_best"] for r in rows), rows
    # not significantly more symmetric than chance (a finding of no effect: p well above 0.05)
    assert symmetry.one_sided_p(evolved, random) > 0.05, (evolved, random.mean())


# RESULTS.md, "The lozenge (Fig. 1): evolved gaits do not prefer sideways motion (5 seeds)":  # noqa: E501
# 2 of 5 evolved bests go sideways against 72 % of random gaits (p = 0.98), and every best is
# a gait that keeps its distance at 4x the substeps. About 3 min a seed on one core.
LOZENGE_SEEDS = (0, 1, 2, 3, 4)


def test_evolved_lozenge_gaits_are_not_more_sideways_than_random_ones():
    from experiments import lozenge
    from experiments.stats_resolution_scaling import KEEP
    from softjax import gait as gaitlib

    cfg = lozenge.config()
    null = lozenge.random_gaits(cfg)
    rows = [lozenge.evolve(seed, cfg) for seed in LOZENGE_SEEDS]
    moved = [a for d, a, f in zip(null["distance"], null["angle"], null["failed"], strict=True)
             if d >= lozenge.MOVED and not f]
    share = float(np.mean(np.array(moved) > gaitlib.SIDEWAYS))
    sideways = sum(r["angle"] > gaitlib.SIDEWAYS for r in rows)
    # random gaits mostly go sideways; evolution does not make it likelier
    assert share > 0.5, share
    assert lozenge.binomial_tail(sideways, len(rows), share) > 0.05, (sideways, share)
    assert all(r["kind"] == "gait" and r["finer"]["distance"] >= KEEP * r["distance"]
               for r in rows), rows
    # evolved gaits go further than the random ones they start from
    assert min(r["distance"] for r in rows) > max(null["distance"]), rows


# RESULTS.md, "Gradients against evolution: at equal wall time the GA alone goes further (5
# seeds)": with 360 s of one core an arm, the GA alone's best evolved gait goes further than
# the GA with gradient refinement on 5 of 5 seeds (12.9 against 9.1 cm), both converged in
# the step. The budget is wall time, so a faster CPU runs more generations in both arms; the
# finding is the ranking. About 13 min a seed on one core.
GRADIENT_SEEDS = (0, 1, 2, 3, 4)


def test_at_equal_wall_time_the_ga_alone_goes_further_than_with_gradients():
    from experiments import gradients
    from experiments.stats_resolution_scaling import KEEP

    rows = [gradients.run_seed(seed, budget=360.0) for seed in GRADIENT_SEEDS]
    ga, hybrid = ([r[arm] for r in rows] for arm in gradients.ARMS)
    # the GA alone ahead on most seeds (RESULTS: 5 of 5) and on the mean, by its margin
    # (the hybrid's mean 0.74 of the GA's: asserted at under 0.9)
    assert sum(g["best"] > h["best"] for g, h in zip(ga, hybrid, strict=True)) >= 4, rows
    assert np.mean([h["best"] for h in hybrid]) < 0.9 * np.mean([g["best"] for g in ga]), rows
    # both arms refine or evolve for real: the hybrid arm refined, and every best is a crawl
    # converged in the step (not harvested error)
    assert all(h["refinements"] >= 1 for h in hybrid), hybrid
    assert all(a["best"] > 0.02 and a["finer"] >= KEEP * a["best"] for a in ga + hybrid), rows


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
