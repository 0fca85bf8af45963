"""softjax beside MuJoCo flex and Newton XPBD on the standard scene; writes BENCHMARKS.md.

The standard scene of `bench/physics.py`: a block of 0.1 m cubes, 5 tets per cube (the very
tet mesh `softjax.mesh.box` builds, handed to each peer), dropped 0.1 m onto friction-0.5
ground, density 1000 kg/m³ (lumped: each vertex gets a quarter of each of its tets' mass),
E = 2.8e5 Pa, nu = 0.4, frames of 1/60 s. The peers:

* MuJoCo flex (`flexcomp type="direct"`, `<elasticity young poisson>`, Euler, timestep
  1/600 s i.e. 10 substeps a frame, no self-collision): 16x4x4 as one body stepped by
  `mj_step` (one thread), and 8x2x2 x 40 bodies through `mujoco.rollout` on 2 threads.
* Newton XPBD (`add_soft_mesh` with the Lamé parameters of E and nu, 10 substeps x 10
  iterations, warp's CPU device): 16x4x4 in one world, 8x2x2 in 40 worlds.
* softjax (`bench.physics.run_case`: `physics.simulate_population`, graph-coloured
  Gauss-Seidel, 4 substeps, float32): 16x4x4 x 40 bodies and 8x2x2 x 40 bodies, in one
  process on one XLA device (XLA runs this solver on about one thread); and 16x4x4 x 40
  split over 2 forced host devices (`bench.devices.run_case`, `sharding.map_population`),
  which uses both cores as MuJoCo's `rollout` does with its 2 threads; and 16x4x4 x 40 at 3
  substeps, the fewest that keep the rest sag within 2 % and the volume within 1 %, on one
  device and on two.

Each case runs in its own process, so a crash, a hang or a missing package in one leaves
the others standing; a peer that is not installed is reported as "not installed".

    python -m bench.peers                       # all cases, writes the "## Peers" section
    python -m bench.peers --frames 60 --repeats 1
    python -m bench.peers --only mujoco,softjax-16x4x4-40   # peers or cases; no write
    python -m bench.peers --case newton-8x2x2-40            # one case, prints JSON

"tet-frames/s" = tets x bodies x frames / wall seconds: the median of `--repeats` timed
rollouts of `--frames` frames from the drop, after a warm-up (softjax: compilation; Newton:
warp's kernel build or cache load and one frame; MuJoCo: one frame). "Rest sag" is the drop
of the top surface's mean height, measured from the block's own bottom surface (so each
engine's contact margin or vertex radius does not count), relative to the undeformed
height, at the end of a rollout; "volume" is the tet volume then over the rest volume.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from datetime import UTC, datetime
from importlib import metadata

from bench.devices import host_devices_env
from bench.physics import run_case, write_section

__all__ = ["CASES", "CELL", "DENSITY", "DROP", "DT", "FRICTION", "HOST_DEVICES", "MUJOCO_CHUNK",
           "MUJOCO_DAMPING", "MUJOCO_RADIUS", "MUJOCO_SUBSTEPS", "MUJOCO_THREADS", "NEWTON_DAMPING",
           "NEWTON_ITERATIONS", "NEWTON_SUBSTEPS", "PACKAGES", "POISSON", "RUNNERS", "SETTINGS",
           "SOFTJAX_FEWEST_SUBSTEPS", "SOFTJAX_SUBSTEPS", "SUBSTEPS", "YOUNG", "best_mujoco",
           "load", "lscpu", "lumped_mass", "main", "mujoco_model", "ratio_table", "rest_measures",
           "run_mujoco", "run_newton", "run_one", "run_softjax", "run_subprocess", "scene",
           "select", "table", "tet_volumes", "timed", "uptime", "versions"]

DT = 1.0 / 60.0
CELL = 0.1
DROP = 0.1
DENSITY = 1000.0
YOUNG = 2.8e5
POISSON = 0.4
FRICTION = 0.5
MUJOCO_SUBSTEPS = 10
MUJOCO_THREADS = 2
MUJOCO_RADIUS = 0.002  # flex vertex radius, m: the contact surface sits this far out
MUJOCO_DAMPING = 5e-4  # flex elasticity damping, s (settles the drop within about 1 s)
MUJOCO_CHUNK = 300  # steps per mujoco.rollout call (bounds the state buffer)
NEWTON_SUBSTEPS = 10
NEWTON_ITERATIONS = 10
NEWTON_DAMPING = 5e-4  # k_damp = this x k_mu, Pa s (the same time constant as MuJoCo's)
SOFTJAX_SUBSTEPS = 4  # as bench/physics.py
# The fewest substeps that keep the bounds on the 16x4x4 block (rest sag <= 2 %,
# volume within 1 %): at 1000 frames 2 substeps sag 2.07 % (volume 98.30 %), 3 sag 1.30 %
# (99.14 %), 4 sag 1.08 % (99.44 %) (measured 2026-12-16, `python -m bench.physics --case
# 16x4x4 --population 1 --substeps N`).
SOFTJAX_FEWEST_SUBSTEPS = 3

# name: (peer, cubes, bodies)
CASES = {
    "mujoco-16x4x4-1": ("mujoco", "16x4x4", 1),
    "mujoco-8x2x2-40": ("mujoco", "8x2x2", 40),
    "newton-16x4x4-1": ("newton", "16x4x4", 1),
    "newton-8x2x2-40": ("newton", "8x2x2", 40),
    "softjax-16x4x4-40": ("softjax", "16x4x4", 40),
    "softjax-8x2x2-40": ("softjax", "8x2x2", 40),
    "softjax-16x4x4-40-2dev": ("softjax", "16x4x4", 40),
    "softjax-16x4x4-40-3sub": ("softjax", "16x4x4", 40),
    "softjax-16x4x4-40-3sub-2dev": ("softjax", "16x4x4", 40),
}
# Cases run on N forced host devices (one per core; the flag is set in the case's process).
HOST_DEVICES = {"softjax-16x4x4-40-2dev": 2, "softjax-16x4x4-40-3sub-2dev": 2}
# softjax cases at other than SOFTJAX_SUBSTEPS substeps a frame
SUBSTEPS = {"softjax-16x4x4-40-3sub": SOFTJAX_FEWEST_SUBSTEPS,
            "softjax-16x4x4-40-3sub-2dev": SOFTJAX_FEWEST_SUBSTEPS}
PACKAGES = {"mujoco": "mujoco", "newton": "newton", "softjax": "jax"}
SETTINGS = {
    "mujoco-16x4x4-1": f"flex, Euler, {MUJOCO_SUBSTEPS} substeps, `mj_step`, 1 thread",
    "mujoco-8x2x2-40": f"flex, Euler, {MUJOCO_SUBSTEPS} substeps, `mujoco.rollout`, "
                       f"{MUJOCO_THREADS} threads",
    "newton-16x4x4-1": f"XPBD, {NEWTON_SUBSTEPS} substeps x {NEWTON_ITERATIONS} iterations, "
                       "warp CPU, 1 world",
    "newton-8x2x2-40": f"XPBD, {NEWTON_SUBSTEPS} substeps x {NEWTON_ITERATIONS} iterations, "
                       "warp CPU, 40 worlds",
    "softjax-16x4x4-40": f"Gauss-Seidel, {SOFTJAX_SUBSTEPS} substeps, float32, "
                         "`simulate_population`",
    "softjax-8x2x2-40": f"Gauss-Seidel, {SOFTJAX_SUBSTEPS} substeps, float32, "
                        "`simulate_population`",
    "softjax-16x4x4-40-2dev": f"Gauss-Seidel, {SOFTJAX_SUBSTEPS} substeps, float32, "
                              "`simulate_population` split over 2 host devices (both cores)",
    "softjax-16x4x4-40-3sub": f"Gauss-Seidel, {SOFTJAX_FEWEST_SUBSTEPS} substeps (the fewest "
                              "within the sag and volume bounds), float32, `simulate_population`",
    "softjax-16x4x4-40-3sub-2dev": f"Gauss-Seidel, {SOFTJAX_FEWEST_SUBSTEPS} substeps, "
                                   "float32, `simulate_population` split over 2 host devices "
                                   "(both cores)",
}


# ---------------------------------------------------------------------------------------
# The scene, shared by the peers: the softjax mesh as NumPy arrays.

def scene(cubes: str):
    """Rest vertices `[V, 3]` (float64, the block's bottom at z = DROP), tets `[T, 4]` and
    the block's height, from the same `softjax.mesh.box` as bench/physics.py."""
    import numpy as np

    from softjax.mesh import box

    nx, ny, nz = (int(n) for n in cubes.split("x"))
    mesh = box(nx, ny, nz, cell=CELL)
    vertices = np.asarray(mesh.vertices, np.float64)[np.asarray(mesh.vertex_mask)]
    tets = np.asarray(mesh.tets)[np.asarray(mesh.tet_mask)]
    vertices[:, 2] += DROP
    return vertices, tets, nz * CELL


def tet_volumes(x, tets):
    import numpy as np

    p = x[tets]
    return np.linalg.det(p[:, 1:] - p[:, :1]) / 6.0


def lumped_mass(vertices, tets):
    import numpy as np

    mass = np.zeros(len(vertices))
    np.add.at(mass, tets.ravel(), np.repeat(DENSITY * np.abs(tet_volumes(vertices, tets)) / 4, 4))
    return mass


def rest_measures(rest, x, tets, height) -> dict:
    """Sag (top surface's mean height over the bottom surface's, against the rest height)
    and volume ratio of one body's final vertex positions `x` (same order as `rest`)."""
    z0 = rest[:, 2]
    top, bottom = z0 > z0.max() - 1e-6, z0 < z0.min() + 1e-6
    z = x[:, 2]
    return {
        "sag": float(1.0 - (z[top].mean() - z[bottom].mean()) / height),
        "volume": float(tet_volumes(x, tets).sum() / tet_volumes(rest, tets).sum()),
        "bottom_z": float(z[bottom].mean()),
    }


def timed(run, repeats: int) -> float:
    """Median wall seconds of `run()` over `repeats` calls."""
    import numpy as np

    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


# ---------------------------------------------------------------------------------------
# MuJoCo flex

def mujoco_model(cubes: str, substeps: int = MUJOCO_SUBSTEPS):
    import mujoco

    vertices, tets, height = scene(cubes)
    mass = lumped_mass(vertices, tets)
    xml = f"""<mujoco>
  <option timestep="{DT / substeps!r}" integrator="Euler"/>
  <worldbody>
    <geom type="plane" size="0 0 1" friction="{FRICTION} 0.005 0.0001"/>
    <flexcomp name="block" type="direct" dim="3" radius="{MUJOCO_RADIUS}"
              mass="{float(mass.sum())!r}"
              point="{' '.join(repr(float(v)) for v in vertices.ravel())}"
              element="{' '.join(str(int(i)) for i in tets.ravel())}">
      <contact condim="3" friction="{FRICTION} 0.005 0.0001" selfcollide="none"/>
      <edge equality="false"/>
      <elasticity young="{YOUNG!r}" poisson="{POISSON!r}" damping="{MUJOCO_DAMPING!r}"/>
    </flexcomp>
  </worldbody>
</mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    # flexcomp shares `mass` equally among the vertices; give each its lumped tet mass instead
    vert_bodies = model.flex_vertbodyid[model.flex_vertadr[0]:][:len(vertices)]
    model.body_mass[vert_bodies] = mass
    data = mujoco.MjData(model)
    mujoco.mj_setConst(model, data)
    mujoco.mj_resetData(model, data)
    return model, data, vertices, tets, height


def run_mujoco(cubes: str, bodies: int, frames: int, repeats: int,
               substeps: int = MUJOCO_SUBSTEPS, threads: int = MUJOCO_THREADS) -> dict:
    import mujoco
    import numpy as np
    from mujoco import rollout

    t0 = time.perf_counter()
    model, data, vertices, tets, height = mujoco_model(cubes, substeps)
    vert = slice(0, len(vertices))
    nstep = frames * substeps
    if bodies == 1:
        def run():
            mujoco.mj_resetData(model, data)
            mujoco.mj_step(model, data, nstep)

        mujoco.mj_step(model, data, substeps)  # warm-up: one frame
        warmup_s = time.perf_counter() - t0
        run_s = timed(run, repeats)
        mujoco.mj_forward(model, data)
        final = np.array(data.flexvert_xpos[vert])
        threads = 1
    else:
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        state0 = np.empty(mujoco.mj_stateSize(model, spec))
        mujoco.mj_getState(model, data, state0, spec)
        datas = [mujoco.MjData(model) for _ in range(threads)]
        chunk = min(MUJOCO_CHUNK, nstep)
        buffer = np.empty((bodies, chunk, len(state0)))
        last = np.empty((bodies, len(state0)))

        def run():
            state = np.tile(state0, (bodies, 1))
            done = 0
            while done < nstep:
                n = min(chunk, nstep - done)
                out = buffer[:, :n] if n == chunk else np.empty((bodies, n, len(state0)))
                pool.rollout(model, datas, state, nstep=n, state=out)
                state = out[:, -1].copy()
                done += n
            last[:] = state

        with rollout.Rollout(nthread=threads) as pool:
            pool.rollout(model, datas, np.tile(state0, (bodies, 1)), nstep=substeps)
            warmup_s = time.perf_counter() - t0
            run_s = timed(run, repeats)
        mujoco.mj_setState(model, data, last[0], spec)
        mujoco.mj_forward(model, data)
        final = np.array(data.flexvert_xpos[vert])
    return {"warmup_s": warmup_s, "run_s": run_s, "tets": len(tets), "threads": threads,
            "substeps": substeps, **rest_measures(vertices, final, tets, height)}


# ---------------------------------------------------------------------------------------
# Newton XPBD

def run_newton(cubes: str, bodies: int, frames: int, repeats: int) -> dict:
    import numpy as np
    import warp as wp

    wp.config.quiet = True
    import newton

    t0 = time.perf_counter()
    vertices, tets, height = scene(cubes)
    k_mu = YOUNG / (2.0 * (1.0 + POISSON))
    k_lambda = YOUNG * POISSON / ((1.0 + POISSON) * (1.0 - 2.0 * POISSON))
    block = newton.ModelBuilder()
    # particle radius 0: contact at the vertices, and no particle hash grid / self-contact
    block.add_soft_mesh(pos=wp.vec3(0.0, 0.0, 0.0), rot=wp.quat_identity(), scale=1.0,
                        vel=wp.vec3(0.0, 0.0, 0.0), vertices=[wp.vec3(*v) for v in vertices],
                        indices=tets.ravel().tolist(), density=DENSITY, k_mu=k_mu,
                        k_lambda=k_lambda, k_damp=NEWTON_DAMPING * k_mu, particle_radius=0.0)
    builder = newton.ModelBuilder()
    builder.default_shape_cfg.mu = FRICTION
    if bodies == 1:
        builder.add_builder(block)
    else:  # worlds apart along y (particles of different worlds would otherwise collide)
        width = float(np.ptp(vertices[:, 1]))
        builder.replicate(block, bodies, spacing=(0.0, 2.0 * width + CELL, 0.0))
    builder.add_ground_plane()
    model = builder.finalize(device="cpu")
    model.soft_contact_mu = FRICTION  # XPBD averages it with the ground's mu
    solver = newton.solvers.SolverXPBD(model, iterations=NEWTON_ITERATIONS)
    control = model.control()
    pipeline = newton.CollisionPipeline(model)
    contacts = pipeline.contacts()
    h = DT / NEWTON_SUBSTEPS
    states = {}

    def simulate(num_frames):
        s0, s1 = model.state(), model.state()
        t = time.perf_counter()
        for _ in range(num_frames * NEWTON_SUBSTEPS):
            s0.clear_forces()
            pipeline.collide(s0, contacts)
            solver.step(s0, s1, control, contacts, h)
            s0, s1 = s1, s0
        wp.synchronize()
        states["last"] = s0
        return time.perf_counter() - t

    simulate(1)  # warm-up: builds or loads warp's kernels
    warmup_s = time.perf_counter() - t0
    times = [simulate(frames) for _ in range(repeats)]
    final = states["last"].particle_q.numpy()[:len(vertices)].astype(np.float64)
    return {"warmup_s": warmup_s, "run_s": float(np.median(times)), "tets": len(tets),
            "threads": 1, "substeps": NEWTON_SUBSTEPS,
            **rest_measures(vertices, final, tets, height)}


# ---------------------------------------------------------------------------------------
# softjax

def run_softjax(cubes: str, bodies: int, frames: int, repeats: int,
                substeps: int = SOFTJAX_SUBSTEPS) -> dict:
    import jax
    import numpy as np

    from softjax import compiler, physics
    from softjax.mesh import box, translate

    if jax.device_count() > 1:  # a HOST_DEVICES case: the bodies split over the devices
        from bench.devices import run_case as run_split

        row = run_split(cubes, bodies, frames, repeats, substeps)
    else:
        row = run_case(cubes, bodies, frames, repeats, substeps)
    # run_case keeps its final positions to itself: one more (untimed) rollout of body 0 for
    # the rest sag as defined here, on bench/physics.py's scene
    nx, ny, nz = (int(n) for n in cubes.split("x"))
    mesh = translate(box(nx, ny, nz, cell=CELL), [0.0, 0.0, DROP])
    config = physics.SimConfig(substeps=substeps, young_max=YOUNG, poisson=POISSON,
                               density=DENSITY)
    material = physics.Material(1.0, 1.0, FRICTION, 0.5)
    out = compiler.jit(lambda m: physics.simulate(m, material, frames, config=config))(mesh)
    final = np.asarray(out.positions, np.float64)[np.asarray(mesh.vertex_mask)]
    rest = np.asarray(mesh.vertices, np.float64)[np.asarray(mesh.vertex_mask)]
    tets = np.asarray(mesh.tets)[np.asarray(mesh.tet_mask)]
    return {"warmup_s": row["compile_s"], "run_s": row["run_s"], "tets": row["tets"],
            "substeps": substeps,
            "failed": row["failed"], "peak_rss_mb": row.get("peak_rss_mb"),
            "devices": jax.device_count(),
            **rest_measures(rest, final, tets, nz * CELL)}


RUNNERS = {"mujoco": run_mujoco, "newton": run_newton, "softjax": run_softjax}


def run_one(name: str, frames: int, repeats: int) -> dict:
    peer, cubes, bodies = CASES[name]
    row = {"case": name, "peer": peer, "cubes": cubes, "bodies": bodies, "frames": frames,
           "repeats": repeats, "setting": SETTINGS[name]}
    try:
        __import__(PACKAGES[peer])
    except ImportError as e:
        return {**row, "status": f"not installed ({e})"}
    import softjax.mesh  # noqa: F401  (the scene's builder: its import is not the peer's warm-up)

    extra = {"substeps": SUBSTEPS[name]} if name in SUBSTEPS else {}
    out = RUNNERS[peer](cubes, bodies, frames, repeats, **extra)
    row.update(out)
    row["tet_frames_per_s"] = row["tets"] * bodies * frames / row["run_s"]
    row["status"] = "ok"
    return row


# ---------------------------------------------------------------------------------------
# The driver

def run_subprocess(name: str, frames: int, repeats: int, timeout: float) -> dict:
    peer, cubes, bodies = CASES[name]
    base = {"case": name, "peer": peer, "cubes": cubes, "bodies": bodies, "frames": frames,
            "setting": SETTINGS[name]}
    cmd = [sys.executable, "-m", "bench.peers", "--case", name, "--frames", str(frames),
           "--repeats", str(repeats)]
    env = host_devices_env(HOST_DEVICES.get(name, 1))
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return {**base, "status": f"failed (timed out after {timeout:.0f} s)"}
    for line in reversed(out.stdout.strip().splitlines()):
        if line.startswith("{"):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                break
    err = [ln for ln in (out.stderr or out.stdout).strip().splitlines() if ln.strip()]
    last = err[-1][:200] if err else "?"
    return {**base, "status": f"failed (exit {out.returncode}: {last})"}


def lscpu() -> str:
    try:
        text = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
    except OSError:
        return f"{os.cpu_count()} logical CPUs (no lscpu)"
    info = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        info.setdefault(key.strip(), value.strip())
    return (f"{info.get('Model name', '?')}, {info.get('CPU(s)', '?')} logical CPUs "
            f"({info.get('Socket(s)', '?')} socket x {info.get('Core(s) per socket', '?')} "
            f"cores x {info.get('Thread(s) per core', '?')} threads), "
            f"L2 {info.get('L2 cache', '?')}")


def load() -> str:
    try:
        return open("/proc/loadavg").read().split()[0]
    except OSError:
        return "?"


def uptime() -> str:
    try:
        out = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
        return out.split("load average:")[-1].strip()
    except OSError:
        return load()


def versions() -> str:
    names = ("jax", "jaxlib", "mujoco", "newton", "warp-lang", "numpy")
    parts = []
    for n in names:
        try:
            parts.append(f"{n} {metadata.version(n)}")
        except metadata.PackageNotFoundError:
            parts.append(f"{n} not installed")
    return f"python {sys.version.split()[0]}, " + ", ".join(parts)


def best_mujoco(rows):
    ok = [r for r in rows if r["peer"] == "mujoco" and r["status"] == "ok"]
    return max(ok, key=lambda r: r["tet_frames_per_s"]) if ok else None


def _peer(r):
    return {"mujoco": "MuJoCo flex", "newton": "Newton XPBD", "softjax": "softjax"}[r["peer"]]


def table(rows) -> str:
    best = best_mujoco(rows)
    lines = ["| system | setting | cubes | tets | bodies | frames | warm-up s | run s "
             "| tet-frames/s | x best MuJoCo | rest sag | volume | load |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        head = f"| {_peer(r)} | {r['setting']} | {r['cubes']} "
        if r["status"] != "ok":
            lines.append(head + f"| | {r['bodies']} | {r['frames']} | | | {r['status']} "
                         "| | | | |")
            continue
        ratio = f"{r['tet_frames_per_s'] / best['tet_frames_per_s']:.3g}" if best else "-"
        lines.append(
            head + f"| {r['tets']} | {r['bodies']} | {r['frames']} | {r['warmup_s']:.1f} "
            f"| {r['run_s']:.2f} | {r['tet_frames_per_s']:.3g} | {ratio} "
            f"| {100 * r['sag']:.2f} % | {100 * r['volume']:.2f} % | {r.get('load', '?')} |")
    return "\n".join(lines)


def ratio_table(rows) -> str:
    best = best_mujoco(rows)
    newton = [r for r in rows if r["peer"] == "newton" and r["status"] == "ok"]
    best_newton = max(newton, key=lambda r: r["tet_frames_per_s"]) if newton else None
    lines = ["| softjax | tet-frames/s | best MuJoCo | softjax / MuJoCo | best Newton "
             "| softjax / Newton |", "|---|---|---|---|---|---|"]
    for r in rows:
        if r["peer"] != "softjax":
            continue
        if r["status"] != "ok":
            lines.append(f"| {r['cubes']} x {r['bodies']} | {r['status']} | | | | |")
            continue
        where = f", {SUBSTEPS[r['case']]} substeps" if r["case"] in SUBSTEPS else ""
        where += f", {HOST_DEVICES[r['case']]} devices" if r["case"] in HOST_DEVICES else ""
        cells = [f"{r['cubes']} x {r['bodies']}{where}", f"{r['tet_frames_per_s']:.3g}"]
        for b in (best, best_newton):
            if b is None:
                cells += ["none ran", "-"]
            else:
                cells += [f"{b['cubes']} x {b['bodies']}: {b['tet_frames_per_s']:.3g}",
                          f"{r['tet_frames_per_s'] / b['tet_frames_per_s']:.3g}x"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def select(only: str | None) -> list[str]:
    if not only:
        return list(CASES)
    wanted = [w.strip() for w in only.split(",") if w.strip()]
    unknown = [w for w in wanted if w not in CASES and w not in PACKAGES]
    if unknown:
        raise SystemExit(f"--only: unknown {unknown}; peers {list(PACKAGES)}, "
                         f"cases {list(CASES)}")
    return [n for n, (peer, _, _) in CASES.items() if n in wanted or peer in wanted]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=90, help="frames per timed rollout")
    parser.add_argument("--repeats", type=int, default=3, help="timed rollouts (median)")
    parser.add_argument("--only", help="comma-separated peers (mujoco, newton, softjax) or "
                                       f"cases ({', '.join(CASES)}); does not write the file")
    parser.add_argument("--case", choices=list(CASES), help="run one case here, print JSON")
    parser.add_argument("--timeout", type=float, default=1800.0,
                        help="seconds per case (Newton's first kernel build takes minutes)")
    parser.add_argument("--output", default="BENCHMARKS.md")
    args = parser.parse_args(argv)
    if args.frames < 1 or args.repeats < 1:
        parser.error("--frames and --repeats must be at least 1")
    if args.case:
        print(json.dumps(run_one(args.case, args.frames, args.repeats)), flush=True)
        return
    names = select(args.only)
    load_before = uptime()
    started = datetime.now(UTC)
    rows = []
    for name in names:
        before = load()
        row = run_subprocess(name, args.frames, args.repeats, args.timeout)
        row["load"] = f"{before}-{load()}"
        rows.append(row)
        if row["status"] == "ok":
            print(f"{name}: {row['tet_frames_per_s']:.3g} tet-frames/s, sag "
                  f"{100 * row['sag']:.2f} %, load {row['load']}", flush=True)
        else:
            print(f"{name}: {row['status']}", flush=True)
    load_after = uptime()
    print()
    print(table(rows))
    print()
    print(ratio_table(rows))
    if args.only:
        print(f"\n(--only: {args.output} not written)")
        return
    body = (
        f"Measured {started.strftime('%Y-%m-%d %H:%M')} UTC on {lscpu()}; {versions()}. "
        f"`python -m bench.peers --frames {args.frames} --repeats {args.repeats}`; load "
        f"average (1, 5, 15 min) {load_before} before and {load_after} after, on a shared "
        "VM whose speed varies from run to run: compare ratios within one run.\n\n"
        "The standard scene in every engine: the same `softjax.mesh.box` tet mesh (0.1 m "
        "cubes, 5 tets each), dropped 0.1 m onto friction-0.5 ground, density 1000 kg/m³ "
        "lumped to the vertices, E = 2.8e5 Pa, nu = 0.4, frames of 1/60 s. MuJoCo: "
        f"`flexcomp type=\"direct\"` with `<elasticity>` (damping {MUJOCO_DAMPING} s), vertex "
        f"radius {1000 * MUJOCO_RADIUS:.0f} mm, no self-collision, Euler at 1/600 s. Newton: "
        "`add_soft_mesh` with the Lamé parameters of E and nu (k_damp = "
        f"{NEWTON_DAMPING} s x k_mu), particle radius 0, worlds side by side, `SolverXPBD`, "
        "the CPU device (no CUDA here). softjax: `bench.physics.run_case`. Run s is the median "
        "of the repeats of a rollout of all the frames from the drop, after the warm-up "
        "(softjax's compilation, Newton's kernel build or cache load plus one frame, one frame "
        "for MuJoCo); tet-frames/s = tets x bodies x frames / run s. Rest sag: the drop of "
        "the top surface's mean height over the bottom surface's, relative to the undeformed "
        "height, at the last frame (body 0); volume likewise. The load column is the "
        "1-minute load average before and after each case. Newton's first run on a machine "
        "builds warp's CPU kernels (about 5 minutes on 2 loaded cores; then cached under "
        "~/.cache/warp); on the CPU its steps are bound by warp's per-launch overhead "
        "(about 50 kernel launches a substep, each over all worlds at once).\n\n"
        + table(rows) + "\n\n" + ratio_table(rows) + "\n"
    )
    write_section(args.output, "Peers", body)
    print(f"\nwrote the Peers section of {args.output}")


if __name__ == "__main__":
    main()
