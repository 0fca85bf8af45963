"""Different morphologies in one batch: per-tet speed against a shared mesh.

Three ways to roll out 16 bodies for the same frames:

* shared: 16 copies of one 4x2x2 block sharing its mesh (`physics.simulate_population`,
  population innermost), the fast path for the gait schemes;
* disjoint: 16 different blocks (1x1x1 .. 4x2x2 cubes) padded to one shape and laid side by
  side as one disjoint mesh (`physics.simulate_bodies`), the developmental scheme's path;
* disjoint, coloured in jit: the same without their host colourings, so each body is
  coloured in `jit` and runs the hybrid solver, as grown bodies do;
* packed: the same 16 blocks with only their real rows, body after body
  (`physics.simulate_bodies(..., max_tets=, max_vertices=)` at `physics.packed_size`, the
  union coloured in `jit`): the cost of the real tets, not of the padded buffers;
* vmap: the same 16 padded blocks through `jax.vmap(physics.simulate)` (a batched gather
  and scatter per constraint pass), the plain reference.

Speed is real tet-frames per second (padding not counted; a second ratio counts the padded
tet slots too), median of the repeats after
compilation; the ratios inside one run are what to compare on a shared machine.

    python -m bench.morphologies [--frames 200] [--repeats 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from datetime import date

from bench.physics import machine, time_jitted, versions, write_section

__all__ = ["SIZES", "main", "padded_batch", "reading", "run"]

SIZES = [(1, 1, 1), (2, 1, 1), (1, 2, 1), (2, 2, 1), (3, 1, 1), (1, 1, 2), (2, 1, 2),
         (3, 2, 1), (4, 1, 1), (2, 2, 2), (3, 2, 2), (4, 2, 1), (1, 3, 2), (4, 1, 2),
         (3, 3, 1), (4, 2, 2)]


def padded_batch():
    """The `SIZES` blocks on the ground, and the same padded to one shape and stacked:
    `(bodies, meshes)`."""
    from softjax.mesh import box, pad, place_on_ground, stack

    bodies = [place_on_ground(box(*n, cell=0.1), 0.05) for n in SIZES]
    cap = lambda f: max(getattr(b, f).shape[0] for b in bodies)
    colours = tuple(tuple(max(getattr(b, t).shape[i] for b in bodies) for i in (0, 1))
                    for t in ("edge_colours", "tet_colours"))
    meshes = stack([pad(b, cap("vertices"), cap("tets"), cap("edges"), cap("faces"),
                        cap("ties"), colour_shapes=colours) for b in bodies])
    return bodies, meshes


def run(frames: int, repeats: int) -> list[dict]:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from softjax import physics

    config = physics.SimConfig(substeps=4)
    material = physics.Material(1.0, 1.0, 0.5, 0.5)
    bodies, meshes = padded_batch()
    different_tets = int(np.asarray(meshes.tet_mask).sum())
    padded_tets = int(np.prod(meshes.tet_mask.shape))  # tet slots: 16 x the largest body
    shared_mesh = bodies[-1]
    n = len(bodies)
    population = jax.tree.map(lambda v: jnp.full((n,), v, jnp.float32), material)

    uncoloured = dataclasses.replace(meshes, edge_colours=None, tet_colours=None)
    real_tets, real_vertices = physics.packed_size(meshes)
    rows = []
    cases = [
        ("shared (simulate_population)", int(shared_mesh.num_tets) * n,
         n * int(shared_mesh.tets.shape[0]),
         lambda m: physics.simulate_population(shared_mesh, m, frames, config=config).centroid,
         population),
        ("disjoint (simulate_bodies)", different_tets, padded_tets,
         lambda ms: physics.simulate_bodies(ms, material, frames, config=config).centroid,
         meshes),
        ("disjoint, coloured in jit (simulate_bodies)", different_tets, padded_tets,
         lambda ms: physics.simulate_bodies(ms, material, frames, config=config).centroid,
         uncoloured),
        ("packed (simulate_bodies, max_tets)", different_tets, real_tets,
         lambda ms: physics.simulate_bodies(ms, material, frames, config=config,
                                            max_tets=real_tets,
                                            max_vertices=real_vertices).centroid,
         uncoloured),
        ("vmap(simulate)", different_tets, padded_tets,
         lambda ms: jax.vmap(lambda m: physics.simulate(m, material, frames,
                                                        config=config).centroid)(ms),
         meshes),
    ]
    for name, tets, slots, fn, arg in cases:
        compile_s, run_s, _ = time_jitted(fn, arg, repeats=repeats)
        rows.append({"case": name, "tets": tets, "slots": slots, "compile_s": compile_s,
                     "run_s": run_s, "tet_frames_per_s": tets * frames / run_s,
                     "slot_frames_per_s": slots * frames / run_s})
        print(rows[-1], flush=True)
    return rows


def reading(rows: list[dict]) -> str:
    """What the table says, as ratios of this run's rows."""
    by = {r["case"].split(" (")[0]: r["tet_frames_per_s"] for r in rows}
    return (f"Reading: packing the real rows (`max_tets`) runs the 16 blocks "
            f"{by['packed'] / by['disjoint, coloured in jit']:.1f}x as fast as padded and "
            f"coloured in jit (the grown bodies' path) and "
            f"{by['packed'] / by['disjoint']:.1f}x as fast as padded with host colourings; "
            f"per real tet it runs at {by['packed'] / by['shared']:.2f}x a shared mesh, whose "
            "passes run over all 16 bodies at once where the packed union is one body of "
            "small colours. The developmental scheme keeps the padded layout: its grown "
            "bodies mostly fill their buffers, so there is little padding to drop.\n")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--output", default="BENCHMARKS.md")
    args = parser.parse_args(argv)
    rows = run(args.frames, args.repeats)
    base, base_slots = rows[0]["tet_frames_per_s"], rows[0]["slot_frames_per_s"]
    lines = ["| batch | real tets | tet slots (padding included) | compile s | run s "
             "| tet-frames/s | vs shared | per tet slot, vs shared |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['tets']} | {r['slots']} | {r['compile_s']:.1f} "
                     f"| {r['run_s']:.2f} | {r['tet_frames_per_s']:.3g} "
                     f"| {r['tet_frames_per_s'] / base:.2f}x "
                     f"| {r['slot_frames_per_s'] / base_slots:.2f}x |")
    body = (f"Measured {date.today().isoformat()} on {machine()} ({versions()}), load average "
            f"{os.getloadavg()[0]:.1f}, `python -m bench.morphologies --frames {args.frames}`: "
            "16 bodies, 4 substeps, graph-coloured Gauss-Seidel (see the module docstring "
            "for the cases). 'vs shared' compares real tets a second; 'per tet slot' "
            "counts the padded slots too (each body padded to the largest, as the "
            "developmental scheme's fixed buffers are), which shows how much of the gap is "
            "padding.\n\n" + "\n".join(lines) + "\n\n" + reading(rows))
    write_section(args.output, "Morphologies", body)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
