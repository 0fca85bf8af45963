"""The app's run records and error paths, in-process and without compiling a scheme:
where runs live, what a resume runs with, a crash's summary, the messages of bad input,
the sweep table, and the package's public face. (tests/test_app.py runs the app end to end.)
"""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from experiments import config as app_config
from experiments import reproductions, resume, runner, sweep
from softjax.coevo import schemes

ROOT = Path(__file__).resolve().parents[1]


def _compose(*overrides, hydra=False):
    app_config.register()
    with initialize_config_module(config_module="experiments.conf", version_base="1.3"):
        return compose("config", overrides=list(overrides), return_hydra_config=hydra)


# -------------------------------------------------------------------- where runs live
@pytest.mark.parametrize("overrides, group", [
    ((), "developmental"),
    (("scheme=gait_material",), "gait_material"),
    (("experiment=resolution_scaling",), "resolution_scaling"),
    (("experiment=dev_trajectory", "outputs_root=elsewhere"), "dev_trajectory"),
])
def test_runs_are_grouped_by_scheme_and_reproductions_by_experiment(overrides, group):
    cfg = _compose(*overrides, hydra=True)
    root = cfg.outputs_root
    assert Path(cfg.hydra.run.dir).parent == Path(root) / group
    assert resume.run_group(cfg) == group


