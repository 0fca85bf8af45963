"""Table 1 over seeds: `python -m experiments.stats resolution_scaling DIR`.

A sweep over seeds (`python -m experiments.main -m seed=0,1,2,3,4
experiment=resolution_scaling preset=quick hydra.sweep.dir=DIR`) leaves one numbered job
folder per seed, each with the sub-runs of the reproduction. `resolution_scaling` reads
them, `resolution_scaling_report` writes:

* per Table 1 cell: the last generation's best fitness and the wall time, mean ± sd over the
  seeds;
* the switch effect, paired by seed: each run with switches against the static run that ends
  on the same mesh (fitness on different meshes does not compare), the mean difference with
  a 95 % bootstrap interval over the seeds, how many seeds went each way, and the exact
  two-sided sign-flip (permutation) p-value of the paired differences;
* Figs. 9/11, the fitness at a switch: for every switch of every run, the best fitness of the
  first generation on the finer mesh over that of the last on the coarser one; how often it
  drops, and the median ratio with a bootstrap interval;
* Fig. 10: fitness jumps against changes of the best's material.

`add_replays` (`--replay K`) replays the best robot of every sub-run alone at its own
substeps and at K times them (`DIR/resolution_scaling_replays.jsonl`, one row a sub-run; a
rerun replays only what is missing), and the report says per cell how far the replays move
and how many keep `KEEP` of their distance at K x: whether the cell's fitness is converged
in the time step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from experiments import outputs
from experiments.reproductions import compute_seconds, parse_grid
from experiments.statistics import (
    agreeing_jobs,
    bootstrap_interval,
    check_factor,
    complete_summaries,
    jump_sources,
    material_report,
    material_transitions,
    mm,
    paired,
    replay_best,
    sd,
    switch_ratios,
)

__all__ = ["KEEP", "REPLAYS", "add_replays", "plot_resolution_scaling", "resolution_scaling",
           "resolution_scaling_report"]

def resolution_scaling(sweep_dir) -> dict:
    """Collect a Table 1 sweep: `{"cells": [(end, switches)], "seeds": [...],
    "fitness": {cell: [per seed]}, "seconds": {...}, "ratios": [per switch],
    "transitions": [(jumped, changed)], "sources": [per jump]}` (a seed missing a complete
    sub-run is left out of every cell, so the pairs stay paired)."""
    per_job = {}
    cells = None
    for job, config, cells in agreeing_jobs(
            sweep_dir, "grid", lambda c: parse_grid(c["experiment"]["grid"])):
        runs = {cell: job / "runs" / f"{cell[0]}_{cell[1]}" for cell in cells}
        summaries = complete_summaries(runs)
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


def add_replays(data: dict, sweep_dir, factor: int, replay=replay_best) -> dict:
    """`data` (from `resolution_scaling`) with `"replays": {cell: [(1x, factor x) per seed]}`
    and `"replay_factor"`. Rows are kept in `sweep_dir/REPLAYS` as they are made (keyed by the
    sub-run's folder and the factor), so an interrupted replay resumes; `replay(run, factor)`
    makes one (`replay_best`)."""
    check_factor(factor)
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


def resolution_scaling_report(data: dict, title: str = "") -> str:
    cells, seeds = data["cells"], data["seeds"]
    lines = [f"# Resolution scaling over seeds (Table 1){title}", "",
             f"{len(seeds)} seeds ({', '.join(map(str, seeds))}). Fitness: the best of the "
             f"last generation, mm; wall time: seconds in generations, compilation excluded.",
             "", "| End Mesh | Mesh Switches | Fitness (mm), mean ± sd | per seed | Wall time (s), "
             "mean ± sd |", "|---|---:|---:|---|---:|"]
    for c in cells:
        f, t = np.array(data["fitness"][c]), np.array(data["seconds"][c])
        lines.append(f"| {c[0]} | {c[1]} | {mm(f.mean())} ± {mm(sd(f))} | "
                     f"{', '.join(mm(x) for x in f)} | {t.mean():.1f} ± {sd(t):.1f} |")
    lines += ["", "Switch effect, paired by seed (switched minus static, same end mesh):", "",
              "| End mesh | switches | fitness difference (mm), mean [95 % CI] | seeds +/- | "
              "sign-flip p | wall time, switched / static |", "|---|---:|---:|---:|---:|---:|"]
    for c in cells:
        static = (c[0], 0)
        if c[1] == 0 or static not in data["fitness"]:
            continue
        r = paired(data["fitness"][c], data["fitness"][static])
        ratio = np.mean(data["seconds"][c]) / np.mean(data["seconds"][static])
        lines.append(f"| {c[0]} | {c[1]} | {mm(r['mean'])} [{mm(r['low'])}, {mm(r['high'])}]"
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
            lines.append(f"| {c[0]} | {c[1]} | {mm(one.mean())} ± {mm(sd(one))} | "
                         f"{mm(fine.mean())} ± {mm(sd(fine))} | {keep} of {len(pairs)} |")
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


def plot_resolution_scaling(data: dict, path) -> None:
    plt = outputs.pyplot()

    cells = data["cells"]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for i, c in enumerate(cells):
        f = 1000 * np.array(data["fitness"][c])
        ax.scatter(np.full(f.size, i), f, s=14, color="0.5", zorder=2)
        ax.errorbar(i + 0.15, f.mean(), yerr=sd(f), fmt="o",
                    color="C0", capsize=3, zorder=3)
    ax.set_xticks(range(len(cells)), [f"{e}\n{k} switch{'es' if k != 1 else ''}"
                                      for e, k in cells])
    ax.set_ylabel("best of last generation (mm)")
    ax.set_title(f"Table 1 cells over {len(data['seeds'])} seeds (grey: seeds; blue: mean ± sd)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
