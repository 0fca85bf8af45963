"""Gait types of a resolution-scaling sweep's bests, by their muscles' phases and by the
body's motion, compared across meshes.

    python -m experiments.gait_types SWEEP_DIR      # writes SWEEP_DIR/gait_types.md

SWEEP_DIR is a Table 1 sweep (`experiment=resolution_scaling`, one job a seed, one sub-run
a cell). Each sub-run's last-generation best (the last row of its `generations.jsonl`, the
robot whose fitness Table 1 reports; `--which run`: the best row of the whole run) is typed
twice, by stated rules: by its phases (`softjax.gait.classify`: a common rhythm or not; left and
right in step, offset or alternating; a wave to the head, to the tail or none) and by the
body's motion in a replay at the run's own settings (`softjax.gait.motion`: along the long
axis, head or tail first, or sideways; `coevo.fitness.locomotion`: a gait or a transient).
The report counts each type per cell (mesh and switches), so a type that belongs to a mesh
shows as a column that changes down the table.
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

import numpy as np

from experiments import outputs, robots, statistics
from softjax import gait as gaitlib
from softjax.coevo import fitness as fitnesslib

__all__ = ["WHICH", "main", "report", "sweep_rows", "typed"]


def typed(run: Path, best: dict) -> dict:
    """The types of `best` (a row of `run`'s `generations.jsonl`)."""
    robot = statistics.run_robot(run, best)
    centroid = np.asarray(robots.rollout(robot)[0].centroid, float)
    phases = gaitlib.classify(robot.mesh, np.asarray(best["muscles"]),
                              gaitlib.from_table(best["gait"]))
    motion = gaitlib.motion(centroid)
    return {"fitness": best["fitness"], "resolution": best["resolution"],
            "phases": phases["kind"], "rhythm": phases["rhythm"],
            "direction": motion["direction"], "heading": motion["heading"],
            "angle": motion["angle"],
            "locomotion": fitnesslib.locomotion(centroid, robot.sim.dt)["kind"]}


WHICH = ("last", "run")


def sweep_rows(sweep: Path, which: str = "last") -> list[dict]:
    """One row per sub-run of the sweep: its seed, cell and the types of its last
    generation's best (`which="last"`) or of its best row (`"run"`)."""
    if which not in WHICH:
        raise ValueError(f"which must be one of {WHICH}, got {which!r}")
    rows = []
    for job in statistics.seed_runs(sweep):
        for run in sorted(p for p in (job / "runs").iterdir() if p.is_dir()):
            generations = outputs.read_rows(run / "generations.jsonl")
            if not generations:
                raise FileNotFoundError(f"{run} has no generations.jsonl rows")
            best = (generations[-1] if which == "last"
                    else max(generations, key=lambda r: r["fitness"]))
            rows.append({"seed": int(job.name), "cell": run.name.rsplit("_", 1)[0],
                         "switches": int(run.name.rsplit("_", 1)[1]), **typed(run, best)})
    return rows


def report(rows: list[dict]) -> str:
    cells = sorted({(r["cell"], r["switches"]) for r in rows},
                   key=lambda c: (c[1], c[0]))
    lines = ["# Gait types of the sweep's bests", "",
             "| cell | bests | by phases | by motion | heading (along the axis) | median "
             "angle, degrees | gait / transient |", "|---|---:|---|---|---|---:|---|"]

    def counts(values):
        c = collections.Counter(values)
        return ", ".join(f"{k} {n}" for k, n in sorted(c.items(), key=lambda kv: -kv[1]))

    for cell, switches in cells:
        group = [r for r in rows if (r["cell"], r["switches"]) == (cell, switches)]
        along = [r["heading"] for r in group if r["direction"] == "along the axis"]
        lines.append(
            f"| {cell}:{switches} | {len(group)} | {counts(r['phases'] for r in group)} | "
            f"{counts(r['direction'] for r in group)} | {counts(along) or '-'} | "
            f"{np.median([r['angle'] for r in group]):.0f} | "
            f"{counts(r['locomotion'] for r in group)} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep", type=Path)
    parser.add_argument("--which", choices=WHICH, default="last",
                        help="type the last generation's bests (Table 1's) or the runs' bests")
    args = parser.parse_args(argv)
    rows = sweep_rows(args.sweep, args.which)
    name = "gait_types" if args.which == "last" else "gait_types_run"
    outputs.write_json(args.sweep / f"{name}.json", rows)
    text = report(rows)
    outputs.write_text(args.sweep / f"{name}.md", text)
    print(text)


if __name__ == "__main__":
    main()
