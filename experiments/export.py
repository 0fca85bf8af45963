"""The export of a run's best individual into `best/`: its body as STL, its rollout as a GIF
and a strip, the viewer pages (`render.write_viewers`) and, if asked, a ParaView series.

`export_best` does it at the end of a run (`experiments.runner.finish`), and returns what
it measured for the summary (the replayed fitness, the rollout's frames and displacement)
and the rollout's centroid path;
`warm_export` compiles the same rollout in a thread while the generations run, so that the
export finds it compiled.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from experiments.runner import Job

__all__ = ["export_best", "warm_export"]

log = logging.getLogger("experiments")


def _export_settings(job: Job, robot) -> tuple[int, int]:
    from experiments import render

    return render.export_settings(job.app.render, robot.steps)


def warm_export(job: Job, state) -> None:
    """Run the export's rollout once for the state's current best (any individual of the
    final shapes would do), so that the real export finds it compiled."""
    from experiments import robots

    try:
        robot = robots.best_robot(job.name, job.entry.best(state, job.config), job.config)
        robots.rollout(robot, *_export_settings(job, robot))
    except Exception as error:  # noqa: BLE001 -- only a head start; the export redoes it
        log.debug("export warm-up failed: %r", error)


def export_best(job: Job, state, best: dict, folder: Path) -> dict:
    """STL, GIF and ParaView series of the best individual; returns what was measured."""
    import numpy as np

    from experiments import render, robots
    from softjax import mesh as meshlib

    settings = job.app.render
    began = time.perf_counter()
    robot = robots.best_robot(job.name, best, job.config)
    steps, record_every = _export_settings(job, robot)
    rollout, replayed = robots.rollout(robot, steps, record_every)
    simulated = time.perf_counter()
    frame_steps = np.arange(len(rollout.frames)) * record_every
    times = frame_steps * robot.sim.dt
    files = []
    try:
        meshlib.save_stl(robot.mesh, folder / "body.stl")
        files.append("body.stl")
    except ValueError as error:  # not watertight: said in the log and the summary
        log.warning("no STL: %s", error)
    title = f"{job.name} seed {job.seed}"
    render.render_gif(robot.mesh, rollout.frames, folder / "rollout.gif", frame_steps,
                      rollout.centroid, robot.sim.dt, muscles=robot.muscles,
                      width=settings.width, height=settings.height, fps=settings.fps,
                      title=title, strip_path=folder / "rollout.png")
    files += ["rollout.gif", "rollout.png"]
    viewers = render.write_viewers(job.name, job.config, robot, rollout, frame_steps, folder,
                                   title=title, history=job.run_dir / "generations.jsonl",
                                   steps=steps, record_every=record_every)
    files += viewers.pop("files")
    if settings.paraview:
        written = render.save_paraview(robot.mesh, rollout.frames, times, folder / "paraview")
        files += [f"paraview/{p.name}" for p in written]
    moved = rollout.centroid[-1, :2] - rollout.centroid[0, :2]
    log.info("exported the best individual to %s in %.1f s (its rollout of %d steps: %.1f s, "
             "compilation included)", folder, time.perf_counter() - began, steps,
             simulated - began)
    return {
        "files": files,
        **viewers,  # "viewer": the pages' paths, sizes and frames
        "replayed_fitness": replayed,
        "render": {"steps": steps, "record_every": record_every, "frames": len(frame_steps),
                   "failed": bool(rollout.failed),
                   "horizontal_displacement_m": float(np.hypot(*moved))},
        # the rollout's centroid every step, for the summary's `locomotion`
        # (`runner.best_locomotion`) without a second rollout; not a summary field
        "centroid": rollout.centroid,
    }
