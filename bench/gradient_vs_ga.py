"""Gradients vs GA on gait-material, and the memory of a checkpointed 8000-step gradient.

Not a test: run it by hand; it rewrites the "## Gradients" section of RESULTS.md (leaving the
other sections alone) from this run and the parts stored by earlier runs, and
`--part compare` writes docs/gradient_vs_ga.png.

    python bench/gradient_vs_ga.py                 # the three curves (default; ~5 min)
    python bench/gradient_vs_ga.py --part memory   # peak RSS, one process per case (~20 min)
    python bench/gradient_vs_ga.py --part growth   # gradient norm against horizon (~5 min)
    python bench/gradient_vs_ga.py --part report   # rewrite the section from stored parts

Compare: on the low-resolution caterpillar with its 8 fixed muscles, a short horizon and the
sigmoid-smoothed square wave (so that all three optimise the same objective, the horizontal
distance of `softjax.coevo.fitness.distance`), three optimisers get the same wall-clock
budget, each after a warm-up that compiles everything it will call:

* GA: `softjax.coevo.SCHEMES["gait_material"]` (two co-evolving populations);
* GA + gradients: the same GA with `refine="gradient"`: every `refine_every` generations
  the elites of both populations take a few Adam steps (`gradient.refine_elites`, each
  against the reference it is evaluated with) and rejoin the population beside the
  unchanged elites (see `softjax.coevo.gait_material`);
* gradients: `gradient.refine` from the best-guess gait and material, in calls of `chunk`
  steps (Adam restarts at each call, from the best iterate so far).

Fitness is the best distance found so far, as evaluated by the optimiser itself (the GA's
evaluations, and for GA + gradients also the refinement's rollouts of its refined elites;
refine's history for gradients). The x axis is wall seconds on whatever machine runs it: on
a shared machine the curves are as noisy as its load, which the report records.

Memory: each measurement runs in a fresh subprocess and reports its peak resident set size
(`resource.getrusage(RUSAGE_SELF).ru_maxrss`, which includes the Python process, JAX and the
compiler): a forward 8000-step rollout of caterpillar("med"); the gradient of the distance
of an 8000-step rollout, checkpointed; and plain (not checkpointed) gradients at shorter
horizons, to show the growth that checkpointing removes.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import pathlib
import platform
import re
import resource
import subprocess
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "RESULTS.md"
PLOT = ROOT / "docs" / "gradient_vs_ga.png"
STASH = pathlib.Path("/tmp/softjax_gradient_vs_ga.json")
SECTION = "## Gradients"
OLD_SECTIONS = ("## Gradients vs GA",)


# ------------------------------------------------------------------ machine
def machine() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        model = re.search(r"Model name:\s*(.+)", out).group(1).strip()
    except (OSError, subprocess.CalledProcessError, AttributeError):
        model = platform.processor() or "unknown CPU"
    return f"{model}, {os.cpu_count()} cores visible (shared)"


# ------------------------------------------------------------------ memory
# (kind, resolution, steps, checkpoint_every, window): window is "sum" mode when set
MEMORY_CASES = (("forward", "med", 8000, None, None), ("grad", "med", 8000, 100, None),
                ("grad", "med", 8000, 100, 100), ("grad", "med", 500, None, None),
                ("grad", "med", 1000, None, None))
# gradient norm against horizon, one process per mesh: exact at each horizon, and windowed
# at the longest
GROWTH_STEPS = {"low": (400,), "med": (50, 100, 200, 300)}
GROWTH_WINDOW = 50


def _robot(resolution: str):
    import jax.numpy as jnp

    from softjax import gait as gaitlib
    from softjax import mesh as meshlib
    from softjax import physics

    mesh = meshlib.place_on_ground(meshlib.caterpillar(resolution))
    pairs = jnp.asarray(meshlib.gait_material_muscles(mesh))
    gait = gaitlib.peristaltic(mesh, pairs)
    material = physics.Material.best_guess().as_array() * 0.999  # off the clip at s = 1
    return mesh, pairs, gait, material


def _value_and_grad(mesh, pairs, num_steps, checkpoint_every=None, window=None):
    import jax

    from softjax import compiler, gradient

    def f(g, m):
        return gradient.distance(g, m, mesh, pairs, num_steps, checkpoint_every=checkpoint_every,
                                 window=window, window_mode="sum")[0]

    return compiler.jit(jax.value_and_grad(f, (0, 1)))


def _norm(grads):
    return float(np.sqrt(sum(np.sum(np.asarray(g, np.float64) ** 2) for g in grads)))


def _memory_child(kind, resolution, num_steps, checkpoint_every, window):
    """Run one measurement in this (fresh) process; print a JSON line."""

    from softjax import compiler, gradient

    mesh, pairs, gait, material = _robot(resolution)
    start = time.perf_counter()
    if kind == "forward":
        f = compiler.jit(lambda g, m: gradient.distance(g, m, mesh, pairs, num_steps)[0])
        value, grad_norm = float(f(gait, material)), float("nan")
    else:
        value, grads = _value_and_grad(mesh, pairs, num_steps, checkpoint_every,
                                       window)(gait, material)
        value, grad_norm = float(value), _norm(grads)
    wall = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    print(json.dumps(dict(kind=kind, resolution=resolution, num_steps=num_steps,
                          checkpoint_every=checkpoint_every, window=window, peak_rss_mb=peak,
                          wall_s=wall, value=value, grad_norm=grad_norm,
                          num_tets=int(mesh.tets.shape[0]))))


def _growth_child(resolution):
    mesh, pairs, gait, material = _robot(resolution)
    rows = []
    horizons = GROWTH_STEPS[resolution]
    for steps in horizons:
        for window in (None, GROWTH_WINDOW) if steps == horizons[-1] else (None,):
            value, grads = _value_and_grad(mesh, pairs, steps, None, window)(gait, material)
            rows.append(dict(resolution=resolution, num_steps=steps, window=window,
                             value=float(value), grad_norm=_norm(grads)))
    print(json.dumps(rows))


def _child(args: list[str]):
    cmd = [sys.executable, __file__, "--child", *map(str, args)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(("{", "["))]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"child {args} failed:\n{proc.stderr[-3000:]}")
    print(lines[-1], flush=True)
    return json.loads(lines[-1])


def measure_memory(saved: list[dict] | None = None) -> list[dict]:
    """Every case of `MEMORY_CASES`, each in a fresh process (reusing `saved` rows)."""
    key = lambda r: (r["kind"], r["resolution"], r["num_steps"], r["checkpoint_every"],
                     r.get("window"))
    done = {key(r): r for r in saved or []}
    return [done[case] if case in done else _child(["memory", *case])
            for case in MEMORY_CASES]


def measure_growth() -> list[dict]:
    return [row for res in ("low", "med") for row in _child(["growth", res])]


# ------------------------------------------------------------------ compare
@dataclasses.dataclass(frozen=True)
class Settings:
    """The compared runs (see the module docstring)."""

    resolution: str = "low"
    num_steps: int = 200
    budget_s: float = 60.0  # wall seconds per optimiser, after its warm-up
    population: int = 8  # gaits, and as many materials
    swap_every: int = 1  # the tests' smoke setting: each population climbs every generation
    refine_every: int = 5  # GA + gradients: generations between refinements
    refine_elites: int = 2  # elites refined per population
    refine_steps: int = 3  # Adam steps per refinement
    learning_rate: float = 0.1  # Adam, logit space (all gradient runs)
    chunk: int = 5  # gradients alone: Adam steps per refine call
    seed: int = 0


def _config(settings: Settings, hybrid: bool):
    from softjax import physics
    from softjax.coevo import gait_material

    return gait_material.Config(
        population=settings.population, generations=10**6, swap_every=settings.swap_every,
        steps=settings.num_steps, end_resolution=settings.resolution,
        refine="gradient" if hybrid else "none", refine_every=settings.refine_every,
        refine_elites=settings.refine_elites, refine_steps=settings.refine_steps,
        refine_learning_rate=settings.learning_rate, sim=physics.SimConfig(smooth_wave=True))


def run_ga(settings: Settings, hybrid: bool) -> dict:
    """The gait-material GA for `budget_s` wall seconds (with `refine="gradient"` if `hybrid`)."""
    import jax

    from softjax.coevo import SCHEMES

    scheme, config = SCHEMES["gait_material"], _config(settings, hybrid)
    key = jax.random.key(settings.seed)
    # warm-up: compile the generation (and the refinement) on a throwaway run; the mesh never
    # changes, so nothing compiles again
    warm = scheme.init(key, config)
    for _ in range(settings.refine_every if hybrid else 1):
        warm, _ = scheme.run_generation(warm, config)
    jax.block_until_ready(warm)
    state = scheme.init(key, config)
    times, best, so_far, gains = [], [], -np.inf, []
    load = os.getloadavg()[0]
    start = time.perf_counter()
    while time.perf_counter() - start < settings.budget_s:
        state, metrics = scheme.run_generation(state, config)
        metrics = jax.device_get(metrics)
        so_far = max(so_far, float(metrics["best"]))
        if hybrid and bool(metrics["refined"]):
            # a refined elite is a robot evaluated (by its last rollout in the refinement)
            so_far = max(so_far, float(np.max(metrics["refine_best"])))
            gains += list(zip(map(float, metrics["refine_start"]),
                              map(float, metrics["refine_best"]), strict=True))
        times.append(time.perf_counter() - start)
        best.append(so_far)
    rollouts = int(state.evaluations)
    name = "GA + gradients" if hybrid else "GA"
    print(f"{name}: {int(state.generation)} generations, best {so_far:.4f} m", flush=True)
    return dict(times=times, best=best, generations=int(state.generation),
                evaluations=rollouts, gains=gains, load=[load, os.getloadavg()[0]],
                refinements=len(gains) // (2 * settings.refine_elites) if hybrid else 0,
                final=scheme.best(state, config))


def run_gradient(settings: Settings) -> dict:
    """`gradient.refine` from the best-guess gait and material for `budget_s` wall seconds."""
    import jax

    from softjax import gait as gaitlib
    from softjax import gradient, physics
    from softjax import mesh as meshlib
    from softjax.coevo import gait_material

    config = _config(settings, hybrid=False)
    mesh = gait_material.body(settings.resolution)
    pairs = jax.numpy.asarray(meshlib.gait_material_muscles(mesh), jax.numpy.int32)
    gait = gaitlib.peristaltic(mesh, pairs)
    material = physics.Material.best_guess().as_array()
    bounds = gait_material._bounds(config)

    def run(g, m):
        return gradient.refine(g, m, mesh, pairs, settings.num_steps, steps=settings.chunk,
                               learning_rate=settings.learning_rate, checkpoint_every=None,
                               config=config.sim, bounds=bounds, objective=config.fitness)

    jax.block_until_ready(run(gait, material))  # warm-up: compile
    times, best, so_far, steps = [], [], -np.inf, 0
    load = os.getloadavg()[0]
    start = time.perf_counter()
    while time.perf_counter() - start < settings.budget_s:
        before = time.perf_counter() - start
        gait, material, history = jax.block_until_ready(run(gait, material))
        spent = time.perf_counter() - start - before
        d = np.asarray(history["distance"])
        # iterate i of a chunk is known after i + 1 of its chunk + 1 rollouts
        for i, value in enumerate(d):
            so_far = max(so_far, float(value))
            times.append(before + spent * (i + 1) / len(d))
            best.append(so_far)
        steps += settings.chunk
        if steps == settings.chunk:
            start_value = float(d[0])
    print(f"gradients: {steps} steps, best {so_far:.4f} m", flush=True)
    return dict(times=times, best=best, gradient_steps=steps, start=start_value,
                load=[load, os.getloadavg()[0]],
                final=dict(gait=np.asarray(gait).tolist(),
                           material=dict(zip(physics.MATERIAL_BOUNDS,
                                             map(float, np.asarray(material)), strict=True))))


def _at(curve: dict, t: float) -> float:
    times, best = np.asarray(curve["times"]), np.asarray(curve["best"])
    done = times <= t
    return float(best[done].max()) if done.any() else float("nan")


def plot(curves: dict, settings: dict):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    PLOT.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for name, curve in curves.items():
        ax.step(curve["times"], np.asarray(curve["best"]) * 100, where="post", label=name)
    ax.set_xlabel("wall seconds (after compilation; shared, loaded 2-core machine)")
    ax.set_ylabel("best distance so far (cm)")
    ax.set_title(f"gait-material, {settings['resolution']} caterpillar, "
                 f"{settings['num_steps']} steps, smoothed wave")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(PLOT, dpi=120)


# ------------------------------------------------------------------ report
def _when(date) -> str:
    return f"measured {date}" if date else "measured by an earlier run, date not stored"


def _memory_lines(rows: list[dict], date=None) -> list[str]:
    lines = [f"Memory ({_when(date)}): peak RSS of one fresh process (Python, JAX and XLA "
             "compilation included), "
             f"caterpillar(\"med\") ({rows[0]['num_tets']} tets), 8 muscles, best-guess gait "
             "and material, float32:", "",
             "| what | steps | checkpoint_every | window (sum) | peak RSS (MB) | wall (s) | "
             "gradient norm |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        grad = r["kind"] != "forward"
        what = "value and gradient" if grad else "forward only"
        every = (r["checkpoint_every"] or "none") if grad else "-"
        window = (r.get("window") or "none") if grad else "-"
        norm = f"{r['grad_norm']:.3g}" if grad else "-"
        lines.append(f"| {what} | {r['num_steps']} | {every} | {window} | "
                     f"{r['peak_rss_mb']:.0f} | {r['wall_s']:.0f} | {norm} |")
    return lines


def _growth_lines(rows: list[dict], date=None) -> list[str]:
    lines = [f"Gradient growth ({_when(date)}): gradient norm (all 28 parameters, raw units) "
             "against horizon, best-guess robot, "
             f"exact and with window_mode=\"sum\", window={GROWTH_WINDOW}:", "",
             "| mesh | steps | distance (m) | exact | windowed |", "|---|---|---|---|---|"]
    for res in dict.fromkeys(r["resolution"] for r in rows):
        for steps in dict.fromkeys(r["num_steps"] for r in rows if r["resolution"] == res):
            pick = {r["window"]: r for r in rows
                    if r["resolution"] == res and r["num_steps"] == steps}
            windowed = f"{pick[GROWTH_WINDOW]['grad_norm']:.3g}" if GROWTH_WINDOW in pick else "-"
            lines.append(f"| {res} | {steps} | {pick[None]['value']:.4f} | "
                         f"{pick[None]['grad_norm']:.3g} | {windowed} |")
    return lines


def _compare_lines(run: dict) -> list[str]:
    s, curves = run["settings"], run["curves"]
    lines = [f"Compare ({run['date']}, `--part compare`): {s['resolution']} caterpillar, "
             f"{s['num_steps']} steps, {s['budget_s']:.0f} s of wall time per optimiser after "
             f"a warm-up that compiles everything it calls; GA population {s['population']} "
             f"gaits + {s['population']} materials, swap every {s['swap_every']}, seed "
             f"{s['seed']}; GA + gradients: the same GA with `refine=\"gradient\"`, the "
             f"{s['refine_elites']} elites of each population take {s['refine_steps']} Adam "
             f"steps every {s['refine_every']} generations; gradients alone: "
             f"`gradient.refine` from the best-guess gait and material in calls of "
             f"{s['chunk']} Adam steps (Adam restarts at each call, from the best iterate); "
             f"learning rate {s['learning_rate']} in logit space, exact gradients (no "
             "window). All three optimise one objective, the distance with the smoothed wave "
             "(`SimConfig(smooth_wave=True)`, edges 2 steps wide), and the GA's fitness is "
             "measured with it too. Best so far as the optimiser itself evaluated it. Load "
             "average (1 min) at the start and end of each curve shows how shared the two "
             "cores were.", "",
             "| optimiser | best at 25 % of budget (cm) | at 50 % | at 100 % | work done | "
             "load |", "|---|---|---|---|---|---|"]
    budget = s["budget_s"]
    for name, c in curves.items():
        if "gradient_steps" in c:
            work = (f"{c['gradient_steps']} gradient steps (start: {100 * c['start']:.2f} "
                    "cm)")
        else:
            work = f"{c['generations']} generations, {c['evaluations']} GA rollouts"
            if c["refinements"]:
                work += (f", {c['refinements']} refinements "
                         f"({c['refinements'] * 2 * s['refine_elites'] * (s['refine_steps'] + 1)}"
                         " value-and-gradient rollouts)")
        cells = " | ".join(f"{100 * _at(c, f * budget):.2f}" for f in (0.25, 0.5, 1.0))
        load = "{:.1f} / {:.1f}".format(*c["load"])
        lines.append(f"| {name} | {cells} | {work} | {load} |")
    ga, hybrid = curves.get("GA"), curves.get("GA + gradients")
    if ga and hybrid:
        n = min(hybrid["generations"], ga["generations"])
        dt = np.diff(np.concatenate([[0.0], hybrid["times"]]))
        refined = (np.arange(len(dt)) + 1) % s["refine_every"] == 0
        lines += ["", f"Per generation instead of per second: after {n} generations the GA "
                  f"alone had {100 * ga['best'][n - 1]:.2f} cm, GA + gradients "
                  f"{100 * hybrid['best'][n - 1]:.2f} cm. A generation took "
                  f"{np.median(dt[~refined]):.1f} s of wall time (median), a generation with "
                  f"its refinement {np.median(dt[refined]):.1f} s."]
    gains = hybrid.get("gains", []) if hybrid else []
    if gains:
        ratio = np.array([b / a for a, b in gains if a > 0])
        lines += ["", f"Refined elites in GA + gradients: {len(gains)}; improved (smoothed "
                  f"fitness, best iterate / start) {int(np.sum(ratio > 1.0001))}; ratio median "
                  f"{np.median(ratio):.3f}, max {np.max(ratio):.3f}."]
    return lines + ["", f"![fitness against wall time]({PLOT.relative_to(ROOT)})"]


def write_section(body: list[str]):
    """Replace this bench's section of RESULTS.md (and the one it wrote under its old title),
    leaving every other section as it is."""
    text = RESULTS.read_text() if RESULTS.exists() else "# Results\n"
    section = SECTION + "\n" + "\n".join(body).rstrip() + "\n"
    for title in OLD_SECTIONS:
        old = re.compile(rf"^{re.escape(title)}\n.*?(?=^## |\Z)", re.S | re.M)
        text = old.sub("", text)
    pattern = re.compile(rf"^{re.escape(SECTION)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(text):
        text = pattern.sub(lambda _: section + "\n", text).rstrip() + "\n"
    else:
        text = text.rstrip() + "\n\n" + section
    RESULTS.write_text(text)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("compare", "memory", "growth", "report"),
                        default="compare",
                        help="what to measure (report: rewrite the section from the stash)")
    parser.add_argument("--budget", type=float, default=Settings.budget_s,
                        help="wall seconds per optimiser")
    parser.add_argument("--remeasure", action="store_true",
                        help="rerun memory cases already stored from an earlier run")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        none_or_int = lambda v: None if v == "None" else int(v)
        if args.child[0] == "memory":
            kind, res, steps, every, window = args.child[1:]
            _memory_child(kind, res, int(steps), none_or_int(every), none_or_int(window))
        else:
            _growth_child(args.child[1])
        return

    settings = Settings(budget_s=args.budget)
    today = datetime.date.today().isoformat()
    # results of earlier parts, so that one part can be rerun alone
    saved = json.loads(STASH.read_text()) if STASH.exists() else {}
    if args.part == "memory":
        saved["memory"] = measure_memory(None if args.remeasure else saved.get("memory"))
        saved["memory_date"] = today
    if args.part == "growth":
        saved["growth"] = measure_growth()
        saved["growth_date"] = today
    if args.part == "compare":
        curves = {"GA": run_ga(settings, hybrid=False),
                  "GA + gradients": run_ga(settings, hybrid=True),
                  "gradients": run_gradient(settings)}
        saved["compare"] = dict(settings=dataclasses.asdict(settings), curves=curves,
                                date=today, machine=machine())
        plot(curves, saved["compare"]["settings"])
    STASH.write_text(json.dumps(saved))

    body = ["`python bench/gradient_vs_ga.py` (the module docstring says what each part "
            "measures); machine: " + saved.get("compare", {}).get("machine", machine()) + ".",
            ""]
    if "compare" in saved:
        body += _compare_lines(saved["compare"]) + [""]
    body += NOTES + [""]
    if "memory" in saved:
        body += _memory_lines(saved["memory"], saved.get("memory_date")) + [""]
    if "growth" in saved:
        body += _growth_lines(saved["growth"], saved.get("growth_date")) + [""]
    write_section(body)
    print(SECTION + "\n" + "\n".join(body))


# What the numbers say: written by hand from the recorded run; rerunning replaces the numbers
# above but not this text, so reread it against them.
NOTES: list[str] = [
    "What the compare run of 2026-12-14 says (one seed, 60 s per optimiser, load 6-7.5 on two "
    "cores: its wall times are good to some tens of per cent, its ordering by far more):",
    "",
    "* At equal wall time the GA alone wins: 26.2 cm against 15.9 cm for GA + gradients and "
    "0.39 cm for gradients alone.",
    "* The gradient steps do help what they touch: per generation GA + gradients is ahead "
    "(17.5 against 15.3 cm after 10 generations) and 6 of the 8 refined elites improved, by "
    "3 % (median) to 12 % in 3 Adam steps. But a refinement (16 value-and-gradient rollouts "
    "of 4 bodies) cost about 22 s, the time of some 11 GA generations (176 forward rollouts "
    "of a 16-body batch): here one value-and-gradient rollout in a batch of 4 costs about "
    "ten forward rollouts in the GA's batch of 16, and on a rugged 28-parameter problem the "
    "GA's sampling spends that CPU better. Rarer or smaller refinements were not tried; "
    "they would cost less and also help less.",
    "* Gradients alone climb steadily (0.06 to 0.39 cm, 6.5 times, in 35 steps) but from a "
    "best-guess gait (period 60 steps, a tail-to-head wave) and stiff material that barely "
    "move in 200 steps, and stay near them (periods 44-87 at the end). The GA's best is far "
    "away: periods of 137-195 steps on 6 of 8 muscles, phases up to 189, and a soft, "
    "undamped material (volume 0.22, stretching 0.35, friction 0.91, damping 0.002). With "
    "periods close to the 200-step horizon each muscle fires about once, so on this short "
    "problem the GA finds a lurch rather than a gait; longer horizons are where gaits, and "
    "perhaps gradients, would be tested (not run: this bench is kept to a few minutes).",
    "* Memory (table below, from the first run of this bench, not rerun since: each 8000-step "
    "case takes about ten minutes here): checkpointed every 100 steps, the 8000-step gradient "
    "of caterpillar(\"med\") peaks at 1.14 GB, within issue 7's 4 GB, where a plain gradient "
    "needs 3.9 GB at only 1000 steps. The exact 8000-step gradient is NaN (it overflows: the "
    "growth table shows the norm multiplying by about a thousand per 100 steps on med), the "
    "windowed one (100-step windows) is finite: long horizons need `window`.",
]


if __name__ == "__main__":
    main()
