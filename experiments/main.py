"""The Hydra app: `python -m experiments.main [scheme=...] [preset=...] [key=value ...]`.

It composes the structured config (`experiments.config`), builds the scheme's plain library
Config once, and runs the scheme's generations with checkpoints, metrics, progress and, at
the end, plots and the export of the best individual. `experiment=...` runs one of the
paper's reproductions instead (`experiments.reproductions`).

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
import shutil
import sys
import threading
import time
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from experiments import config as app_config

app_config.register()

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


# -------------------------------------------------------------------- set-up
def setup_jax(cache: str | None) -> None:
    """Point JAX's persistent compilation cache at `cache` (None: leave it off)."""
    import jax

    if cache:
        path = os.path.abspath(os.path.expanduser(cache))
        os.makedirs(path, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", path)
    for name in ("absl", "orbax", "jax._src.xla_bridge"):
        logging.getLogger(name).setLevel(logging.WARNING)


def hydra_output_dir() -> Path | None:
    """Hydra's output folder of this job, or None outside a Hydra app."""
    if HydraConfig.initialized():
        return Path(HydraConfig.get().runtime.output_dir)
    return None


def run_group(cfg: DictConfig) -> str:
    """The folder under `outputs_root` that a run of this config lives in."""
    return cfg.scheme.name if cfg.experiment.name == "none" else cfg.experiment.name


def resolve_run_dir(cfg: DictConfig) -> Path:
    """The folder this invocation writes to (see `AppConfig.run_dir`).

    Raises:
        ValueError: resume=true but no checkpointed run to resume was found.
    """
    from experiments.checkpoint import find_resumable, holds_checkpoint

    hydra_dir = hydra_output_dir()
    if cfg.run_dir:
        path = Path(cfg.run_dir)
        if cfg.resume and not holds_checkpoint(path):
            raise ValueError(f"resume=true but run_dir={str(path)!r} holds no checkpoint")
        return path
    if hydra_dir is None:
        raise ValueError("outside a Hydra app, give run_dir")
    if not cfg.resume or holds_checkpoint(hydra_dir):
        return hydra_dir
    found = find_resumable(cfg.outputs_root, run_group(cfg), exclude=hydra_dir)
    if found is None:
        raise ValueError(f"resume=true but no run folder with a checkpoint under "
                         f"{str(Path(cfg.outputs_root) / run_group(cfg))!r}; give run_dir=PATH")
    log.info("resuming the most recent %s run: %s", run_group(cfg), found)
    return found


def write_run_config(cfg: DictConfig, run_dir: Path) -> None:
    """`config.yaml` (resolved) and, when the run folder is not Hydra's, a copy of `.hydra/`."""
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    hydra_dir = hydra_output_dir()
    if hydra_dir is not None and os.path.realpath(hydra_dir) != os.path.realpath(run_dir):
        source = hydra_dir / HydraConfig.get().output_subdir if HydraConfig.get().output_subdir \
            else None
        if source is not None and source.is_dir() and not (run_dir / ".hydra").exists():
            shutil.copytree(source, run_dir / ".hydra")


# -------------------------------------------------------------------- progress
class Progress:
    """A tqdm bar on a terminal, else one log line per generation.

    Both show the generation, best fitness, evaluations per second and the ETA (from the
    generations after the first, which includes compilation).
    """

    def __init__(self, total: int, initial: int, label: str, bar: bool | None):
        self.total, self.initial, self.label = total, initial, label
        self.use_bar = sys.stderr.isatty() if bar is None else bool(bar)
        self.started = time.perf_counter()
        self.first_done = None
        self.bar = None
        if self.use_bar:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, desc=label or "generations",
                            unit="gen", file=sys.stderr, dynamic_ncols=True)

    def update(self, row: dict) -> None:
        done = row["generation"] + 1
        now = time.perf_counter()
        if self.first_done is None:
            self.first_done = (done, now)
        best = _fmt(row.get("best"))
        rate = row.get("evals_per_second")
        if self.bar is not None:
            self.bar.set_postfix_str(f"best {best} m, {rate or 0:.1f} evals/s", refresh=False)
            self.bar.update(1)
            return
        eta = "?"
        first_gen, first_time = self.first_done
        if done > first_gen:
            per_gen = (now - first_time) / (done - first_gen)
            eta = _duration(per_gen * (self.total - done))
        log.info("%sgeneration %d/%d  best %s m  mean %s m  %.1f evals/s  eta %s",
                 f"[{self.label}] " if self.label else "", done, self.total, best,
                 _fmt(row.get("mean")), rate or 0.0, eta)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _fmt(x) -> str:
    return "failed" if x is None or not math.isfinite(x) else f"{x:.5f}"


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600:d}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


