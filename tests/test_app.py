"""The Hydra app end to end (`python -m experiments.main` in a subprocess, smoke preset):
every promised output of every scheme, start-up errors, kill/resume equality, refusal of an
incompatible checkpoint, a joblib sweep; and, in-process, the config mirror, the presets
against the paper's numbers, the metrics log and the renderer's orientation.

The subprocesses share one JAX compilation cache (a session temp folder), so only the first
run of each scheme compiles.
"""

import dataclasses
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import imageio.v3 as iio
import meshio
import numpy as np
import pytest
import trimesh
import yaml
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf
from PIL import Image

from experiments import config as app_config
from experiments import outputs, render
from softjax import lsystem, physics
from softjax import mesh as meshlib
from softjax.coevo import SCHEMES

ROOT = Path(__file__).resolve().parents[1]
SCHEME_NAMES = sorted(SCHEMES)


def app_command(*overrides, cache):
    # Hydra's flags (-m, --cfg) must come before the key=value overrides.
    flags = [o for o in overrides if o.startswith("-")]
    rest = [o for o in overrides if not o.startswith("-")]
    return [sys.executable, "-m", "experiments.main", *flags, f"compile_cache={cache}", *rest]


def run_app(*overrides, cache, timeout=900, check=True, env=None):
    """`python -m experiments.main *overrides` (with `env` added to the environment);
    returns the CompletedProcess."""
    cmd = app_command(*overrides, cache=cache)
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          env=None if env is None else {**os.environ, **env})
    if check and proc.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout}\n"
                             f"{proc.stderr}")
    return proc


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory, compile_cache):
    """Every scheme's smoke run, started together on first use (compilation is mostly
    single-threaded, so they share the cores): `smoke_run(name)` is its run folder."""
    folders, procs = {}, {}

    def get(name):
        if not folders:
            for scheme in SCHEME_NAMES:
                folders[scheme] = tmp_path_factory.mktemp(f"run_{scheme}")
                cmd = app_command(f"scheme={scheme}", "preset=smoke",
                                  f"hydra.run.dir={folders[scheme]}", cache=compile_cache)
                procs[scheme] = (cmd, subprocess.Popen(cmd, cwd=ROOT, text=True,
                                                       stdout=subprocess.PIPE,
                                                       stderr=subprocess.STDOUT))
        cmd, proc = procs[name]
        out, _ = proc.communicate(timeout=1800)  # generous: compilation on a loaded machine
        if proc.returncode != 0:
            raise AssertionError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{out}")
        return folders[name]

    yield get
    for _, proc in procs.values():
        if proc.poll() is None:
            proc.kill()


def library_of(folder):
    """The registry entry and library Config of a finished run's folder."""
    return app_config.library_config(OmegaConf.load(folder / "config.yaml"))


def _strip_wall_clock(rows):
    return [{k: v for k, v in r.items() if k not in outputs.WALL_CLOCK_FIELDS} for r in rows]


