"""Checkpoints of the app (experiments/checkpoint.py): round trip, refusal of an incompatible
fingerprint, atomicity against a half-written step, resume lookup and signal handling.
In-process and tiny: no scheme is run here (tests/test_app.py runs the app end to end)."""

import dataclasses
import os
import signal

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import config as app_config
from experiments.checkpoint import (
    Checkpointer,
    CorruptCheckpoint,
    GracefulStop,
    IncompatibleCheckpoint,
    abstract_state,
    find_resumable,
    holds_checkpoint,
)
from softjax.coevo import developmental


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class _State:
    key: jax.Array
    generation: jax.Array
    population: jax.Array


def _state(generation=3, population=4, seed=0):
    key = jax.random.key(seed)
    return _State(jax.random.key_data(key), jnp.int32(generation),
                  jax.random.normal(key, (population, 2)))


def _fingerprint(state, population=4, seed=0):
    config = developmental.Config(population=population, generations=5)
    return app_config.fingerprint("developmental", config, seed, state)


def test_save_restore_round_trip_and_keep(tmp_path):
    ckpt = Checkpointer(tmp_path / "checkpoints", keep=2)
    states = {g: _state(g) for g in (2, 4, 6)}
    for g, s in states.items():
        ckpt.save(g, s, _fingerprint(s))
    assert ckpt.latest_step() == 6
    assert sorted(int(p.name) for p in (tmp_path / "checkpoints").iterdir()) == [4, 6]
    abstract = jax.eval_shape(lambda: states[6])
    restored = ckpt.restore(6, abstract)
    assert isinstance(restored, _State)
    for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(states[6]), strict=True):
        np.testing.assert_array_equal(a, b)
        assert a.dtype == b.dtype
    assert ckpt.fingerprint(6)["digest"] == _fingerprint(states[6])["digest"]


def test_incompatible_fingerprint_is_refused_naming_each_difference(tmp_path):
    ckpt = Checkpointer(tmp_path / "checkpoints")
    saved = _state(population=4)
    ckpt.save(1, saved, _fingerprint(saved, population=4))
    bigger = _state(population=6)
    with pytest.raises(IncompatibleCheckpoint) as err:
        ckpt.check_compatible(1, _fingerprint(bigger, population=6, seed=1))
    message = str(err.value)
    assert "scheme.population: checkpoint 4, now 6" in message
    assert "seed: checkpoint 0, now 1" in message
    assert "state.population" in message and "[4, 2]" in message and "[6, 2]" in message
    # A longer run of the same config is compatible (extending a finished run).
    longer = app_config.fingerprint("developmental",
                                    developmental.Config(population=4, generations=50), 0, saved)
    ckpt.check_compatible(1, longer)
    # ...but not under the linear iteration schedule, which reads the run length.
    linear = dict(_fingerprint(saved), config={**_fingerprint(saved)["config"],
                                               "iteration_schedule": "linear"})
    changed = dict(linear, config={**linear["config"], "generations": 50})
    assert any("scheme.generations" in d
               for d in app_config.fingerprint_differences(linear, changed))
    other = dict(_fingerprint(saved), scheme="gait_muscle")
    assert app_config.fingerprint_differences(_fingerprint(saved), other) == [
        "scheme: checkpoint 'developmental', now 'gait_muscle'"]


def test_a_field_added_since_the_checkpoint_is_compatible_at_its_old_behaviour():
    # a run written before SimConfig.muscle_radius existed resumes while it stays 0 (point
    # muscles, what it did then), whatever the field's default, and is refused if the resume
    # changes it; a field the checkpoint lacks that is not a known addition is a difference
    saved = _state()
    current = _fingerprint(saved)
    sim = {**current["config"]["sim"], "muscle_radius": 0.0}
    current = dict(current, config={**current["config"], "sim": sim})
    old_sim = {k: v for k, v in sim.items() if k != "muscle_radius"}
    written = dict(current, config={**current["config"], "sim": old_sim})
    assert app_config.ADDED_FIELDS["sim.muscle_radius"] == 0.0
    assert app_config.fingerprint_differences(written, current) == []
    changed = dict(current, config={**current["config"], "sim": {**sim, "muscle_radius": 0.02}})
    assert app_config.fingerprint_differences(written, changed) == [
        "sim.muscle_radius: checkpoint '(absent)', now 0.02"]
    no_substeps = {k: v for k, v in sim.items() if k != "substeps"}
    written = dict(current, config={**current["config"], "sim": no_substeps})
    assert app_config.fingerprint_differences(written, current) == [
        f"sim.substeps: checkpoint '(absent)', now {sim['substeps']!r}"]


def test_half_written_step_is_invisible(tmp_path):
    folder = tmp_path / "checkpoints"
    ckpt = Checkpointer(folder)
    s = _state(2)
    ckpt.save(2, s, _fingerprint(s))
    # What a process killed while saving step 4 leaves behind: orbax's temporary folder.
    (folder / "4.orbax-checkpoint-tmp-1234567").mkdir()
    (folder / "4.orbax-checkpoint-tmp-1234567" / "state").mkdir()
    fresh = Checkpointer(folder)
    assert fresh.latest_step() == 2
    restored = fresh.restore(2, jax.eval_shape(lambda: s))
    assert int(restored.generation) == 2


