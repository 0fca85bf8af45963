"""Do the robots crawl, and is the crawl the physics'? Writes BENCHMARKS.md '## Locomotion'.

The gates of the locomotion model, each a measured row, each muscle model side by side:

* **random gaits**: gaits drawn uniformly within the gait bounds (`softjax.gait.bounds`) on
  the gait-material scheme's 8 flank muscles of the low caterpillar, at contraction 0.1 /
  0.3 / 0.5 (the contractile model) or 1 / 4 N (the force model), on a soft (stiffness
  0.3) and a stiff (1.0) material: failures, the highest rise of a centroid, and the four
  best movers' distance at the setting against 4x its substeps;
* **hand-made waves**: tail-to-head waves along the flanks (the README's) and along the
  belly (one segment at a time) on the best-guess and the soft material, at the setting and
  4x its substeps, on the low, medlow and med caterpillars, for the contractile model and
  the paper's force muscles;
* **cost**: wall seconds per simulated second of the low caterpillar, in this run.

Rollouts compared across substeps run in float64, as `bench.fidelity` does; the float32 row
is what a user's default run computes.

    python -m bench.locomotion                 # every table, writes BENCHMARKS.md
    python -m bench.locomotion --only wave     # one table, printed only
    python -m bench.locomotion --gaits 8       # fewer random gaits
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import time
from datetime import date

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["SOFT", "STEPS", "STIFF", "WAVES", "alike", "as_dtype", "belly_wave", "body_length",
           "cost_table", "flank_wave", "fmt_cm", "main", "model_configs", "random_muscles",
           "random_table", "render", "rollouts", "summary", "wave_table"]

jax.config.update("jax_enable_x64", True)

from bench.physics import machine, versions, write_section  # noqa: E402
from softjax import gait as gaitlib  # noqa: E402
from softjax import physics  # noqa: E402
from softjax.mesh import (  # noqa: E402
    caterpillar,
    caterpillar_ventral_muscles,
    gait_material_muscles,
)

STEPS = 600  # 10 s
SOFT = physics.Material(0.3, 0.3, 0.8, 0.1)
STIFF = physics.Material.best_guess()
KEEP, SLACK = 0.15, 0.002  # "alike": within 15 % + 2 mm


def as_dtype(tree, dtype):
    return jax.tree.map(lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating)
                        else a, tree)


def body_length(mesh) -> float:
    x = np.asarray(mesh.vertices)[np.asarray(mesh.vertex_mask), 0]
    return float(x.max() - x.min())


def belly_wave(mesh, period: float = 60, duty: float = 0.25) -> physics.Muscles:
    """A tail-to-head wave along the belly: the 8 ventral muscles (both sides in step), a
    segment starting every quarter `period` from tail to head, each on for `duty` of it (by
    default one segment at a time, 15 steps each, a period of 60 steps)."""
    segment = np.array([0, 1, 2, 3, 0, 1, 2, 3])  # front to back
    return physics.Muscles.create(caterpillar_ventral_muscles(mesh), period=period,
                                  phase=(-segment % 4) * period / 4, duty=duty)


def flank_wave(mesh) -> physics.Muscles:
    """The README's wave: the 8 flank muscles of the gait-material scheme, a segment (both
    sides in step) starting every 15 steps from tail to head, each on for 30, a period of 60
    steps."""
    segment = np.array([0, 1, 2, 3, 0, 1, 2, 3])
    return physics.Muscles.create(gait_material_muscles(mesh), period=60,
                                  phase=(-segment % 4) * 15, duty=0.5)


WAVES = {"flank": flank_wave, "belly": belly_wave}


def random_muscles(key, mesh, num: int) -> physics.Muscles:
    """`num` random gaits on the gait-material muscles, batched `[num, 8]`."""
    pairs = gait_material_muscles(mesh)
    lower, upper = gaitlib.bounds(len(pairs))
    gaits = gaitlib.uniform(key, num, lower, upper)
    return gaitlib.to_muscles(jnp.broadcast_to(pairs, (num,) + pairs.shape), gaits)


def rollouts(mesh, material, muscles, config, steps=STEPS):
    """Centroids `[P, S + 1, 3]` and failure flags `[P]` of a batch of muscles."""
    run = jax.jit(jax.vmap(lambda m: physics.simulate(mesh, material, steps, muscles=m,
                                                      config=config)))
    out = run(muscles)
    return np.asarray(out.centroid), np.asarray(out.failed)


def summary(centroids, failed):
    dx = centroids[:, -1, 0] - centroids[:, 0, 0]
    rise = centroids[:, :, 2].max(1) - centroids[:, 0, 2]
    return dx, rise, failed


def alike(a, b) -> bool:
    return abs(a - b) <= KEEP * max(abs(a), abs(b)) + SLACK


def model_configs(base: physics.SimConfig):
    """The settings each table compares: the contractile model at three strengths, the
    force model at two (1 N is the gait schemes' setting before the contractile model), and
    `SimConfig()` itself."""
    out = []
    for c in (0.1, 0.3, 0.5):
        out.append((f"contract {c}", dataclasses.replace(base, muscle_model="contract",
                                                         contraction=c, muscle_radius=0.0)))
    for f in (1.0, 4.0):
        out.append((f"force {f:g} N", dataclasses.replace(
            base, muscle_model="force", muscle_force=f, muscle_radius=0.02)))
    out.append(("SimConfig() (24 substeps, no viscosity, hard edges)", physics.SimConfig()))
    return out


def random_table(base, num_gaits: int, seed: int = 7):
    mesh = as_dtype(caterpillar("low"), jnp.float64)
    length = body_length(mesh)
    muscles = random_muscles(jax.random.key(seed), mesh, num_gaits)
    rows = []
    for name, cfg in model_configs(base):
        for mname, mat in (("soft", SOFT), ("stiff", STIFF)):
            fine = dataclasses.replace(cfg, substeps=4 * cfg.substeps)
            c, f = rollouts(mesh, mat, muscles, cfg)
            dx, rise, failed = summary(c, f)
            c4, f4 = rollouts(mesh, mat, muscles, fine)
            dx4, _, failed4 = summary(c4, f4)
            best = np.argsort(-np.where(failed, -np.inf, np.abs(dx)))[:4]
            kept = sum(alike(dx[i], dx4[i]) for i in best)
            row = dict(model=name, material=mname, failed=int(failed.sum()),
                       failed_fine=int(failed4.sum()), rise=float(rise.max()) / length,
                       best=[float(dx[i]) for i in best], best_fine=[float(dx4[i]) for i in best],
                       kept=int(kept), length=length)
            print(row, flush=True)
            rows.append(row)
    return rows


def wave_table(base):
    rows = []
    configs = model_configs(base)
    for (name, cfg), wname in itertools.product((configs[1], configs[3]), WAVES):
        for res in ("low", "medlow", "med"):
            mesh = as_dtype(caterpillar(res), jnp.float64)
            length = body_length(mesh)
            wave = jax.tree.map(lambda a: a[None], WAVES[wname](mesh))
            for mname, mat in (("best-guess", STIFF), ("soft", SOFT)):
                subs = (cfg.substeps, 4 * cfg.substeps) if res == "low" else (cfg.substeps,)
                dxs = []
                for n in subs:
                    c, f = rollouts(mesh, mat, wave, dataclasses.replace(cfg, substeps=n))
                    dxs.append((float(c[0, -1, 0] - c[0, 0, 0]),
                                float(c[0, -1, 0] - c[0, STEPS // 2, 0]), bool(f[0])))
                row = dict(model=name, wave=wname, mesh=res, material=mname, length=length,
                           dx=[d[0] for d in dxs], second_half=[d[1] for d in dxs],
                           failed=[d[2] for d in dxs])
                print(row, flush=True)
                rows.append(row)
    return rows


def cost_table(base, repeats: int = 3):
    mesh = caterpillar("low")
    muscles = random_muscles(jax.random.key(0), mesh, 40)
    rows = []
    for name, cfg in model_configs(base)[1:5:3]:  # contract 0.3, force 4 N
        run = jax.jit(jax.vmap(lambda m, cfg=cfg: physics.simulate(
            mesh, STIFF, 120, muscles=m, config=cfg).centroid))
        jax.block_until_ready(run(muscles))
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            jax.block_until_ready(run(muscles))
            times.append(time.perf_counter() - t)
        rows.append(dict(model=name, seconds=float(np.median(times)) / (120 * cfg.dt) / 40))
        print(rows[-1], flush=True)
    return rows


def fmt_cm(x):
    return f"{100 * x:.2f}"


def render(base, random_rows, wave_rows, cost_rows):
    out = []
    if random_rows:
        out += ["### Random gaits", "",
                "Random gaits within the gait bounds on the "
                "gait-material scheme's 8 flank muscles of the low caterpillar "
                f"({100 * random_rows[0]['length']:.1f} cm), 10 s, float64, at "
                f"{base.substeps} substeps and 4x. Rise: the highest any centroid rose, in "
                "body lengths. Kept: of the four best movers, how many travel alike at 4x the "
                "substeps (within 15 % + 2 mm).", "",
                "| model | material | failed (4x) | rise | four best, cm | at 4x, cm | kept |",
                "|---|---|---:|---:|---|---|---:|"]
        for r in random_rows:
            out.append(f"| {r['model']} | {r['material']} | {r['failed']} ({r['failed_fine']})"
                       f" | {r['rise']:.3f} | {', '.join(map(fmt_cm, r['best']))} | "
                       f"{', '.join(map(fmt_cm, r['best_fine']))} | {r['kept']} / 4 |")
        out.append("")
    if wave_rows:
        out += ["### Hand-made waves", "",
                "Tail-to-head waves, 10 s, float64: the flank wave (the README's, "
                "`bench.locomotion.flank_wave`) and the belly wave (one ventral segment at a "
                "time, `belly_wave`). The distance along x (negative: tail first) at "
                f"{base.substeps} substeps, and at 4x on low, in cm and body lengths, and the "
                "second half's share of it.", "",
                "| model | wave | mesh | material | distance, cm | body lengths | at 4x, cm | "
                "second half |", "|---|---|---|---|---:|---:|---:|---:|"]
        for r in wave_rows:
            fine = fmt_cm(r["dx"][1]) if len(r["dx"]) > 1 else ""
            share = r["second_half"][0] / r["dx"][0] if abs(r["dx"][0]) > 1e-4 else 0.0
            out.append(f"| {r['model']} | {r['wave']} | {r['mesh']} | {r['material']} | "
                       f"{fmt_cm(r['dx'][0])}"
                       f"{' (failed)' if r['failed'][0] else ''} | "
                       f"{r['dx'][0] / r['length']:.3f} | {fine} | {share:.2f} |")
        out.append("")
    if cost_rows:
        out += ["### Cost", "", "Wall seconds per simulated second and body, 40 bodies of the "
                f"low caterpillar at {base.substeps} substeps, float32, median of 3.", "",
                "| model | s per simulated s and body |", "|---|---:|"]
        out += [f"| {r['model']} | {r['seconds']:.4f} |" for r in cost_rows]
        out.append("")
    return "\n".join(out)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--only", choices=("random", "wave", "cost"))
    parser.add_argument("--gaits", type=int, default=24)
    parser.add_argument("--substeps", type=int, default=None,
                        help="the setting's substeps (default: physics.presets.GAIT's)")
    args = parser.parse_args()
    base = physics.presets.GAIT
    if args.substeps:
        base = dataclasses.replace(base, substeps=args.substeps)
    random_rows = random_table(base, args.gaits) if args.only in (None, "random") else []
    wave_rows = wave_table(base) if args.only in (None, "wave") else []
    cost_rows = cost_table(base) if args.only in (None, "cost") else []
    text = render(base, random_rows, wave_rows, cost_rows)
    print(text)
    if args.only is None:
        header = (f"Measured {date.today()} by `python -m bench.locomotion` on {machine()}, "
                  f"{versions()}.\n\n")
        write_section("BENCHMARKS.md", "Locomotion", header + text)


if __name__ == "__main__":
    main()
