"""The paper's reproductions (`experiment=` config group), at whatever scale the preset sets.

* `resolution_scaling` (Table 1): one gait-material run per `experiment.grid` cell
  ("end_mesh:switches"), all with the same population, generations and seed; writes
  `resolution_scaling.md` (the table's columns: fitness, wall time, end mesh, switches) and
  `resolution_scaling.png` (best fitness per generation, Fig. 11 style).
* `dev_iterations` (Fig. 14): one developmental run per `experiment.iterations` count;
  writes `dev_iterations.md` and `dev_iterations.png`.
* `dev_trajectory` (Fig. 17): one developmental run (or the best grammar of
  `experiment.source_run`), then the fitness of every developmental stage of its best
  grammar from 1 to `trajectory_iterations` iterations, normalised by the fitness at the
  iteration limit; writes `trajectory.csv`, `trajectory.json` and `trajectory.png`.

Each is an entry of `experiments.registry.EXPERIMENTS` (the scheme it evolves, which the
entry checks before running it, its run function here and its statistics over seeds); the
app starts them through it.

Sub-runs live in `<run>/runs/<label>/` with the outputs of an ordinary run (metrics, plots,
summary, checkpoints), so `resume=true` continues an interrupted reproduction: finished
sub-runs are kept, the interrupted one resumes, and every sub-run's checkpoint is checked
against the config before anything is written.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from experiments import config as app_config
from experiments import outputs
from experiments.records import RunRecords

__all__ = ["compute_seconds", "dev_iterations", "dev_trajectory", "parse_grid",
           "resolution_scaling", "stage_fitness"]

log = logging.getLogger("experiments")


def _sub_jobs(cfg: DictConfig, run_dir: Path, variants: dict):
    """A `Job` per labelled variant (a dict merged into the config)."""
    from experiments.runner import Job

    jobs = []
    for label, change in variants.items():
        sub = OmegaConf.merge(cfg, change)
        entry, library = app_config.library_config(sub)
        jobs.append(Job(sub.scheme.name, entry, library, int(sub.seed),
                        run_dir / "runs" / label, sub, export=cfg.experiment.export_best,
                        label=label))
    return jobs


def _run_all(cfg: DictConfig, run_dir: Path, jobs, records: RunRecords | None) -> dict:
    """Run the sub-runs in order (resuming and skipping finished ones); summaries by label.

    Every sub-run is prepared first (its checkpoint, if any, checked against the config), so
    an incompatible one stops the reproduction before anything is written.
    """
    from experiments.runner import evolve, prepare

    records = RunRecords() if records is None else records
    prepared = {job.label: prepare(job, cfg.resume) for job in jobs}
    records.write_config(cfg, run_dir, log_here=True)
    summaries = {}
    for job in jobs:
        done = _finished(job)
        if done is not None:
            log.info("[%s] already complete, kept", job.label)
            summaries[job.label] = done
            continue
        records.write_config(job.app, job.run_dir)
        summary = evolve(job, cfg.resume, prepared[job.label])
        summaries[job.label] = summary
        if summary["status"] != "complete":
            break
    return summaries


def _finished(job) -> dict | None:
    path = job.run_dir / "summary.json"
    if not path.exists():
        return None
    try:
        summary = json.loads(path.read_text())
    except json.JSONDecodeError:
        return None  # written by a killed process: the sub-run is redone from its checkpoint
    total = job.entry.num_generations(job.config)
    if summary.get("status") == "complete" and summary.get("generations_done") == total:
        return summary
    return None


def _interrupted(summaries: dict, count: int) -> bool:
    return len(summaries) < count or any(s["status"] != "complete" for s in summaries.values())


def compute_seconds(rows, stage_key: str | None) -> float:
    """Seconds spent in generations, compilation excluded: each stage's first generation
    (which compiles) counts as the median of that stage's others."""
    wall = np.array([r.get("wall_seconds") or 0.0 for r in rows])
    stage = np.array([r.get(stage_key, 0) if stage_key else 0 for r in rows])
    total = 0.0
    for s in np.unique(stage):
        w = wall[stage == s]
        total += w.sum() if len(w) < 2 else np.median(w[1:]) + w[1:].sum()
    return float(total)


def _curves(summaries: dict, run_dir: Path, key: str = "best") -> dict:
    curves = {}
    for label in summaries:
        rows = outputs.read_rows(run_dir / "runs" / label / "metrics.jsonl")
        curves[label] = (np.array([r["generation"] for r in rows]),
                         np.array([np.nan if r.get(key) is None else r[key] for r in rows]))
    return curves


def _fmt(x, digits=4) -> str:
    return outputs.fmt_fitness(x, digits)


# -------------------------------------------------------------------- Table 1
def parse_grid(grid) -> list[tuple[str, int]]:
    """`["med:2", ...]` as `[("med", 2), ...]`.

    Raises:
        ValueError: a cell that is not "end_mesh:switches".
    """
    cells = []
    for cell in grid:
        end, sep, switches = str(cell).partition(":")
        if not sep or not switches.isdigit():
            raise ValueError(f"experiment.grid cell {cell!r} must be 'end_mesh:switches', "
                             f"e.g. 'med:2'")
        cells.append((end, int(switches)))
    return cells