# -------------------------------------------------------------------- outputs
@pytest.mark.parametrize("name", SCHEME_NAMES)
def test_smoke_run_writes_every_output(smoke_run, name):
    folder = smoke_run(name)
    resolved = yaml.safe_load((folder / "config.yaml").read_text())
    assert (folder / ".hydra" / "config.yaml").exists()
    assert resolved["scheme"]["name"] == name and resolved["preset"]["name"] == "smoke"
    entry, library = library_of(folder)
    total = entry.num_generations(library)
    best = json.loads((folder / "best" / "best.json").read_text())
    grown = "rules" in best  # a grammar's body, not the caterpillar

    # Metrics: one row per generation, in both files, with the promised columns.
    rows = outputs.read_rows(folder / "metrics.jsonl")
    assert [r["generation"] for r in rows] == list(range(1, total + 1))  # counted from 1
    with open(folder / "metrics.csv") as f:
        csv_rows = list(__import__("csv").DictReader(f))
    assert len(csv_rows) == total
    assert [float(r["best"]) for r in csv_rows] == pytest.approx([r["best"] for r in rows])
    for prefix in entry.populations:
        for stat in ("best", "mean", "median"):
            assert f"{prefix}{stat}" in rows[0]
    assert {"evaluations", "wall_seconds", "evals_per_second"} <= set(rows[0])
    assert any("diversity" in k for k in rows[0])
    assert entry.plots.switch_column in rows[0]
    step = entry.evaluations_per_generation(library)
    assert [r["evaluations"] for r in rows] == [step * (g + 1) for g in range(total)]
    assert all(r["best"] is not None and r["best"] >= r["mean"] for r in rows)

    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["generations_done"] == total
    assert summary["best_fitness_last_generation"] == rows[-1]["best"]
    assert summary["best_fitness"] == max(r["best"] for r in rows)
    found = summary["best_found_in_generation"]
    assert rows[found - 1]["best"] == summary["best_fitness"]
    assert all(r["best"] < summary["best_fitness"] for r in rows[:found - 1])
    # One count of generations: metrics rows, best.json, genome.txt and checkpoints.
    assert sorted(int(p.name) for p in (folder / "checkpoints").iterdir())[-1] == total
    # The exported rollout is the best individual's: replaying it scores what evolution saw.
    # Not for random grown bodies: alone and in a batch their float rounding differs (1e-7 m
    # after a step), and their small tets amplify it about tenfold every 15 steps, so a
    # 250-step replay scores a different distance; it must still be a real one.
    if grown:
        assert np.isfinite(summary["replayed_fitness"]) and summary["replayed_fitness"] > 0
    else:
        assert summary["replayed_fitness"] == pytest.approx(summary["best_fitness_last_generation"],
                                                            rel=1e-3, abs=1e-5)
        # how the last best moves: its distance is the fitness it was scored (`distance`)
        loco = summary["locomotion"]
        assert loco["kind"] in ("gait", "transient")
        assert loco["distance"] == pytest.approx(summary["replayed_fitness"], rel=1e-3, abs=1e-5)
        assert loco["kind"] == "transient" or loco["second_half"] >= 0.4 * loco["distance"]

    # Plots: valid PNGs.
    pngs = ["fitness.png"] + [f"{plot}.png" for plot in entry.plots.extra]
    for png in pngs:
        with Image.open(folder / png) as img:
            assert img.format == "PNG" and img.size[0] > 300
    for f in summary["files"]:
        assert (folder / f).exists(), f

    # The genome as text.
    text = (folder / "best" / "genome.txt").read_text()
    if grown:
        # The whole file parses: its header is a comment.
        np.testing.assert_array_equal(lsystem.parse(text), np.asarray(best["genome"]))
    else:
        rows_of_muscles = [ln for ln in text.splitlines() if ln.strip()[:1].isdigit()]
        assert len(rows_of_muscles) == len(best["gait"]) > 0

    # STL: closed and of positive volume, in millimetres (the header says so); for the
    # caterpillar, the volume of its tets (m^3 x 1e9).
    stl = trimesh.load(folder / "best" / "body.stl", force="mesh")
    assert stl.is_watertight and stl.volume > 0
    assert meshlib.io.stl_unit(folder / "best" / "body.stl") == "mm"
    if not grown:
        body = meshlib.caterpillar("low")
        volume = float(physics.volume(body))
        assert stl.volume == pytest.approx(1e9 * volume, rel=1e-4)

    # The viewer pages, linked from summary.json: self-contained, at most 10 MB, the
    # generations page showing the first generation's best and the last's.
    viewer = summary["viewer"]
    for page, size in ((viewer["page"], viewer["bytes"]),
                       (viewer["generations_page"], viewer["generations_bytes"])):
        assert page in summary["files"] and (folder / page).stat().st_size == size <= 10e6
    assert viewer["frames"] == viewer["generations_frames"] == summary["render"]["frames"]
    assert viewer["generations"][0] == 1 and viewer["generations"][-1] == total
    history = outputs.read_rows(folder / "generations.jsonl")
    assert [b["generation"] for b in history] == list(range(1, total + 1))
    assert history[-1] == best

    # GIF and ParaView series: the same frames, times increasing, frame 0 at rest.
    gif = iio.imread(folder / "best" / "rollout.gif", index=None)
    assert gif.ndim == 4 and gif.shape[0] > 1
    assert gif.shape[0] == summary["render"]["frames"]
    pvd = folder / "best" / "paraview" / "rollout.pvd"
    sets = ElementTree.parse(pvd).getroot().findall("./Collection/DataSet")
    assert len(sets) == gif.shape[0]
    times = [float(s.get("timestep")) for s in sets]
    assert times == sorted(times) and times[0] == 0.0
    files = [pvd.parent / s.get("file") for s in sets]
    assert all(f.exists() and f.suffix == ".vtu" for f in files)
    first, last = meshio.read(files[0]), meshio.read(files[-1])
    assert len(first.cells_dict["tetra"]) > 0
    np.testing.assert_allclose(first.point_data["displacement"], 0.0, atol=1e-6)
    assert np.abs(last.point_data["displacement"]).max() > 1e-5


