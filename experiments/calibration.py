"""Is an evolved gait the robot's or the solver's? Evolve under one simulator setting, then
replay the best robot alone at that setting and at 2x and 4x its substeps.

    python -m experiments.calibration --scheme gait_material --settings 8:2.5 16:1.0
    python -m experiments.calibration --scheme developmental --settings 24:1 --seeds 0 1 2

Each setting is `substeps:muscle_force` (developmental bodies have no muscles: the force is
ignored there). The gait schemes' evolution is their slow RESULTS test
(`tests/test_schemes.py`): gait_muscle population 16, 2 x 20 generations, see-saw every 10;
gait_material population 12, 30 generations, swap every 10; 400 steps on the low
caterpillar. developmental's is the app's quick preset (population 8, 8 generations, 6
growth iterations, 64 tets, 800 steps). A setting can be trusted when the evolved distance
survives the finer steps: the fidelity goal is 80 % of it at 4x the substeps (RESULTS.md,
"Which setting gives converged gaits"). One JSON line per setting and seed goes to stdout,
and a markdown table row for each at the end.

Some evolved bodies move chaotically at fine steps: a body of the same shape to a micrometre
travels a different distance (a grown body at 96 substeps: 0.7 to 3.6 cm over five such
copies; at 24 substeps 2.9 to 3.2 cm). One replay per setting then compares two draws, not
two answers. `--ensemble N` also replays N copies of the best, each vertex moved by
`PERTURBATION` (1 um), at each setting, and compares the distributions.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments import robots
from softjax import physics
from softjax.coevo import SCHEMES, developmental, gait_material, gait_muscle

__all__ = ["PERTURBATION", "REPLAY_FACTORS", "SLOW_TEST_RUNS", "at_substeps", "calibrate",
           "ensemble", "ensemble_row", "main", "parse_setting", "perturbed", "slow_test_config",
           "table_row"]

REPLAY_FACTORS = (2, 4)  # replays at these multiples of the setting's substeps
PERTURBATION = 1e-6  # m: the size of the ensemble's changes of the body's vertices


# The slow RESULTS test's run of each scheme, under a given SimConfig.
SLOW_TEST_RUNS = {
    "gait_muscle": lambda sim: gait_muscle.Config(population=16, generations_each=20,
                                                  switch_every=10, steps=400, sim=sim),
    "gait_material": lambda sim: gait_material.Config(population=12, generations=30,
                                                      swap_every=10, steps=400, sim=sim),
    "developmental": lambda sim: developmental.Config(population=8, generations=8,
                                                      iterations=6, max_tets=64, steps=800,
                                                      sim=sim),
}


def slow_test_config(name: str, sim: physics.SimConfig):
    """The slow RESULTS test's run of scheme `name`, under `sim`."""
    if name not in SLOW_TEST_RUNS:
        raise ValueError(f"--scheme must be one of {tuple(SLOW_TEST_RUNS)}, got {name!r}")
    return SLOW_TEST_RUNS[name](sim)


def parse_setting(text: str) -> tuple[int, float]:
    try:
        substeps, force = text.split(":")
        return int(substeps), float(force)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"a setting is substeps:muscle_force (e.g. 16:1.0), got {text!r}") from None


def perturbed(robot: robots.Robot, amplitude: float, seed: int) -> robots.Robot:
    """`robot` with each real vertex of its body moved by a normal draw of `amplitude` m
    per coordinate (a body as made twice: for chaotic motion, whose distance is a
    distribution, not a number)."""
    mesh = robot.mesh
    noise = np.random.default_rng(seed).normal(0.0, amplitude, mesh.vertices.shape)
    noise = noise * np.asarray(mesh.vertex_mask)[:, None]
    return robot._replace(mesh=dataclasses.replace(
        mesh, vertices=mesh.vertices + jnp.asarray(noise, mesh.vertices.dtype)))


def at_substeps(robot: robots.Robot, substeps: int) -> robots.Robot:
    """`robot` at `substeps`, inverted tets not failed (the finer replays count what a body
    does, not whether a tet flattens on the way)."""
    return robot._replace(sim=dataclasses.replace(robot.sim, substeps=substeps,
                                                  fail_on_inversion=False))


def ensemble(robot: robots.Robot, substeps: int, size: int,
             amplitude: float = PERTURBATION) -> list[float]:
    """The distances of `size` perturbed copies of `robot` (`perturbed`, seeds 0..size-1)
    at `substeps` (`at_substeps`)."""
    finer = at_substeps(robot, substeps)
    return [robots.rollout(perturbed(finer, amplitude, k))[1] for k in range(size)]


