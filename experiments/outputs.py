"""Run outputs on the host: metrics (JSON Lines and CSV), summary, plots, genome listings.

Metrics are one row per generation of flat scalars (the scalar entries of the scheme's
metrics plus a few derived ones); the arrays (per-individual fitness, genomes) stay in the
checkpoints. Plots use matplotlib's Agg backend (headless) and are redrawn from
`metrics.jsonl` at the end of a run, so a resumed run's plots cover the whole run. Their
fitness axes are in m, cm or mm, whichever keeps the numbers readable (`length_unit`), and
their generation axes have integer ticks.

`generations.jsonl` holds the best individual of every generation (`BestLog`), a line of
JSON each (a few hundred bytes for a gait, a few kB for a grammar), for the page of the best
robots of several generations (`experiments.render.write_generations_viewer`).
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np

from softjax import physics
from softjax.coevo import SCHEMES

__all__ = ["BestLog", "EXTRA_PLOTS", "MetricsLog", "WALL_CLOCK_FIELDS", "append_row",
           "fmt_fitness", "genome_text", "length_unit", "metrics_row", "plot_curves",
           "plot_fitness", "plot_materials", "pyplot", "read_rows", "seed_rows", "write_json",
           "write_text"]

# Columns that hold wall-clock time: they differ between two runs of the same seed.
WALL_CLOCK_FIELDS = ("wall_seconds", "elapsed_seconds", "evals_per_second")

# -------------------------------------------------------------------- metrics rows
def _scalar(value):
    """A JSON scalar: Python bool/int/float, non-finite floats as None."""
    if isinstance(value, np.ndarray | np.generic):
        value = value.item()
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    value = float(value)
    return value if math.isfinite(value) else None


def metrics_row(entry, metrics: dict, config, elapsed: float) -> dict:
    """One generation's metrics as a flat row of scalars.

    Args:
        entry: the scheme's `Scheme` (or its name in `SCHEMES`).
        metrics: the scheme's metrics of the generation (host or device arrays).
        config: the scheme's library Config.
        elapsed: wall seconds since this process started the run.

    Returns:
        The scalar metrics, what the scheme's `Scheme.record` adds (the mesh, the best
        material, body sizes), `elapsed_seconds` and `evals_per_second`.
    """
    entry = SCHEMES[entry] if isinstance(entry, str) else entry
    row = {}
    for key, value in metrics.items():
        array = np.asarray(value)
        if array.ndim == 0:
            row[key] = _scalar(array)
    # The library's metrics index generations from 0; the app's records count them from 1:
    # row g is the g-th generation, and checkpoint g/ holds the state after it.
    row["generation"] = int(row["generation"]) + 1
    row.update({k: v if isinstance(v, str) else _scalar(v)
                for k, v in entry.record(metrics, config).items()})
    wall = row.get("wall_seconds")
    row["evals_per_second"] = entry.evaluations_per_generation(config) / wall if wall else None
    row["elapsed_seconds"] = float(elapsed)
    return row


class MetricsLog:
    """`metrics.jsonl` and `metrics.csv`, one row per generation, appended as the run goes.

    Rows count generations from 1. On resume from the checkpoint after generation
    `start_generation`, rows of later generations (written after that checkpoint, before the
    process died) are dropped, so the files never hold a generation twice and end with
    exactly the rows of an unbroken run.
    """

    def __init__(self, run_dir, start_generation: int = 0, write: bool = True):
        self.jsonl = Path(run_dir) / "metrics.jsonl"
        self.csv = Path(run_dir) / "metrics.csv"
        self.write = write  # False: keep the rows in memory only (a secondary host)
        self.rows = [r for r in read_rows(self.jsonl) if r["generation"] <= start_generation]
        got = [r["generation"] for r in self.rows]
        if got != list(range(1, start_generation + 1)):
            raise ValueError(f"{self.jsonl} holds generations {got[:3]}...{got[-3:]} up to "
                             f"the checkpoint after generation {start_generation}, expected "
                             f"1..{start_generation} (was it edited or removed?)")
        self._rewrite()

    def _rewrite(self):
        if not self.write:
            return
        tmp = self.jsonl.with_suffix(".jsonl.tmp")
        with open(tmp, "w") as f:
            for row in self.rows:
                f.write(json.dumps(row) + "\n")
        os.replace(tmp, self.jsonl)
        self._write_csv()

    def _write_csv(self):
        tmp = self.csv.with_suffix(".csv.tmp")
        columns = _columns(self.rows)
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=columns)
            writer.writeheader()
            writer.writerows(self.rows)
        os.replace(tmp, self.csv)

    def append(self, row: dict) -> None:
        self.rows.append(row)
        if not self.write:
            return
        with open(self.jsonl, "a") as f:
            f.write(json.dumps(row) + "\n")
            f.flush()
        if len(self.rows) > 1 and set(row) == set(self.rows[0]):
            with open(self.csv, "a", newline="") as f:
                csv.DictWriter(f, fieldnames=_columns(self.rows[:1])).writerow(row)
        else:
            self._write_csv()


class BestLog:
    """`generations.jsonl`: the best individual (`entry.best(state, config)`) after every
    generation, one JSON object a line, appended as the run goes.

    Each line is `best(state, config)` after one generation; its `generation` field is the
    generations done (the generation that produced it, counted from 1). On resume from the
    checkpoint after generation `start_generation`, lines of later generations are dropped,
    as `MetricsLog` does. A run older than this file has none, or too few lines: it is not
    refused, and the generations page shows the generations the file holds.
    """

    def __init__(self, run_dir, start_generation: int = 0, write: bool = True):
        self.path = Path(run_dir) / "generations.jsonl"
        self.write = write
        if not write:
            return
        kept = [r for r in read_rows(self.path) if r.get("generation", 0) <= start_generation]
        tmp = self.path.with_suffix(".jsonl.tmp")
        with open(tmp, "w") as f:
            for row in kept:
                f.write(json.dumps(_jsonable(row)) + "\n")
        os.replace(tmp, self.path)

    def append(self, best: dict) -> None:
        if not self.write:
            return
        with open(self.path, "a") as f:
            f.write(json.dumps(_jsonable(best)) + "\n")


def _columns(rows) -> list[str]:
    """Union of the rows' keys, `generation` first, in first-seen order."""
    columns = {"generation": None}
    for row in rows:
        columns.update(dict.fromkeys(row))
    return list(columns)