# -------------------------------------------------------------------- one run
def prepare(job: Job, resume: bool):
    """Initial or restored state, checked against any checkpoint before anything is written.

    Returns:
        `(state, checkpointer, fingerprint)`.

    Raises:
        experiments.checkpoint.IncompatibleCheckpoint: the checkpoint's config differs.
        ValueError: the folder has checkpoints but resume=false.
    """
    import jax

    from experiments.checkpoint import Checkpointer, abstract_state

    key = jax.random.key(job.seed)
    abstract, state = abstract_state(job.entry.init, key, job.config)
    fingerprint = app_config.fingerprint(job.name, job.config, job.seed, abstract)
    ckpt = Checkpointer(job.run_dir / "checkpoints", job.app.checkpoint.keep)
    step = ckpt.latest_step()
    if step is not None and not resume:
        raise ValueError(f"{job.run_dir} already holds checkpoints (generation {step}); pass "
                         f"resume=true to continue it, or choose another folder")
    if step is not None:
        ckpt.check_compatible(step, fingerprint)
        state = ckpt.restore(step, abstract)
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
    total = job.entry.num_generations(job.config)
    every = job.app.checkpoint.every
    progress = Progress(total, start, job.label, job.app.progress.bar)
    began = time.perf_counter()
    warm = None
    if job.export and job.app.render.enabled and start < total and primary:
        # Compile the export's rollout while the generations run (compilation is mostly
        # single-threaded): a throwaway rollout of an individual of the same shapes.
        warm = threading.Thread(target=_warm_export, args=(job, state), daemon=True)
        warm.start()
    with GracefulStop() as stop:
        try:
            while int(state.generation) < total and not stop.requested:
                state, m = job.entry.run_generation(state, job.config)
                row = outputs.metrics_row(job.name, jax.device_get(m), job.config,
                                          time.perf_counter() - began)
                metrics.append(row)
                progress.update(row)
                done = int(state.generation)
                if every and done % every == 0:
                    ckpt.save(done, state, fingerprint)
            ckpt.save(int(state.generation), state, fingerprint)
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
        summary = {"final_best_fitness": metrics.rows[-1].get("best") if metrics.rows
                   else None}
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
    files = ["metrics.jsonl", "metrics.csv", "summary.json"]
    if rows:
        outputs.plot_fitness(job.name, rows, run_dir / "fitness.png")
        files.append("fitness.png")
        if job.name == "gait_material":
            outputs.plot_materials(rows, run_dir / "materials.png")
            files.append("materials.png")
    best = job.entry.best(state, job.config)
    best_dir = run_dir / "best"
    best_dir.mkdir(exist_ok=True)
    outputs.write_json(best_dir / "best.json", best)
    (best_dir / "genome.txt").write_text(outputs.genome_text(best))
    files += ["best/best.json", "best/genome.txt"]
    exported = {}
    if job.export and job.app.render.enabled and not interrupted and rows:
        exported = export_best(job, state, best, best_dir)
        files += [f"best/{f}" for f in exported.pop("files")]
    best_values = [r["best"] for r in rows if r.get("best") is not None]
    summary = {
        "scheme": job.name,
        "seed": job.seed,
        "status": f"interrupted ({interrupted})" if interrupted else "complete",
        "generations_done": int(state.generation),
        "generations_total": total,
        "final_best_fitness": rows[-1].get("best") if rows else None,
        "max_best_fitness": max(best_values) if best_values else None,
        "evaluations": rows[-1].get("evaluations") if rows else 0,
        "compute_seconds": sum(r.get("wall_seconds") or 0.0 for r in rows),
        "session_seconds": session_seconds,
        "best": best,
        **exported,
        "config": app_config.config_dict(job.config),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "python": platform.python_version(), "backend": _backend()},
        "files": files,
    }
    outputs.write_json(run_dir / "summary.json", summary)
    return summary


