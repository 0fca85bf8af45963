"""The run machinery under the app: one evolutionary run (`Job`) prepared, evolved with
checkpoints, metrics and progress, and finished with plots and the export of the best
individual; the run folder, devices and JAX set-up. `experiments.main` composes the config
and dispatches here; `experiments.reproductions` runs several jobs.

Run folder (Hydra's, or `run_dir=`)::

    config.yaml  .hydra/  main.log
    metrics.jsonl  metrics.csv  summary.json  fitness.png  [materials.png]
    checkpoints/<generation>/{state,fingerprint}
    best/{best.json, genome.txt, body.stl, rollout.gif, paraview/rollout.pvd + *.vtu}
"""

from __future__ import annotations

import dataclasses
import logging
import logging.handlers
import math
import os
import platform
import shutil
import sys
import threading
import time
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, ListConfig, OmegaConf

from experiments import config as app_config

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
    """The folder under `outputs_root` that a run of this config lives in: the scheme's
    name for an ordinary run, the experiment's for a reproduction (the same rule as
    `hydra.run.dir`, through the `softjax_group` resolver)."""
    return app_config.run_group(cfg.experiment.name, cfg.scheme.name)


def saved_config(run_dir: Path) -> DictConfig | None:
    """The run folder's own `config.yaml`, or None when it has none.

    Raises:
        ValueError: the file exists but is not a YAML mapping (it names the file).
    """
    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        return None
    try:
        saved = OmegaConf.load(path)
    except Exception as error:  # noqa: BLE001 -- any parse error, named with its file
        raise ValueError(f"{path} does not parse as YAML ({type(error).__name__}: "
                         f"{str(error).splitlines()[0]}); fix it or restore it from "
                         f"{Path(run_dir) / '.hydra' / 'config.yaml'}") from error
    if not isinstance(saved, DictConfig):
        raise ValueError(f"{path} holds a {type(saved).__name__}, not the run's config mapping")
    return saved


def resolve_run_dir(cfg: DictConfig) -> Path:
    """The folder this invocation writes to (see `AppConfig.run_dir`).

    Raises:
        ValueError: resume=true but the folder does not exist, holds no checkpoint of this
            kind of run, or no checkpointed run to resume was found.
    """
    from experiments.checkpoint import experiment_of, find_resumable, holds_checkpoint

    hydra_dir = hydra_output_dir()
    experiment = cfg.experiment.name
    if cfg.run_dir:
        path = Path(cfg.run_dir)
        if cfg.resume:
            if not path.is_dir():
                raise ValueError(f"resume=true but run_dir={str(path)!r} does not exist")
            if not holds_checkpoint(path, experiment=experiment_of(path) or experiment):
                raise ValueError(f"resume=true but run_dir={str(path)!r} holds no checkpoint "
                                 f"(no checkpoints/ folder with a complete step)")
        return path
    if hydra_dir is None:
        raise ValueError("outside a Hydra app, give run_dir")
    if not cfg.resume or holds_checkpoint(hydra_dir, experiment=experiment):
        return hydra_dir
    group = run_group(cfg)
    found = find_resumable(cfg.outputs_root, group, experiment, exclude=hydra_dir)
    if found is None:
        what = "run" if experiment == "none" else f"experiment={experiment} run"
        raise ValueError(f"resume=true but no {what} with a checkpoint under "
                         f"{str(Path(cfg.outputs_root) / group)!r}; give run_dir=PATH")
    log.info("resuming the most recent %s run: %s", group, found)
    return found


# Keys a resume's command line may give without changing the run: where it is and how.
_INVOCATION_KEYS = ("resume", "run_dir")


def command_line_overrides() -> list[str]:
    """This invocation's explicit overrides (`key=value`, `group=option`), Hydra's own
    (`hydra.*`) left out; empty outside a Hydra app."""
    if not HydraConfig.initialized():
        return []
    return [o for o in HydraConfig.get().overrides.task if not o.lstrip("+~").startswith("hydra")]