# -------------------------------------------------------------------- start-up errors
@pytest.mark.parametrize("override, message", [
    ("scheme.bogus=1", "Key 'bogus' not in 'DevelopmentalConf'"),
    ("scheme.population=many", "could not be converted to Integer"),
    ("mesh.resolution=ultra", "Invalid value 'ultra'"),
])
def test_bad_config_fails_at_start_up(tmp_path, override, message):
    # A cache of its own that keeps every compilation, however small: after the failed
    # start it must hold none, so nothing was compiled before the error.
    cache = tmp_path / "cache"
    proc = run_app("preset=smoke", override, f"hydra.run.dir={tmp_path / 'run'}",
                   cache=cache, check=False,
                   env={"JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
                        "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0"})
    assert proc.returncode != 0
    assert message in proc.stderr + proc.stdout
    assert not (tmp_path / "run" / "metrics.jsonl").exists()
    assert not cache.exists() or not any(cache.iterdir())


# -------------------------------------------------------------------- checkpoints
def _snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_killed_run_resumes_to_the_unbroken_result(smoke_run, tmp_path, compile_cache):
    unbroken = smoke_run("gait_material")
    killed = tmp_path / "killed"
    cmd = app_command("scheme=gait_material", "preset=smoke", "render.enabled=false",
                      f"hydra.run.dir={killed}", cache=compile_cache)
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 600
        # Orbax renames a step folder into place only when it is complete.
        while not (killed / "checkpoints" / "2").is_dir():
            assert proc.poll() is None, "the run ended before its first checkpoint"
            assert time.time() < deadline
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    total = len(outputs.read_rows(unbroken / "metrics.jsonl"))
    assert len(outputs.read_rows(killed / "metrics.jsonl")) < total  # killed midway
    assert not (killed / "summary.json").exists()

    # The command the app prints on a stop: the run's own config.yaml supplies the rest.
    proc = run_app("resume=true", f"run_dir={killed}",
                   f"hydra.run.dir={tmp_path / 'resume_invocation'}", cache=compile_cache)
    assert "resumed from the checkpoint at generation" in proc.stdout + proc.stderr
    assert "resumed from the checkpoint" in (killed / "main.log").read_text()
    assert not (tmp_path / "resume_invocation").exists()  # nothing of the run's there
    invocations = yaml.safe_load((killed / "invocations.yaml").read_text())
    assert [i["resume"] for i in invocations] == [False, True]
    want = _strip_wall_clock(outputs.read_rows(unbroken / "metrics.jsonl"))
    got = _strip_wall_clock(outputs.read_rows(killed / "metrics.jsonl"))
    assert got == want
    with open(killed / "metrics.csv") as f:
        assert sum(1 for _ in f) == total + 1
    assert json.loads((killed / "best" / "best.json").read_text()) == \
        json.loads((unbroken / "best" / "best.json").read_text())
    assert outputs.read_rows(killed / "generations.jsonl") == \
        outputs.read_rows(unbroken / "generations.jsonl")  # no generation twice or missing


@pytest.mark.parametrize("override, difference", [
    ("scheme.population=6", "scheme.population: checkpoint 4, now 6"),
    ("seed=1", "seed: checkpoint 0, now 1"),
    ("scheme=developmental", "scheme: checkpoint 'gait_material', now 'developmental'"),
])
def test_incompatible_checkpoint_is_refused_and_nothing_changes(smoke_run, tmp_path,
                                                                compile_cache, override,
                                                                difference):
    folder = smoke_run("gait_material")
    before = _snapshot(folder)
    proc = run_app("scheme=gait_material", "preset=smoke", override, "resume=true",
                   f"run_dir={folder}", f"hydra.run.dir={tmp_path / 'invocation'}",
                   cache=compile_cache, check=False)
    assert proc.returncode != 0
    assert difference in proc.stderr + proc.stdout
    assert "Nothing was changed" in proc.stderr + proc.stdout
    assert _snapshot(folder) == before