def resolution_scaling(cfg: DictConfig, run_dir: Path, records: RunRecords | None = None):
    """Table 1: a run per `experiment.grid` cell; `resolution_scaling.md` and `.png`."""
    cells = parse_grid(cfg.experiment.grid)
    variants = {f"{end}_{k}": {"mesh": {"resolution": end, "switches": k}} for end, k in cells}
    jobs = _sub_jobs(cfg, run_dir, variants)
    summaries = _run_all(cfg, run_dir, jobs, records)
    lines = [
        "# Resolution scaling (Table 1)",
        "",
        f"{cfg.scheme.name}, preset {cfg.preset.name}: population {jobs[0].config.population}, "
        f"{jobs[0].config.generations} generations, {jobs[0].config.steps} steps, switches "
        f"every {jobs[0].config.resolution_every} generations, seed {cfg.seed}. Fitness: best "
        f"over the run, and of the last generation (m; they differ when a switch lowers it). Wall "
        f"time: seconds in generations, compilation excluded.",
        "",
        "| Best of run | Best of last generation | Wall time (s) | End Mesh | Mesh Switches |",
        "|---:|---:|---:|---|---:|",
    ]
    for job, (end, k) in zip(jobs, cells, strict=True):
        s = summaries.get(job.label)
        if s is None:
            continue
        rows = outputs.read_rows(job.run_dir / "metrics.jsonl")
        lines.append(f"| {_fmt(s['best_fitness'])} | {_fmt(s['best_fitness_last_generation'])}"
                     f" | {compute_seconds(rows, 'stage'):.1f} | {end} | {k} |")
    if _interrupted(summaries, len(jobs)):
        lines += ["", "(interrupted: rows missing; resume=true completes it)"]
    (run_dir / "resolution_scaling.md").write_text("\n".join(lines) + "\n")
    outputs.plot_curves(_curves(summaries, run_dir), run_dir / "resolution_scaling.png",
                        f"{cfg.scheme.name}: best fitness per generation (end mesh_switches)")
    log.info("wrote %s", run_dir / "resolution_scaling.md")
    return None