def test_abstract_state_is_the_restore_target_of_a_real_init(tmp_path):
    config = developmental.Config(population=4, generations=2, iterations=2, max_tets=16,
                                  steps=400, cycle_period=100, fitness_window=3)
    abstract, state = abstract_state(developmental.init, jax.random.key(0), config)
    assert abstract.grammar.population.shape == (4, 7, 5)
    assert abstract.grammar.population.dtype == jnp.int32
    ckpt = Checkpointer(tmp_path / "checkpoints")
    ckpt.save(0, state, app_config.fingerprint("developmental", config, 0, abstract))
    restored = ckpt.restore(0, abstract)
    assert type(restored) is type(state)
    for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(state), strict=True):
        np.testing.assert_array_equal(a, b)


def test_find_resumable_picks_the_latest_started_run_with_a_checkpoint(tmp_path):
    root = tmp_path / "outputs"
    runs = {}
    for name in ("2026-01-01_10-00-00", "2026-01-02_09-00-00", "2026-01-03_08-00-00"):
        runs[name] = root / "gait_muscle" / name
        runs[name].mkdir(parents=True)
    for name in ("2026-01-01_10-00-00", "2026-01-02_09-00-00"):
        s = _state()
        Checkpointer(runs[name] / "checkpoints").save(1, s, _fingerprint(s))
    # The newest folder has no checkpoint (a run that died at start-up): it is skipped.
    assert find_resumable(root, "gait_muscle") == runs["2026-01-02_09-00-00"]
    assert find_resumable(root, "gait_muscle", exclude=runs["2026-01-02_09-00-00"]) == \
        runs["2026-01-01_10-00-00"]
    assert find_resumable(root, "developmental") is None


def test_resume_lookup_tells_a_reproduction_from_an_ordinary_run(tmp_path):
    root = tmp_path / "outputs"
    repro = root / "gait_material" / "2026-01-01_10-00-00"  # where older versions put them
    s = _state()
    Checkpointer(repro / "runs" / "low_0" / "checkpoints").save(1, s, _fingerprint(s))
    (repro / "config.yaml").write_text("experiment:\n  name: resolution_scaling\n")
    # Its checkpoints are its sub-runs': not an ordinary run's to resume.
    assert not holds_checkpoint(repro)
    assert holds_checkpoint(repro, experiment="resolution_scaling")
    assert find_resumable(root, "gait_material") is None
    assert find_resumable(root, "gait_material", "resolution_scaling") == repro
    assert find_resumable(root, "gait_material", "dev_iterations") is None


def _truncate_a_state_file(step_dir):
    files = sorted(p for p in (step_dir / "state").rglob("*") if p.is_file()
                   and p.stat().st_size > 0 and "metadata" not in p.name)
    assert files, f"no data file under {step_dir / 'state'}"
    files[0].write_bytes(b"")


@pytest.mark.parametrize("damage", ["state", "fingerprint"])
def test_unreadable_newest_checkpoint_falls_back_to_the_one_before(tmp_path, damage):
    folder = tmp_path / "checkpoints"
    ckpt = Checkpointer(folder, keep=3)
    states = {g: _state(g) for g in (2, 4)}
    for g, s in states.items():
        ckpt.save(g, s, _fingerprint(s))
    if damage == "state":
        _truncate_a_state_file(folder / "4")
    else:
        (folder / "4" / "fingerprint" / "metadata").write_text('{"scheme": "devel')
    fresh = Checkpointer(folder, keep=3)
    abstract = jax.eval_shape(lambda: states[4])
    with pytest.raises(CorruptCheckpoint, match=str(folder / "4")):
        if damage == "state":
            fresh.restore(4, abstract)
        else:
            fresh.fingerprint(4)
    step, restored = fresh.restore_latest(abstract, _fingerprint(states[2]))
    assert step == 2 and int(restored.generation) == 2
    # The unreadable one is kept, out of the way, and generation 4 can be saved again.
    assert (tmp_path / "checkpoints_corrupt" / "4").is_dir()
    assert fresh.all_steps() == [2]
    fresh.save(4, states[4], _fingerprint(states[4]))
    assert int(fresh.restore(4, abstract).generation) == 4


def test_no_readable_checkpoint_is_an_error_naming_the_folder(tmp_path):
    folder = tmp_path / "checkpoints"
    s = _state(2)
    Checkpointer(folder).save(2, s, _fingerprint(s))
    _truncate_a_state_file(folder / "2")
    with pytest.raises(CorruptCheckpoint, match="no checkpoint of this run could be read"):
        Checkpointer(folder).restore_latest(jax.eval_shape(lambda: s), _fingerprint(s))


def test_graceful_stop_turns_sigterm_into_a_flag():
    before = signal.getsignal(signal.SIGTERM)
    with GracefulStop() as stop:
        assert not stop.requested
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.requested and stop.signal == "SIGTERM"
    assert signal.getsignal(signal.SIGTERM) is before
