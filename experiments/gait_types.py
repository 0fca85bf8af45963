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

    python -m experiments.gait_types --random ROWS.json   # the motions' null, per mesh

`--random` rolls out, on each Gait-Material mesh, random gaits (the GA's first draw) and the
hand-made wave at the best-guess material and the scheme's `sim` (`experiments.lozenge`'s
null, on the caterpillar), and reports how often those that move go sideways, and which way
the furthest of them go (`random_motions`, `random_summary`): what the body does with a gait
before evolution chooses among them.
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

import numpy as np

from experiments import outputs, robots, statistics
from softjax import gait as gaitlib
from softjax.coevo import fitness as fitnesslib

__all__ = ["WHICH", "main", "random_motions", "random_report", "random_summary", "report",
           "sweep_rows", "typed"]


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


def random_motions(resolutions=("low", "medlow", "med"), num: int = 48, steps: int = 240,
                   seed: int = 7) -> dict:
    """`{mesh: rows}`: on each Gait-Material caterpillar, `num` random gaits and then the
    hand-made wave (the last row), as `experiments.lozenge.random_gaits` rolls them out (the
    GA's first draw, key `seed`, at the best-guess material and the scheme's `sim`) for
    `steps` steps; each row the net displacement's `distance` and `angle` (`gait.motion`)
    and whether its body failed."""
    from experiments import lozenge
    from softjax.coevo import gait_material

    out = {}
    for res in resolutions:
        null = lozenge.random_gaits(gait_material.Config(end_resolution=res, steps=steps),
                                    num, seed)
        out[res] = [{"distance": d, "angle": a, "failed": bool(f)} for d, a, f in
                    zip(null["distance"], null["angle"], null["failed"], strict=True)]
        out[res].append({**null["reference"], "failed": False})
    return out


def random_summary(rows: list[dict], top: int = 5) -> dict:
    """Of one mesh's `random_motions` rows (the wave last): how many random gaits move
    (`lozenge.MOVED` or more, not failed), how many of those go sideways (past
    `gait.SIDEWAYS`), how many of the `top` furthest, the median and largest distance of each
    direction (m), and the wave's angle."""
    from experiments.lozenge import MOVED

    *draws, wave = rows
    sideways = lambda r: r["angle"] > gaitlib.SIDEWAYS
    moving = [r for r in draws if not r["failed"] and r["distance"] >= MOVED]
    side = [r["distance"] for r in moving if sideways(r)]
    along = [r["distance"] for r in moving if not sideways(r)]
    furthest = sorted(moving, key=lambda r: -r["distance"])[:top]
    stat = lambda f, v: float(f(v)) if v else float("nan")
    return {"gaits": len(draws), "moving": len(moving), "sideways": len(side),
            "top": len(furthest), "top_sideways": sum(map(sideways, furthest)),
            "median_sideways": stat(np.median, side), "median_along": stat(np.median, along),
            "furthest_sideways": stat(max, side), "furthest_along": stat(max, along),
            "wave_angle": wave["angle"], "wave_sideways": sideways(wave)}


def random_report(results: dict) -> str:
    lines = ["| mesh | random gaits | moving | sideways | sideways of the 5 furthest | "
             "median distance, sideways / along (cm) | furthest, sideways / along (cm) | "
             "the wave's angle, degrees |", "|---|---:|---:|---:|---:|---|---|---:|"]
    for res, rows in results.items():
        s = random_summary(rows)
        cm = lambda a, b: f"{100 * a:.1f} / {100 * b:.1f}"
        lines.append(f"| {res} | {s['gaits']} | {s['moving']} | {s['sideways']} | "
                     f"{s['top_sideways']} of {s['top']} | "
                     f"{cm(s['median_sideways'], s['median_along'])} | "
                     f"{cm(s['furthest_sideways'], s['furthest_along'])} | "
                     f"{s['wave_angle']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep", type=Path, nargs="?")
    parser.add_argument("--which", choices=WHICH, default="last",
                        help="type the last generation's bests (Table 1's) or the runs' bests")
    parser.add_argument("--random", type=Path, metavar="ROWS",
                        help="roll out random gaits on each mesh instead, rows to ROWS (json)")
    args = parser.parse_args(argv)
    if args.random is not None:
        if args.sweep is not None:
            parser.error("--random takes no sweep folder")
        results = random_motions()
        outputs.write_json(args.random, results)
        print(random_report(results))
        return
    if args.sweep is None:
        parser.error("give a sweep folder (or --random ROWS)")
    rows = sweep_rows(args.sweep, args.which)
    name = "gait_types" if args.which == "last" else "gait_types_run"
    outputs.write_json(args.sweep / f"{name}.json", rows)
    text = report(rows)
    outputs.write_text(args.sweep / f"{name}.md", text)
    print(text)


if __name__ == "__main__":
    main()
