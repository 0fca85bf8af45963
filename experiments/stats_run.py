"""One run folder: `python -m experiments.stats run RUN_DIR [--replay K] [--motion]`.

Reads one (long, paper-scale) run folder, which may still be going: the best fitness at
milestone generations, the compute time, the switches, Fig. 10's fitness jumps against
material changes, and with `--replay K` (`add_run_replay`) the last generation's best
replayed alone at 1x and K x the substeps; with `--motion` (`add_run_motion`), how
far that best is from its start along its horizon, against the same body with its muscles
off (`RUN_DIR/run_stats.md`; the best's material per generation over the fitness in
`RUN_DIR/run_stats.png`, the motion in `RUN_DIR/run_stats_motion.png`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from experiments import outputs
from experiments.statistics import (
    check_factor,
    complete_summary,
    jump_sources,
    material_report,
    material_transitions,
    mm,
    replay_best,
    run_robot,
    switch_ratios,
)
from softjax.coevo import fitness

__all__ = ["MILESTONES", "MOTION_STEPS", "add_run_replay", "add_run_motion",
           "best_motion", "plot_run", "plot_run_motion", "replay_last", "run_report",
           "single_run", "motion_report"]

MILESTONES = (1, 10, 25, 50, 75, 100)  # generations whose best `run_report` lists


def single_run(run_dir) -> dict:
    """One run folder (a paper-scale run, finished or still going): `{"run", "config",
    "rows", "last_best", "complete", "ratios", "transitions", "sources", "seeds"}`, the rows
    those of `metrics.jsonl`, `last_best` the last row of `generations.jsonl` (the last
    generation's best, which the replay and the motion roll out).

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
            "complete": complete_summary(run_dir) is not None,
            "ratios": switch_ratios(rows), "transitions": material_transitions(rows),
            "sources": jump_sources(rows), "seeds": [config.get("seed")] if rows else []}


def add_run_replay(data: dict, factor: int, replay=replay_best) -> dict:
    """`data` (from `single_run`) with `"replay": (1x, factor x)` of its last generation's
    best (the last row of `generations.jsonl`) and `"replay_factor"`."""
    check_factor(factor)
    best = data["last_best"]
    return {**data, "replay": replay(data["run"], factor, best), "replay_factor": factor,
            "replay_generation": best["generation"]}


def replay_last(data: dict, run_dir, factor: int) -> dict:
    """`add_run_replay` as `--replay K` calls it (`experiments.registry.Stats.replay`: the
    folder is the run's own, already in `data`)."""
    return add_run_replay(data, factor)


def best_motion(run: Path, best: dict) -> dict:
    """The robot `best` (a row of `run`'s `generations.jsonl`) rolled out over its horizon
    twice, as it is and with its muscles' force set to 0 (what the body does by settling
    alone): `{"distance": f[steps + 1], "still": f[steps + 1], "dt": s}`, the horizontal
    distance of the centroid from its start after each step, m."""
    import dataclasses

    from experiments import robots

    robot = run_robot(run, best)

    def centroid(r):
        return np.asarray(robots.rollout(r)[0].centroid, float)

    distance = lambda c: np.linalg.norm(c[:, :2] - c[0, :2], axis=1)
    still = robot._replace(sim=dataclasses.replace(robot.sim, muscle_force=0.0, contraction=0.0))
    moving = centroid(robot)
    return {"distance": distance(moving), "still": distance(centroid(still)),
            "dt": robot.sim.dt, "locomotion": fitness.locomotion(moving, robot.sim.dt)}


MOTION_STEPS = (60, 240, 1000, 2000, 4000, 8000)  # steps at which `run_report` says how far


def add_run_motion(data: dict, motion=best_motion) -> dict:
    """`data` (from `single_run`) with `"motion"` (`best_motion`) of its last
    generation's best: does it move steadily, or is its distance a transient?"""
    best = data["last_best"]
    return {**data, "motion": motion(data["run"], best),
            "motion_generation": best["generation"]}