# -------------------------------------------------------------------- what a resume runs
def _saved_run(folder: Path, *overrides) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    cfg = _compose(*overrides)
    (folder / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    return folder


def test_resume_runs_with_the_run_folders_own_config(tmp_path):
    folder = _saved_run(tmp_path / "x", "scheme=gait_muscle", "preset=smoke",
                        "scheme.population=6", "sim.substeps=20")
    line = ["resume=true", f"run_dir={folder}"]
    cfg = resume.resumed_config(_compose(*line), folder, overrides=line)
    assert cfg.scheme.name == "gait_muscle" and cfg.preset.name == "smoke"
    assert cfg.scheme.population == 6 and cfg.sim.substeps == 20
    assert cfg.resume and cfg.run_dir == str(folder)
    # What the command line states changes it; restating the run's own scheme does not.
    line = ["resume=true", f"run_dir={folder}", "scheme=gait_muscle",
            "scheme.generations_each=9"]
    cfg = resume.resumed_config(_compose(*line), folder, overrides=line)
    assert cfg.scheme.generations_each == 9 and cfg.scheme.population == 6
    # A different scheme is a different config (the checkpoint then refuses it).
    line = ["resume=true", f"run_dir={folder}", "scheme=developmental"]
    assert resume.resumed_config(_compose(*line), folder, overrides=line).scheme.name == \
        "developmental"
    # An edit to config.yaml is what the resume runs, not silently dropped.
    text = (folder / "config.yaml").read_text().replace("population: 6", "population: 5")
    (folder / "config.yaml").write_text(text)
    line = ["resume=true", f"run_dir={folder}"]
    assert resume.resumed_config(_compose(*line), folder, overrides=line).scheme.population == 5
    # ... and a typo in it is named.
    (folder / "config.yaml").write_text(text.replace("population: 5", "populaton: 5"))
    with pytest.raises(ValueError, match="populaton"):
        resume.resumed_config(_compose(*line), folder, overrides=line)


def test_resume_keeps_the_sim_its_checkpoint_ran_with(tmp_path):
    # config.yaml leaves the scheme's sim defaults null; a default changed since the run
    # started (gait muscles became contractile) must not change the run, so a
    # resume takes them from the checkpoint; a field the checkpoint predates gets the value
    # that did what the run did; what the command line states still decides
    from experiments.checkpoint import Checkpointer

    folder = _saved_run(tmp_path / "x", "scheme=gait_muscle", "preset=smoke")
    assert OmegaConf.load(folder / "config.yaml").sim.muscle_model is None
    assert schemes.GAIT_SIM.muscle_model == "contract"
    ckpt = Checkpointer(folder / "checkpoints")
    ran = {"substeps": 20, "viscosity": 0.25}  # written before muscle_model existed
    ckpt.save(3, {"generation": jnp.int32(3)},
              {"scheme": "gait_muscle", "seed": 0, "config": {"sim": ran}, "state": {}})
    ckpt.close()
    line = ["resume=true", f"run_dir={folder}"]
    cfg = resume.resumed_config(_compose(*line), folder, overrides=line)
    assert (cfg.sim.substeps, cfg.sim.viscosity, cfg.sim.muscle_model) == (20, 0.25, "force")
    assert app_config.library_config(cfg)[1].sim.muscle_model == "force"
    line = ["resume=true", f"run_dir={folder}", "sim.substeps=40"]
    cfg = resume.resumed_config(_compose(*line), folder, overrides=line)
    assert (cfg.sim.substeps, cfg.sim.viscosity) == (40, 0.25)
    # a run without a checkpoint yet resumes with today's defaults
    bare = _saved_run(tmp_path / "y", "scheme=gait_muscle", "preset=smoke")
    line = ["resume=true", f"run_dir={bare}"]
    cfg = resume.resumed_config(_compose(*line), bare, overrides=line)
    assert app_config.library_config(cfg)[1].sim.muscle_model == "contract"


def test_a_run_older_than_a_sim_field_is_replayed_as_it_ran(tmp_path):
    # a run whose config.yaml and checkpoint predate `sim.muscle_model` ran force muscles:
    # its replays, viewers and reports (`resume.run_config`) simulate those, not today's
    # contractile default
    from experiments.checkpoint import Checkpointer

    folder = _saved_run(tmp_path / "old", "scheme=gait_muscle", "preset=smoke")
    saved = OmegaConf.load(folder / "config.yaml")
    del saved.sim["muscle_model"]
    OmegaConf.save(saved, folder / "config.yaml")
    ckpt = Checkpointer(folder / "checkpoints")
    ckpt.save(1, {"generation": jnp.int32(1)},
              {"scheme": "gait_muscle", "seed": 0, "config": {"sim": {"substeps": 32}},
               "state": {}})
    ckpt.close()
    library = app_config.library_config(resume.run_config(folder))[1]
    assert (library.sim.muscle_model, library.sim.substeps) == ("force", 32)


def test_resume_refuses_another_kind_of_run(tmp_path):
    folder = _saved_run(tmp_path / "repro", "experiment=resolution_scaling", "preset=smoke")
    line = ["resume=true", f"run_dir={folder}"]
    assert resume.resumed_config(_compose(*line), folder, overrides=line).experiment.name == \
        "resolution_scaling"
    line = ["resume=true", f"run_dir={folder}", "experiment=none"]
    with pytest.raises(ValueError, match="holds an experiment=resolution_scaling run"):
        resume.resumed_config(_compose(*line), folder, overrides=line)


@pytest.mark.parametrize("make, message", [
    (lambda p: None, "does not exist"),
    (lambda p: p.mkdir(), "holds no checkpoint"),
])
def test_resume_names_what_is_wrong_with_run_dir(tmp_path, make, message):
    folder = tmp_path / "nowhere"
    make(folder)
    with pytest.raises(ValueError, match=f"run_dir='{folder}' {message}"):
        resume.resolve_run_dir(_compose("resume=true", f"run_dir={folder}"))


# -------------------------------------------------------------------- a crash
@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class _State:
    generation: jax.Array
    value: jax.Array


@dataclasses.dataclass(frozen=True)
class _Config:
    population: int = 2
    generations: int = 5


class _CrashingScheme:
    """A scheme whose third generation raises."""

    name = "toy"
    populations = ("",)
    plots = schemes.Plots(switch_column="stage", switch_label="stage change")

    @staticmethod
    def record(metrics, config):
        return {}

    @staticmethod
    def evaluations_per_generation(config):
        return config.population

    @staticmethod
    def init(key, config):
        return _State(jnp.int32(0), jnp.zeros(2))

    @staticmethod
    def num_generations(config):
        return config.generations

    @staticmethod
    def best(state, config):
        return {"scheme": "toy", "generation": int(state.generation), "fitness": 0.0}

    @staticmethod
    def run_generation(state, config):
        g = int(state.generation)
        if g == 2:
            raise RuntimeError("solver exploded")
        return _State(state.generation + 1, state.value + 1), \
            {"generation": g, "best": 0.1 * g, "wall_seconds": 0.01}


def test_a_crash_mid_run_writes_a_failed_summary(tmp_path):
    app = OmegaConf.create({"checkpoint": {"every": 1, "keep": 3}, "render": {"enabled": False},
                            "progress": {"bar": False}})
    job = runner.Job("toy", _CrashingScheme, _Config(), 0, tmp_path / "run", app)
    with pytest.raises(RuntimeError, match="solver exploded"):
        runner.evolve(job)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "failed"
    assert summary["error"] == "RuntimeError: solver exploded"
    assert summary["generations_done"] == 2 and summary["checkpoint"] == 2
    assert "resume=true" in summary["resume"]


# -------------------------------------------------------------------- bad input
def test_resolution_switches_error_names_the_app_keys_and_the_fix():
    with pytest.raises(ValueError) as err:
        app_config.library_config(_compose("scheme=gait_material", "mesh.switches=3"))
    message = str(err.value)
    assert "mesh.switches=3" in message and "mesh.resolution" in message
    assert "'high' or finer" in message


def test_truncated_source_run_summary_is_named(tmp_path):
    source = tmp_path / "source"
    source.mkdir()
    (source / "summary.json").write_text('{"scheme": "developmental", "be')
    cfg = _compose("experiment=dev_trajectory", "preset=smoke",
                   f"experiment.source_run={source}")
    with pytest.raises(ValueError, match=f"{source / 'summary.json'} is not valid JSON"):
        reproductions.dev_trajectory(cfg, tmp_path / "run")


def test_a_failed_start_prints_the_message_alone_and_leaves_no_folder(tmp_path):
    folder = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "experiments.main", "preset=smoke", "mesh.resolution=med",
         f"hydra.run.dir={folder}", "compile_cache=null"],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2, out
    assert "mesh.resolution='med' does not apply to scheme=developmental" in out
    assert "Traceback" not in out
    assert not folder.exists()


