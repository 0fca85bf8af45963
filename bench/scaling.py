"""Cost of a substep against mesh size and population; writes its section of BENCHMARKS.md.

Two sweeps through the standard scene of `bench.physics` (0.1 m cubes, 5 tets each, dropped
onto friction-0.5 ground, graph-coloured Gauss-Seidel, 4 substeps a frame, float32,
`physics.simulate_population`), each case in its own process:

* tets: 100 to 10240 tets (box meshes 5x2x2 ... 32x8x8) at a population of 40, in the
  batches `physics.rollout.population_batch` picks (the batch column);
* population: 1 to 640 bodies of the 16x4x4 block (1280 tets), and of the 8x2x2 block, in one
  batch, and where `physics.rollout.population_batch` splits the population, also in its batches.

Each case simulates enough frames for about `--work` tet-frames (at least 10, at most 300),
so every case runs for seconds, not minutes; run time is the median of `--repeats` calls after
compilation. The "state" column is the size of the arrays one substep reads and writes for
the whole batch (positions, velocities and the positions before the substep: 3 x V x 3 x P
floats) of one batch: where it outgrows the L2 cache, throughput per tet falls (the cache
cliff), which is why `simulate_population` runs large populations in batches.

    python -m bench.scaling                # both sweeps, writes BENCHMARKS.md and docs/scaling.png
    python -m bench.scaling --work 2e6     # shorter
"""

from __future__ import annotations

import argparse
import json

__all__ = ["POP_MESHES", "POP_SWEEP", "TET_SWEEP", "frames_for", "l2_bytes", "main", "num_tets",
           "plot", "run", "table"]

TET_SWEEP = ("5x2x2", "8x4x2", "16x4x4", "16x8x4", "32x8x4", "32x8x8")
POP_SWEEP = (1, 4, 10, 40, 160, 640)
POP_MESHES = ("8x2x2", "16x4x4")


def num_tets(size: str) -> int:
    nx, ny, nz = (int(n) for n in size.split("x"))
    return 5 * nx * ny * nz


def frames_for(size: str, population: int, work: float) -> int:
    return int(min(300, max(10, round(work / (num_tets(size) * population)))))


def l2_bytes() -> int | None:
    """The per-core L2 size from sysfs, or None."""
    import glob

    for path in sorted(glob.glob("/sys/devices/system/cpu/cpu0/cache/index*/level")):
        try:
            if open(path).read().strip() == "2":
                text = open(path.replace("level", "size")).read().strip()
                scale = {"K": 1024, "M": 1024**2}.get(text[-1], 1)
                return int(text.rstrip("KM")) * scale
        except OSError:
            continue
    return None


def run(size: str, population: int, work: float, repeats: int, substeps: int,
        batch_size: int | None = None) -> dict:
    from bench.physics import run_case_in_process

    return run_case_in_process(size, population, frames_for(size, population, work), repeats,
                               substeps, batch_size)


def table(rows: list[dict]) -> str:
    lines = ["| cubes | tets | bodies | batch | frames | state MB | compile s | run s "
             "| tet-substeps/s | per tet vs best |", "|---|---|---|---|---|---|---|---|---|---|"]
    best = max(r["tet_substeps_per_s"] for r in rows)
    for r in rows:
        lines.append(f"| {r['size']} | {r['tets']} | {r['population']} | {r['batch']} "
                     f"| {r['frames']} "
                     f"| {r['state_mb']:.2f} | {r['compile_s']:.1f} | {r['run_s']:.2f} "
                     f"| {r['tet_substeps_per_s']:.3g} | {r['tet_substeps_per_s'] / best:.2f} |")
    return "\n".join(lines)


def plot(tet_rows, pop_rows, path: str, l2: int | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    ax = axes[0]
    ax.plot([r["tets"] for r in tet_rows], [r["tet_substeps_per_s"] for r in tet_rows], "o-",
            label="40 bodies")
    ax.set(xscale="log", yscale="log", xlabel="tets per body",
           ylabel="tet-substeps / s", title="mesh size (population 40)")
    ax.legend()
    ax = axes[1]
    for size in POP_MESHES:
        rows = [r for r in pop_rows if r["size"] == size and r["batch"] == r["population"]]
        ax.plot([r["state_mb"] for r in rows], [r["tet_substeps_per_s"] for r in rows], "o-",
                label=f"{size} ({rows[0]['tets']} tets), 1 to 640 bodies in one batch")
        rows = [r for r in pop_rows if r["size"] == size and r["batch"] < r["population"]]
        if rows:
            ax.plot([r["state_mb"] for r in rows], [r["tet_substeps_per_s"] for r in rows], "s",
                    label=f"{size}, in batches of population_batch")
    if l2:
        ax.axvline(l2 / 1e6, color="grey", ls="--", label=f"L2 ({l2 / 2**20:.0f} MiB)")
    ax.set(xscale="log", yscale="log", xlabel="state of the whole batch (MB)",
           ylabel="tet-substeps / s", title="population")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> None:
    from bench.physics import measured, write_section

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--work", type=float, default=5e6, help="tet-frames per case")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--substeps", type=int, default=4)
    parser.add_argument("--output", default="BENCHMARKS.md")
    parser.add_argument("--plot", default="docs/scaling.png")
    args = parser.parse_args(argv)

    import os

    load0 = os.getloadavg()
    tet_rows, pop_rows = [], []
    for size in TET_SWEEP:
        tet_rows.append(run(size, 40, args.work, args.repeats, args.substeps))
        print(table(tet_rows).splitlines()[-1], flush=True)
    from bench.physics import standard_scene
    from softjax.physics import rollout as physics_rollout

    for size in POP_MESHES:
        mesh = standard_scene(size, args.substeps)[0]
        for population in POP_SWEEP:
            pop_rows.append(run(size, population, args.work, args.repeats, args.substeps,
                                batch_size=population))
            print(table(pop_rows).splitlines()[-1], flush=True)
            if physics_rollout.population_batch(mesh, population) < population:  # and as batched
                pop_rows.append(run(size, population, args.work, args.repeats, args.substeps))
                print(table(pop_rows).splitlines()[-1], flush=True)
    load1 = os.getloadavg()
    l2 = l2_bytes()
    plot(tet_rows, pop_rows, args.plot, l2)
    with open(os.path.splitext(args.plot)[0] + ".json", "w") as f:
        json.dump({"tets": tet_rows, "population": pop_rows}, f, indent=1)
    body = (
        measured(f"python -m bench.scaling --work {args.work:g}", load0, load1)
        + " Per-core L2: "
        f"{'unknown' if l2 is None else f'{l2 / 2**20:.0f} MiB'}. The standard scene at "
        f"{args.substeps} substeps (see the module docstring); 'state' is x, v and x_prev of "
        f"one batch; 'per tet vs best' is each row's tet-substeps/s over the best row "
        f"of its table.\n\n"
        f"Mesh size, 40 bodies:\n\n{table(tet_rows)}\n\n"
        f"Population:\n\n{table(pop_rows)}\n\n![scaling]({args.plot})\n"
    )
    write_section(args.output, "Scaling", body)
    print(f"wrote {args.output} and {args.plot}")


if __name__ == "__main__":
    main()
