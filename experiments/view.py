"""Rebuild the interactive pages of an existing run: `python -m experiments.view RUN_DIR`.

Writes `RUN_DIR/best/viewer.html` (the best robot's rollout) and, when the run kept
`generations.jsonl` (runs since the viewer came), `RUN_DIR/best/viewer_generations.html`
(the bests of several generations side by side), exactly as the run's own export does: the
run's `config.yaml` gives the scheme, its config and the render settings, `best/best.json`
the robot. The rollouts are simulated again (seconds to minutes: the evaluation horizon, once
per robot shown). `summary.json`, where there is one, is updated to link the pages.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

__all__ = ["main", "rebuild"]

log = logging.getLogger("experiments")


def rebuild(run_dir, generations: int = 6) -> dict:
    """Write the run's pages again; returns what was written (`render.write_viewers`).

    Raises:
        FileNotFoundError: `run_dir` lacks `config.yaml` or `best/best.json`.
        ValueError: the run is a reproduction (its sub-runs are runs: view each of them).
    """
    from omegaconf import OmegaConf

    from experiments import config as app_config
    from experiments import outputs, render, resume, robots

    run_dir = Path(run_dir)
    for need in ("config.yaml", "best/best.json"):
        if not (run_dir / need).is_file():
            raise FileNotFoundError(f"{run_dir / need} not found: RUN_DIR must be the folder "
                                    f"of a finished run (it holds config.yaml and best/)")
    cfg = resume.run_config(run_dir)  # a null sim.* as the run had it, not today's default
    experiment = OmegaConf.select(cfg, "experiment.name", default=app_config.ORDINARY_RUN)
    if experiment != app_config.ORDINARY_RUN:
        raise ValueError(f"{run_dir} is the {experiment!r} reproduction; give one of its "
                         f"runs instead (its runs/<label>/ folders)")
    name = cfg.scheme.name
    _, library = app_config.library_config(cfg)
    best = json.loads((run_dir / "best" / "best.json").read_text())
    robot = robots.best_robot(name, best, library)
    steps, record_every = render.export_settings(cfg.render, robot.steps)
    rollout, _ = robots.rollout(robot, steps, record_every)
    frame_steps = [i * record_every for i in range(len(rollout.frames))]
    written = render.write_viewers(name, library, robot, rollout, frame_steps,
                                   run_dir / "best", title=f"{name} seed {cfg.seed}",
                                   history=run_dir / "generations.jsonl", steps=steps,
                                   record_every=record_every, generations=generations)
    summary_path = run_dir / "summary.json"
    if summary_path.is_file():
        summary = json.loads(summary_path.read_text())
        summary["viewer"] = written["viewer"]
        files = summary.setdefault("files", [])
        files += [f"best/{f}" for f in written["files"] if f"best/{f}" not in files]
        outputs.write_json(summary_path, summary)
    return written


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.view",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", help="the folder of a finished run")
    parser.add_argument("--generations", type=int, default=6,
                        help="how many generations the generations page shows (default 6)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    written = rebuild(args.run_dir, args.generations)
    viewer = written["viewer"]
    print(f"wrote {Path(args.run_dir) / viewer['page']} ({viewer['bytes'] / 1e6:.1f} MB, "
          f"{viewer['frames']} frames)")
    if viewer.get("generations_page"):
        print(f"wrote {Path(args.run_dir) / viewer['generations_page']} "
              f"({viewer['generations_bytes'] / 1e6:.1f} MB, generations "
              f"{viewer['generations']})")
    else:
        print(f"no generations page: {viewer['generations_note']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
