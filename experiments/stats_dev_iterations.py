"""Fig. 14 over seeds: `python -m experiments.stats dev_iterations DIR`.

Reads a sweep over seeds of `experiment=dev_iterations` (one numbered job folder per seed,
each with a developmental sub-run per growth iteration count) and reports, per iteration
count, the last generation's best fitness (mean ± sd), the bodies' size and overflow; and
every pair of counts, paired by seed (bootstrap interval, exact sign-flip p).
"""

from __future__ import annotations

import itertools

import numpy as np

from experiments import outputs
from experiments.statistics import agreeing_jobs, complete_summaries, mm, paired, sd

__all__ = ["dev_iterations", "dev_iterations_report", "plot_dev_iterations"]

def dev_iterations(sweep_dir) -> dict:
    """Collect a Fig. 14 sweep: `{"counts": [iterations], "seeds": [...], "fitness":
    {n: [per seed]}, "tets": {n: [...]}, "overflowed": {n: [...]}, "population": P,
    "max_tets": T}`; a seed missing a complete sub-run is left out (the pairs stay paired)."""
    per_job, counts, sizes = {}, None, None
    for job, config, counts in agreeing_jobs(
            sweep_dir, "iterations", lambda c: [int(n) for n in c["experiment"]["iterations"]]):
        if sizes is None:  # the first job's
            sizes = (int(config["scheme"]["population"]), int(config["scheme"]["max_tets"]))
        runs = {n: job / "runs" / f"iterations_{n}" for n in counts}
        summaries = complete_summaries(runs)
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
        lines.append(f"| {n} | {mm(f.mean())} ± {mm(sd(f))} | "
                     f"{', '.join(mm(x) for x in f)} | {t.mean():.0f} | "
                     f"{o.mean():.1f}/{data['population']} |")
    lines += ["", "More iterations against fewer, paired by seed:", "",
              "| Iterations | fitness difference (mm), mean [95 % CI] | seeds +/- | "
              "sign-flip p |", "|---|---:|---:|---:|"]
    for a, b in itertools.combinations(counts, 2):
        r = paired(data["fitness"][b], data["fitness"][a])
        lines.append(f"| {b} vs {a} | {mm(r['mean'])} [{mm(r['low'])}, {mm(r['high'])}] | "
                     f"{r['above']}/{r['below']} | {r['p']:.3f} |")
    return "\n".join(lines) + "\n"


def plot_dev_iterations(data: dict, path) -> None:
    plt = outputs.pyplot()

    counts = data["counts"]
    fig, ax = plt.subplots(figsize=(5, 3.4))
    for s in range(len(data["seeds"])):
        ax.plot(counts, [1000 * data["fitness"][n][s] for n in counts], color="0.6", lw=0.8,
                marker=".", zorder=2)
    means = [1000 * np.mean(data["fitness"][n]) for n in counts]
    sds = [1000 * sd(np.array(data["fitness"][n])) for n in counts]
    ax.errorbar(counts, means, yerr=sds, fmt="o-", color="C0", capsize=3, zorder=3)
    ax.set_xticks(counts)
    ax.set_xlabel("growth iterations")
    ax.set_ylabel("best of last generation (mm)")
    ax.set_title(f"Fig. 14 over {len(data['seeds'])} seeds (grey: seeds; blue: mean ± sd)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