def test_joblib_multirun_sweep(tmp_path, compile_cache):
    sweep = tmp_path / "sweep"
    run_app("-m", "seed=0,1", "hydra/launcher=local",  # the shipped joblib config, 2 jobs
            "scheme=gait_muscle", "preset=smoke", "render.enabled=false",
            f"hydra.sweep.dir={sweep}", cache=compile_cache)
    summaries = [json.loads((sweep / str(i) / "summary.json").read_text()) for i in (0, 1)]
    assert [s["seed"] for s in summaries] == [0, 1]
    assert all(s["status"] == "complete" for s in summaries)
    first = outputs.read_rows(sweep / "0" / "metrics.jsonl")
    second = outputs.read_rows(sweep / "1" / "metrics.jsonl")
    assert len(first) == len(second) and first != second
    # One table across the jobs at the sweep's root.
    with open(sweep / "multirun.csv") as f:
        table = list(__import__("csv").DictReader(f))
    assert [int(r["seed"]) for r in table] == [0, 1]
    assert [float(r["best_fitness"]) for r in table] == \
        pytest.approx([s["best_fitness"] for s in summaries])
    assert all("seed=" in r["overrides"] for r in table)
    with Image.open(sweep / "multirun.png") as img:
        assert img.format == "PNG"


@pytest.mark.slow
@pytest.mark.parametrize("experiment", ["resolution_scaling", "dev_iterations",
                                        "dev_trajectory"])
def test_reproduction_at_smoke_scale(tmp_path, compile_cache, experiment):
    folder = tmp_path / experiment
    run_app(f"experiment={experiment}", "preset=smoke", f"hydra.run.dir={folder}",
            cache=compile_cache)
    resolved = yaml.safe_load((folder / "config.yaml").read_text())
    if experiment == "resolution_scaling":
        grid = resolved["experiment"]["grid"]
        table = (folder / "resolution_scaling.md").read_text().splitlines()
        rows = [ln for ln in table if ln.startswith("| ") and ln[2:3].isdigit()]
        assert [tuple(c.strip() for c in r.strip("|").split("|")[3:]) for r in rows] == \
            [tuple(cell.split(":")) for cell in grid]
        every = resolved["mesh"]["switch_every"]
        switched = outputs.read_rows(folder / "runs" / "medlow_1" / "metrics.jsonl")
        assert [r["resolution"] for r in switched] == \
            ["low"] * every + ["medlow"] * (len(switched) - every)
        assert (folder / "resolution_scaling.png").exists()
    elif experiment == "dev_iterations":
        counts = resolved["experiment"]["iterations"]
        for n in counts:
            rows = outputs.read_rows(folder / "runs" / f"iterations_{n}" / "metrics.jsonl")
            assert {r["iterations"] for r in rows} == {n}
        table = (folder / "dev_iterations.md").read_text()
        assert all(f"\n| {n} |" in table for n in counts)
    else:
        summary = json.loads((folder / "summary.json").read_text())
        data = json.loads((folder / "trajectory.json").read_text())
        limit = data["iteration_limit"]
        assert limit == resolved["scheme"]["iterations"]
        assert data["iterations"] == list(range(1, int(np.ceil(1.75 * limit)) + 1))
        assert data["normalised"][limit - 1] == pytest.approx(1.0)
        # The stage at the limit is the evolved body: it scores what evolution measured.
        assert data["fitness_at_limit"] == pytest.approx(summary["best_fitness_last_generation"],
                                                         rel=1e-3, abs=1e-5)
        assert (folder / "trajectory.png").exists()