def calibrate(name: str, substeps: int, force: float, fail_on_inversion: bool | None = None,
              seed: int = 1, viscosity: float | None = None, ensemble_size: int = 0,
              smooth_wave: bool | None = None, muscle_radius: float | None = None) -> dict:
    """Evolve scheme `name` at one setting and replay its best at finer steps;
    `fail_on_inversion`, `viscosity`, `smooth_wave` and `muscle_radius` left None keep the
    scheme's own. With `ensemble_size`, also `ensemble_1x`, `ensemble_2x`, ...: the distances
    of that many perturbed copies of the best at each setting (`ensemble`)."""
    given = dict(fail_on_inversion=fail_on_inversion, viscosity=viscosity,
                 smooth_wave=smooth_wave, muscle_radius=muscle_radius)
    sim = dataclasses.replace(SCHEMES[name].Config().sim, substeps=substeps, muscle_force=force,
                              **{k: v for k, v in given.items() if v is not None})
    config = slow_test_config(name, sim)
    start = time.perf_counter()
    state, history = SCHEMES[name].run(jax.random.key(seed), config)
    wall = time.perf_counter() - start
    robot = robots.best_robot(name, SCHEMES[name].best(state, config), config)
    row = {"scheme": name, "seed": seed, "substeps": substeps, "muscle_force": force,
           "viscosity": sim.viscosity, "smooth_wave": sim.smooth_wave,
           "muscle_radius": sim.muscle_radius,
           "fail_on_inversion": sim.fail_on_inversion, "wall_s": round(wall, 1),
           "best_gen0": float(history[0]["best"]),
           "best_evolved": max(float(m["best"]) for m in history)}
    out, fit = robots.rollout(robot)
    row["replayed"] = fit
    row["replayed_failed"] = bool(out.failed)
    for k in REPLAY_FACTORS:
        row[f"at_{k}x"] = robots.rollout(at_substeps(robot, k * substeps))[1]
    if ensemble_size:
        for k in (1,) + REPLAY_FACTORS:
            row[f"ensemble_{k}x"] = ensemble(robot, k * substeps, ensemble_size)
    return row


def table_row(row: dict) -> str:
    flag = "on" if row["fail_on_inversion"] else "off"
    replay = f"{row['replayed']:.3f}" + (" (failed)" if row["replayed_failed"] else "")
    finer = " | ".join(f"{row[f'at_{k}x']:.3f}" for k in REPLAY_FACTORS)
    return (f"| {row['seed']} | {row['substeps']} | {row['muscle_force']:g} N | {flag} | "
            f"{row['wall_s']:.0f} | {row['best_gen0']:.4f} | {row['best_evolved']:.3f} | "
            f"{replay} | {finer} |")


def ensemble_row(row: dict) -> str:
    """The ensemble's distances at each setting as mean ± sd (cm), and the 4x mean over the
    1x mean."""
    cells = []
    for k in (1,) + REPLAY_FACTORS:
        d = 100 * np.array(row[f"ensemble_{k}x"])
        cells.append(f"{d.mean():.2f} ± {d.std(ddof=1):.2f}")
    last = np.mean(row[f"ensemble_{REPLAY_FACTORS[-1]}x"]) / np.mean(row["ensemble_1x"])
    return f"| {row['seed']} | {row['substeps']} | " + " | ".join(cells) + f" | {last:.2f} |"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scheme", default="gait_material", choices=tuple(SLOW_TEST_RUNS))
    parser.add_argument("--settings", nargs="+", type=parse_setting,
                        default=[(8, 2.5), (16, 1.0)])
    parser.add_argument("--fail-on-inversion", choices=("on", "off"),
                        help="fail bodies with an inverted tet (default: the scheme's own)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1])
    parser.add_argument("--viscosity", type=float,
                        help="SimConfig.viscosity, m^2/s (default: the scheme's own)")
    parser.add_argument("--smooth-wave", choices=("on", "off"),
                        help="muscles' square waves with smoothed edges (default: the "
                             "scheme's own; the gait schemes' are smoothed)")
    parser.add_argument("--muscle-radius", type=float,
                        help="SimConfig.muscle_radius, m (default: the scheme's own)")
    parser.add_argument("--ensemble", type=int, default=0, metavar="N",
                        help=f"also replay N copies of the best, each vertex moved by "
                             f"{PERTURBATION:g} m, at every setting (chaotic motion)")
    args = parser.parse_args(argv)
    flag = None if args.fail_on_inversion is None else args.fail_on_inversion == "on"
    smooth = None if args.smooth_wave is None else args.smooth_wave == "on"
    rows = []
    for substeps, force in args.settings:
        for seed in args.seeds:
            row = calibrate(args.scheme, substeps, force, flag, seed, args.viscosity,
                            args.ensemble, smooth, args.muscle_radius)
            print(json.dumps(row), flush=True)
            rows.append(row)
    print("| seed | substeps | muscle force | fail_on_inversion | evolution wall s "
          "| best, gen. 0 (m) | best evolved (m) | same robot replayed alone (m) | "
          + " | ".join(f"at {k}x the substeps" for k in REPLAY_FACTORS) + " |")
    print("|---:|---:|---:|---|---:|---:|---:|---:|" + "---:|" * len(REPLAY_FACTORS))
    for row in rows:
        print(table_row(row))
    if args.ensemble:
        print(f"\nEnsembles of {args.ensemble} (cm, mean ± sd):\n")
        print("| seed | substeps | " + " | ".join(f"{k}x" for k in (1,) + REPLAY_FACTORS)
              + f" | {REPLAY_FACTORS[-1]}x mean / 1x mean |")
        print("|---:|---:|" + "---:|" * (len(REPLAY_FACTORS) + 2))
        for row in rows:
            print(ensemble_row(row))


if __name__ == "__main__":
    main()