def resumed_config(cfg: DictConfig, run_dir: Path,
                   overrides: list[str] | None = None) -> DictConfig:
    """The config a resume runs with: the run folder's `config.yaml` (so its own scheme,
    preset and overrides, and any edit made to the file), with only the values this command
    line states (`overrides`; default: the invocation's) taken from the composed `cfg`.

    A group override (`scheme=...`, `preset=...`) that names the run's own choice changes
    nothing; another choice takes that whole node from `cfg` (`preset=` also the scheme
    node it sets). The checkpoint's fingerprint then decides
    whether the result may continue the run (`prepare`): a changed run length extends it,
    anything else is refused with the differences. A folder without `config.yaml` (an
    older run) resumes with `cfg` as composed.

    Raises:
        ValueError: the saved config is not a mapping, or it is another kind of run (an
            experiment's folder for an ordinary run, or the other way round).
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    saved = saved_config(run_dir)
    if saved is None:
        log.warning("%s has no config.yaml: resuming with this command line's config",
                    run_dir)
        return cfg
    overrides = command_line_overrides() if overrides is None else overrides
    parsed = OverridesParser.create().parse_overrides(overrides)
    choices = set(HydraConfig.get().runtime.choices) if HydraConfig.initialized() else \
        {"scheme", "preset", "mesh", "experiment"}
    merged = OmegaConf.to_container(saved, resolve=False)
    for override in parsed:
        key = override.key_or_group
        if key in _INVOCATION_KEYS:
            continue
        keys = [key]
        if key in choices:
            if key in ("scheme", "preset", "experiment") and \
                    OmegaConf.select(cfg, f"{key}.name") == \
                    OmegaConf.select(saved, f"{key}.name"):
                continue  # restating the run's own choice changes nothing
            keys = {"preset": ["preset", "scheme"], "scheme_preset": ["scheme"]}.get(key, [key])
        for k in keys:
            node = OmegaConf.select(cfg, k, throw_on_missing=False)
            value = OmegaConf.to_container(node, resolve=True) \
                if isinstance(node, DictConfig | ListConfig) else node
            _set_path(merged, k, value)
    _pin_sim_defaults(merged, run_dir, {o.key_or_group for o in parsed})
    merged["resume"] = True
    merged["run_dir"] = str(run_dir)
    out = OmegaConf.merge(OmegaConf.structured(app_config.AppConfig), {
        k: v for k, v in merged.items() if k != "scheme"})
    name = merged.get("scheme", {}).get("name")
    if name not in app_config.SCHEME_CONFS:
        raise ValueError(f"{run_dir / 'config.yaml'}: scheme.name={name!r} is not one of "
                         f"{tuple(app_config.SCHEME_CONFS)}")
    try:
        out.scheme = OmegaConf.merge(OmegaConf.structured(app_config.SCHEME_CONFS[name]),
                                     merged["scheme"])
    except Exception as error:  # noqa: BLE001 -- OmegaConf's own message names the key
        raise ValueError(f"{run_dir / 'config.yaml'}: {error}") from error
    saved_experiment = str(OmegaConf.select(saved, "experiment.name", default="none"))
    if out.experiment.name != saved_experiment:
        raise ValueError(f"{run_dir} holds an experiment={saved_experiment} run, and this "
                         f"command asks for experiment={out.experiment.name}; nothing was "
                         f"changed")
    changed = [o for o in overrides if o.split("=", 1)[0] not in _INVOCATION_KEYS]
    log.info("resuming %s with its config.yaml%s", run_dir,
             f" and {' '.join(changed)}" if changed else "")
    return out


def _checkpointed_sim(run_dir: Path) -> dict | None:
    """The resolved `SimConfig` fields of the newest readable checkpoint of the run (or of
    one of an experiment's sub-runs), from its fingerprint; None when there is none."""
    from experiments.checkpoint import Checkpointer, CorruptCheckpoint

    for folder in [run_dir / "checkpoints", *sorted(run_dir.glob("*/checkpoints"))]:
        if not folder.is_dir():
            continue
        ckpt = Checkpointer(folder)
        try:
            step = ckpt.latest_step()
            if step is not None:
                return dict(ckpt.fingerprint(step).get("config", {}).get("sim", {}))
        except CorruptCheckpoint:
            continue
        finally:
            ckpt.close()
    return None


def _pin_sim_defaults(merged: dict, run_dir: Path, stated: set[str]) -> None:
    """A `sim.*` left null in a run's config.yaml means the scheme's default when the run
    started; a resume takes that value from the checkpoint, so that a default changed since
    does not change (or refuse) the run. A field the checkpoint predates takes the value
    that did what the run did (`config.ADDED_FIELDS`). What the command line states stays."""
    sim = merged.get("sim")
    if not isinstance(sim, dict) or "sim" in stated:
        return
    pinned = _checkpointed_sim(run_dir)
    if pinned is None:
        return
    for key, value in sim.items():
        if value is not None or f"sim.{key}" in stated:
            continue
        if key in pinned:
            sim[key] = pinned[key]
        elif f"sim.{key}" in app_config.ADDED_FIELDS:
            sim[key] = app_config.ADDED_FIELDS[f"sim.{key}"]


def _set_path(tree: dict, dotted: str, value) -> None:
    *parents, last = dotted.split(".")
    for p in parents:
        tree = tree.setdefault(p, {})
    tree[last] = value


_RECORDED: set[str] = set()


def write_run_config(cfg: DictConfig, run_dir: Path, log_here: bool = False) -> None:
    """`config.yaml` (resolved: what this run uses, and what a resume starts from), one
    entry per invocation in `invocations.yaml` (time and command-line overrides), and,
    when the run folder is not Hydra's, a copy of the first invocation's `.hydra/` and,
    with `log_here`, this process's log appended to its `main.log` (`log_to`).

    Called once the run is known to go ahead (its checkpoint checked), so that a refused
    resume leaves the folder as it was."""
    import datetime

    import yaml

    run_dir.mkdir(parents=True, exist_ok=True)
    from experiments import outputs

    outputs.write_text(run_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    key = os.path.realpath(run_dir)
    if key not in _RECORDED:
        _RECORDED.add(key)
        if log_here:
            log_to(run_dir)
        entry = {"time": datetime.datetime.now().isoformat(timespec="seconds"),
                 "resume": bool(cfg.resume), "overrides": command_line_overrides()}
        with open(run_dir / "invocations.yaml", "a") as f:
            f.write(yaml.safe_dump([entry], sort_keys=False))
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
        done = row["generation"]  # counted from 1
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
        warm = threading.Thread(target=_warm_export, args=(job, state), daemon=True)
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
    exported = {}
    if job.export and job.app.render.enabled and not interrupted and rows:
        exported = export_best(job, state, best, best_dir)
        files += [f"best/{f}" for f in exported.pop("files")]
    if rows and not interrupted:
        exported.update(best_locomotion(job, best))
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
                    "python": platform.python_version(), "backend": _backend()},
        "files": files,
    }
    outputs.write_json(run_dir / "summary.json", summary)
    return summary


