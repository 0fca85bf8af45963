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
import time
from pathlib import Path

import jax
import numpy as np

from experiments import outputs
from experiments.calibration import slow_test_config
from experiments.statistics import bootstrap_interval
from softjax import mesh as meshlib
from softjax.coevo import SCHEMES, gait_muscle

__all__ = ["DRAWS", "EDGES", "OPPOSED_DEGREES", "OPPOSED_RADIUS", "RANDOM_LAYOUTS", "active",
           "evolve", "main", "muscles_text", "one_sided_p", "opposed_pairs", "plot",
           "random_layouts", "report", "sim_summary"]

RANDOM_LAYOUTS = 2000
DRAWS = 20_000


def active(pairs) -> np.ndarray:
    """The muscles whose two ends differ, `[M', 2]`."""
    pairs = np.asarray(pairs)
    return pairs[pairs[:, 0] != pairs[:, 1]]


def random_layouts(body, count: int = RANDOM_LAYOUTS, seed: int = 2) -> list[np.ndarray]:
    """`count` layouts of 10 muscles between uniformly random surface vertices (the "random"
    initial attachments of the scheme), inactive muscles left out."""
    surface = np.asarray(body.surface)
    rng = np.random.default_rng(seed)
    picks = surface[rng.integers(0, len(surface), size=(count, gait_muscle.NUM_MUSCLES, 2))]
    return [active(p) for p in picks]


def one_sided_p(evolved, random, draws: int = DRAWS, seed: int = 3,
                greater: bool = False) -> float:
    """The share of means of `len(evolved)` values drawn from `random` that are at or below
    the mean of `evolved` (small: evolved layouts are more symmetric than chance), or at or
    above it with `greater`."""
    evolved, random = np.asarray(evolved, float), np.asarray(random, float)
    rng = np.random.default_rng(seed)
    means = random[rng.integers(0, random.size, size=(draws, evolved.size))].mean(axis=1)
    if greater:
        return float(np.mean(means >= evolved.mean()))
    return float(np.mean(means <= evolved.mean()))


OPPOSED_RADIUS = 0.025  # m: ends this close act on the same place (one edge of the low mesh)
OPPOSED_DEGREES = 120.0


def opposed_pairs(vertices, pairs, radius: float = OPPOSED_RADIUS,
                  degrees: float = OPPOSED_DEGREES) -> int:
    """How many pairs of muscles act in opposition: an end of each within `radius` of the
    other's, and their other ends more than `degrees` apart seen from there (a place pulled
    two opposite ways, as the paper's leg pulled forward and back)."""
    x, pairs = np.asarray(vertices, float), np.asarray(pairs)
    count = 0
    for i in range(len(pairs)):
        for j in range(i + 1, len(pairs)):
            found = False
            for a in range(2):
                for b in range(2):
                    p, q = x[pairs[i, a]], x[pairs[j, b]]
                    if np.linalg.norm(p - q) > radius:
                        continue
                    centre = (p + q) / 2
                    u, v = x[pairs[i, 1 - a]] - centre, x[pairs[j, 1 - b]] - centre
                    cos = u @ v / max(np.linalg.norm(u) * np.linalg.norm(v), 1e-12)
                    found |= cos < np.cos(np.radians(degrees))
            count += int(found)
    return count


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
            "sim": sim_summary(config.sim)}


def sim_summary(sim) -> dict:
    """The simulator settings a run's row records (a rerun refuses rows made at others)."""
    return {"substeps": sim.substeps, "muscle_model": sim.muscle_model,
            "muscle_force": sim.muscle_force, "contraction": sim.contraction,
            "contraction_radius": sim.contraction_radius, "viscosity": sim.viscosity,
            "smooth_wave": sim.smooth_wave}


def muscles_text(sim: dict) -> str:
    """How a row's muscles pulled (rows from before contractile muscles were force muscles)."""
    if sim.get("muscle_model", "force") == "contract":
        return (f"contractile muscles (contraction {sim['contraction']:g} within "
                f"{100 * sim['contraction_radius']:g} cm)")
    return f"force muscles of {sim['muscle_force']:g} N"


EDGES = {True: "smoothed muscle edges", False: "muscles switched instantly",
         None: "muscles switched instantly (rows that do not record their edges)"}


def report(rows: list[dict], random: np.ndarray, hand: float, opposed=None,
           random_opposed=None) -> str:
    e = np.array([r["mirror_error"] for r in rows])
    lo, hi = bootstrap_interval(e)
    sim = rows[0]["sim"]
    lines = [
        "# Gait-Muscle: are evolved attachments bilaterally symmetric?", "",
        f"{len(rows)} seeds of the slow test's run (population 16, 2 x 20 generations, 400 "
        f"steps, low caterpillar; {sim['substeps']} substeps, {muscles_text(sim)}, "
        f"{EDGES[sim.get('smooth_wave')]}, viscosity {sim['viscosity']:g} m²/s). Mirror "
        f"error: 0 = symmetric, in body widths.",
        "", "| seed | mirror error | active muscles | best fitness (mm) |", "|---:|---:|---:|---:|"]
    lines += [f"| {r['seed']} | {r['mirror_error']:.3f} | {r['active_muscles']} | "
              f"{1000 * r['best_fitness']:.2f} |" for r in rows]
    lines += ["", f"Evolved: mean {e.mean():.3f} [95 % CI {lo:.3f}, {hi:.3f}], sd "
                  f"{e.std(ddof=1) if e.size > 1 else 0:.3f}. Random layouts "
                  f"({random.size}): {random.mean():.3f} ± {random.std():.3f}. Hand-placed: "
                  f"{hand:.3f}. One-sided p (evolved mean at or below that of {e.size} random "
                  f"layouts): {one_sided_p(e, random):.3f}."]
    if opposed is not None:
        o, ro = np.asarray(opposed, float), np.asarray(random_opposed, float)
        lines += ["", f"Opposed pairs (ends within {100 * OPPOSED_RADIUS:g} cm, other ends more "
                      f"than {OPPOSED_DEGREES:g} degrees apart): evolved "
                      f"{', '.join(str(int(k)) for k in o)} (mean {o.mean():.2f}); random "
                      f"layouts {ro.mean():.2f} ± {ro.std():.2f}; one-sided p (evolved mean at "
                      f"or above that of {o.size} random layouts): "
                      f"{one_sided_p(o, ro, greater=True):.3f}."]
    return "\n".join(lines) + "\n"


def plot(rows, random, path) -> None:
    plt = outputs.pyplot()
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
    sim = sim_summary(gait_muscle.Config().sim)
    rows = outputs.seed_rows(
        args.out / "runs.jsonl", args.seeds, evolve, lambda row: row.get("sim") == sim,
        f"gait_muscle's own ({sim})",
        lambda row: {k: row[k] for k in ("seed", "mirror_error", "best_fitness")})
    body = gait_muscle.body("low")
    layouts = random_layouts(body)
    random = np.array([meshlib.mirror_pairs_error(body.mesh, p) for p in layouts])
    hand = meshlib.mirror_pairs_error(body.mesh, np.asarray(body.initial))
    x = np.asarray(body.mesh.vertices)
    opposed = [opposed_pairs(x, r["pairs"]) for r in rows]
    random_opposed = [opposed_pairs(x, p) for p in layouts]
    text = report(rows, random, hand, opposed, random_opposed)
    outputs.write_text(args.out / "symmetry.md", text)
    plot(rows, random, args.out / "symmetry.png")
    print(text)


if __name__ == "__main__":
    main()