# -------------------------------------------------------------------- a sweep's table
def test_sweep_summary_lists_every_job(tmp_path):
    for job, (seed, best) in enumerate([(0, 0.02), (1, 0.03)]):
        folder = tmp_path / str(job)
        (folder / ".hydra").mkdir(parents=True)
        (folder / ".hydra" / "overrides.yaml").write_text(f"- seed={seed}\n")
        (folder / "summary.json").write_text(json.dumps(
            {"scheme": "gait_muscle", "seed": seed, "status": "complete",
             "best_fitness": best}))
    (tmp_path / "2" / ".hydra").mkdir(parents=True)  # a job that never started
    rows = sweep.summarise(tmp_path)
    assert [r["job"] for r in rows] == [0, 1, 2]
    assert [r["best_fitness"] for r in rows] == [0.02, 0.03, None]
    assert rows[2]["status"] == "missing" and rows[1]["overrides"] == "seed=1"
    assert (tmp_path / "multirun.csv").read_text().count("\n") == 4
    assert (tmp_path / "multirun.png").stat().st_size > 1000


# -------------------------------------------------------------------- the public face
def test_package_is_discoverable():
    script = ("import softjax, importlib.metadata as m\n"
              "assert softjax.__version__ == m.version('softjax'), softjax.__version__\n"
              "assert softjax.physics.simulate is not None\n"
              "assert softjax.__doc__ and 'physics' in dir(softjax)\n"
              "p = softjax.physics\n"
              "assert not {'jax', 'jnp', 'np'} & set(dir(p)), 'physics re-exports jax'\n"
              "assert all(hasattr(p, n) for n in p.__all__)\n"
              "for name in ('mesh', 'lsystem', 'coevo', 'sharding', 'compiler'):\n"
              "    mod = getattr(softjax, name)\n"
              "    assert all(hasattr(mod, n) for n in mod.__all__), name\n")
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_the_app_starts_without_the_plotting_and_mesh_file_libraries():
    # matplotlib, trimesh (with networkx and scipy), meshio: a second or more of every
    # start-up (a `--help`, each sweep job, each test's subprocess), imported where used
    code = ("import sys, experiments.main; print(sorted(m for m in ('matplotlib', 'meshio', "
            "'networkx', 'scipy', 'trimesh') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_help_lists_the_user_facing_choices_not_internal_groups():
    proc = subprocess.run([sys.executable, "-m", "experiments.main", "--help"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    for word in ("scheme=developmental|gait_muscle|gait_material", "preset=smoke|quick|paper",
                 "experiment=", "resume=true", "run_dir=PATH", "seed=", "sim.<field>"):
        assert word in text, word
    assert "scheme_preset" not in text and "experiment_preset" not in text