def best_locomotion(job: Job, best: dict) -> dict:
    """`{"locomotion": ...}` of a robot with muscles: how the last best moves over its horizon
    (`fitness.locomotion`: distance, second half, steady speed, gait or transient); empty
    for a robot without muscles."""
    from experiments import robots
    from softjax.coevo import fitness

    robot = job.entry.robot(best, job.config)
    if robot.muscles is None:
        return {}
    out, _ = robots.rollout(robot)
    return {"locomotion": fitness.locomotion(out.centroid, robot.sim.dt)}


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


def _backend() -> str:
    import jax

    return f"{jax.default_backend()} ({jax.devices()[0].device_kind}), jax {jax.__version__}"


def _export_settings(job: Job, robot) -> tuple[int, int]:
    from experiments import render

    return render.export_settings(job.app.render, robot.steps)


def _warm_export(job: Job, state) -> None:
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
    }


# -------------------------------------------------------------------- devices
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


# -------------------------------------------------------------------- the app's entry
_RECORDS_ONLY = {".hydra", "main.log"}


_BUFFER: logging.handlers.MemoryHandler | None = None


def hold_log() -> None:
    """Keep this process's log lines in memory until `log_to` names the run's folder (a
    resume: the run folder is known only after the config, and is written to only once its
    checkpoint is found compatible)."""
    global _BUFFER
    if _BUFFER is None:
        _BUFFER = logging.handlers.MemoryHandler(capacity=10_000, flushLevel=logging.CRITICAL + 1)
        logging.getLogger().addHandler(_BUFFER)


def log_to(run_dir: Path) -> None:
    """Also log to `run_dir/main.log` (appending) when it is not Hydra's own folder, the
    lines held since `hold_log` first: a resumed run's log lands beside its earlier one."""
    global _BUFFER
    hydra_dir = hydra_output_dir()
    if hydra_dir is None or os.path.realpath(hydra_dir) == os.path.realpath(run_dir):
        return
    run_dir.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(run_dir / "main.log")
    handler.setFormatter(logging.Formatter("[%(asctime)s][%(name)s][%(levelname)s] - "
                                           "%(message)s"))
    if _BUFFER is not None:
        logging.getLogger().removeHandler(_BUFFER)
        _BUFFER.setTarget(handler)
        _BUFFER.flush()
        _BUFFER = None
    logging.getLogger().addHandler(handler)


def _drop_bare_folder(folder: Path | None) -> None:
    """Remove Hydra's folder of this invocation when it holds nothing but Hydra's records
    (a failed start, or a resume whose run lives elsewhere)."""
    if folder is None or not folder.is_dir():
        return
    if {p.name for p in folder.iterdir()} <= _RECORDS_ONLY:
        shutil.rmtree(folder, ignore_errors=True)


def guarded(fn, cfg: DictConfig):
    """Run `fn(cfg)` as the app's entry point.

    A `ValueError` (a bad value, folder or checkpoint: the app's and the library's
    validation errors) is logged as its message alone and exits with status 2;
    `SOFTJAX_TRACEBACK=1` re-raises it with the traceback instead. Either way, Hydra's
    folder of this invocation is removed if it holds nothing but Hydra's own records.
    """
    hydra_dir = hydra_output_dir()
    try:
        return fn(cfg)
    except ValueError as error:
        if os.environ.get("SOFTJAX_TRACEBACK"):
            raise
        log.error("%s", error)
        log.error("(set SOFTJAX_TRACEBACK=1 to see the traceback)")
        raise SystemExit(2) from None
    finally:
        _drop_bare_folder(hydra_dir)
