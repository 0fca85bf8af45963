"""Speed of the jittable L-system growth against the plain reference; writes BENCHMARKS.md.

The issue-3 case: 20 random genomes (7 labels, fixed key) grown for 100 iterations into a
capacity of 4096 tets in one vmapped, jitted call, `jax.vmap(lsystem.grow, in_axes=(0, None,
None))`. Compilation is timed apart from the runs (ahead-of-time lower + compile); the run
time is the median of the repeats. The reference (`lsystem.grow_reference`, plain Python) is
slow, so it is timed on the first few genomes and its time per genome is scaled to the 20;
those genomes are also checked against the jitted result, tet for tet.

    python -m bench.growth                       # the issue's case, writes BENCHMARKS.md
    python -m bench.growth --reference-genomes 2 --no-write    # quicker, prints only
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from datetime import date

import numpy as np

from bench.physics import machine, versions, write_section

__all__ = ["load", "main", "report", "run"]


def load() -> str:
    """The 1, 5 and 15 minute load averages (the machine is shared)."""
    one, five, fifteen = os.getloadavg()
    return f"{one:.1f} / {five:.1f} / {fifteen:.1f}"


def run(num_genomes: int, iterations: int, max_tets: int, repeats: int,
        reference_genomes: int, seed: int) -> dict:
    import jax
    import jax.numpy as jnp

    from softjax import lsystem

    capacity = lsystem.Capacity(max_tets, max_iterations=iterations)
    keys = jax.random.split(jax.random.key(seed), num_genomes)
    genomes = jax.vmap(lsystem.random_genome)(keys)
    grow = jax.jit(jax.vmap(lsystem.grow, in_axes=(0, None, None)), static_argnums=2)

    load_before = load()
    t0, c0 = time.perf_counter(), time.process_time()
    compiled = grow.lower(genomes, jnp.int32(iterations), capacity).compile()
    compile_s, compile_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    grown = jax.block_until_ready(compiled(genomes, jnp.int32(iterations)))  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(genomes, jnp.int32(iterations)))
        times.append(time.perf_counter() - t0)
    zero = []  # the fixed part: seed, finalisation (edges, faces, ties, placing)
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(genomes, jnp.int32(0)))
        zero.append(time.perf_counter() - t0)
    load_after = load()

    reference_times = []
    tets = np.asarray(grown.mesh.tets)
    tet_mask = np.asarray(grown.mesh.tet_mask)
    for i in range(reference_genomes):
        t0 = time.perf_counter()
        slow = lsystem.grow_reference(np.asarray(genomes[i]), iterations, capacity)
        reference_times.append(time.perf_counter() - t0)
        same = (np.array_equal(np.asarray(slow.mesh.tet_mask), tet_mask[i])
                and np.array_equal(np.asarray(slow.mesh.tets), tets[i]))
        if not same:
            raise AssertionError(f"genome {i}: the jitted growth differs from the reference")
    num_tets = np.asarray(grown.mesh.num_tets)
    stages = np.asarray(grown.tets_per_iteration)
    full_at = [int(np.argmax(s >= max_tets)) if s[-1] >= max_tets else None for s in stages]
    run_s = float(np.median(times))
    reference_s = float(np.mean(reference_times)) * num_genomes if reference_times else None
    return dict(
        genomes=num_genomes, iterations=iterations, max_tets=max_tets, repeats=repeats,
        compile_s=compile_s, compile_cpu_s=compile_cpu_s, run_s=run_s,
        run_min_s=float(np.min(times)), run_max_s=float(np.max(times)),
        zero_s=float(np.median(zero)),
        reference_genomes=reference_genomes, reference_per_genome_s=(
            float(np.mean(reference_times)) if reference_times else None),
        reference_s=reference_s, ratio=reference_s / run_s if reference_s else None,
        median_tets=float(np.median(num_tets)), total_tets=int(num_tets.sum()),
        overflowed=int(np.asarray(grown.overflowed).sum()),
        full_at=[f for f in full_at if f is not None],
        load_before=load_before, load_after=load_after,
    )


def report(r: dict, command: str) -> str:
    full = sorted(r["full_at"])
    filled = (f"{len(full)} of them fill the {r['max_tets']} rows, after {full[0]} to {full[-1]} "
              f"iterations (median {int(np.median(full))})" if full else "none fills the buffer")
    reference = (
        f"The reference took {r['reference_per_genome_s']:.1f} s per genome (mean of the first "
        f"{r['reference_genomes']}, each equal to the jitted result tet for tet), so "
        f"{r['reference_s']:.0f} s for the {r['genomes']} genomes, extrapolated: "
        f"**{r['ratio']:.0f}x** the jitted run." if r["reference_s"] else
        "The reference was not timed.")
    uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    return (
        f"Measured {date.today().isoformat()} on {machine()} ({versions()}), `{command}`; "
        f"load average (1 / 5 / 15 min) {r['load_before']} before the compile and "
        f"{r['load_after']} after the runs (`uptime` at the end: {uptime}). The machine is a "
        "shared VM whose speed varies from run to run: the figures are medians.\n\n"
        f"{r['genomes']} random genomes (7 labels, `random_genome`, fixed key) grown for "
        f"{r['iterations']} iterations into {r['max_tets']} tets, one call of "
        "`jax.jit(jax.vmap(lsystem.grow, in_axes=(0, None, None)), static_argnums=2)`: "
        f"{filled}; {r['overflowed']} overflowed; {r['total_tets']} tets in all.\n\n"
        "| | issue goal | measured |\n|---|---|---|\n"
        f"| compile (lower + compile, wall) | <= 30 s | {r['compile_s']:.1f} s "
        f"({r['compile_cpu_s']:.1f} s CPU) |\n"
        f"| run, median of {r['repeats']} after compilation | <= 1 s | {r['run_s']:.2f} s "
        f"(min {r['run_min_s']:.2f}, max {r['run_max_s']:.2f}) |\n"
        + f"| same call at 0 iterations (seed and finalisation only) | | {r['zero_s']:.2f} s |\n"
        + (f"| reference, same work (extrapolated) | | {r['reference_s']:.0f} s "
           f"({r['ratio']:.0f}x) |\n" if r["reference_s"] else "")
        + "\n" + reference + "\n"
    )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--genomes", type=int, default=20)
    parser.add_argument("--iterations", type=int, default=100)
    parser.add_argument("--max-tets", type=int, default=4096)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--reference-genomes", type=int, default=3,
                        help="genomes the reference is timed on (scaled to --genomes)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", default="BENCHMARKS.md")
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args(argv)
    r = run(args.genomes, args.iterations, args.max_tets, args.repeats,
            args.reference_genomes, args.seed)
    command = " ".join(["python -m bench.growth", *(sys.argv[1:] if argv is None else argv)])
    text = report(r, command)
    print(text)
    if not args.no_write:
        write_section(args.output, "Growth", text)
        print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