def motion_report(t: dict, generation) -> list[str]:
    d, still, dt = np.asarray(t["distance"]), np.asarray(t["still"]), t["dt"]
    steps = [k for k in MOTION_STEPS if k < d.size] + [d.size - 1]
    half = d.size // 2
    speed = (d[-1] - d[half]) / ((d.size - 1 - half) * dt)
    return ["", f"Generation {generation}'s best along its horizon: "
                + ", ".join(f"{mm(d[k])} mm at step {k}" for k in dict.fromkeys(steps))
                + f"; over the second half it gains {mm(d[-1] - d[half])} mm "
                  f"({1000 * speed:.4f} mm/s; the distance's sd there {mm(d[half:].std())} mm)"
                  f", and its farthest is {mm(d.max())} mm at step {int(d.argmax())}. "
                  f"With its muscles off the body settles {mm(still[-1])} mm."
                + _locomotion_text(t.get("locomotion"))]


def _locomotion_text(loco: dict | None) -> str:
    if not loco:
        return ""
    return (f" Steady speed {1000 * loco['steady_speed']:.3f} mm/s after the first "
            f"{fitness.STEADY_SETTLE} steps; the second half carries "
            f"{mm(loco['second_half'])} of its {mm(loco['distance'])} mm: a {loco['kind']}.")


def plot_run_motion(data: dict, path) -> None:
    """The last best's distance from its start over time, and the body's without muscles."""
    plt = outputs.pyplot()

    t = data["motion"]
    seconds = np.arange(len(t["distance"])) * t["dt"]
    fig, ax = plt.subplots(figsize=(7, 3.4))
    ax.plot(seconds, 1000 * np.asarray(t["distance"]), lw=0.8, label="the evolved robot")
    ax.plot(seconds, 1000 * np.asarray(t["still"]), lw=0.8, color="0.5",
            label="the same body, muscles off")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance from the start (mm)")
    ax.set_title(f"Generation {data['motion_generation']}'s best over its horizon")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_report(data: dict) -> str:
    from omegaconf import OmegaConf

    from experiments import config as app_config

    config, rows = data["config"], data["rows"]
    scheme = config["scheme"]
    try:  # the run's own values, where config.yaml leaves them to the scheme
        entry, library = app_config.library_config(OmegaConf.create(config))
        planned, sim = entry.num_generations(library), {"substeps": library.sim.substeps}
    except Exception:  # noqa: BLE001 -- a partial config.yaml: say what it holds
        planned, sim = scheme.get("generations"), config.get("sim", {})
    done = rows[-1]["generation"]
    best = {int(r["generation"]): r["best"] for r in rows}
    state = "complete" if data["complete"] else f"running: {done} of {planned} generations"
    lines = [f"# {scheme['name']}, one run ({state})", "",
             f"`{data['run']}`: preset {config['preset']['name']}, mesh "
             f"{config['mesh']['resolution'] or 'the scheme default'}, seed {config['seed']}; "
             f"population "
             f"{scheme['population']}, {planned} generations, {scheme['steps']} steps, "
             f"{sim['substeps']} substeps.", "",
             "| generation | " + " | ".join(str(g) for g in MILESTONES if g in best) + " |",
             "|---|" + "---:|" * sum(g in best for g in MILESTONES),
             "| best fitness (mm) | " + " | ".join(mm(best[g]) for g in MILESTONES
                                                 if g in best) + " |", ""]
    wall = np.array([r.get("wall_seconds") or 0.0 for r in rows])
    lines.append(f"Time: median {np.median(wall) / 60:.1f} min a generation, so "
                 f"{len(rows) * np.median(wall) / 3600:.1f} h for its {len(rows)} generations "
                 f"(the rows' sum, {wall.sum() / 3600:.1f} h, also counts the compilation "
                 f"after each resume and any time the process was paused); the last "
                 f"generation's best {mm(rows[-1]['best'])} mm.")
    if data.get("replay"):
        one, fine = data["replay"]
        k = data["replay_factor"]
        lines.append(f"Generation {data['replay_generation']}'s best replayed alone: "
                     f"{mm(one)} mm at 1x, {mm(fine)} mm at {k}x the substeps "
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
    if data.get("motion"):
        lines += motion_report(data["motion"], data["motion_generation"])
    return "\n".join(lines) + "\n"


def plot_run(data: dict, path) -> None:
    """Fig. 10 for the run: the best's material per generation over the fitness (and with a
    motion, `plot_run_motion` beside it, `*_motion.png`)."""
    outputs.plot_materials(data["rows"], path)
    if data.get("motion"):
        path = Path(path)
        plot_run_motion(data, path.with_name(f"{path.stem}_motion{path.suffix}"))