def read_rows(path) -> list[dict]:
    """Rows of a JSON Lines file (metrics.jsonl, an experiment's runs.jsonl); a line cut by a
    killed writer is dropped."""
    path = Path(path)
    if not path.exists():
        return []
    rows = []
    with open(path) as f:
        for line in f:
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return rows


def append_row(path, row: dict) -> None:
    """Append `row` as a line of JSON, on a line of its own even after a cut one."""
    path = Path(path)
    start = ""
    if path.exists() and path.stat().st_size:
        with open(path, "rb") as f:
            f.seek(-1, os.SEEK_END)
            start = "" if f.read(1) == b"\n" else "\n"
    with open(path, "a") as f:
        f.write(start + json.dumps(row) + "\n")


def seed_rows(store, seeds, run, same, setting: str, show) -> list[dict]:
    """An experiment's rows, one a seed (its key "seed"), kept in the JSON Lines file
    `store`: the seeds of `seeds` not there yet are run (`run(seed) -> row`), each row
    appended as it finishes so that a killed run resumes, and `show(row)` printed as JSON.
    Returns every row of `store`, in seed order.

    Raises:
        SystemExit: `store` holds rows for which `same(row)` is false, rows made at another
            setting than this run's (`setting` says which).
    """
    done = {row["seed"]: row for row in read_rows(store)}
    other = sorted(seed for seed, row in done.items() if not same(row))
    if other:
        raise SystemExit(f"{store} holds seeds {other} run at other settings than {setting}: "
                         f"give another --out")
    for seed in seeds:
        if seed in done:
            continue
        row = run(seed)
        append_row(store, row)
        done[seed] = row
        print(json.dumps(show(row)), flush=True)
    return [done[seed] for seed in sorted(done)]


