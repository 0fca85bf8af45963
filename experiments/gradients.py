"""Gradients against evolution: at equal wall time, does refining the GA's elites by gradient
find gaits that travel further than the GA alone? Over seeds, paired.

    python -m experiments.gradients --seeds 0 1 2 3 4 --budget 300 --out outputs/gradients

Not a claim of the paper (its PhysX was not differentiable); softjax is. Each seed runs
Gait-Material twice on the low caterpillar at the quick preset's sizes (two populations of
12, 600 steps, the scheme's own simulator settings, whose smoothed muscle edges make the gait
differentiable), its references never swapped, so that every gait is scored with the
best-guess material: the GA alone, and the same GA with `refine="gradient"` (every
`refine_every` generations the `refine_elites` elites of each population take
`refine_steps` Adam steps on the exact gradient of the same fitness and rejoin the
population beside the unchanged elites; `coevo.gait_material`). Each arm gets the same
`budget` of wall seconds on one process, after a warm-up that compiles everything it calls
(once a process); the arms alternate seed by seed so that a drift in the machine's load falls
on both. Generations are whole: an arm stops at the first generation boundary past its
budget, and the report gives each arm's time.

Score: the best evolved gait each arm had found (`gait_material.best_gait` after each
generation, the GA's own evaluation: a refined elite counts once the GA has evaluated it) at
the time both arms had used (the shorter of their walls, so a refinement that runs past the
budget buys nothing), replayed alone at 4x the substeps to check that neither arm harvests
the time step's error. Gait-Material's own best (`gait_material.best`) is not the score: with
the references held, it is the hand-made reference wave on the best evolved material, found
in the first generations by both arms alike. The test: the paired differences (hybrid - GA)
of the bests, their mean, bootstrap interval and exact two-sided sign-flip p
(`experiments.statistics.paired`). One line of JSON per seed (both arms)
goes to `OUT/runs.jsonl`, so a killed run resumes; `OUT/gradients.md` is rewritten.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import jax
import numpy as np

from experiments import outputs, robots
from experiments.calibration import at_substeps
from experiments.statistics import paired
from experiments.symmetry import sim_summary
from softjax.coevo import gait_material

__all__ = ["ARMS", "FINER", "best_at", "config", "main", "report", "run_arm", "run_seed"]

ARMS = ("GA", "GA + gradients")
NEVER = 10**6  # generations: the run is stopped by its budget, its references never swapped
FINER = 4
_WARM: set[str] = set()


def config(arm: str, refine_every: int = 5) -> gait_material.Config:
    """Gait-Material at the quick preset's sizes; `refine="gradient"` for the hybrid arm."""
    if arm not in ARMS:
        raise ValueError(f"arm must be one of {ARMS}, got {arm!r}")
    return gait_material.Config(population=12, generations=NEVER, swap_every=NEVER, steps=600,
                                refine="gradient" if arm == ARMS[1] else "none",
                                refine_every=refine_every)


def _warm_up(arm: str, cfg: gait_material.Config) -> None:
    """Compile the generation (and the refinement) once a process, on a throwaway run."""
    if arm in _WARM:
        return
    warm_cfg = dataclasses.replace(cfg, refine_every=1) if cfg.refine != "none" else cfg
    state = gait_material.init(jax.random.key(12345), warm_cfg)
    state, _ = gait_material.run_generation(state, warm_cfg)
    jax.block_until_ready(state)
    _WARM.add(arm)


def run_arm(seed: int, arm: str, budget: float, refine_every: int = 5) -> dict:
    """One arm for `budget` wall seconds after its warm-up (whole generations): its time,
    work and `found`, `[seconds, best dict]` each time its best improved."""
    cfg = config(arm, refine_every)
    _warm_up(arm, cfg)
    generation = gait_material.make_generation(cfg)
    state = gait_material.init(jax.random.key(seed), cfg)
    found, refinements = [], 0
    start = time.perf_counter()
    while time.perf_counter() - start < budget:
        state, metrics = generation(state)
        jax.block_until_ready(state)
        refinements += int(bool(metrics.get("refined", False)))
        candidate = gait_material.best_gait(state, cfg)
        if not found or candidate["fitness"] > found[-1][1]["fitness"]:
            found.append([time.perf_counter() - start, candidate])
    return {"arm": arm, "wall_seconds": time.perf_counter() - start,
            "generations": int(state.generation), "refinements": refinements,
            "evaluations": int(state.evaluations), "found": found}


