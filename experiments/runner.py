"""One evolutionary run of the app (`Job`): prepared (its initial or checkpointed state,
checked against the config before anything is written), evolved generation by generation
with checkpoints, metrics and progress, and finished with plots, the best individual, its
export and `summary.json`. `experiments.main` composes the config and runs a job here;
`experiments.reproductions` runs several.

The rest of a run's machinery lives beside it: `experiments.resume` (which folder, and what
a resume runs with), `experiments.records` (the folder's config, invocations and log),
`experiments.progress` (the bar or log lines), `experiments.export` (the best's STL, GIF,
viewers and ParaView files) and `experiments.devices` (JAX and device set-up).

Run folder (Hydra's, or `run_dir=`)::

    config.yaml  .hydra/  main.log
    metrics.jsonl  metrics.csv  summary.json  fitness.png  [materials.png]
    checkpoints/<generation>/{state,fingerprint}
    best/{best.json, genome.txt, body.stl, rollout.gif, paraview/rollout.pvd + *.vtu}
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import platform
import threading
import time
from pathlib import Path

from omegaconf import DictConfig

from experiments import config as app_config
from experiments.devices import backend_description
from experiments.export import export_best, warm_export
from experiments.progress import Progress

__all__ = ["Job", "best_locomotion", "evolve", "finish", "prepare", "write_failure"]

log = logging.getLogger("experiments")


@dataclasses.dataclass
class Job:
    """One evolutionary run: a scheme, its library config, a seed and a folder.

    Attributes:
        name: the scheme's registry name.
        entry: the registry entry (`softjax.coevo.SCHEMES[name]`).
        config: the scheme's library Config.
        seed: the seed.
        run_dir: the folder of its outputs.
        app: the composed app config (checkpoint, render, progress settings).
        export: export the best individual at the end (GIF, STL, ParaView).
        label: shown in the progress display.
    """

    name: str
    entry: object
    config: object
    seed: int
    run_dir: Path
    app: DictConfig
    export: bool = True
    label: str = ""


# -------------------------------------------------------------------- one run
def prepare(job: Job, resume: bool, must_exist: bool = False):
    """Initial or restored state, checked against any checkpoint before anything is written.

    With resume, the newest checkpoint that reads is used: an unreadable newer one (a
    truncated file) is moved to `checkpoints_corrupt/` with a warning, and the run goes on
    from the one before, which the metrics log then agrees with.

    Returns:
        `(state, checkpointer, fingerprint)`.

    Raises:
        experiments.checkpoint.IncompatibleCheckpoint: the checkpoint's config differs.
        experiments.checkpoint.CorruptCheckpoint: no checkpoint of the run reads.
        ValueError: the folder has checkpoints but resume=false, or `must_exist` and it
            has none.
    """
    import jax

    from experiments.checkpoint import Checkpointer, abstract_state

    key = jax.random.key(job.seed)
    abstract, state = abstract_state(job.entry.init, key, job.config)
    fingerprint = app_config.fingerprint(job.name, job.config, job.seed, abstract)
    ckpt = Checkpointer(job.run_dir / "checkpoints", job.app.checkpoint.keep)
    newest = ckpt.latest_step()
    if newest is not None and not resume:
        raise ValueError(f"{job.run_dir} already holds checkpoints (generation {newest}); pass "
                         f"resume=true to continue it, or choose another folder")
    if resume:
        step, restored = ckpt.restore_latest(abstract, fingerprint)
        if step is None and must_exist:
            raise ValueError(f"resume=true but {ckpt.directory} holds no checkpoint")
        if step is not None:
            state = restored
            log.info("%sresumed from the checkpoint at generation %d in %s",
                     f"[{job.label}] " if job.label else "", step, ckpt.directory)
    return state, ckpt, fingerprint


def evolve(job: Job, resume: bool = False, prepared=None) -> dict:
    """Run (or resume) one evolution to its end or to a stop signal; write its outputs.

    Returns:
        The summary (also written to `summary.json`).
    """
    import jax

    from experiments import outputs
    from experiments.checkpoint import GracefulStop

    state, ckpt, fingerprint = prepared or prepare(job, resume)
    job.run_dir.mkdir(parents=True, exist_ok=True)
    start = int(state.generation)
    # In a multi-host run every process computes the same (replicated) results; process 0
    # writes the files, and all of them take part in orbax's collective checkpoint saves.
    primary = jax.process_index() == 0
    metrics = outputs.MetricsLog(job.run_dir, start, write=primary)
    bests = outputs.BestLog(job.run_dir, start, write=primary)  # for the generations viewer
    total = job.entry.num_generations(job.config)
    every = job.app.checkpoint.every
    progress = Progress(total, start, job.label, job.app.progress.bar)
    began = time.perf_counter()
    warm = None
    if job.export and job.app.render.enabled and start < total and primary:
        # Compile the export's rollout while the generations run (compilation is mostly
        # single-threaded): a throwaway rollout of an individual of the same shapes.
        warm = threading.Thread(target=warm_export, args=(job, state), daemon=True)
        warm.start()
    with GracefulStop() as stop:
        try:
            while int(state.generation) < total and not stop.requested:
                state, m = job.entry.run_generation(state, job.config)
                row = outputs.metrics_row(job.entry, jax.device_get(m), job.config,
                                          time.perf_counter() - began)
                metrics.append(row)
                bests.append(job.entry.best(state, job.config))
                progress.update(row)
                done = int(state.generation)
                if every and done % every == 0:
                    ckpt.save(done, state, fingerprint)
            ckpt.save(int(state.generation), state, fingerprint)
        except BaseException as error:
            # A crash (or a second Ctrl-C): say so in summary.json, with what was kept.
            if primary:
                write_failure(job.run_dir, job.name, job.seed, error,
                              generations_done=len(metrics.rows), generations_total=total,
                              checkpoint=ckpt.latest_step())
            raise
        finally:
            progress.close()
    # A signal during the last generation stops nothing: the run is complete.
    interrupted = stop.signal if int(state.generation) < total else None
    if warm is not None:  # also when stopping: never exit with a compile in flight
        warm.join()
    if primary:
        summary = finish(job, state, metrics.rows, total, interrupted,
                         time.perf_counter() - began)
    else:
        summary = {"best_fitness": _run_best(metrics.rows)[0], "status": _status(interrupted)}
    ckpt.close()
    if interrupted:
        log.warning("stopped by %s at generation %d/%d; checkpoint saved. Resume with: python "
                    "-m experiments.main resume=true run_dir=%s", interrupted,
                    int(state.generation), total, job.run_dir)
    return summary


def finish(job: Job, state, rows, total: int, interrupted, session_seconds: float) -> dict:
    """Plots, the best individual and `summary.json` at the end (or a stop) of a run."""
    from experiments import outputs

    run_dir = job.run_dir
    files = ["metrics.jsonl", "metrics.csv", "summary.json", "generations.jsonl"]
    if rows:
        outputs.plot_fitness(job.entry, rows, run_dir / "fitness.png")
        files.append("fitness.png")
        for plot in job.entry.plots.extra:
            outputs.EXTRA_PLOTS[plot](rows, run_dir / f"{plot}.png")
            files.append(f"{plot}.png")
    best = job.entry.best(state, job.config)
    best_dir = run_dir / "best"
    best_dir.mkdir(exist_ok=True)
    outputs.write_json(best_dir / "best.json", best)
    (best_dir / "genome.txt").write_text(outputs.genome_text(best))
    files += ["best/best.json", "best/genome.txt"]
    exported, centroid = {}, None
    if job.export and job.app.render.enabled and not interrupted and rows:
        exported = export_best(job, state, best, best_dir)
        files += [f"best/{f}" for f in exported.pop("files")]
        centroid = exported.pop("centroid")
    if rows and not interrupted:
        exported.update(best_locomotion(job, best, centroid))
    last_best = rows[-1].get("best") if rows else None
    run_best, found_in = _run_best(rows)
    summary = {
        "scheme": job.name,
        "seed": job.seed,
        "status": _status(interrupted),
        "generations_done": int(state.generation),
        "generations_total": total,
        # The run's best, and the last generation's (whose individual best/ holds): they
        # differ when co-evolution swaps a population or the schedule changes the task.
        "best_fitness": run_best,
        "best_found_in_generation": found_in,
        "best_fitness_last_generation": last_best,
        "evaluations": rows[-1].get("evaluations") if rows else 0,
        "compute_seconds": sum(r.get("wall_seconds") or 0.0 for r in rows),
        "session_seconds": session_seconds,
        "best": best,
        **exported,
        "config": app_config.config_dict(job.config),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "python": platform.python_version(), "backend": backend_description()},
        "files": files,
    }
    outputs.write_json(run_dir / "summary.json", summary)
    return summary


def best_locomotion(job: Job, best: dict, centroid=None) -> dict:
    """`{"locomotion": ...}` of a robot with muscles: how the last best moves over its horizon
    (`fitness.locomotion`: distance, second half, steady speed, gait or transient); empty
    for a robot without muscles. `centroid`: the best's centroid path from a rollout already
    made (the export's, recorded every step); simulated here when None or shorter than the
    horizon."""
    from experiments import robots
    from softjax.coevo import fitness

    robot = job.entry.robot(best, job.config)
    if robot.muscles is None:
        return {}
    if centroid is None or len(centroid) < robot.steps + 1:
        centroid = robots.rollout(robot)[0].centroid
    return {"locomotion": fitness.locomotion(centroid[: robot.steps + 1], robot.sim.dt)}


def _status(interrupted: str | None) -> str:
    return f"interrupted ({interrupted})" if interrupted else "complete"


def _run_best(rows) -> tuple[float | None, int | None]:
    """The best fitness over the run's generations and the first generation (from 1)
    that reached it."""
    scored = [(r["best"], r["generation"]) for r in rows
              if r.get("best") is not None and math.isfinite(r["best"])]
    if not scored:
        return None, None
    top = max(b for b, _ in scored)
    return top, min(g for b, g in scored if b == top)


def write_failure(run_dir: Path, name: str, seed: int, error: BaseException, **kept) -> None:
    """`summary.json` with status "failed", the error, and what the run kept."""
    from experiments import outputs

    status = "interrupted (KeyboardInterrupt)" if isinstance(error, KeyboardInterrupt) \
        else "failed"
    try:
        outputs.write_json(Path(run_dir) / "summary.json", {
            "scheme": name, "seed": seed, "status": status,
            "error": f"{type(error).__name__}: {error}", **kept,
            "resume": f"python -m experiments.main resume=true run_dir={run_dir}"})
    except OSError as io_error:  # never hide the original error behind this one
        log.error("could not write %s/summary.json: %s", run_dir, io_error)