# -------------------------------------------------------------------- Fig. 14
def dev_iterations(cfg: DictConfig, run_dir: Path, records: RunRecords | None = None):
    """Fig. 14: a run per `experiment.iterations` count; `dev_iterations.md` and `.png`."""
    counts = [int(n) for n in cfg.experiment.iterations]
    if not counts or any(n < 1 for n in counts):
        raise ValueError(f"experiment.iterations must be positive ints, got {counts}")
    variants = {f"iterations_{n}": {"scheme": {"iterations": n}} for n in counts}
    jobs = _sub_jobs(cfg, run_dir, variants)
    summaries = _run_all(cfg, run_dir, jobs, records)
    c = jobs[0].config
    lines = [
        "# Developmental fitness against growth iterations (Fig. 14)",
        "",
        f"{cfg.scheme.name}, preset {cfg.preset.name}: population {c.population}, "
        f"{c.generations} generations, {c.steps} steps, max_tets {c.max_tets}, seed "
        f"{cfg.seed}. Fitness in m; tets and overflow of the last generation's population.",
        "",
        "| Iterations | Best of last generation | Best of run | Mean tets | Overflowed | "
        "Wall time (s) |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for job, n in zip(jobs, counts, strict=True):
        s = summaries.get(job.label)
        if s is None:
            continue
        rows = outputs.read_rows(job.run_dir / "metrics.jsonl")
        last = rows[-1] if rows else {}
        lines.append(f"| {n} | {_fmt(s['best_fitness_last_generation'])} | "
                     f"{_fmt(s['best_fitness'])}"
                     f" | {last.get('num_tets_mean', float('nan')):.0f} | "
                     f"{last.get('overflowed', 0)}/{c.population} | "
                     f"{compute_seconds(rows, None):.1f} |")
    if _interrupted(summaries, len(jobs)):
        lines += ["", "(interrupted: rows missing; resume=true completes it)"]
    (run_dir / "dev_iterations.md").write_text("\n".join(lines) + "\n")
    curves = {f"{n} iterations": v for n, v in zip(counts, _curves(summaries, run_dir).values(),
                                                     strict=False)}
    outputs.plot_curves(curves, run_dir / "dev_iterations.png",
                        f"{cfg.scheme.name}: best fitness per generation")
    log.info("wrote %s", run_dir / "dev_iterations.md")
    return None


# -------------------------------------------------------------------- Fig. 17
def stage_fitness(genome, config, last: int, max_tets: int | None = None):
    """Fitness of the body grown by `genome` after 1..`last` iterations, `f[last]`, and the
    number of tets at each stage (the developmental scheme's evaluation at every stage), in
    a capacity of `max_tets` tets (default `config.max_tets`)."""
    import jax

    from softjax import compiler, lsystem
    from softjax.coevo import developmental

    max_tets = config.max_tets if max_tets is None else int(max_tets)
    if max_tets < 1:
        raise ValueError(f"experiment.trajectory_max_tets must be a positive int, got "
                         f"{max_tets}")
    capacity = lsystem.Capacity(max_tets=max_tets, max_iterations=last)
    stages = lsystem.trajectory(np.asarray(genome, np.int32), last, capacity)
    meshes = jax.tree.map(lambda a: a[1:], stages.mesh)
    score = developmental.score(config)

    @compiler.jit
    def evaluate(meshes):  # as the scheme's evaluation (developmental.simulate_grown)
        r = developmental.simulate_grown(meshes, config)
        return jax.vmap(lambda c, f: score(c, failed=f))(r.centroid, r.failed)

    fitness = np.asarray(jax.device_get(evaluate(meshes)), float)
    tets = np.asarray(jax.device_get(meshes.tet_mask)).sum(-1)
    return fitness, tets


def dev_trajectory(cfg: DictConfig, run_dir: Path, records: RunRecords | None = None):
    """Fig. 17: one run (or `experiment.source_run`'s best), then the fitness of every stage
    of its best grammar; `trajectory.csv`, `trajectory.json` and `trajectory.png`."""
    from experiments.runner import Job, evolve, prepare

    records = RunRecords() if records is None else records
    entry, config = app_config.library_config(cfg)
    if cfg.experiment.source_run:
        source = Path(cfg.experiment.source_run) / "summary.json"
        if not source.exists():
            raise ValueError(f"experiment.source_run={cfg.experiment.source_run!r} has no "
                             f"summary.json")
        try:
            summary = json.loads(source.read_text())
        except json.JSONDecodeError as error:
            raise ValueError(f"experiment.source_run: {source} is not valid JSON ({error}); "
                             f"was the run interrupted while writing it? Rerun its export "
                             f"with resume=true run_dir={cfg.experiment.source_run}") from error
        if summary.get("status") != "complete" or "best" not in summary:
            raise ValueError(f"experiment.source_run: {source} is a run with status "
                             f"{summary.get('status')!r}; its best grammar is taken only from "
                             f"a complete run")
        if summary.get("scheme") != entry.name:
            raise ValueError(f"{source} is a {summary.get('scheme')} run, not {entry.name}")
        current = app_config.fingerprint(entry.name, config, cfg.seed, {})
        diffs = [d for d in app_config.fingerprint_differences(
            {"scheme": entry.name, "seed": cfg.seed, "config": summary["config"],
             "state": {}}, current) if not d.startswith("seed")]
        if diffs:
            raise ValueError(f"experiment.source_run={cfg.experiment.source_run!r} was evolved "
                             f"with another config; evaluate its stages with the same one:\n  "
                             + "\n  ".join(diffs))
        best = summary["best"]
        records.write_config(cfg, run_dir, log_here=True)
    else:
        job = Job(entry.name, entry, config, int(cfg.seed), run_dir, cfg)
        prepared = prepare(job, cfg.resume)
        records.write_config(cfg, run_dir, log_here=True)
        summary = evolve(job, cfg.resume, prepared)
        if summary["status"] != "complete":
            return None
        best = summary["best"]
    limit = int(best["iterations"])
    last = cfg.experiment.trajectory_iterations or math.ceil(1.75 * limit)
    if last < limit:
        raise ValueError(f"experiment.trajectory_iterations={last} is below the iteration "
                         f"limit {limit}")
    max_tets = cfg.experiment.trajectory_max_tets
    max_tets = config.max_tets if max_tets is None else max_tets
    fitness, tets = stage_fitness(best["genome"], config, int(last), max_tets)
    at_limit = fitness[limit - 1]
    normalised = fitness / at_limit if at_limit > 0 else np.full_like(fitness, np.nan)
    iterations = np.arange(1, last + 1)
    with open(run_dir / "trajectory.csv", "w") as f:
        f.write("iterations,num_tets,fitness,normalised\n")
        for n, t, v, r in zip(iterations, tets, fitness, normalised, strict=True):
            f.write(f"{int(n)},{int(t)},{float(v)!r},{float(r)!r}\n")
    outputs.write_json(run_dir / "trajectory.json", {
        "genome": best["rules"] if "rules" in best else best["genome"],
        "iteration_limit": limit,
        "fitness_at_limit": float(at_limit),
        "evolution_fitness": best["fitness"],
        "iterations": iterations.tolist(),
        "num_tets": tets.tolist(),
        "fitness": fitness.tolist(),
        "normalised": normalised.tolist(),
        "steps": config.steps,
        "max_tets": int(max_tets),
        "evolution_max_tets": config.max_tets,
    })
    outputs.plot_curves({"best grammar": (iterations, normalised)}, run_dir / "trajectory.png",
                        "fitness along the developmental trajectory", xlabel="growth iterations",
                        ylabel="fitness / fitness at the limit", marks=[(limit, "tab:red")])
    log.info("trajectory: fitness at the limit (%d iterations) %.5f m; evolution measured "
             "%.5f m; wrote %s", limit, at_limit, best["fitness"], run_dir / "trajectory.csv")
    return float(at_limit)
