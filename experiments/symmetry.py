"""Do evolved Gait-Muscle attachments come out bilaterally symmetric? Evolve several seeds
and compare each evolved layout's mirror error with random layouts'.

    python -m experiments.symmetry --seeds 0 1 2 3 4 5 6 7 --out outputs/symmetry

Each seed is the slow RESULTS test's gait_muscle run (`experiments.calibration`: population
16, 2 x 20 generations, see-saw every 10, 400 steps, the low caterpillar) at the scheme's
own simulator settings. `softjax.mesh.mirror_pairs_error` scores a layout (0: every muscle
has a mirror image across the body's mid-plane; in body widths); muscles whose ends meet
are inactive and left out, as evolution's random layouts do.

The test: if evolution favoured symmetry, the evolved errors would sit below random ones.
The p-value is one-sided, the share of `DRAWS` means of n random layouts (n the number of
seeds, drawn from the same random distribution the first generation starts from) at or
below the evolved mean. One line of JSON per seed goes to `OUT/runs.jsonl` (a rerun skips
the seeds already there, so a killed run resumes); `OUT/symmetry.md` and `OUT/symmetry.png`
are rewritten from all of them.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

from experiments.calibration import slow_test_config
from experiments.stats import bootstrap_interval
from softjax import mesh as meshlib
from softjax.coevo import SCHEMES, gait_muscle

RANDOM_LAYOUTS = 2000
DRAWS = 20_000


def active(pairs) -> np.ndarray:
    """The muscles whose two ends differ, `[M', 2]`."""
    pairs = np.asarray(pairs)
    return pairs[pairs[:, 0] != pairs[:, 1]]


def random_errors(body, count: int = RANDOM_LAYOUTS, seed: int = 2) -> np.ndarray:
    """Mirror errors of `count` layouts of 10 muscles between uniformly random surface
    vertices (the "random" initial attachments of the scheme)."""
    surface = np.asarray(body.surface)
    rng = np.random.default_rng(seed)
    picks = surface[rng.integers(0, len(surface), size=(count, gait_muscle.NUM_MUSCLES, 2))]
    return np.array([meshlib.mirror_pairs_error(body.mesh, active(p)) for p in picks])


def one_sided_p(evolved, random, draws: int = DRAWS, seed: int = 3) -> float:
    """The share of means of `len(evolved)` values drawn from `random` that are at or below
    the mean of `evolved` (small: evolved layouts are more symmetric than chance)."""
    evolved, random = np.asarray(evolved, float), np.asarray(random, float)
    rng = np.random.default_rng(seed)
    means = random[rng.integers(0, random.size, size=(draws, evolved.size))].mean(axis=1)
    return float(np.mean(means <= evolved.mean()))


def evolve(seed: int) -> dict:
    """One seed's run: its best layout's mirror error and fitness."""
    config = slow_test_config("gait_muscle", gait_muscle.Config().sim)
    start = time.perf_counter()
    state, history = SCHEMES["gait_muscle"].run(jax.random.key(seed), config)
    body = gait_muscle.body(config.resolution)
    pairs = active(state.attachment.best)
    return {"seed": seed, "mirror_error": meshlib.mirror_pairs_error(body.mesh, pairs),
            "active_muscles": int(len(pairs)),
            "best_fitness": float(max(m["best"] for m in history)),
            "first_best": float(history[0]["best"]), "pairs": pairs.tolist(),
            "wall_seconds": time.perf_counter() - start,
            "sim": {"substeps": config.sim.substeps, "muscle_force": config.sim.muscle_force,
                    "viscosity": config.sim.viscosity}}


def report(rows: list[dict], random: np.ndarray, hand: float) -> str:
    e = np.array([r["mirror_error"] for r in rows])
    lo, hi = bootstrap_interval(e)
    sim = rows[0]["sim"]
    lines = [
        "# Gait-Muscle: are evolved attachments bilaterally symmetric?", "",
        f"{len(rows)} seeds of the slow test's run (population 16, 2 x 20 generations, 400 "
        f"steps, low caterpillar; {sim['substeps']} substeps, {sim['muscle_force']:g} N, "
        f"viscosity {sim['viscosity']:g} m²/s). Mirror error: 0 = symmetric, in body widths.",
        "", "| seed | mirror error | active muscles | best fitness (mm) |", "|---:|---:|---:|---:|"]
    lines += [f"| {r['seed']} | {r['mirror_error']:.3f} | {r['active_muscles']} | "
              f"{1000 * r['best_fitness']:.2f} |" for r in rows]
    lines += ["", f"Evolved: mean {e.mean():.3f} [95 % CI {lo:.3f}, {hi:.3f}], sd "
                  f"{e.std(ddof=1) if e.size > 1 else 0:.3f}. Random layouts "
                  f"({random.size}): {random.mean():.3f} ± {random.std():.3f}. Hand-placed: "
                  f"{hand:.3f}. One-sided p (evolved mean at or below that of {e.size} random "
                  f"layouts): {one_sided_p(e, random):.3f}."]
    return "\n".join(lines) + "\n"


def plot(rows, random, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.hist(random, bins=40, color="0.75", density=True, label="random layouts")
    for i, r in enumerate(rows):
        ax.axvline(r["mirror_error"], color="C3", lw=1.2, label="evolved (one per seed)"
                   if i == 0 else None)
    ax.set_xlabel("mirror error (body widths; 0 = symmetric)")
    ax.set_ylabel("density")
    ax.legend(frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    parser.add_argument("--out", type=Path, default=Path("outputs/symmetry"))
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    store = args.out / "runs.jsonl"
    done = {}
    if store.exists():
        for line in store.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:  # a line cut by a kill
                continue
            done[row["seed"]] = row
    for seed in args.seeds:
        if seed in done:
            continue
        row = evolve(seed)
        with open(store, "a") as f:
            f.write(json.dumps(row) + "\n")
        done[seed] = row
        print(json.dumps({k: row[k] for k in ("seed", "mirror_error", "best_fitness")}),
              flush=True)
    rows = [done[s] for s in sorted(done)]
    body = gait_muscle.body("low")
    random = random_errors(body)
    hand = meshlib.mirror_pairs_error(body.mesh, np.asarray(body.initial))
    text = report(rows, random, hand)
    (args.out / "symmetry.md").write_text(text)
    plot(rows, random, args.out / "symmetry.png")
    print(text)


if __name__ == "__main__":
    main()