# -------------------------------------------------------------------- in-process
@pytest.mark.parametrize("launcher, target, key, value", [
    ("local", "joblib_launcher.JoblibLauncher", "n_jobs", 2),
    ("slurm", "submitit_launcher.SlurmLauncher", "gpus_per_node", 1),
])
def test_shipped_launcher_configs_compose(launcher, target, key, value):
    app_config.register()
    with initialize_config_module(config_module="experiments.conf", version_base="1.3"):
        cfg = compose("config", overrides=[f"hydra/launcher={launcher}"],
                      return_hydra_config=True)
    assert cfg.hydra.launcher._target_.endswith(target)
    assert cfg.hydra.launcher[key] == value



def _compose(*overrides):
    app_config.register()
    with initialize_config_module(config_module="experiments.conf", version_base="1.3"):
        return compose("config", overrides=list(overrides))


def test_default_is_developmental_quick_and_every_library_field_is_a_key():
    cfg = _compose()
    assert (cfg.scheme.name, cfg.preset.name, cfg.experiment.name) == ("developmental",
                                                                       "quick", "none")
    for name, entry in SCHEMES.items():
        cfg = _compose(f"scheme={name}")
        keys = set(cfg.scheme) | {f"mesh.{k}" for k in SCHEMES[name].mesh_fields} | {"sim"}
        for field in dataclasses.fields(entry.Config):
            mesh_key = [k for k, v in SCHEMES[name].mesh_fields.items() if v == field.name]
            assert field.name in keys or f"mesh.{mesh_key[0]}" in keys, (name, field.name)
        assert set(cfg.sim) == {f.name for f in dataclasses.fields(physics.SimConfig)}


@pytest.mark.parametrize("name, expected", [
    # The paper: section 3 (2000 generations of each, see-saw every 200, 8000 steps),
    # section 4 (population 40, 100 generations, swap every 10th, 8000 steps), section 5.3
    # (population 20, 500 generations, 4000 steps, 20 iterations).
    ("gait_muscle", {"generations_each": 2000, "switch_every": 200, "steps": 8000}),
    ("gait_material", {"population": 40, "generations": 100, "swap_every": 10,
                       "steps": 8000}),
    ("developmental", {"population": 20, "generations": 500, "steps": 4000,
                       "iterations": 20}),
])
def test_paper_preset_has_the_papers_numbers(name, expected):
    entry, library = app_config.library_config(_compose(f"scheme={name}", "preset=paper"))
    assert isinstance(library, entry.Config)
    assert {k: getattr(library, k) for k in expected} == expected


def test_each_scheme_keeps_its_own_sim_unless_sim_is_set():
    # The gait schemes resolve their muscles with more substeps than grown bodies need.
    want = {name: entry.Config().sim for name, entry in SCHEMES.items()}
    assert want["gait_muscle"].substeps != want["developmental"].substeps
    for name, sim in want.items():
        _, library = app_config.library_config(_compose(f"scheme={name}"))
        assert library.sim == sim, name
        _, library = app_config.library_config(_compose(f"scheme={name}", "sim.dt=0.01"))
        assert library.sim == dataclasses.replace(sim, dt=0.01), name
    with pytest.raises(ValueError, match="substeps"):
        app_config.library_config(_compose("sim.substeps=0"))


def test_cpu_devices_split_the_host_before_jax_starts():
    # A fresh process: the split must come before JAX starts its backend.
    script = ("from experiments import config, devices\n"
              "devices.setup_devices(config.DevicesConf(cpu_devices=2))\n"
              "import jax\n"
              "from softjax import sharding\n"
              "print(len(jax.devices('cpu')), len(sharding.use_devices(None)))\n")
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["2", "2"]


@pytest.mark.parametrize("count, message", [
    (0, "devices.cpu_devices must be an int >= 1, got 0"),
    (True, "devices.cpu_devices must be an int >= 1, got True"),
    ("more", "devices.cpu_devices=(?P<n>\\d+): JAX already started its CPU backend with "
             "(?P<have>\\d+) device"),
])
def test_cpu_devices_bad_value_or_too_late_is_refused(count, message):
    import jax

    from experiments import devices

    have = len(jax.devices("cpu"))  # this test process's backend exists now
    with pytest.raises(ValueError, match=message):
        devices.split_cpu(have + 1 if count == "more" else count)