def best_at(arm: dict, seconds: float) -> dict:
    """The best robot `arm` had found `seconds` into its budget."""
    done = [b for t, b in arm["found"] if t <= seconds]
    if not done:
        raise ValueError(f"the {arm['arm']} arm finished no generation in {seconds:.1f} s")
    return done[-1]


def run_seed(seed: int, budget: float, refine_every: int = 5) -> dict:
    """Both arms of one seed, compared at the time both had used (the shorter of their
    walls: each stops at the first generation past `budget`), each best replayed at
    `FINER`x the substeps."""
    arms = [run_arm(seed, arm, budget, refine_every) for arm in ARMS]
    seconds = min(a["wall_seconds"] for a in arms)
    row = {"seed": seed, "budget": budget, "refine_every": refine_every,
           "compared_at": seconds, "sim": sim_summary(config(ARMS[0]).sim)}
    for arm in arms:
        cfg = config(arm["arm"], refine_every)
        best = best_at(arm, seconds)
        robot = gait_material.robot(best, cfg)
        row[arm["arm"]] = {
            "best": best["fitness"], "best_generation": best["generation"],
            "finer": robots.rollout(at_substeps(robot, FINER * cfg.sim.substeps))[1],
            "gait": best["gait"], "material": best["material"],
            "final_best": arm["found"][-1][1]["fitness"],
            "curve": [[t, b["fitness"]] for t, b in arm["found"]],
            **{k: arm[k] for k in ("wall_seconds", "generations", "refinements",
                                   "evaluations")}}
    return row


def report(rows: list[dict]) -> str:
    if not rows:
        raise ValueError("no seed has run yet: nothing to compare")
    rows = sorted(rows, key=lambda r: r["seed"])
    ga = np.array([r[ARMS[0]]["best"] for r in rows])
    hybrid = np.array([r[ARMS[1]]["best"] for r in rows])
    test = paired(hybrid, ga)
    first = rows[0]
    sim = first["sim"]
    lines = [
        "# Gradients against evolution: GA + gradients vs the GA alone, equal wall time", "",
        f"{len(rows)} seeds; the best evolved gait of Gait-Material at the best-guess "
        f"material, low caterpillar, two populations of 12, 600 steps, "
        f"{sim['substeps']} substeps, {sim['muscle_model']} muscles; budget "
        f"{first['budget']:.0f} s an arm; refinement every {first['refine_every']} "
        f"generations.", "",
        "| seed | arm | best at the common time, cm | at 4x, cm | generations | refinements "
        "| wall s (compared at) |", "|---:|---|---:|---:|---:|---:|---:|"]
    for row in rows:
        for arm in ARMS:
            r = row[arm]
            lines.append(f"| {row['seed']} | {arm} | {100 * r['best']:.1f} | "
                         f"{100 * r['finer']:.1f} | {r['generations']} | {r['refinements']} | "
                         f"{r['wall_seconds']:.0f} ({row['compared_at']:.0f}) |")
    lines += ["", f"GA alone: mean {100 * ga.mean():.1f} cm; GA + gradients: mean "
                  f"{100 * hybrid.mean():.1f} cm. Paired difference (hybrid - GA): "
                  f"{100 * test['mean']:+.2f} cm [95 % CI {100 * test['low']:+.2f}, "
                  f"{100 * test['high']:+.2f}], hybrid ahead on {test['above']} of "
                  f"{test['n']} seeds, behind on {test['below']}; sign-flip p "
                  f"{test['p']:.3f} (two-sided)."]
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(5)))
    parser.add_argument("--budget", type=float, default=300.0,
                        help="wall seconds an arm gets after its warm-up")
    parser.add_argument("--refine-every", type=int, default=5)
    parser.add_argument("--out", type=Path, default=Path("outputs/gradients"))
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    setting = (args.budget, args.refine_every, sim_summary(config(ARMS[0]).sim))
    rows = outputs.seed_rows(
        args.out / "runs.jsonl", args.seeds,
        lambda seed: run_seed(seed, args.budget, args.refine_every),
        lambda row: (row["budget"], row["refine_every"], row["sim"]) == setting,
        "this budget, refinement and simulator setting",
        lambda row: {"seed": row["seed"], **{arm: row[arm]["best"] for arm in ARMS}})
    text = report(rows)
    outputs.write_text(args.out / "gradients.md", text)
    print(text)


if __name__ == "__main__":
    main()
