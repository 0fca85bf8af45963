"""How often do evolved grown bodies topple, with and without the fitness's low-pass filter?

    python -m experiments.toppling --seeds 0 1 2 3 4 --out outputs/toppling

A body that falls over moves its centroid once, by about its height, and an unfiltered
distance pays for that as if it were locomotion. The developmental fitness therefore sums
per-cycle displacements after a running median over cycles (`fitness.cycle_distance`,
`fitness_filter="median"`), which passes steady motion and rejects a one-cycle burst. Here
each seed is evolved twice, with the median filter and with none (`fitness_filter="none"`),
on the calibration's developmental run (the quick preset: population 8, 8 generations, 6
growth iterations, 64 tets, 800 steps) at the scheme's simulator settings, and the best body
of each run is replayed alone.

Toppled: the body's best-fit rotation from its start (Kabsch, over its real vertices) tips
its vertical axis by more than `TOPPLE_DEGREES` at some recorded frame (every 10 steps);
turned over: by more than `FLIP_DEGREES`. A turn about the vertical is not toppling. The tilt
from the pose after the first cycle is reported too (a body put down on an edge settles).
The two filters' counts are compared with
Fisher's exact test (two-sided). One JSON line per run goes to `OUT/runs.jsonl` (a rerun
skips what is there, and refuses a store made at other substeps or viscosity than the
scheme's, `same_setting`); `OUT/toppling.md` is rewritten from all of them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import jax
import numpy as np

from experiments import outputs, robots
from experiments.calibration import slow_test_config
from softjax.coevo import SCHEMES, developmental, fitness

__all__ = ["FILTERS", "FLIP_DEGREES", "RECORD_EVERY", "TOPPLE_DEGREES", "evolve", "main", "report",
           "same_setting", "tilt_degrees"]

TOPPLE_DEGREES = 45.0
FLIP_DEGREES = 90.0  # tipped past its side: turned over
RECORD_EVERY = 10
FILTERS = ("median", "none")


def tilt_degrees(start, frames, mask) -> np.ndarray:
    """For each frame `[F, V, 3]`, the angle by which the best-fit rotation from `start`
    `[V, 3]` (over the vertices where `mask`) tips the vertical axis, degrees `[F]`."""
    a = np.asarray(start, float)[mask]
    a = a - a.mean(0)
    out = []
    for x in np.asarray(frames, float):
        b = x[mask] - x[mask].mean(0)
        u, _, vt = np.linalg.svd(a.T @ b)
        d = np.sign(np.linalg.det(vt.T @ u.T))
        r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T  # b ~ a @ r.T
        out.append(np.degrees(np.arccos(np.clip(r[2, 2], -1.0, 1.0))))
    return np.array(out)


def same_setting(row: dict) -> bool:
    """Whether a stored run was made at the developmental scheme's current substeps and
    viscosity (rows from before the viscosity was recorded ran without one)."""
    sim = developmental.Config().sim
    return (row["substeps"], row.get("viscosity", 0.0)) == (sim.substeps, sim.viscosity)


def evolve(seed: int, filter_: str) -> dict:
    base = slow_test_config("developmental", developmental.Config().sim)
    config = dataclasses.replace(base, fitness_filter=filter_)
    start = time.perf_counter()
    state, history = SCHEMES["developmental"].run(jax.random.key(seed), config)
    wall = time.perf_counter() - start
    best = SCHEMES["developmental"].best(state, config)
    robot = robots.best_robot("developmental", best, config)
    out, fit = robots.rollout(robot, record_every=RECORD_EVERY)
    mask = np.asarray(robot.mesh.vertex_mask)
    tilt = tilt_degrees(np.asarray(robot.mesh.vertices), out.frames, mask)
    # the same from the pose after the first cycle: a body that settles onto a face when
    # first put down is not toppling during its gait
    settled = config.cycle_period // RECORD_EVERY
    later = tilt_degrees(out.frames[settled], out.frames[settled:], mask)
    c = out.centroid[: config.steps + 1]
    period = config.cycle_period
    median = float(fitness.cycle_distance(c, period, "median", config.fitness_window))
    plain = float(fitness.cycle_distance(c, period, "none"))
    return {"seed": seed, "filter": filter_, "fitness": fit, "median_distance": median,
            "unfiltered_distance": plain, "max_tilt_degrees": float(tilt.max()),
            "final_tilt_degrees": float(tilt[-1]),
            "max_tilt_after_first_cycle_degrees": float(later.max()),
            "genome": best["genome"], "iterations": best["iterations"],
            "toppled": bool(tilt.max() > TOPPLE_DEGREES), "failed": bool(out.failed),
            "num_tets": int(np.sum(np.asarray(robot.mesh.tet_mask))),
            "wall_seconds": wall, "substeps": config.sim.substeps,
            "viscosity": config.sim.viscosity}


def report(rows: list[dict]) -> str:
    from scipy.stats import fisher_exact

    lines = ["# Toppling of evolved grown bodies, with and without the low-pass filter", "",
             f"Developmental, the quick preset, {rows[0]['substeps']} substeps, viscosity "
             f"{rows[0]['viscosity']:g} m²/s; toppled = tipped"
             f" more than {TOPPLE_DEGREES:g} degrees at some frame of the best body's replay.",
             "", "| filter | seed | max tilt (deg) | max tilt after the first cycle (deg) | "
             "median-filtered distance (cm) | unfiltered distance (cm) | tets |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for r in sorted(rows, key=lambda r: (r["filter"], r["seed"])):
        later = r.get("max_tilt_after_first_cycle_degrees")
        lines.append(f"| {r['filter']} | {r['seed']} | {r['max_tilt_degrees']:.0f} | "
                     f"{'-' if later is None else f'{later:.0f}'} | "
                     f"{100 * r['median_distance']:.2f} | "
                     f"{100 * r['unfiltered_distance']:.2f} | {r['num_tets']} |")
    lines.append("")
    for label, limit in (("toppled", TOPPLE_DEGREES), ("turned over", FLIP_DEGREES)):
        counts = {f: [sum(r["max_tilt_degrees"] > limit for r in rows if r["filter"] == f),
                      sum(r["filter"] == f for r in rows)] for f in FILTERS}
        text = "; ".join(f"{f}: {k} of {n}" for f, (k, n) in counts.items())
        if all(n for _, n in counts.values()):
            table = [[k, n - k] for k, n in counts.values()]
            text += f" (Fisher's exact test, two-sided: p = {fisher_exact(table)[1]:.3f})"
        lines.append(f"{label} (more than {limit:g} degrees): {text}.")
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(5)))
    parser.add_argument("--filters", nargs="+", choices=FILTERS, default=list(FILTERS))
    parser.add_argument("--out", type=Path, default=Path("outputs/toppling"))
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    store = args.out / "runs.jsonl"
    done = {(row["filter"], row["seed"]): row for row in outputs.read_rows(store)}
    other = sorted(key for key, row in done.items() if not same_setting(row))
    if other:  # as experiments.symmetry refuses a store made at other settings
        sim = developmental.Config().sim
        raise SystemExit(f"{store} holds runs {other} made at other settings than the "
                         f"developmental scheme's own ({sim.substeps} substeps, viscosity "
                         f"{sim.viscosity:g}): give another --out")
    for seed in args.seeds:
        for filter_ in args.filters:
            if (filter_, seed) in done:
                continue
            row = evolve(seed, filter_)
            outputs.append_row(store, row)
            done[(filter_, seed)] = row
            print(json.dumps({k: row[k] for k in ("seed", "filter", "toppled",
                                                  "max_tilt_degrees")}), flush=True)
    text = report(list(done.values()))
    outputs.write_text(args.out / "toppling.md", text)
    print(text)


if __name__ == "__main__":
    main()