def write_text(path, text: str) -> None:
    """Write `text` atomically: a temporary file beside `path`, renamed over it."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_json(path, data) -> None:
    """Write JSON atomically (non-finite floats as null)."""
    write_text(path, json.dumps(_jsonable(data), indent=2) + "\n")


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, float | np.floating | int | np.integer | np.bool_) and not isinstance(x, bool):
        return _scalar(x)
    return x


# -------------------------------------------------------------------- genome listings
def genome_text(best: dict) -> str:
    """The best individual as text: Table 2 notation for a grammar, tables for gaits.

    The header lines start with `#`, so `lsystem.parse` reads a grammar's file as it is.
    `best["generation"]` counts from 1 (the generation that produced it)."""
    head = (f"# {best['scheme']}: best of generation {best['generation']}, fitness "
            f"{fmt_fitness(best['fitness'])} m")
    if "rules" in best:  # a grammar
        return f"{head}, {best['iterations']} growth iterations\n\n{best['rules']}\n"
    lines = [head + f", mesh {best['resolution']}"]
    if "material" in best:
        lines += ["", "material:"] + [f"  {k:22s} {v:.4f}" for k, v in best["material"].items()]
    pairs = best.get("attachments", best.get("muscles"))
    lines += ["", "muscle  vertex_1  vertex_2  period_steps  phase_steps  duty"]
    for i, (gait, pair) in enumerate(zip(best["gait"], pairs, strict=True)):
        inactive = "  (inactive: both ends on one vertex)" if pair[0] == pair[1] else ""
        lines.append(f"{i:6d}  {pair[0]:8d}  {pair[1]:8d}  {gait['period']:12.2f}  "
                     f"{gait['phase']:11.2f}  {gait['duty']:4.2f}{inactive}")
    return "\n".join(lines) + "\n"


def fmt_fitness(x, digits: int = 5) -> str:
    """A fitness as text: `digits` decimals, or "failed" for a missing or non-finite one."""
    return "failed" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


# -------------------------------------------------------------------- plots
def length_unit(values) -> tuple[float, str]:
    """`(factor, unit)` to show lengths in metres as m, cm or mm: mm below 1 cm, cm below
    1 m, else m (by the largest finite magnitude; m when there is none)."""
    finite = np.abs(np.asarray(values, float))
    finite = finite[np.isfinite(finite)]
    top = float(finite.max()) if finite.size else 1.0
    if top < 0.01:
        return 1000.0, "mm"
    if top < 1.0:
        return 100.0, "cm"
    return 1.0, "m"


def pyplot():
    """matplotlib's `pyplot` on the Agg backend (headless), imported at the first plot: the
    app's start-up (and a `--help`) does not pay matplotlib's import."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _integer_ticks(ax) -> None:
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))


def _generation_axis(ax) -> None:
    ax.set_xlabel("generation")
    _integer_ticks(ax)


def _column(rows, key):
    return np.array([np.nan if r.get(key) is None else r[key] for r in rows], float)


def _switches(plots, rows) -> list[int]:
    """Generations where the scheme's switch column changed (`Scheme.plots`); none when the
    records lack the column."""
    if not any(plots.switch_column in r for r in rows):
        return []
    column = _column(rows, plots.switch_column)
    return [int(rows[i]["generation"]) for i in range(1, len(rows))
            if column[i] != column[i - 1]]


