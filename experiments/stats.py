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
`--trajectory`, how far that best is from its start along its horizon, against the same body
with its muscles off (`RUN_DIR/run_stats.md`; the best's material per generation over the
fitness in `RUN_DIR/run_stats.png`, the trajectory in `RUN_DIR/run_stats_trajectory.png`).

Choices: the bootstrap resamples seeds (the independent unit), 10 000 times, percentile
intervals; the sign-flip test is exact (all 2^n sign patterns) for n <= 16 seeds. With 5 seeds
the smallest two-sided p is 2 / 32 = 0.0625, so a p below 0.05 needs 6 or more.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
from pathlib import Path

import numpy as np
import yaml

from experiments import outputs
from experiments.reproductions import compute_seconds, parse_grid
from softjax.coevo import fitness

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


def _agreeing_jobs(sweep_dir, what: str, read):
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


def _summary(run: Path) -> dict | None:
    try:
        summary = json.loads((run / "summary.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return summary if summary.get("status") == "complete" else None


def _complete(runs: dict) -> dict | None:
    """The summaries of a job's sub-run folders `{key: path}`, or None unless all are
    complete (a seed is then left out of every cell, so the pairs stay paired)."""
    summaries = {key: _summary(path) for key, path in runs.items()}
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


def resolution_scaling(sweep_dir) -> dict:
    """Collect a Table 1 sweep: `{"cells": [(end, switches)], "seeds": [...],
    "fitness": {cell: [per seed]}, "seconds": {...}, "ratios": [per switch],
    "transitions": [(jumped, changed)], "sources": [per jump]}` (a seed missing a complete
    sub-run is left out of every cell, so the pairs stay paired)."""
    per_job = {}
    cells = None
    for job, config, cells in _agreeing_jobs(
            sweep_dir, "grid", lambda c: parse_grid(c["experiment"]["grid"])):
        runs = {cell: job / "runs" / f"{cell[0]}_{cell[1]}" for cell in cells}
        summaries = _complete(runs)
        if summaries is None:
            continue
        rows = {cell: outputs.read_rows(path / "metrics.jsonl") for cell, path in runs.items()}
        per_job[int(config["seed"])] = {
            "runs": runs,
            "fitness": {c: summaries[c]["best_fitness_last_generation"] for c in cells},
            "seconds": {c: compute_seconds(rows[c], "stage") for c in cells},
            "ratios": [r for c in cells for r in switch_ratios(rows[c])],
            "transitions": [t for c in cells for t in material_transitions(rows[c])],
            "sources": [j for c in cells for j in jump_sources(rows[c])],
        }
    seeds = sorted(per_job)
    return {
        "cells": cells or [],
        "seeds": seeds,
        "fitness": {c: [per_job[s]["fitness"][c] for s in seeds] for c in cells or []},
        "seconds": {c: [per_job[s]["seconds"][c] for s in seeds] for c in cells or []},
        "runs": {c: [per_job[s]["runs"][c] for s in seeds] for c in cells or []},
        "ratios": [r for s in seeds for r in per_job[s]["ratios"]],
        "transitions": [t for s in seeds for t in per_job[s]["transitions"]],
        "sources": [j for s in seeds for j in per_job[s]["sources"]],
    }


KEEP = 0.8  # a replay at K x the substeps "keeps" its distance if it moves this much of 1x's
REPLAYS = "resolution_scaling_replays.jsonl"


def _check_factor(factor) -> None:
    if not (isinstance(factor, int) and factor >= 2):
        raise ValueError(f"the replay factor must be an int >= 2, got {factor!r}")


def _run_robot(run: Path, best: dict | None):
    """The robot of `best` (a row of `run`'s `generations.jsonl`; None: the finished run's
    `best/best.json`) at `run`'s own config."""
    from omegaconf import OmegaConf

    from experiments import config as app_config
    from experiments import robots

    entry, library = app_config.library_config(OmegaConf.load(run / "config.yaml"))
    if best is None:
        best = json.loads((run / "best" / "best.json").read_text())
    return robots.best_robot(entry.name, best, library)


def replay_best(run: Path, factor: int, best: dict | None = None) -> tuple[float, float]:
    """The best robot of the finished sub-run `run` (or `best`, a row of its
    `generations.jsonl`), replayed alone at its own substeps and at `factor` times them:
    `(fitness at 1x, fitness at factor x)`, m."""
    import dataclasses

    from experiments import robots

    robot = _run_robot(run, best)
    finer = robot._replace(sim=dataclasses.replace(robot.sim,
                                                   substeps=factor * robot.sim.substeps))
    return float(robots.rollout(robot)[1]), float(robots.rollout(finer)[1])


def add_replays(data: dict, sweep_dir, factor: int, replay=replay_best) -> dict:
    """`data` (from `resolution_scaling`) with `"replays": {cell: [(1x, factor x) per seed]}`
    and `"replay_factor"`. Rows are kept in `sweep_dir/REPLAYS` as they are made (keyed by the
    sub-run's folder and the factor), so an interrupted replay resumes; `replay(run, factor)`
    makes one (`replay_best`)."""
    _check_factor(factor)
    store = Path(sweep_dir) / REPLAYS
    done = {(r["run"], r["factor"]): r for r in outputs.read_rows(store)}
    out = {}
    for cell in data["cells"]:
        pairs = []
        for run in data["runs"][cell]:
            key = (str(Path(run).relative_to(sweep_dir)), factor)
            if key not in done:
                coarse, fine = replay(Path(run), factor)
                row = {"run": key[0], "factor": factor, "at_1x": coarse, "at_factor": fine}
                outputs.append_row(store, row)
                done[key] = row
            pairs.append((done[key]["at_1x"], done[key]["at_factor"]))
        out[cell] = pairs
    return {**data, "replays": out, "replay_factor": factor}


def paired(a, b) -> dict:
    """`a - b` per seed: mean, 95 % bootstrap interval, seeds above/below, sign-flip p."""
    d = np.asarray(a, float) - np.asarray(b, float)
    lo, hi = bootstrap_interval(d)
    return {"mean": float(d.mean()), "low": lo, "high": hi, "above": int(np.sum(d > 0)),
            "below": int(np.sum(d < 0)), "p": sign_flip_p(d), "n": int(d.size)}


def _sd(a) -> float:
    """The sample standard deviation (0 for one value)."""
    return float(a.std(ddof=1)) if a.size > 1 else 0.0


def _mm(x: float) -> str:
    return f"{1000 * x:.2f}"


def resolution_scaling_report(data: dict, title: str = "") -> str:
    cells, seeds = data["cells"], data["seeds"]
    lines = [f"# Resolution scaling over seeds (Table 1){title}", "",
             f"{len(seeds)} seeds ({', '.join(map(str, seeds))}). Fitness: the best of the "
             f"last generation, mm; wall time: seconds in generations, compilation excluded.",
             "", "| End Mesh | Mesh Switches | Fitness (mm), mean ± sd | per seed | Wall time (s), "
             "mean ± sd |", "|---|---:|---:|---|---:|"]
    for c in cells:
        f, t = np.array(data["fitness"][c]), np.array(data["seconds"][c])
        lines.append(f"| {c[0]} | {c[1]} | {_mm(f.mean())} ± {_mm(_sd(f))} | "
                     f"{', '.join(_mm(x) for x in f)} | {t.mean():.1f} ± {_sd(t):.1f} |")
    lines += ["", "Switch effect, paired by seed (switched minus static, same end mesh):", "",
              "| End mesh | switches | fitness difference (mm), mean [95 % CI] | seeds +/- | "
              "sign-flip p | wall time, switched / static |", "|---|---:|---:|---:|---:|---:|"]
    for c in cells:
        static = (c[0], 0)
        if c[1] == 0 or static not in data["fitness"]:
            continue
        r = paired(data["fitness"][c], data["fitness"][static])
        ratio = np.mean(data["seconds"][c]) / np.mean(data["seconds"][static])
        lines.append(f"| {c[0]} | {c[1]} | {_mm(r['mean'])} [{_mm(r['low'])}, {_mm(r['high'])}]"
                     f" | {r['above']}/{r['below']} | {r['p']:.3f} | {ratio:.2f} |")
    if data.get("replays"):
        k = data["replay_factor"]
        lines += ["", f"Each cell's bests replayed alone at 1x and {k}x the substeps (is the "
                      f"fitness converged in the time step?):", "",
                  f"| End mesh | switches | 1x (mm), mean ± sd | {k}x (mm), mean ± sd | "
                  f"keeping {100 * KEEP:.0f} % at {k}x |", "|---|---:|---:|---:|---:|"]
        for c in cells:
            pairs = np.array(data["replays"][c], float).reshape(-1, 2)
            one, fine = pairs[:, 0], pairs[:, 1]
            keep = int(np.sum(fine >= KEEP * one))
            lines.append(f"| {c[0]} | {c[1]} | {_mm(one.mean())} ± {_mm(_sd(one))} | "
                         f"{_mm(fine.mean())} ± {_mm(_sd(fine))} | {keep} of {len(pairs)} |")
    ratios = np.array(data["ratios"])
    if ratios.size:
        lo, hi = bootstrap_interval(ratios, np.median)
        lines += ["", f"Fitness at a switch (Figs. 9/11): {int(np.sum(ratios < 1))} of "
                      f"{ratios.size} switches lowered the best fitness; new / old best, median "
                      f"{np.median(ratios):.2f} [95 % CI {lo:.2f}, {hi:.2f}], range "
                      f"{ratios.min():.2f}-{ratios.max():.2f}."]
    lines += material_report(data["transitions"])
    if data.get("sources"):
        k = data["sources"].count("material")
        lines += [f"Of the {len(data['sources'])} jumps, {k} were the material population's "
                  f"best (a new material with the reference gait), "
                  f"{len(data['sources']) - k} the gait population's."]
    return "\n".join(lines) + "\n"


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


def plot_resolution_scaling(data: dict, path) -> None:
    import matplotlib.pyplot as plt

    cells = data["cells"]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for i, c in enumerate(cells):
        f = 1000 * np.array(data["fitness"][c])
        ax.scatter(np.full(f.size, i), f, s=14, color="0.5", zorder=2)
        ax.errorbar(i + 0.15, f.mean(), yerr=_sd(f), fmt="o",
                    color="C0", capsize=3, zorder=3)
    ax.set_xticks(range(len(cells)), [f"{e}\n{k} switch{'es' if k != 1 else ''}"
                                      for e, k in cells])
    ax.set_ylabel("best of last generation (mm)")
    ax.set_title(f"Table 1 cells over {len(data['seeds'])} seeds (grey: seeds; blue: mean ± sd)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# -------------------------------------------------------------------- Fig. 14
def dev_iterations(sweep_dir) -> dict:
    """Collect a Fig. 14 sweep: `{"counts": [iterations], "seeds": [...], "fitness":
    {n: [per seed]}, "tets": {n: [...]}, "overflowed": {n: [...]}, "population": P,
    "max_tets": T}`; a seed missing a complete sub-run is left out (the pairs stay paired)."""
    per_job, counts, sizes = {}, None, None
    for job, config, counts in _agreeing_jobs(
            sweep_dir, "iterations", lambda c: [int(n) for n in c["experiment"]["iterations"]]):
        if sizes is None:  # the first job's
            sizes = (int(config["scheme"]["population"]), int(config["scheme"]["max_tets"]))
        runs = {n: job / "runs" / f"iterations_{n}" for n in counts}
        summaries = _complete(runs)
        if summaries is None:
            continue
        last = {n: outputs.read_rows(path / "metrics.jsonl")[-1] for n, path in runs.items()}
        per_job[int(config["seed"])] = {
            "fitness": {n: summaries[n]["best_fitness_last_generation"] for n in counts},
            "tets": {n: last[n].get("num_tets_mean", float("nan")) for n in counts},
            "overflowed": {n: last[n].get("overflowed", 0) for n in counts},
        }
    seeds = sorted(per_job)
    counts = counts or []
    pick = lambda key: {n: [per_job[s][key][n] for s in seeds] for n in counts}
    return {"counts": counts, "seeds": seeds, "fitness": pick("fitness"), "tets": pick("tets"),
            "overflowed": pick("overflowed"), "population": sizes[0] if sizes else 0,
            "max_tets": sizes[1] if sizes else 0}


def dev_iterations_report(data: dict) -> str:
    counts, seeds = data["counts"], data["seeds"]
    lines = ["# Developmental fitness against growth iterations over seeds (Fig. 14)", "",
             f"{len(seeds)} seeds ({', '.join(map(str, seeds))}), population "
             f"{data['population']}, capacity {data['max_tets']} tets. Fitness: the best of the "
             f"last generation, mm; tets and overflowed bodies: the last generation's.", "",
             "| Iterations | Fitness (mm), mean ± sd | per seed | Mean tets | Overflowed, mean |",
             "|---:|---:|---|---:|---:|"]
    for n in counts:
        f, t = np.array(data["fitness"][n]), np.array(data["tets"][n], float)
        o = np.array(data["overflowed"][n], float)
        lines.append(f"| {n} | {_mm(f.mean())} ± {_mm(_sd(f))} | "
                     f"{', '.join(_mm(x) for x in f)} | {t.mean():.0f} | "
                     f"{o.mean():.1f}/{data['population']} |")
    lines += ["", "More iterations against fewer, paired by seed:", "",
              "| Iterations | fitness difference (mm), mean [95 % CI] | seeds +/- | "
              "sign-flip p |", "|---|---:|---:|---:|"]
    for a, b in itertools.combinations(counts, 2):
        r = paired(data["fitness"][b], data["fitness"][a])
        lines.append(f"| {b} vs {a} | {_mm(r['mean'])} [{_mm(r['low'])}, {_mm(r['high'])}] | "
                     f"{r['above']}/{r['below']} | {r['p']:.3f} |")
    return "\n".join(lines) + "\n"


def plot_dev_iterations(data: dict, path) -> None:
    import matplotlib.pyplot as plt

    counts = data["counts"]
    fig, ax = plt.subplots(figsize=(5, 3.4))
    for s in range(len(data["seeds"])):
        ax.plot(counts, [1000 * data["fitness"][n][s] for n in counts], color="0.6", lw=0.8,
                marker=".", zorder=2)
    means = [1000 * np.mean(data["fitness"][n]) for n in counts]
    sds = [1000 * _sd(np.array(data["fitness"][n])) for n in counts]
    ax.errorbar(counts, means, yerr=sds, fmt="o-", color="C0", capsize=3, zorder=3)
    ax.set_xticks(counts)
    ax.set_xlabel("growth iterations")
    ax.set_ylabel("best of last generation (mm)")
    ax.set_title(f"Fig. 14 over {len(data['seeds'])} seeds (grey: seeds; blue: mean ± sd)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# -------------------------------------------------------------------- Fig. 17
def dev_trajectory(sweep_dir) -> dict:
    """Collect a Fig. 17 sweep (`experiment=dev_trajectory`): `{"seeds": [...], "runs":
    [trajectory.json of each seed]}`, the seeds whose trajectory was written."""
    runs = {}
    for job in seed_runs(sweep_dir):
        try:
            t = json.loads((job / "trajectory.json").read_text())
        except (OSError, json.JSONDecodeError):
            continue
        config = yaml.safe_load((job / "config.yaml").read_text())
        # a stage that failed, or a limit of fitness 0, is written as null (JSON has no NaN)
        for key in ("fitness", "normalised"):
            t[key] = [float("nan") if x is None else float(x) for x in t[key]]
        runs[int(config["seed"])] = t
    seeds = sorted(runs)
    return {"seeds": seeds, "runs": [runs[s] for s in seeds]}


def past_the_limit(runs) -> dict:
    """Normalised fitness `k` iterations past each run's limit, `{k: [per run]}` (k >= 1,
    while every run has the stage); a failed stage (not finite) counts as 0."""
    out = {}
    k = 1
    while all(r["iteration_limit"] - 1 + k < len(r["normalised"]) for r in runs):
        v = [float(r["normalised"][r["iteration_limit"] - 1 + k]) for r in runs]
        out[k] = [x if math.isfinite(x) else 0.0 for x in v]
        k += 1
    return out


def _stage(x: float) -> str:
    return f"{x:.2f}" if math.isfinite(x) else "failed"


def dev_trajectory_report(data: dict) -> str:
    runs = data["runs"]
    limit = sorted({r["iteration_limit"] for r in runs})
    lines = ["# Fitness along the developmental trajectory over seeds (Fig. 17)", "",
             f"{len(runs)} evolved grammars (seeds {', '.join(map(str, data['seeds']))}), "
             f"iteration limit {'/'.join(map(str, limit))}, evolved in a capacity of "
             f"{runs[0].get('evolution_max_tets', runs[0]['max_tets'])} tets, stages grown in "
             f"{runs[0]['max_tets']}, {runs[0]['steps']} steps. Normalised fitness: fitness of "
             f"the body grown n iterations over that at the limit (1 at the limit). As "
             f"evolved: the body at the limit fits the evolution's capacity, so it is the "
             f"body evolution scored.", "",
             "| seed | as evolved | fitness at the limit (mm) | in evolution (mm) | "
             "tets per stage | normalised per stage |", "|---:|---|---:|---:|---|---|"]
    for seed, r in zip(data["seeds"], runs, strict=True):
        cap = r.get("evolution_max_tets", r["max_tets"])
        same = r["num_tets"][r["iteration_limit"] - 1] <= cap
        lines.append(f"| {seed} | {'yes' if same else 'no'} | "
                     f"{1000 * r['fitness_at_limit']:.2f} | "
                     f"{1000 * r['evolution_fitness']:.2f} | "
                     f"{', '.join(str(int(t)) for t in r['num_tets'])} | "
                     f"{', '.join(_stage(x) for x in r['normalised'])} |")
    lines += ["", "Past the limit:", "",
              "| iterations past the limit | median normalised | above 1 (further) | "
              "at least 0.5 | below 0.1 |", "|---:|---:|---:|---:|---:|"]
    for k, v in past_the_limit(runs).items():
        v = np.array(v)
        lines.append(f"| {k} | {np.median(v):.2f} | {int(np.sum(v > 1))}/{v.size} | "
                     f"{int(np.sum(v >= 0.5))}/{v.size} | {int(np.sum(v < 0.1))}/{v.size} |")
    return "\n".join(lines) + "\n"


def plot_dev_trajectory(data: dict, path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for seed, r in zip(data["seeds"], data["runs"], strict=True):
        past = np.array(r["iterations"]) - r["iteration_limit"]
        ax.plot(past, np.maximum(np.array(r["normalised"], float), 1e-3), marker=".",
                lw=1, label=f"seed {seed}")
    ax.axvline(0, color="0.5", lw=0.8, ls="--")
    ax.axhline(1, color="0.5", lw=0.8, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel("growth iterations past the evolved limit")
    ax.set_ylabel("fitness / fitness at the limit")
    ax.set_title(f"Fig. 17 over {len(data['runs'])} grammars", fontsize=9)
    ax.legend(frameon=False, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# -------------------------------------------------------------------- one long run
MILESTONES = (1, 10, 25, 50, 75, 100)  # generations whose best `run_report` lists


def single_run(run_dir) -> dict:
    """One run folder (a paper-scale run, finished or still going): `{"run", "config",
    "rows", "last_best", "complete", "ratios", "transitions", "sources", "seeds"}`, the rows
    those of `metrics.jsonl`, `last_best` the last row of `generations.jsonl` (the last
    generation's best, which the replay and the trajectory roll out).

    Raises:
        FileNotFoundError: `run_dir` has no `config.yaml`, `metrics.jsonl` or
            `generations.jsonl`.
    """
    run_dir = Path(run_dir)
    for name in ("config.yaml", "metrics.jsonl", "generations.jsonl"):
        if not (run_dir / name).is_file():
            raise FileNotFoundError(f"{run_dir} has no {name}: not a run folder "
                                    f"(`python -m experiments.main run_dir=...`)")
    config = yaml.safe_load((run_dir / "config.yaml").read_text())
    rows = outputs.read_rows(run_dir / "metrics.jsonl")
    generations = outputs.read_rows(run_dir / "generations.jsonl")
    return {"run": run_dir, "config": config, "rows": rows,
            "last_best": generations[-1] if generations else None,
            "complete": _summary(run_dir) is not None,
            "ratios": switch_ratios(rows), "transitions": material_transitions(rows),
            "sources": jump_sources(rows), "seeds": [config.get("seed")] if rows else []}


def add_run_replay(data: dict, factor: int, replay=replay_best) -> dict:
    """`data` (from `single_run`) with `"replay": (1x, factor x)` of its last generation's
    best (the last row of `generations.jsonl`) and `"replay_factor"`."""
    _check_factor(factor)
    best = data["last_best"]
    return {**data, "replay": replay(data["run"], factor, best), "replay_factor": factor,
            "replay_generation": best["generation"]}


def best_trajectory(run: Path, best: dict) -> dict:
    """The robot `best` (a row of `run`'s `generations.jsonl`) rolled out over its horizon
    twice, as it is and with its muscles' force set to 0 (what the body does by settling
    alone): `{"distance": f[steps + 1], "still": f[steps + 1], "dt": s}`, the horizontal
    distance of the centroid from its start after each step, m."""
    import dataclasses

    from experiments import robots

    robot = _run_robot(run, best)

    def centroid(r):
        return np.asarray(robots.rollout(r)[0].centroid, float)

    distance = lambda c: np.linalg.norm(c[:, :2] - c[0, :2], axis=1)
    still = robot._replace(sim=dataclasses.replace(robot.sim, muscle_force=0.0, contraction=0.0))
    moving = centroid(robot)
    return {"distance": distance(moving), "still": distance(centroid(still)),
            "dt": robot.sim.dt, "locomotion": fitness.locomotion(moving, robot.sim.dt)}


TRAJECTORY_STEPS = (60, 240, 1000, 2000, 4000, 8000)  # steps at which `run_report` says how far


def add_run_trajectory(data: dict, trajectory=best_trajectory) -> dict:
    """`data` (from `single_run`) with `"trajectory"` (`best_trajectory`) of its last
    generation's best: does it move steadily, or is its distance a transient?"""
    best = data["last_best"]
    return {**data, "trajectory": trajectory(data["run"], best),
            "trajectory_generation": best["generation"]}


def trajectory_report(t: dict, generation) -> list[str]:
    d, still, dt = np.asarray(t["distance"]), np.asarray(t["still"]), t["dt"]
    steps = [k for k in TRAJECTORY_STEPS if k < d.size] + [d.size - 1]
    half = d.size // 2
    speed = (d[-1] - d[half]) / ((d.size - 1 - half) * dt)
    return ["", f"Generation {generation}'s best along its horizon: "
                + ", ".join(f"{_mm(d[k])} mm at step {k}" for k in dict.fromkeys(steps))
                + f"; over the second half it gains {_mm(d[-1] - d[half])} mm "
                  f"({1000 * speed:.4f} mm/s; the distance's sd there {_mm(d[half:].std())} mm)"
                  f", and its farthest is {_mm(d.max())} mm at step {int(d.argmax())}. "
                  f"With its muscles off the body settles {_mm(still[-1])} mm."
                + _locomotion_text(t.get("locomotion"))]


def _locomotion_text(loco: dict | None) -> str:
    if not loco:
        return ""
    return (f" Steady speed {1000 * loco['steady_speed']:.3f} mm/s after the first "
            f"{fitness.STEADY_SETTLE} steps; the second half carries "
            f"{_mm(loco['second_half'])} of its {_mm(loco['distance'])} mm: a {loco['kind']}.")


def plot_run_trajectory(data: dict, path) -> None:
    """The last best's distance from its start over time, and the body's without muscles."""
    import matplotlib.pyplot as plt

    t = data["trajectory"]
    seconds = np.arange(len(t["distance"])) * t["dt"]
    fig, ax = plt.subplots(figsize=(7, 3.4))
    ax.plot(seconds, 1000 * np.asarray(t["distance"]), lw=0.8, label="the evolved robot")
    ax.plot(seconds, 1000 * np.asarray(t["still"]), lw=0.8, color="0.5",
            label="the same body, muscles off")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance from the start (mm)")
    ax.set_title(f"Generation {data['trajectory_generation']}'s best over its horizon")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_report(data: dict) -> str:
    config, rows = data["config"], data["rows"]
    scheme, sim = config["scheme"], config["sim"]
    done, planned = rows[-1]["generation"], scheme["generations"]
    best = {int(r["generation"]): r["best"] for r in rows}
    state = "complete" if data["complete"] else f"running: {done} of {planned} generations"
    lines = [f"# {scheme['name']}, one run ({state})", "",
             f"`{data['run']}`: preset {config['preset']['name']}, mesh "
             f"{config['mesh']['resolution']}, seed {config['seed']}; population "
             f"{scheme['population']}, {planned} generations, {scheme['steps']} steps, "
             f"{sim['substeps']} substeps.", "",
             "| generation | " + " | ".join(str(g) for g in MILESTONES if g in best) + " |",
             "|---|" + "---:|" * sum(g in best for g in MILESTONES),
             "| best fitness (mm) | " + " | ".join(_mm(best[g]) for g in MILESTONES
                                                 if g in best) + " |", ""]
    wall = np.array([r.get("wall_seconds") or 0.0 for r in rows])
    lines.append(f"Time: median {np.median(wall) / 60:.1f} min a generation, so "
                 f"{len(rows) * np.median(wall) / 3600:.1f} h for its {len(rows)} generations "
                 f"(the rows' sum, {wall.sum() / 3600:.1f} h, also counts the compilation "
                 f"after each resume and any time the process was paused); the last "
                 f"generation's best {_mm(rows[-1]['best'])} mm.")
    if data.get("replay"):
        one, fine = data["replay"]
        k = data["replay_factor"]
        lines.append(f"Generation {data['replay_generation']}'s best replayed alone: "
                     f"{_mm(one)} mm at 1x, {_mm(fine)} mm at {k}x the substeps "
                     f"({100 * fine / one:.0f} %).")
    if data["ratios"]:
        ratios = np.array(data["ratios"])
        lines.append(f"Switches: {ratios.size}, {int(np.sum(ratios < 1))} lowered the best "
                     f"(new / old: {', '.join(f'{r:.2f}' for r in ratios)}).")
    lines += material_report(data["transitions"])
    if data["sources"]:
        k = data["sources"].count("material")
        lines.append(f"Of the {len(data['sources'])} jumps, {k} were the material "
                     f"population's best, {len(data['sources']) - k} the gait population's.")
    if data.get("trajectory"):
        lines += trajectory_report(data["trajectory"], data["trajectory_generation"])
    return "\n".join(lines) + "\n"


def plot_run(data: dict, path) -> None:
    """Fig. 10 for the run: the best's material per generation over the fitness (and with a
    trajectory, `plot_run_trajectory` beside it, `*_trajectory.png`)."""
    outputs.plot_materials(data["rows"], path)
    if data.get("trajectory"):
        path = Path(path)
        plot_run_trajectory(data, path.with_name(f"{path.stem}_trajectory{path.suffix}"))


# experiment: (collect the sweep, its report, its plot)
EXPERIMENTS = {
    "run": (single_run, run_report, plot_run),
    "resolution_scaling": (resolution_scaling, resolution_scaling_report,
                           plot_resolution_scaling),
    "dev_iterations": (dev_iterations, dev_iterations_report, plot_dev_iterations),
    "dev_trajectory": (dev_trajectory, dev_trajectory_report, plot_dev_trajectory),
}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("experiment", choices=sorted(EXPERIMENTS))
    parser.add_argument("sweep_dir", type=Path)
    parser.add_argument("--replay", type=int, metavar="K", default=None,
                        help="resolution_scaling: also replay every sub-run's best alone at 1x "
                             "and K x its substeps (resumable); run: the last generation's best")
    parser.add_argument("--trajectory", action="store_true",
                        help="run: also roll the last generation's best out over its horizon, "
                             "with and without its muscles, and plot its distance over time")
    args = parser.parse_args(argv)
    if args.trajectory and args.experiment != "run":
        parser.error(f"--trajectory is for run, not {args.experiment}")
    if args.replay is not None and args.experiment not in ("resolution_scaling", "run"):
        parser.error(f"--replay is for resolution_scaling and run, not {args.experiment}")
    collect, report_of, plot = EXPERIMENTS[args.experiment]
    data = collect(args.sweep_dir)
    if not data["seeds"]:
        raise SystemExit(f"{args.sweep_dir}: no seed has every sub-run complete yet")
    if args.replay is not None and args.experiment == "run":
        data = add_run_replay(data, args.replay)
    elif args.replay is not None:
        data = add_replays(data, args.sweep_dir, args.replay)
    if args.trajectory:
        data = add_run_trajectory(data)
    report = report_of(data)
    outputs.write_text(args.sweep_dir / f"{args.experiment}_stats.md", report)
    plot(data, args.sweep_dir / f"{args.experiment}_stats.png")
    print(report)


if __name__ == "__main__":
    main()
