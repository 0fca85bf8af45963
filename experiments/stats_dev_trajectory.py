"""Fig. 17 over seeds: `python -m experiments.stats dev_trajectory DIR`.

Gathers the `trajectory.json` of every seed of an `experiment=dev_trajectory` sweep: each
evolved grammar's normalised fitness per developmental stage, and how many stay ahead of or
fall behind the fitness at the iteration limit past it (`past_the_limit`).
"""

from __future__ import annotations

import json
import math

import numpy as np
import yaml

from experiments.statistics import seed_runs

__all__ = ["dev_trajectory", "dev_trajectory_report", "past_the_limit", "plot_dev_trajectory"]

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
    from experiments import outputs

    plt = outputs.pyplot()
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