def plot_fitness(entry, rows, path, title: str | None = None) -> None:
    """Best and mean fitness per population per generation, schedule switches marked, as the
    scheme's `Scheme.plots` says (Fig. 9 and 11 for gait-material; Fig. 14 style, with the
    iterations, for developmental). `entry` is the `Scheme` or its name in `SCHEMES`."""
    entry = SCHEMES[entry] if isinstance(entry, str) else entry
    plots = entry.plots
    g = _column(rows, "generation")
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8.5, 4), dpi=110)
    colours = ("tab:blue", "tab:orange", "tab:green")
    curves = [(prefix, _column(rows, f"{prefix}best"), _column(rows, f"{prefix}mean"))
              for prefix in entry.populations]
    scale, unit = length_unit(np.concatenate([c for _, b, m in curves for c in (b, m)]))
    for (prefix, best, mean), colour in zip(curves, colours, strict=False):
        label = prefix.rstrip("_") or "population"
        ax.plot(g, scale * best, color=colour, lw=1.8, label=f"{label} best")
        ax.plot(g, scale * mean, color=colour, lw=1, ls="--", label=f"{label} mean")
    for i, s in enumerate(_switches(plots, rows)):
        ax.axvline(s - 0.5, color="tab:red", lw=0.8, alpha=0.7,
                   label=plots.switch_label if i == 0 else None)
    if plots.annotate_column:
        column = plots.annotate_column
        for i, r in enumerate(rows):
            if i == 0 or r[column] != rows[i - 1][column]:
                ax.annotate(str(r[column]), (r["generation"], 1),
                            xycoords=("data", "axes fraction"), xytext=(2, -12),
                            textcoords="offset points", fontsize=8, color="tab:red")
    default_title = f"{entry.name}: fitness per generation"
    twin_axis = False  # the twin column's axis on the right
    if plots.twin_column:
        values = _column(rows, plots.twin_column)
        what = plots.twin_label or plots.twin_column
        if np.nanmin(values) != np.nanmax(values):  # a schedule: show it
            twin = ax.twinx()
            twin.step(g, values, where="mid", color="grey", lw=0.8, alpha=0.6)
            twin.set_ylabel(what, color="grey")
            twin_axis = True
        else:
            default_title += f" ({values[0]:g} {what})"
    _generation_axis(ax)
    ax.set_ylabel(f"fitness ({unit})")
    ax.set_title(title or default_title)
    ax.grid(alpha=0.3)
    # Outside the axes, right of the plot (and of the iterations axis): it covers no curve.
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.1 if twin_axis else 1.02, 1.0),
              borderaxespad=0)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_materials(rows, path) -> None:
    """Material values of the best material per generation, over the fitness (Fig. 10)."""
    g = _column(rows, "generation")
    plt = pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5.5), dpi=110, sharex=True,
                                      gridspec_kw={"height_ratios": [3, 2]})
    for field in physics.MATERIAL_BOUNDS:
        top.plot(g, _column(rows, f"best_material.{field}"), marker=".", label=field)
    top.set_ylabel("value (unit-less)")
    top.set_ylim(-0.02, 1.02)
    top.set_title("gait_material: material of the best per generation")
    top.legend(fontsize=8, ncol=2)
    top.grid(alpha=0.3)
    material_best, best = _column(rows, "material_best"), _column(rows, "best")
    scale, unit = length_unit(np.concatenate([material_best, best]))
    bottom.plot(g, scale * material_best, color="k", label="material population best")
    bottom.plot(g, scale * best, color="grey", lw=0.8, label="best of both")
    _generation_axis(bottom)
    bottom.set_ylabel(f"fitness ({unit})")
    bottom.legend(fontsize=8)
    bottom.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_curves(curves: dict, path, title: str, xlabel="generation", ylabel="best fitness (m)",
                marks=None) -> None:
    """Several labelled `(x, y)` curves on one axis (reproductions). A `ylabel` ending in
    "(m)" is a length: it is shown in m, cm or mm (`length_unit`)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    scale = 1.0
    if ylabel.endswith("(m)"):
        scale, unit = length_unit(np.concatenate([np.ravel(y) for _, y in curves.values()])
                                  if curves else [])
        ylabel = f"{ylabel[:-3]}({unit})"
    for label, (x, y) in curves.items():
        ax.plot(x, scale * np.asarray(y, float), label=str(label), lw=1.5)
    for i, (x, colour) in enumerate(marks or []):
        ax.axvline(x, color=colour, lw=1, label="iteration limit" if i == 0 else None)
    ax.set_xlabel(xlabel)
    if xlabel in ("generation", "growth iterations"):
        _integer_ticks(ax)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


EXTRA_PLOTS = {"materials": plot_materials}
"""The plots a scheme may name in `Scheme.plots.extra`, each `plot(rows, path)`, written to
`<name>.png`."""
