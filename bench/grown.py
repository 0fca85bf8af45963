"""The developmental scheme's own evaluation: random grown bodies rolled out together.

16 random genomes (7 labels, a fixed key) grown 6 iterations into 512-tet buffers (most fill
them), rolled out for 200 frames by `developmental.simulate_grown` (one disjoint mesh, each
body coloured in `jit`, the developmental default `SimConfig`) under `softjax.compiler.jit`.
Prints one JSON line: compile and median run seconds, real tets, real tet-frames per second,
and the final centroids' checksum, so that two versions of the code can be compared for speed
and for identical results (run each in a fresh process, alternating, on a quiet machine).

    python -m bench.grown [--repeats 3] [--bodies 16] [--frames 200]
    python -m bench.grown --viscosity 1.0     # with a material viscosity (m^2/s)
"""

from __future__ import annotations

import argparse
import json

from bench.physics import time_jitted

__all__ = ["main", "run"]


def run(bodies: int, frames: int, repeats: int, viscosity: float | None = None) -> dict:
    import dataclasses

    import jax
    import numpy as np

    from softjax import lsystem
    from softjax.coevo import developmental

    config = developmental.Config(max_tets=512, iterations=6, steps=3 * 200)
    if viscosity is not None:
        config = dataclasses.replace(config, sim=dataclasses.replace(config.sim,
                                                                     viscosity=viscosity))
    capacity = lsystem.Capacity(max_tets=512, max_iterations=6)
    keys = jax.random.split(jax.random.PRNGKey(0), bodies)
    genomes = jax.vmap(lambda k: lsystem.random_genome(k, 7))(keys)
    grown = jax.jit(jax.vmap(lambda g: lsystem.grow(g, 6, capacity)))(genomes)
    fn = lambda m: developmental.simulate_grown(m, config, frames).centroid
    compile_s, run_s, centroid = time_jitted(fn, grown.mesh, repeats=repeats)
    tets = int(np.asarray(grown.mesh.tet_mask).sum())
    return {"bodies": bodies, "frames": frames, "real_tets": tets,
            "substeps": config.sim.substeps, "viscosity": config.sim.viscosity,
            "compile_s": round(compile_s, 2), "run_s": round(run_s, 3),
            "tet_frames_per_s": round(tets * frames / run_s, -3),
            "centroid_checksum": float(np.asarray(centroid, np.float64).sum())}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--bodies", type=int, default=16)
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--viscosity", type=float,
                        help="SimConfig.viscosity, m^2/s (default: the developmental one)")
    args = parser.parse_args(argv)
    print(json.dumps(run(args.bodies, args.frames, args.repeats, args.viscosity)))


if __name__ == "__main__":
    main()
