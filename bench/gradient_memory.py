"""The memory of a gradient through a long rollout, and the gradient's growth with the
horizon; writes BENCHMARKS.md, "Gradient memory and growth".

    python -m bench.gradient_memory                  # both parts (~30 min on one core)
    python -m bench.gradient_memory --part growth    # the growth table alone (~5 min)

The robot: the caterpillar with its 8 Gait-Material muscles, the hand-made tail-to-head wave
(`gait.peristaltic`) and the best-guess material, at the gait preset
(`physics.presets.GAIT`: contractile muscles, smoothed muscle edges, so the gait is
differentiable), float32; the objective is `gradient.distance`, the horizontal distance.

Memory: each case runs in a fresh process and reports its peak resident set size
(`resource.getrusage(RUSAGE_SELF).ru_maxrss`: the Python process, JAX and the compiler
included): a forward rollout; the value and gradient checkpointed every 100 steps, exact and
in 100-step windows (`window_mode="sum"`); a plain (not checkpointed) gradient at a shorter
horizon, whose memory grows with the steps. Growth: the gradient's norm (all 28 parameters,
raw units) against the horizon, exact and windowed at the longest (checkpointed every 50
steps past 150, which changes the gradient only by rounding).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bench.physics import measured, write_section

__all__ = ["GROWTH_STEPS", "GROWTH_WINDOW", "MEMORY_CASES", "ROOT", "growth_table", "main",
           "memory_table"]

ROOT = Path(__file__).resolve().parents[1]
# (kind, resolution, steps, checkpoint_every, window): window is "sum" mode when set
MEMORY_CASES = (("forward", "med", 8000, None, None), ("grad", "med", 8000, 100, None),
                ("grad", "med", 8000, 100, 100), ("grad", "med", 100, None, None),
                ("grad", "med", 200, None, None))
GROWTH_STEPS = {"low": (150, 600), "med": (150, 600, 2000)}
GROWTH_WINDOW = 100


def _robot(resolution: str):
    import jax.numpy as jnp

    from softjax import gait as gaitlib
    from softjax import mesh as meshlib
    from softjax import physics

    mesh = meshlib.place_on_ground(meshlib.caterpillar(resolution))
    pairs = jnp.asarray(meshlib.gait_material_muscles(mesh))
    gait = gaitlib.peristaltic(mesh, pairs)
    material = physics.Material.best_guess().as_array() * 0.999  # off the clip at s = 1
    return mesh, pairs, gait, material


def _distance(mesh, pairs, num_steps, checkpoint_every=None, window=None):
    from softjax import gradient, physics

    return lambda g, m: gradient.distance(g, m, mesh, pairs, num_steps, physics.presets.GAIT,
                                          checkpoint_every=checkpoint_every, window=window,
                                          window_mode="sum")[0]


def _value_and_grad(mesh, pairs, num_steps, checkpoint_every=None, window=None):
    import jax

    from softjax import compiler

    f = _distance(mesh, pairs, num_steps, checkpoint_every, window)
    return compiler.jit(jax.value_and_grad(f, (0, 1)))


def _norm(grads) -> float:
    return float(np.sqrt(sum(np.sum(np.asarray(g, np.float64) ** 2) for g in grads)))


def _memory_child(kind, resolution, num_steps, checkpoint_every, window):
    """One measurement in this (fresh) process: a JSON line on stdout."""
    from softjax import compiler

    mesh, pairs, gait, material = _robot(resolution)
    start = time.perf_counter()
    if kind == "forward":
        value = float(compiler.jit(_distance(mesh, pairs, num_steps))(gait, material))
        grad_norm = float("nan")
    else:
        value, grads = _value_and_grad(mesh, pairs, num_steps, checkpoint_every,
                                       window)(gait, material)
        value, grad_norm = float(value), _norm(grads)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    print(json.dumps(dict(kind=kind, resolution=resolution, num_steps=num_steps,
                          checkpoint_every=checkpoint_every, window=window, peak_rss_mb=peak,
                          wall_s=time.perf_counter() - start, value=value,
                          grad_norm=grad_norm, num_tets=int(mesh.num_tets))))


def _growth_child(resolution):
    mesh, pairs, gait, material = _robot(resolution)
    rows = []
    horizons = GROWTH_STEPS[resolution]
    for steps in horizons:
        for window in (None, GROWTH_WINDOW) if steps == horizons[-1] else (None,):
            every = 50 if steps > 150 else None  # a plain 600-step med gradient needs 26 GB
            value, grads = _value_and_grad(mesh, pairs, steps, every, window)(gait, material)
            rows.append(dict(resolution=resolution, num_steps=steps, window=window,
                             value=float(value), grad_norm=_norm(grads)))
    print(json.dumps(rows))


def _child(args: list) -> dict | list:
    cmd = [sys.executable, "-m", "bench.gradient_memory", "--child", *map(str, args)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(("{", "["))]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"child {args} failed:\n{proc.stderr[-3000:]}")
    print(lines[-1], flush=True)
    return json.loads(lines[-1])


def memory_table(rows: list[dict]) -> list[str]:
    lines = [f"Memory: caterpillar(\"med\") ({rows[0]['num_tets']} tets), one fresh process a "
             "row.", "",
             "| what | steps | checkpoint_every | window (sum) | peak RSS (MB) | wall (s) | "
             "gradient norm |", "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        grad = r["kind"] != "forward"
        norm = f"{r['grad_norm']:.3g}" if grad else "-"
        lines.append(
            f"| {'value and gradient' if grad else 'forward only'} | {r['num_steps']} | "
            f"{(r['checkpoint_every'] or 'none') if grad else '-'} | "
            f"{(r['window'] or 'none') if grad else '-'} | {r['peak_rss_mb']:.0f} | "
            f"{r['wall_s']:.0f} | {norm} |")
    return lines


def growth_table(rows: list[dict]) -> list[str]:
    lines = [f"Growth: the gradient's norm against the horizon, exact and in "
             f"{GROWTH_WINDOW}-step windows (`window_mode=\"sum\"`) at the longest.", "",
             "| mesh | steps | distance (m) | exact | windowed |", "|---|---:|---:|---:|---:|"]
    for r in rows:
        if r["window"] is not None:
            continue
        windowed = [w for w in rows if w["window"] is not None
                    and (w["resolution"], w["num_steps"]) == (r["resolution"], r["num_steps"])]
        w = f"{windowed[0]['grad_norm']:.3g}" if windowed else "-"
        lines.append(f"| {r['resolution']} | {r['num_steps']} | {r['value']:.4f} | "
                     f"{r['grad_norm']:.3g} | {w} |")
    return lines


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--part", choices=("both", "memory", "growth"), default="both")
    parser.add_argument("--output", default="BENCHMARKS.md")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        none_or_int = lambda v: None if v == "None" else int(v)
        if args.child[0] == "memory":
            kind, res, steps, every, window = args.child[1:]
            _memory_child(kind, res, int(steps), none_or_int(every), none_or_int(window))
        else:
            _growth_child(args.child[1])
        return
    load0 = os.getloadavg()
    parts = []
    if args.part in ("both", "growth"):
        rows = [row for res in GROWTH_STEPS for row in _child(["growth", res])]
        parts.append(growth_table(rows))
    if args.part in ("both", "memory"):
        parts.append(memory_table([_child(["memory", *case]) for case in MEMORY_CASES]))
    body = measured(f"python -m bench.gradient_memory --part {args.part}", load0,
                    os.getloadavg()) + (
        " The caterpillar with its 8 Gait-Material muscles, the tail-to-head wave and the "
        "best-guess material at `physics.presets.GAIT`, float32; `gradient.distance`.\n\n")
    body += "\n\n".join("\n".join(p) for p in parts) + "\n"
    write_section(args.output, "Gradient memory and growth", body)
    print(body)


if __name__ == "__main__":
    main()
