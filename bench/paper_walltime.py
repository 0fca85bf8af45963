"""Wall time of the paper's Gait-Material setting, against its hours; writes BENCHMARKS.md.

The paper (section 4.1, Table 1): population 40, 100 generations of each population, 8000
steps an evaluation; "a typical run took 24 hours" on a 2.66 GHz Core i7 (Table 1: 34 and 42
hours for the static low mesh, 24 and 48 for runs ending on med). Here `coevo.gait_material`
with `Config(population=40, steps=...)`: a generation evaluates both populations, 2 x 40
rollouts, in one batch, so 100 generations are the paper's 100 of each.

For each mesh the bench runs a few generations, times each one (the first includes the
compilation, reported apart) and extrapolates the median of the others to 100 generations.
At `--steps` below 8000 (the med mesh by default, to keep the bench to minutes) the time is
also scaled by 8000 / steps: a rollout's cost is linear in its steps (a `lax.scan` over frames;
the low mesh is measured at both horizons in one run to check it).

    python -m bench.paper_walltime                         # low at 8000 and 800 steps, med at 800
    python -m bench.paper_walltime --cases low:8000 med:8000 --generations 5
    python -m bench.paper_walltime --cases low:2000 --generations 3 --cpu-devices 1 2

`--cpu-devices` runs the cases with the CPU split into that many XLA devices (the
population spread over them, `softjax.sharding`), each count in a fresh process.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from bench.physics import measured, write_section

__all__ = ["PAPER_GENERATIONS", "PAPER_HOURS", "PAPER_STEPS", "main", "run", "table"]

PAPER_STEPS = 8000
PAPER_GENERATIONS = 100
# The paper's hours for runs ending on each mesh (Table 1; "typical": 24 h).
PAPER_HOURS = {"low": (34, 42), "med": (24, 48)}


def run(resolution: str, steps: int, generations: int, seed: int = 0,
        substeps: int | None = None) -> dict:
    import dataclasses

    import jax

    from softjax import mesh as meshlib
    from softjax import sharding
    from softjax.coevo import gait_material

    sim = gait_material.SIM if substeps is None else dataclasses.replace(gait_material.SIM,
                                                                          substeps=substeps)
    config = gait_material.Config(population=40, generations=generations, steps=steps,
                                  end_resolution=resolution, sim=sim)
    state = gait_material.init(jax.random.key(seed), config)
    walls = []
    for _ in range(generations):
        t0 = time.perf_counter()
        state, metrics = gait_material.run_generation(state, config)
        jax.block_until_ready(state)
        walls.append(time.perf_counter() - t0)
    per_generation = float(np.median(walls[1:]))
    scale = PAPER_STEPS / steps
    hours = per_generation * scale * PAPER_GENERATIONS / 3600
    return {"resolution": resolution, "tets": int(meshlib.caterpillar(resolution).num_tets),
            "steps": steps, "substeps": sim.substeps, "generations": generations,
            "first_s": walls[0], "generation_s": per_generation,
            "spread": (min(walls[1:]), max(walls[1:])), "hours": hours,
            "best": float(metrics["best"]), "load": os.getloadavg()[0],
            "devices": len(sharding.population_devices()),
            "cores": len(os.sched_getaffinity(0))}


def table(rows) -> str:
    lines = ["| mesh | tets | substeps | devices (cores) | steps measured | generations run "
             "| first generation s (compile included) | generation s (median of the rest) "
             "| 100 generations at 8000 steps | paper (Table 1) | speed-up |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        paper = PAPER_HOURS.get(r["resolution"])
        ratio = f"{paper[0] / r['hours']:.0f}-{paper[1] / r['hours']:.0f}x" if paper else "-"
        paper = f"{paper[0]}-{paper[1]} h" if paper else "-"
        lo, hi = r["spread"]
        scaled = "" if r["steps"] == PAPER_STEPS else f" (x {PAPER_STEPS // r['steps']} steps)"
        lines.append(
            f"| {r['resolution']} | {r['tets']} | {r['substeps']} "
            f"| {r.get('devices', 1)} ({r.get('cores', '-')}) | {r['steps']} "
            f"| {r['generations']} "
            f"| {r['first_s']:.1f} | {r['generation_s']:.2f} ({lo:.2f}-{hi:.2f}) "
            f"| {r['hours'] * 60:.1f} min{scaled} | {paper} | {ratio} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", nargs="+", default=["low:8000", "low:800", "med:800"],
                        help="mesh:steps")
    parser.add_argument("--generations", type=int, default=5)
    parser.add_argument("--substeps", type=int, nargs="+",
                        help="run every case at each of these substep counts (default: "
                             "gait_material.SIM's)")
    parser.add_argument("--cpu-devices", type=int, nargs="+",
                        help="run every case with the CPU split into each of these numbers "
                             "of XLA devices (`devices.cpu_devices`; each count in a fresh "
                             "process), the population spread over them")
    parser.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--output", default="BENCHMARKS.md")
    args = parser.parse_args(argv)
    if args.worker is not None:
        _worker(args)
        return
    from softjax.coevo import gait_material

    load0 = os.getloadavg()
    rows = []
    if args.cpu_devices:
        rows = [row for n in args.cpu_devices for row in _in_fresh_process(n, argv)]
    else:
        for row in _case_rows(args):
            rows.append(row)
            print(table(rows).splitlines()[-1], flush=True)
    load1 = os.getloadavg()
    check = ""
    low = {r["steps"]: r for r in rows if r["resolution"] == "low"
           and r["substeps"] == rows[0]["substeps"]}
    if PAPER_STEPS in low and len(low) > 1:
        short = min(low)
        ratio = low[PAPER_STEPS]["generation_s"] / low[short]["generation_s"]
        check = (f" Linearity in steps, low mesh: a generation at {PAPER_STEPS} steps took "
                 f"{ratio:.2f}x one at {short} ({PAPER_STEPS / short:.0f}x the steps).")
    body = (
        measured(f"python -m bench.paper_walltime --cases {' '.join(args.cases)} "
                 f"--generations {args.generations}"
                 + (f" --cpu-devices {' '.join(map(str, args.cpu_devices))}"
                    if args.cpu_devices else ""), load0, load1)
        + f" The process ran on {len(os.sched_getaffinity(0))} of the machine's "
        f"{os.cpu_count()} cores (devices: the XLA CPU devices the population was spread "
        "over). The paper's Gait-Material setting: population 40, "
        "2 x 40 rollouts a generation "
        f"(gaits and materials), gait-material's default `SimConfig` "
        f"({gait_material.SIM.substeps} substeps a frame of 1/60 s unless the row says "
        "otherwise, Gauss-Seidel, float32), extrapolated to 100 generations of 8000 steps (module "
        "docstring); the paper's hours are for the same setting on PhysX and a 2.66 GHz "
        f"Core i7.{check}\n\n{table(rows)}\n"
    )
    write_section(args.output, "Paper Gait-Material wall time", body)
    print(f"wrote {args.output}")


def _case_rows(args):
    """`run`'s row for every case and substep count of `args`, in turn."""
    for case in args.cases:
        resolution, steps = case.split(":")
        for n in args.substeps or [None]:
            yield run(resolution, int(steps), args.generations, substeps=n)


def _worker(args) -> None:
    """`--worker N`: the CPU split into N devices before JAX starts, the population spread
    over them; each case's row printed as JSON."""
    import json

    import jax

    from softjax import sharding

    jax.config.update("jax_num_cpu_devices", args.worker)
    sharding.use_devices(args.worker)
    for row in _case_rows(args):
        print("ROW " + json.dumps(row), flush=True)


def _in_fresh_process(devices: int, argv) -> list[dict]:
    """The rows of `--worker devices` run in a fresh process (the device split must come
    before JAX starts its backend)."""
    import json
    import subprocess
    import sys

    argv = list(sys.argv[1:] if argv is None else argv)
    proc = subprocess.run([sys.executable, "-m", "bench.paper_walltime", *argv, "--worker",
                           str(devices)], capture_output=True, text=True, check=True)
    rows = [json.loads(line[4:]) for line in proc.stdout.splitlines() if line.startswith("ROW ")]
    for r in rows:
        r["spread"] = tuple(r["spread"])
        print(table([r]).splitlines()[-1], flush=True)
    return rows


if __name__ == "__main__":
    main()
