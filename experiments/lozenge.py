"""Does evolution move the lozenge sideways? The paper's Fig. 1, over seeds.

    python -m experiments.lozenge --seeds 0 1 2 3 4 --out outputs/lozenge

Rieffel et al. (2014, Fig. 1): a small lozenge-shaped robot with a fixed body and fixed
muscles, its firing patterns evolved for locomotion, moved sideways ("side-winding") rather
than along its long axis as expected. Here each seed evolves firing patterns alone on the
lozenge: the gait population of a Gait-Material run (`gait_material.Config(shape="lozenge")`,
the quick preset's sizes: 12 gaits, 20 generations, 600 steps, the low mesh, the scheme's
own simulator settings) whose references are never swapped, so every gait is scored with the
best-guess material, and the run's best is the best evolved gait (never the hand-made
reference gait that Gait-Material's other population is scored with). The 8 fixed muscles
run front to back along the lozenge's flanks, so a crawl along the long axis is what the
layout was made for; the tail-to-head wave (`gait.peristaltic`) is that crawl.

Direction: the angle of the centroid's net horizontal displacement from the long axis (x),
0 to 90 degrees, sideways past 45 (`softjax.gait.motion`). The run's best
gait (the gait population's best over its generations) is replayed alone at 1x and 4x the
substeps (its direction must hold at 4x to count).

The null: `RANDOM_GAITS` gaits drawn from the GA's initial distribution at the best-guess
material, those that move at least `MOVED` (a direction needs a displacement). The test is
one-sided: the binomial probability of at least as many sideways bests as found if each
seed were sideways with the random gaits' share; and the share of means of n random angles
(n seeds) at or above the evolved mean. One line of JSON per seed goes to `OUT/runs.jsonl`
(a rerun skips seeds already there, so a killed run resumes); `OUT/lozenge.md` is rewritten
from all of them.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from experiments import outputs, robots
from experiments.calibration import at_substeps
from experiments.symmetry import one_sided_p, sim_summary
from softjax import gait as gaitlib
from softjax import mesh as meshlib
from softjax import physics
from softjax.coevo import fitness as fitnesslib
from softjax.coevo import gait_material, schemes

__all__ = ["FINER", "GENERATIONS", "MOVED", "RANDOM_GAITS", "binomial_tail", "config",
           "evolve", "main", "random_gaits", "report"]

RANDOM_GAITS = 64
MOVED = 0.01  # m: a displacement shorter than this has no direction worth counting
FINER = 4
GENERATIONS = 20


def config() -> gait_material.Config:
    """The lozenge run: Gait-Material at the quick preset's sizes on the lozenge, its
    references never swapped (the gaits are scored with the best-guess material)."""
    return gait_material.Config(population=12, generations=GENERATIONS,
                                swap_every=GENERATIONS + 1, steps=600, shape="lozenge")


def _motion(robot) -> dict:
    centroid = np.asarray(robots.rollout(robot)[0].centroid, float)
    dx, dy = centroid[-1, :2] - centroid[0, :2]
    motion = gaitlib.motion(centroid)
    return {"distance": motion["distance"], "dx": float(dx), "dy": float(dy),
            "angle": motion["angle"],
            "kind": fitnesslib.locomotion(centroid, robot.sim.dt)["kind"]}


def evolve(seed: int, cfg: gait_material.Config | None = None) -> dict:
    """One seed's run: its best evolved gait's motion at 1x and `FINER`x the substeps."""
    cfg = config() if cfg is None else cfg
    if cfg.swap_every <= cfg.generations:
        raise ValueError(f"swap_every={cfg.swap_every} must exceed generations="
                         f"{cfg.generations}: the gaits are scored with the best-guess material")
    start = time.perf_counter()
    generation = gait_material.make_generation(cfg)
    state = gait_material.init(jax.random.key(seed), cfg)
    best = None
    for _ in range(cfg.generations):
        state, _ = generation(state)
        candidate = gait_material.best_gait(state, cfg)
        if best is None or candidate["fitness"] > best["fitness"]:
            best = candidate
    wall = time.perf_counter() - start
    robot = gait_material.robot(best, cfg)
    one = _motion(robot)
    finer = _motion(at_substeps(robot, FINER * cfg.sim.substeps))
    return {"seed": seed, "fitness": best["fitness"], "generation": best["generation"],
            **one, "finer": finer, "gait_table": best["gait"],
            "wall_seconds": wall, "sim": sim_summary(cfg.sim)}


def random_gaits(cfg: gait_material.Config, count: int = RANDOM_GAITS, seed: int = 7) -> dict:
    """`count` gaits from the GA's initial distribution at the best-guess material, and the
    reference gait, on the lozenge: their distances and angles."""
    mesh = gait_material.body(cfg.schedule.stages[0], cfg.shape)
    pairs = jnp.asarray(meshlib.gait_material_muscles(mesh), jnp.int32)
    lower, upper = gaitlib.bounds(gait_material.NUM_MUSCLES, cfg.period_min, cfg.period_max,
                                  cfg.duty_min, cfg.duty_max)
    gaits = gaitlib.uniform(jax.random.key(seed), count, lower, upper)
    gaits = jnp.concatenate([gaits, gaitlib.peristaltic(mesh, pairs)[None]])
    materials = jnp.broadcast_to(physics.Material.best_guess().as_array(),
                                 (count + 1, len(physics.MATERIAL_BOUNDS)))
    centroid, failed = schemes.simulate_gaits(
        mesh, jnp.broadcast_to(pairs, (count + 1,) + pairs.shape), gaits, materials,
        cfg.steps, cfg.sim)
    motions = [gaitlib.motion(c) for c in np.asarray(centroid, float)]
    return {"distance": [m["distance"] for m in motions[:-1]],
            "angle": [m["angle"] for m in motions[:-1]],
            "failed": np.asarray(failed)[:-1].tolist(),
            "reference": {k: motions[-1][k] for k in ("distance", "angle")}}


def binomial_tail(k: int, n: int, p: float) -> float:
    """P(X >= k) for X ~ Binomial(n, p)."""
    return float(sum(math.comb(n, j) * p ** j * (1 - p) ** (n - j) for j in range(k, n + 1)))


def report(rows: list[dict], null: dict) -> str:
    sim = rows[0]["sim"]
    angles = np.array([a for d, a, f in zip(null["distance"], null["angle"], null["failed"],
                                            strict=True) if d >= MOVED and not f])
    if angles.size == 0:
        raise ValueError(f"no random gait moved {MOVED} m or more: no null direction to "
                         f"compare with (a longer horizon is needed)")
    share = float(np.mean(angles > gaitlib.SIDEWAYS))
    evolved = np.array([r["angle"] for r in rows])
    held = [r for r in rows if (r["angle"] > gaitlib.SIDEWAYS)
            == (r["finer"]["angle"] > gaitlib.SIDEWAYS)]
    k = int(np.sum(evolved > gaitlib.SIDEWAYS))
    ref = null["reference"]
    lines = [
        "# The lozenge: does evolution prefer sideways motion?", "",
        f"{len(rows)} seeds of gaits evolved on the low lozenge at the best-guess material (12 "
        f"gaits, {GENERATIONS} generations, 600 steps; {sim['substeps']} substeps, "
        f"{sim['muscle_model']} muscles, viscosity {sim['viscosity']:g} m²/s). Angle: of the "
        f"net displacement from the long axis (0 along it, 90 sideways).", "",
        "| seed | best, cm | generation | angle, degrees | at 4x: cm / degrees | kind |",
        "|---:|---:|---:|---:|---|---|"]
    for r in rows:
        f = r["finer"]
        lines.append(f"| {r['seed']} | {100 * r['distance']:.1f} | {r['generation']} | "
                     f"{r['angle']:.0f} | {100 * f['distance']:.1f} / {f['angle']:.0f} | "
                     f"{r['kind']} |")
    lines += [
        "", f"Sideways (angle > {gaitlib.SIDEWAYS:g}): {k} of {len(rows)} bests; the side "
            f"holds at 4x the substeps for {len(held)} of {len(rows)}. Random gaits that move "
            f"at least {100 * MOVED:g} cm ({angles.size} of {len(null['angle'])}): "
            f"{100 * share:.0f} % sideways, angle {angles.mean():.0f} ± {angles.std():.0f}. "
            f"Reference wave: {100 * ref['distance']:.1f} cm at {ref['angle']:.0f} degrees.",
        f"One-sided p (at least {k} sideways if each best were sideways with the random "
        f"share): {binomial_tail(k, len(rows), share):.3f}; (evolved mean angle "
        f"{evolved.mean():.0f} at or above the mean of {len(rows)} random angles): "
        f"{one_sided_p(evolved, angles, greater=True):.3f}."]
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(5)))
    parser.add_argument("--out", type=Path, default=Path("outputs/lozenge"))
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    cfg = config()
    sim = sim_summary(cfg.sim)
    rows = outputs.seed_rows(args.out / "runs.jsonl", args.seeds, lambda s: evolve(s, cfg),
                             lambda row: row.get("sim") == sim, "gait_material's own",
                             lambda row: {k: row[k] for k in ("seed", "distance", "angle")})
    null_path = args.out / "random.json"
    if null_path.exists():
        null = json.loads(null_path.read_text())
    else:
        null = random_gaits(cfg)
        outputs.write_json(null_path, null)
    text = report(rows, null)
    outputs.write_text(args.out / "lozenge.md", text)
    print(text)


if __name__ == "__main__":
    main()
