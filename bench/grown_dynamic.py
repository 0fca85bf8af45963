"""Random grown bodies under the stiffness cycle at 1x and 4x the developmental substeps.

The fidelity issue's Dynamic goal for "a handful of random grown bodies": each body's distance
in 800 frames (stiffness cycling 200 frames, 100 % / 80 %) at the developmental default (24
substeps) and at 96 must agree within 15 % + 2 mm. `bench.fidelity` holds three such bodies
(key 7); this draws `--bodies` more from another key, rolled out as `bench.fidelity` does
(float64, coloured as the developmental scheme colours grown bodies, its `SimConfig`),
prints one JSON line a body and a summary line, and writes BENCHMARKS.md '## Random grown
bodies' when run at the defaults (no `--only`, `--ensemble`, `--substeps` or `--viscosity`).

    python -m bench.grown_dynamic [--bodies 10] [--key 11]
    python -m bench.grown_dynamic --only 1 8 --ensemble 4   # chaos or unresolved?
    python -m bench.grown_dynamic --substeps 48              # 48 against 192
    python -m bench.grown_dynamic --viscosity 0.5            # with a material viscosity

`--ensemble N` also rolls out N copies of each body with every vertex moved by a normal draw
of 1 um (`PERTURBATION`) at both counts: a chaotic body's distance is then a spread at either
count, an unresolved one's a shift between them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from datetime import date

import jax
import numpy as np

from bench.fidelity import agrees, f64, rollout, uncoloured
from bench.physics import machine, versions, write_section
from softjax import lsystem, physics
from softjax.coevo import developmental
from softjax.mesh import place_on_ground

__all__ = ["FACTOR", "PERTURBATION", "main", "section"]

FACTOR = 4
PERTURBATION = 1e-6  # m


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--bodies", type=int, default=10)
    parser.add_argument("--key", type=int, default=11)
    parser.add_argument("--iterations", type=int, default=6)
    parser.add_argument("--max-tets", type=int, default=512)
    parser.add_argument("--only", type=int, nargs="+", help="these bodies of the draw")
    parser.add_argument("--ensemble", type=int, default=0, metavar="N")
    parser.add_argument("--substeps", type=int,
                        help="compare this count with 4x it (default: the developmental one)")
    parser.add_argument("--viscosity", type=float,
                        help="SimConfig.viscosity, m^2/s (default: the developmental one)")
    parser.add_argument("--output", default="BENCHMARKS.md")
    args = parser.parse_args(argv)
    load0 = os.getloadavg()
    cap = lsystem.Capacity(max_tets=args.max_tets, max_iterations=args.iterations)
    config = developmental.Config()
    sim = developmental.body_sim(config)
    if args.substeps is not None:
        sim = dataclasses.replace(sim, substeps=args.substeps)
    if args.viscosity is not None:
        sim = dataclasses.replace(sim, viscosity=args.viscosity)
    cycle = physics.StiffnessCycle(200.0, 0.8)
    with jax.enable_x64(False):  # the growth is written for 32-bit indices
        keys = jax.random.split(jax.random.key(args.key), args.bodies)
        meshes = [place_on_ground(jax.tree.map(np.asarray, lsystem.grow(
            lsystem.random_genome(k, 7), args.iterations, cap).mesh)) for k in keys]
    rows = []
    for i, mesh in enumerate(meshes):
        if args.only is not None and i not in args.only:
            continue
        m = developmental.colour_grown(uncoloured(f64(mesh)))
        row = {"body": i, "tets": int(mesh.num_tets)}

        def distance(body, n):
            r = rollout(body, physics.Material.best_guess(), 800,
                        dataclasses.replace(sim, substeps=n), cycle=cycle, record_every=100)
            c = np.asarray(r.centroid)
            return float(np.linalg.norm(c[-1, :2] - c[0, :2])), bool(r.failed)

        for n in (sim.substeps, FACTOR * sim.substeps):
            row[f"d_{n}"], row[f"failed_{n}"] = distance(m, n)
            for k in range(args.ensemble):
                noise = np.random.default_rng(k).normal(0.0, PERTURBATION, m.vertices.shape)
                moved = dataclasses.replace(m, vertices=m.vertices + noise * np.asarray(
                    m.vertex_mask)[:, None])
                row.setdefault(f"ensemble_{n}", []).append(distance(moved, n)[0])
        a, b = row[f"d_{sim.substeps}"], row[f"d_{FACTOR * sim.substeps}"]
        row["agrees"] = agrees(a, b, row[f"failed_{sim.substeps}"])
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(json.dumps({"bodies": len(rows), "agree": sum(r["agrees"] for r in rows),
                      "substeps": [sim.substeps, FACTOR * sim.substeps],
                      "viscosity": sim.viscosity}))
    if (args.only, args.ensemble, args.substeps, args.viscosity) == (None, 0, None, None):
        command = f"python -m bench.grown_dynamic --bodies {args.bodies} --key {args.key}"
        write_section(args.output, "Random grown bodies",
                      section(rows, sim, command, load0, os.getloadavg()))


def section(rows: list[dict], sim: physics.SimConfig, command: str, load0, load1) -> str:
    """The BENCHMARKS.md section: one row a body, and how many of those that move agree."""
    a, b = sim.substeps, FACTOR * sim.substeps
    moving = [r for r in rows if max(r[f"d_{a}"], r[f"d_{b}"]) >= 0.002 and r["tets"] > 1]
    lines = [f"Measured {date.today().isoformat()} on {machine()} ({versions()}), `{command}`; "
             f"load average (1 min) {load0[0]:.2f} before and {load1[0]:.2f} after. Random "
             "genomes (7 labels) grown 6 iterations into 512-tet buffers, 800 frames under "
             "the stiffness cycle (200 frames, 100 % / 80 %), the best-guess material, at the "
             f"developmental default (`presets.GROWN`: viscosity {sim.viscosity:g} m²/s, a "
             f"tet turned inside out fails the body) in float64, at {a} and {b} substeps. "
             "Agrees: within 15 % + 2 mm, and not failed at the default.", "",
             f"| body | tets | {a} substeps | {b} substeps | agrees |", "|---:|---:|---:|---:|---|"]
    for r in rows:
        cell = lambda n: f"{100 * r[f'd_{n}']:.2f} cm" + (", failed" if r[f"failed_{n}"] else "")
        lines.append(f"| {r['body']} | {r['tets']} | {cell(a)} | {cell(b)} | "
                     f"{'yes' if r['agrees'] else 'no'} |")
    lines += ["", f"{sum(r['agrees'] for r in moving)} of the {len(moving)} bodies that move "
              f"(2 mm or more) agree at {a} against {b} substeps."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    jax.config.update("jax_enable_x64", True)
    main()