def test_overrides_reach_the_library_config():
    _, library = app_config.library_config(_compose(
        "scheme=gait_material", "mesh.resolution=med", "mesh.switches=2", "mesh.switch_every=5",
        "sim.substeps=6", "scheme.population=10"))
    assert (library.end_resolution, library.num_switches, library.population) == ("med", 2, 10)
    assert library.schedule.switch_generations == (5, 10)
    assert library.sim.substeps == 6 and library.schedule.stages == ("low", "medlow", "med")
    assert library.sim.muscle_force == SCHEMES["gait_material"].Config().sim.muscle_force
    with pytest.raises(ValueError, match="mesh.resolution"):
        app_config.library_config(_compose("mesh.resolution=med"))  # developmental: grown
    with pytest.raises(ValueError, match="last resolution switch"):
        app_config.library_config(_compose("scheme=gait_material", "preset=paper",
                                           "mesh.resolution=max", "mesh.switches=4"))


def test_metrics_log_drops_rows_after_the_checkpoint(tmp_path):
    log = outputs.MetricsLog(tmp_path)
    for g in range(1, 6):  # generations count from 1
        log.append({"generation": g, "best": 0.1 * g, "wall_seconds": 1.0})
    with open(tmp_path / "metrics.jsonl", "a") as f:
        f.write('{"generation": 6, "be')  # a writer killed mid-line
    resumed = outputs.MetricsLog(tmp_path, start_generation=3)
    resumed.append({"generation": 4, "best": 0.3, "wall_seconds": 2.0})
    assert [r["generation"] for r in outputs.read_rows(tmp_path / "metrics.jsonl")] == [1, 2, 3, 4]
    assert (tmp_path / "metrics.csv").read_text().count("\n") == 5
    with pytest.raises(ValueError, match="expected 1..7"):
        outputs.MetricsLog(tmp_path, start_generation=7)  # rows missing: refuse


def test_gif_shows_forward_motion_to_the_right(tmp_path):
    body = meshlib.place_on_ground(meshlib.box(3, 2, 2, cell=0.1))
    rest = np.asarray(body.vertices)
    steps = np.arange(8) * 10
    travel = np.array([0.3, 0.3, 0.0]) / np.sqrt(2)  # diagonal: the camera turns with it
    frames = rest[None] + (steps / steps[-1])[:, None, None] * travel
    centroid = rest.mean(0) + (np.arange(71) / 70)[:, None] * travel
    n = render.render_gif(body, frames, tmp_path / "a.gif", steps, centroid, 1 / 60,
                          width=320, height=200)
    gif = iio.imread(tmp_path / "a.gif", index=None)
    assert n == gif.shape[0] == 8

    def body_x(img):  # mean column of the body's blue pixels
        blue = (img[..., 2].astype(int) - img[..., 0] > 40) & (img[..., 2] > 80)
        return np.nonzero(blue)[1].mean()

    assert body_x(gif[-1]) > body_x(gif[0]) + 40


def test_paraview_series_round_trips_positions(tmp_path):
    body = meshlib.box(2, 1, 1, cell=0.1)
    rest = np.asarray(body.vertices)
    frames = np.stack([rest, rest + [0.0, 0.0, 0.01]])
    written = render.save_paraview(body, frames, [0.0, 0.5], tmp_path)
    assert written[-1].suffix == ".pvd" and len(written) == 3
    back = meshio.read(written[1])
    np.testing.assert_allclose(back.points, frames[1][np.asarray(body.vertex_mask)], atol=1e-6)
    np.testing.assert_allclose(back.point_data["displacement"][:, 2], 0.01, atol=1e-6)


def test_calibration_settings_and_configs_are_checked():
    from experiments import calibration

    assert calibration.parse_setting("16:1.0") == (16, 1.0)
    for bad in ("16", "16:x", "a:1"):
        with pytest.raises(Exception, match="substeps:muscle_force"):
            calibration.parse_setting(bad)
    sim = physics.SimConfig(substeps=32)
    for name in calibration.SLOW_TEST_RUNS:
        config = calibration.slow_test_config(name, sim)
        assert isinstance(config, SCHEMES[name].Config) and config.sim == sim
    with pytest.raises(ValueError, match="nope"):
        calibration.slow_test_config("nope", sim)