def _backend() -> str:
    import jax

    return f"{jax.default_backend()} ({jax.devices()[0].device_kind}), jax {jax.__version__}"


def _export_settings(job: Job, robot) -> tuple[int, int]:
    steps = job.app.render.steps or robot.steps
    return steps, max(1, steps // max(job.app.render.frames, 1))


def _warm_export(job: Job, state) -> None:
    """Run the export's rollout once for the state's current best (any individual of the
    final shapes would do), so that the real export finds it compiled."""
    from experiments import robots

    try:
        robot = robots.best_robot(job.name, state, job.config)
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
    robot = robots.best_robot(job.name, state, job.config, best)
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
    if settings.paraview:
        written = render.save_paraview(robot.mesh, rollout.frames, times, folder / "paraview")
        files += [f"paraview/{p.name}" for p in written]
    moved = rollout.centroid[-1, :2] - rollout.centroid[0, :2]
    log.info("exported the best individual to %s in %.1f s (its rollout of %d steps: %.1f s, "
             "compilation included)", folder, time.perf_counter() - began, steps,
             simulated - began)
    return {
        "files": files,
        "replayed_fitness": replayed,
        "render": {"steps": steps, "record_every": record_every, "frames": len(frame_steps),
                   "failed": bool(rollout.failed),
                   "horizontal_displacement_m": float(np.hypot(*moved))},
    }


# -------------------------------------------------------------------- entry point
def split_cpu(count) -> None:
    """Make the CPU backend `count` XLA devices (`devices.cpu_devices`); None: leave it.

    Must run before JAX starts a backend (the app's start-up does); raises `ValueError`
    for a bad count or once a backend exists with another count."""
    import jax

    from softjax.coevo import schemes

    if count is None:
        return
    schemes.check_positive_int("devices.cpu_devices", count)
    try:
        jax.config.update("jax_num_cpu_devices", count)
    except RuntimeError as e:
        have = len(jax.devices("cpu"))
        if have != count:
            raise ValueError(f"devices.cpu_devices={count}: JAX already started its CPU "
                             f"backend with {have} device(s); set it before any JAX "
                             f"operation runs") from e


def setup_devices(devices) -> None:
    """Split the CPU if asked, join a multi-host run if asked, then choose the devices
    populations use."""
    import jax

    from softjax import sharding

    split_cpu(devices.cpu_devices)
    if devices.distributed:
        sharding.initialize_distributed(devices.coordinator_address, devices.num_processes,
                                        devices.process_id)
    if devices.cpu_devices is not None and jax.default_backend() != "cpu":
        raise ValueError(f"devices.cpu_devices={devices.cpu_devices} splits a CPU backend, "
                         f"but the default backend is {jax.default_backend()!r}; leave it "
                         f"null there")
    used = sharding.use_devices(devices.count)
    if len(used) > 1:
        log.info("populations are spread over %d %s devices", len(used), used[0].platform)


def run(cfg: DictConfig):
    """Run what `cfg` asks for; returns the best fitness (for sweepers)."""
    import jax

    setup_jax(cfg.compile_cache)
    setup_devices(cfg.devices)
    if cfg.experiment.name not in app_config.EXPERIMENTS:
        raise ValueError(f"experiment.name={cfg.experiment.name!r} is not one of "
                         f"{app_config.EXPERIMENTS}")
    run_dir = resolve_run_dir(cfg)
    if cfg.experiment.name != "none":
        from experiments import reproductions

        return reproductions.run(cfg, run_dir)
    name = cfg.scheme.name
    entry, library = app_config.library_config(cfg)
    job = Job(name, entry, library, int(cfg.seed), run_dir, cfg)
    log.info("%s (preset %s, seed %d) -> %s", name, cfg.preset.name, cfg.seed, run_dir)
    prepared = prepare(job, cfg.resume)
    if jax.process_index() == 0:
        write_run_config(cfg, run_dir)
    summary = evolve(job, cfg.resume, prepared)
    return summary["final_best_fitness"]


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(cfg: DictConfig):
    return run(cfg)


if __name__ == "__main__":
    main()
