"""The statistics and measurements that the experiments' reports over seeds share.

* Over seeds: the percentile bootstrap interval (`bootstrap_interval`), the exact two-sided
  sign-flip p-value of paired differences (`sign_flip_p`) and both for a paired effect
  (`paired`); the bootstrap resamples seeds (the independent unit), 10 000 times, and the
  sign-flip test enumerates all 2^n sign patterns for n <= 16 seeds. With 5 seeds the
  smallest two-sided p is 2 / 32 = 0.0625, so a p below 0.05 needs 6 or more.
* A sweep's folders: its job folders (`seed_runs`), the jobs with the layout of the first
  (`agreeing_jobs`), and the summaries of complete sub-runs (`complete_summaries`).
* A run's metric rows: the fitness at each mesh switch (`switch_ratios`, Figs. 9/11) and
  fitness jumps against changes of the best's material (`material_transitions`,
  `jump_sources`, `material_report`: Fig. 10).
* A run's best robot replayed alone at K times its substeps (`replay_best`).

`experiments.stats` (the command line) and the reports of each experiment
(`experiments.stats_<experiment>`) use them; `experiments.symmetry` takes the bootstrap.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import yaml

__all__ = ["BOOTSTRAP", "JUMP", "MATERIAL_CHANGE", "MATERIAL_PREFIX", "agreeing_jobs",
           "bootstrap_interval", "check_factor", "complete_summaries", "complete_summary",
           "jump_sources", "material_report", "material_transitions", "mm", "paired", "replay_best",
           "run_robot", "sd", "seed_runs", "sign_flip_p", "switch_ratios"]

BOOTSTRAP = 10_000


def bootstrap_interval(values, statistic=np.mean, level: float = 0.95, seed: int = 0):
    """The percentile bootstrap interval of `statistic` over `values` (resampled with
    replacement, `BOOTSTRAP` times); `(nan, nan)` for fewer than 2 values."""
    v = np.asarray(values, dtype=float)
    if v.size < 2:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    draws = v[rng.integers(0, v.size, size=(BOOTSTRAP, v.size))]
    stats = np.apply_along_axis(statistic, 1, draws)
    tail = (1.0 - level) / 2.0
    return float(np.quantile(stats, tail)), float(np.quantile(stats, 1.0 - tail))


def sign_flip_p(differences) -> float:
    """Exact two-sided p-value of paired `differences` under the null that each is as likely
    positive as negative: the share of the 2^n sign patterns whose |mean| is at least the
    observed one.

    Raises:
        ValueError: more than 16 differences (use a sampled test).
    """
    d = np.asarray(differences, dtype=float)
    if d.size == 0:
        return math.nan
    if d.size > 16:
        raise ValueError(f"sign_flip_p enumerates 2^n patterns; got n={d.size} > 16")
    observed = abs(d.mean())
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=d.size)))
    means = np.abs((signs * d).mean(axis=1))
    return float(np.mean(means >= observed - 1e-15 * max(observed, 1.0)))


def paired(a, b) -> dict:
    """`a - b` per seed: mean, 95 % bootstrap interval, seeds above/below, sign-flip p."""
    d = np.asarray(a, float) - np.asarray(b, float)
    lo, hi = bootstrap_interval(d)
    return {"mean": float(d.mean()), "low": lo, "high": hi, "above": int(np.sum(d > 0)),
            "below": int(np.sum(d < 0)), "p": sign_flip_p(d), "n": int(d.size)}


def sd(a) -> float:
    """The sample standard deviation (0 for one value)."""
    return float(a.std(ddof=1)) if a.size > 1 else 0.0


def mm(x: float) -> str:
    """A distance in m as mm text, two decimals (the reports' unit)."""
    return f"{1000 * x:.2f}"


def seed_runs(sweep_dir) -> list[Path]:
    """The job folders of a sweep (numbered sub-folders), in job order.

    Raises:
        FileNotFoundError: no numbered job folder under `sweep_dir`.
    """
    sweep_dir = Path(sweep_dir)
    jobs = sorted((p for p in sweep_dir.iterdir() if p.is_dir() and p.name.isdigit()),
                  key=lambda p: int(p.name))
    if not jobs:
        raise FileNotFoundError(f"{sweep_dir} has no numbered job folders (a Hydra sweep's "
                                f"`hydra.sweep.dir`)")
    return jobs


def agreeing_jobs(sweep_dir, what: str, read):
    """Each job of a sweep (`seed_runs`) as `(job, config, read(config))`, the job's
    `config.yaml` loaded; `read` picks the experiment's layout (`what`), which every job must
    share with the first, or the cells of different jobs would not pair.

    Raises:
        ValueError: a job whose `read(config)` differs from the first job's.
    """
    first = None
    for job in seed_runs(sweep_dir):
        config = yaml.safe_load((job / "config.yaml").read_text())
        value = read(config)
        if first is None:
            first = value
        elif value != first:
            raise ValueError(f"{job} has {what} {value}, the sweep's first job {first}")
        yield job, config, value


def complete_summary(run: Path) -> dict | None:
    try:
        summary = json.loads((run / "summary.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return summary if summary.get("status") == "complete" else None


def complete_summaries(runs: dict) -> dict | None:
    """The summaries of a job's sub-run folders `{key: path}`, or None unless all are
    complete (a seed is then left out of every cell, so the pairs stay paired)."""
    summaries = {key: complete_summary(path) for key, path in runs.items()}
    return None if any(s is None for s in summaries.values()) else summaries


def _steps(rows, across_switch: bool):
    """Consecutive metric rows `(before, after, best before, best after)` on one mesh, or
    across a change of `resolution` with `across_switch`; only where both bests are known
    and the first is positive."""
    for before, after in itertools.pairwise(rows):
        if (before.get("resolution") != after.get("resolution")) != across_switch:
            continue
        b, a = before.get("best"), after.get("best")
        if b is not None and a is not None and b > 0:
            yield before, after, b, a


def switch_ratios(rows) -> list[float]:
    """For each change of `resolution` between consecutive metric rows: the best fitness of
    the first generation on the new mesh over the best of the last on the old one."""
    return [a / b for _, _, b, a in _steps(rows, across_switch=True)]


MATERIAL_PREFIX = "best_material."
JUMP = 1.10  # a fitness jump: the generation's best at least 10 % above the last one's
MATERIAL_CHANGE = 0.02  # a material change: some field of the best's material moved this much


def material_transitions(rows) -> list[tuple[bool, bool]]:
    """For consecutive generations on one mesh (switches left out): `(jumped, changed)`,
    whether the best fitness rose by `JUMP` and whether the best robot's material moved by
    `MATERIAL_CHANGE` in some field (Fig. 10's question: do fitness jumps come with new
    materials?)."""
    out = []
    for before, after, b, a in _steps(rows, across_switch=False):
        fields = [k for k in after if k.startswith(MATERIAL_PREFIX) and k in before]
        if fields:
            moved = max(abs(after[k] - before[k]) for k in fields)
            out.append((bool(a >= JUMP * b), bool(moved >= MATERIAL_CHANGE)))
    return out


def jump_sources(rows) -> list[str]:
    """For each fitness jump (as `material_transitions`), which population's best made it:
    "material" (a new material with the reference gait) or "gait"."""
    out = []
    for _, after, b, a in _steps(rows, across_switch=False):
        gait, material = after.get("gait_best"), after.get("material_best")
        if a >= JUMP * b and gait is not None and material is not None:
            out.append("material" if material > gait else "gait")
    return out


def material_report(transitions) -> list[str]:
    """Fig. 10 as a 2 x 2 table: fitness jumps against changes of the best's material."""
    if not transitions:
        return []
    from scipy.stats import fisher_exact

    t = np.array(transitions, bool)
    table = [[int(np.sum(t[:, 0] & t[:, 1])), int(np.sum(t[:, 0] & ~t[:, 1]))],
             [int(np.sum(~t[:, 0] & t[:, 1])), int(np.sum(~t[:, 0] & ~t[:, 1]))]]
    jumps, others = max(sum(table[0]), 1), max(sum(table[1]), 1)
    return ["", f"Fitness jumps and materials (Fig. 10): of {len(t)} generation-to-generation "
                f"steps on one mesh, {sum(table[0])} raised the best fitness by "
                f"{100 * (JUMP - 1):.0f} % or more; the best robot's material had changed "
                f"(some field by {MATERIAL_CHANGE:g} or more) in {table[0][0]} of them "
                f"({100 * table[0][0] / jumps:.0f} %) against {table[1][0]} of the other "
                f"{sum(table[1])} ({100 * table[1][0] / others:.0f} %); Fisher's exact test, "
                f"two-sided, p = {fisher_exact(table)[1]:.3f}."]


def check_factor(factor) -> None:
    """Refuse a replay factor that is not an int >= 2 (`ValueError`)."""
    if not (isinstance(factor, int) and factor >= 2):
        raise ValueError(f"the replay factor must be an int >= 2, got {factor!r}")


def run_robot(run: Path, best: dict | None):
    """The robot of `best` (a row of `run`'s `generations.jsonl`; None: the finished run's
    `best/best.json`) at `run`'s own config."""
    from experiments import config as app_config
    from experiments import resume, robots

    entry, library = app_config.library_config(resume.run_config(run))
    if best is None:
        best = json.loads((run / "best" / "best.json").read_text())
    return robots.best_robot(entry.name, best, library)


def replay_best(run: Path, factor: int, best: dict | None = None) -> tuple[float, float]:
    """The best robot of the finished sub-run `run` (or `best`, a row of its
    `generations.jsonl`), replayed alone at its own substeps and at `factor` times them:
    `(fitness at 1x, fitness at factor x)`, m."""
    import dataclasses

    from experiments import robots

    robot = run_robot(run, best)
    finer = robot._replace(sim=dataclasses.replace(robot.sim,
                                                   substeps=factor * robot.sim.substeps))
    return float(robots.rollout(robot)[1]), float(robots.rollout(finer)[1])
