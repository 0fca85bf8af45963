"""The experiments' statistics (experiments.stats, which names those of .statistics and the
.stats_<experiment> reports; .symmetry, .toppling, .calibration's ensembles) that RESULTS.md
quotes, checked on numbers whose answer is known and on a sweep folder laid out as the app
writes one."""

import itertools
import json

import numpy as np
import pytest
import yaml

from experiments import stats


def test_sign_flip_p_is_exact():
    # five differences of one sign: only the all-plus and all-minus patterns are as extreme
    assert stats.sign_flip_p([1.0, 2.0, 3.0, 4.0, 5.0]) == pytest.approx(2 / 32)
    # symmetric about 0: every pattern is at least as extreme as a mean of 0
    assert stats.sign_flip_p([1.0, -1.0]) == 1.0
    # one large positive and four small negative differences, counted by brute force
    d = np.array([4.0, -0.1, -0.1, -0.1, -0.1])
    count = sum(abs(np.mean(d * np.array(s))) >= abs(d.mean()) - 1e-12
                for s in itertools.product((1, -1), repeat=5))
    assert count == 32  # the 4 dominates: whatever the small ones' signs, |mean| >= 0.72
    assert stats.sign_flip_p(d) == pytest.approx(count / 32)
    with pytest.raises(ValueError, match="n=17"):
        stats.sign_flip_p(np.ones(17))


def test_bootstrap_interval_holds_the_mean_and_narrows_with_more_seeds():
    rng = np.random.default_rng(1)
    few, many = rng.normal(3.0, 1.0, 5), rng.normal(3.0, 1.0, 200)
    lo5, hi5 = stats.bootstrap_interval(few)
    lo, hi = stats.bootstrap_interval(many)
    assert lo5 < few.mean() < hi5 and lo < 3.0 < hi
    assert hi - lo < (hi5 - lo5) / 2
    assert all(np.isnan(stats.bootstrap_interval([1.0])))


def test_switch_ratios_compare_the_generations_either_side_of_a_mesh_change():
    rows = [{"resolution": "low", "best": 2.0}, {"resolution": "low", "best": 4.0},
            {"resolution": "med", "best": 1.0}, {"resolution": "med", "best": 3.0},
            {"resolution": "max", "best": 6.0}]
    assert stats.switch_ratios(rows) == [0.25, 2.0]


def _sweep(tmp_path, fitness):
    """A sweep folder as `-m seed=...` writes it: job folders 0..n-1, each with the sub-runs
    of `fitness` ({cell label: [per seed]}) complete, and a mesh switch in the switched runs."""
    grid = ["low:0", "med:0", "med:1"]
    for seed in range(len(fitness["low_0"])):
        job = tmp_path / str(seed)
        job.mkdir()
        (job / "config.yaml").write_text(yaml.safe_dump(
            {"seed": seed, "experiment": {"name": "resolution_scaling", "grid": grid}}))
        for label in ("low_0", "med_0", "med_1"):
            run = job / "runs" / label
            run.mkdir(parents=True)
            final = fitness[label][seed]
            meshes = ["low", "med"] if label == "med_1" else [label.split("_")[0]] * 2
            rows = [{"generation": 1, "best": 2 * final, "resolution": meshes[0], "stage": 0,
                     "wall_seconds": 10.0},
                    {"generation": 2, "best": final, "resolution": meshes[1],
                     "stage": int(meshes[1] != meshes[0]), "wall_seconds": 1.0}]
            (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
            (run / "summary.json").write_text(json.dumps(
                {"status": "complete", "best_fitness_last_generation": final}))
    return tmp_path


def test_a_sweep_is_paired_by_seed(tmp_path):
    fitness = {"low_0": [1.0, 1.0, 1.0, 1.0, 1.0], "med_0": [1.0, 2.0, 3.0, 4.0, 5.0],
               "med_1": [1.5, 2.4, 3.6, 4.1, 5.9]}  # switched beats static on every seed
    data = stats.resolution_scaling(_sweep(tmp_path, fitness))
    assert data["seeds"] == [0, 1, 2, 3, 4]
    assert data["fitness"][("med", 1)] == fitness["med_1"]
    r = stats.paired(data["fitness"][("med", 1)], data["fitness"][("med", 0)])
    assert (r["above"], r["below"], r["n"]) == (5, 0, 5)
    assert r["mean"] == pytest.approx(0.5) and 0 < r["low"] < 0.5 < r["high"]
    assert r["p"] == pytest.approx(2 / 32)
    # every switched run halves its best at the switch (2 final -> final)
    assert data["ratios"] == [0.5] * 5
    report = stats.resolution_scaling_report(data)
    assert "5 of 5 switches lowered" in report and "| med | 1 | 500.00" in report


def test_replays_are_stored_resumed_and_counted_per_cell(tmp_path):
    fitness = {"low_0": [1.0, 1.0, 1.0], "med_0": [1.0, 2.0, 3.0], "med_1": [1.5, 2.4, 3.6]}
    sweep = _sweep(tmp_path, fitness)
    data = stats.resolution_scaling(sweep)
    # a fake replay: every med_1 best loses half at 4x, the others keep 90 %
    calls = []

    def replay(run, factor):
        calls.append((run.name, factor))
        one = 0.01 * (1 + int(run.parent.parent.name))
        return one, one * (0.5 if run.name == "med_1" else 0.9)

    with_replays = stats.add_replays(data, sweep, 4, replay=replay)
    assert len(calls) == 9  # 3 cells x 3 seeds
    report = stats.resolution_scaling_report(with_replays)
    assert "| med | 1 | 20.00 ± 10.00 | 10.00 ± 5.00 | 0 of 3 |" in report
    assert "| low | 0 | 20.00 ± 10.00 | 18.00 ± 9.00 | 3 of 3 |" in report
    # a rerun reads the stored rows and replays nothing; another factor replays anew
    calls.clear()
    again = stats.add_replays(data, sweep, 4, replay=replay)
    assert calls == [] and again["replays"] == with_replays["replays"]
    stats.add_replays(data, sweep, 2, replay=replay)
    assert len(calls) == 9
    with pytest.raises(ValueError, match="replay factor"):
        stats.add_replays(data, sweep, 1, replay=replay)


def test_a_seed_with_an_unfinished_sub_run_is_left_out_of_every_cell(tmp_path):
    fitness = {"low_0": [1.0, 1.0, 1.0], "med_0": [1.0, 2.0, 3.0], "med_1": [1.0, 2.0, 3.0]}
    sweep = _sweep(tmp_path, fitness)
    (sweep / "1" / "runs" / "med_1" / "summary.json").write_text('{"status": "interrupted"}')
    data = stats.resolution_scaling(sweep)
    assert data["seeds"] == [0, 2]
    assert data["fitness"][("med", 0)] == [1.0, 3.0]  # still paired with med_1's seeds


def _long_run(tmp_path, bests, materials):
    """A run folder as `python -m experiments.main run_dir=...` leaves it mid-run: config,
    one metrics row a generation (best, both populations' bests, the best's friction) and
    generations.jsonl."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text(yaml.safe_dump(
        {"seed": 3, "preset": {"name": "paper"}, "mesh": {"resolution": "low"},
         "scheme": {"name": "gait_material", "population": 40, "generations": 100,
                    "steps": 8000}, "sim": {"substeps": 32}}))
    pairs = enumerate(zip(bests, materials, strict=True))
    rows = [{"generation": g + 1, "best": b, "gait_best": b, "material_best": b / 2,
             "resolution": "low", "stage": 0, "wall_seconds": 60.0 * (1 + g % 2),
             "best_material.friction": m} for g, (b, m) in pairs]
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (run / "generations.jsonl").write_text("".join(
        json.dumps({"generation": r["generation"], "fitness": r["best"]}) + "\n"
        for r in rows))
    return run


def test_one_long_run_reports_milestones_time_jumps_and_its_replay(tmp_path):
    # 12 generations; jumps (>= 10 %) at 2, 5 and 11, the material changing at 5 and 11 only
    bests = [1, 2, 2, 2, 3, 3, 3, 3, 3, 3, 4, 4]
    friction = [0.5, 0.5, 0.5, 0.5, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.1, 0.1]
    run = _long_run(tmp_path, [1e-3 * b for b in bests], friction)
    data = stats.single_run(run)
    assert data["seeds"] == [3] and not data["complete"] and data["ratios"] == []
    # 11 steps: 3 jumps, 2 with a new material; of the 8 others none changed it
    assert sorted(data["transitions"]) == [(False, False)] * 8 + [(True, False)] + \
        [(True, True)] * 2
    assert data["sources"] == ["gait"] * 3  # material_best is half of gait_best
    calls = []

    def replay(path, factor, best):
        calls.append((path, factor, best["generation"]))
        return best["fitness"], 0.9 * best["fitness"]

    report = stats.run_report(stats.add_run_replay(data, 4, replay=replay))
    assert calls == [(run, 4, 12)]  # the last generation's best, at the factor asked
    assert "running: 12 of 100 generations" in report
    assert "| best fitness (mm) | 1.00 | 3.00 |" in report  # generations 1 and 10 only
    assert "median 1.5 min a generation, so 0.3 h for its 12 generations" in report
    assert "4.00 mm at 1x, 3.60 mm at 4x the substeps (90 %)" in report
    assert "3 raised the best fitness" in report and "in 2 of them (67 %)" in report
    with pytest.raises(ValueError, match="replay factor"):
        stats.add_run_replay(data, 1, replay=replay)
    # a motion that gains 2 mm at 1 mm/s in its first 2 s (120 steps at 60 Hz) and then
    # stands still for 240 steps; without muscles it settles 0.5 mm
    d = np.concatenate([np.linspace(0, 2e-3, 121), np.full(240, 2e-3)])

    def motion(path, best):
        assert path == run and best["generation"] == 12
        return {"distance": d, "still": np.full(d.size, 5e-4), "dt": 1 / 60}

    with_motion = stats.add_run_motion(data, motion=motion)
    report = stats.run_report(with_motion)
    assert "1.00 mm at step 60, 2.00 mm at step 240, 2.00 mm at step 360" in report
    assert "over the second half it gains 0.00 mm (0.0000 mm/s" in report
    assert "settles 0.50 mm" in report
    stats.plot_run(with_motion, tmp_path / "run_stats.png")
    assert (tmp_path / "run_stats_motion.png").stat().st_size > 0
    with pytest.raises(FileNotFoundError, match="no config.yaml"):
        stats.single_run(tmp_path)
    (run / "metrics.jsonl").unlink()
    with pytest.raises(FileNotFoundError, match="no metrics.jsonl"):
        stats.single_run(run)


def test_a_fig14_sweep_pairs_iteration_counts_by_seed(tmp_path):
    fitness = {2: [0.001, 0.002, 0.001], 4: [0.010, 0.001, 0.020]}  # seed 1 gets worse
    for seed in range(3):
        job = tmp_path / str(seed)
        job.mkdir()
        (job / "config.yaml").write_text(yaml.safe_dump(
            {"seed": seed, "experiment": {"name": "dev_iterations", "iterations": [2, 4]},
             "scheme": {"population": 8, "max_tets": 96}}))
        for n in (2, 4):
            run = job / "runs" / f"iterations_{n}"
            run.mkdir(parents=True)
            (run / "metrics.jsonl").write_text(json.dumps(
                {"generation": 1, "best": fitness[n][seed], "num_tets_mean": 10.0 * n,
                 "overflowed": n // 2}) + "\n")
            (run / "summary.json").write_text(json.dumps(
                {"status": "complete", "best_fitness_last_generation": fitness[n][seed]}))
    data = stats.dev_iterations(tmp_path)
    assert data["seeds"] == [0, 1, 2] and data["counts"] == [2, 4]
    assert data["fitness"][4] == fitness[4] and data["tets"][4] == [40.0] * 3
    report = stats.dev_iterations_report(data)
    # 4 vs 2: +9, -1, +19 mm -> mean +9 mm, 2 seeds up, 1 down
    assert "| 4 vs 2 | 9.00 [" in report and "| 2/1 |" in report
    assert "capacity 96 tets" in report and "| 4 | 10.33 ± 9.50 |" in report


def test_a_sweep_whose_jobs_differ_in_layout_is_refused(tmp_path):
    # Cells are paired across jobs: a job with another grid (Table 1) or other iteration
    # counts (Fig. 14) than the first job's is named, not silently pooled.
    (tmp_path / "table1").mkdir()
    sweep = _sweep(tmp_path / "table1", {"low_0": [1.0, 1.0], "med_0": [1.0, 2.0],
                                         "med_1": [1.0, 2.0]})
    config = yaml.safe_load((sweep / "1" / "config.yaml").read_text())
    config["experiment"]["grid"] = ["low:0", "med:0"]
    (sweep / "1" / "config.yaml").write_text(yaml.safe_dump(config))
    with pytest.raises(ValueError, match="has grid .* the sweep's first job"):
        stats.resolution_scaling(sweep)
    for seed, counts in enumerate(([2, 4], [2, 3])):
        job = tmp_path / "fig14" / str(seed)
        job.mkdir(parents=True)
        (job / "config.yaml").write_text(yaml.safe_dump(
            {"seed": seed, "experiment": {"name": "dev_iterations", "iterations": counts},
             "scheme": {"population": 8, "max_tets": 96}}))
    with pytest.raises(ValueError, match=r"has iterations \[2, 3\], the sweep's first job"):
        stats.dev_iterations(tmp_path / "fig14")


def test_past_the_limit_reads_each_trajectory_from_its_own_limit():
    runs = [{"iteration_limit": 2, "normalised": [0.1, 1.0, 3.0, 0.05]},
            {"iteration_limit": 3, "normalised": [0.0, 0.2, 1.0, 0.4, 0.9]}]
    # run 0 has two stages past its limit, run 1 two: k = 1, 2 for both
    assert stats.past_the_limit(runs) == {1: [3.0, 0.4], 2: [0.05, 0.9]}
    runs[1]["normalised"] = runs[1]["normalised"][:4]  # now one stage past its limit
    assert stats.past_the_limit(runs) == {1: [3.0, 0.4]}
    runs[0]["normalised"][2] = float("-inf")  # a stage that failed: no distance
    assert stats.past_the_limit(runs) == {1: [0.0, 0.4]}


def test_a_folder_without_jobs_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="no numbered job folders"):
        stats.resolution_scaling(tmp_path)


def test_symmetry_p_value_is_small_only_for_layouts_more_symmetric_than_chance():
    from experiments import symmetry

    random = np.random.default_rng(0).uniform(0.4, 0.8, 1000)
    assert symmetry.one_sided_p([0.1, 0.1, 0.2], random) == 0.0
    assert symmetry.one_sided_p([0.79, 0.79, 0.79], random) == 1.0
    # drawn from the random distribution itself: p is near one half
    assert 0.2 < symmetry.one_sided_p(random[:8], random) < 0.8
    np.testing.assert_array_equal(symmetry.active([[1, 2], [3, 3], [4, 5]]), [[1, 2], [4, 5]])


def test_tilt_is_the_tipping_of_the_vertical_not_a_turn_about_it():
    from experiments import toppling

    rng = np.random.default_rng(0)
    start = rng.normal(size=(30, 3)) * [0.3, 0.1, 0.05]
    mask = np.ones(30, bool)
    mask[-3:] = False  # padded vertices, wherever they are
    def rotated(axis, degrees):
        t = np.radians(degrees)
        c, s = np.cos(t), np.sin(t)
        r = {"z": [[c, -s, 0], [s, c, 0], [0, 0, 1]], "x": [[1, 0, 0], [0, c, -s], [0, s, c]]}
        x = start @ np.array(r[axis]).T + [1.0, 2.0, 0.5]
        x[-3:] = 99.0
        return x
    frames = np.stack([start, rotated("z", 80), rotated("x", 30), rotated("x", 90)])
    np.testing.assert_allclose(toppling.tilt_degrees(start, frames, mask), [0, 0, 30, 90],
                               atol=1e-6)


def test_toppling_refuses_a_store_made_at_another_setting(tmp_path):
    # a store from before the developmental viscosity must not be reported as today's runs
    from experiments import outputs, toppling
    from softjax.coevo import developmental

    sim = developmental.Config().sim
    assert toppling.same_setting({"substeps": sim.substeps, "viscosity": sim.viscosity})
    assert not toppling.same_setting({"substeps": sim.substeps})  # recorded without one
    assert not toppling.same_setting({"substeps": 2 * sim.substeps,
                                      "viscosity": sim.viscosity})
    outputs.append_row(tmp_path / "runs.jsonl", {"filter": "median", "seed": 0,
                                                 "substeps": sim.substeps})
    with pytest.raises(SystemExit, match="other settings.*give another --out"):
        toppling.main(["--seeds", "0", "--out", str(tmp_path)])


def test_material_transitions_pair_fitness_jumps_with_material_changes():
    m = lambda v: {"best_material.friction": v}
    rows = [{"resolution": "low", "best": 1.0, **m(0.5)},
            {"resolution": "low", "best": 1.2, **m(0.6)},  # jump with a new material
            {"resolution": "low", "best": 1.21, **m(0.6)},  # neither
            {"resolution": "med", "best": 3.0, **m(0.9)},  # a switch: left out
            {"resolution": "med", "best": 3.0, **m(0.95)}]  # a new material, no jump
    assert stats.material_transitions(rows) == [(True, True), (False, False), (False, True)]
    rows[1].update(gait_best=1.0, material_best=1.2)  # the jump was the material's
    assert stats.jump_sources(rows) == ["material"]
    text = " ".join(stats.material_report(stats.material_transitions(rows)))
    assert "of 3 generation-to-generation steps on one mesh, 1 raised" in text


def test_a_perturbed_copy_moves_the_real_vertices_by_the_amplitude_only():
    from experiments import calibration
    from softjax import mesh as meshlib
    from softjax import physics
    from softjax.coevo import schemes

    body = meshlib.pad(meshlib.box(2, 1, 1, cell=0.1), max_vertices=40, max_tets=20)
    robot = schemes.Robot(body, physics.Material.best_guess(), None, None,
                          physics.SimConfig(), 10, None)
    a = np.asarray(calibration.perturbed(robot, 1e-3, 0).mesh.vertices)
    b = np.asarray(calibration.perturbed(robot, 1e-3, 1).mesh.vertices)
    x, real = np.asarray(body.vertices), np.asarray(body.vertex_mask)
    assert (~real).sum() > 0
    moved = a - x
    assert np.all(moved[~real] == 0)
    assert np.std(moved[real]) == pytest.approx(1e-3, rel=0.3)
    assert not np.allclose(a, b)  # each seed its own copy


def test_opposed_pairs_are_two_pulls_on_one_place_in_opposite_directions():
    from experiments import symmetry

    x = np.array([[0.0, 0, 0], [0.1, 0, 0], [-0.1, 0, 0], [0.01, 0, 0], [0.0, 0.1, 0]])
    assert symmetry.opposed_pairs(x, [[0, 1], [2, 3]]) == 1  # 0 and 3 are 1 cm apart
    assert symmetry.opposed_pairs(x, [[0, 1], [0, 4]]) == 0  # 90 degrees apart
    assert symmetry.opposed_pairs(x, [[0, 1], [1, 2]]) == 0  # no end shared
    assert symmetry.opposed_pairs(x, [[0, 1], [0, 2], [3, 2]]) == 2  # 0-1 against both


def test_symmetry_refuses_to_mix_runs_of_other_settings(tmp_path):
    # Rows resumed from --out must be of gait_muscle's own settings, or the report would pool
    # two physics (the rows before 2026-12-22 switched their muscles instantly).
    from experiments import outputs, symmetry
    from softjax.coevo import gait_muscle

    own = symmetry.sim_summary(gait_muscle.Config().sim)
    outputs.append_row(tmp_path / "runs.jsonl",
                       {"seed": 3, "sim": dict(own, smooth_wave=not own["smooth_wave"])})
    with pytest.raises(SystemExit, match=r"seeds \[3\] run at other settings"):
        symmetry.main(["--seeds", "3", "--out", str(tmp_path)])


def test_an_experiment_store_keeps_its_rows_after_a_cut_line(tmp_path):
    from experiments import outputs

    store = tmp_path / "runs.jsonl"
    outputs.append_row(store, {"seed": 0})
    with open(store, "a") as f:
        f.write('{"seed": 1, "mirr')  # a kill mid-line
    outputs.append_row(store, {"seed": 1})
    outputs.append_row(store, {"seed": 2})
    assert outputs.read_rows(store) == [{"seed": 0}, {"seed": 1}, {"seed": 2}]


def test_a_trajectory_capacity_below_one_tet_is_refused():
    from experiments import reproductions
    from softjax import lsystem
    from softjax.coevo import developmental

    with pytest.raises(ValueError, match="trajectory_max_tets must be a positive int, got 0"):
        reproductions.stage_fitness(lsystem.TABLE2, developmental.Config(), 3, max_tets=0)


def test_the_lozenge_binomial_tail_is_exact():
    from experiments.lozenge import binomial_tail

    assert binomial_tail(0, 5, 0.3) == pytest.approx(1.0)
    assert binomial_tail(5, 5, 0.5) == pytest.approx(1 / 32)
    assert binomial_tail(1, 5, 0.72) == pytest.approx(1 - 0.28 ** 5)
    assert binomial_tail(4, 5, 0.5) == pytest.approx(6 / 32)


def test_gradients_compare_each_arm_at_the_time_both_had_used():
    from experiments import gradients

    arm = {"arm": "GA", "found": [[5.0, {"fitness": 0.1}], [50.0, {"fitness": 0.2}],
                                  [400.0, {"fitness": 0.9}]]}
    assert gradients.best_at(arm, 360.0)["fitness"] == 0.2  # the late find does not count
    assert gradients.best_at(arm, 50.0)["fitness"] == 0.2
    with pytest.raises(ValueError, match="finished no generation in 1.0 s"):
        gradients.best_at(arm, 1.0)
    sim = {"substeps": 32, "muscle_model": "contract"}
    rows = [{"seed": s, "budget": 360.0, "refine_every": 5, "compared_at": 361.0, "sim": sim,
             "GA": {"best": 0.20, "finer": 0.20, "generations": 40, "refinements": 0,
                    "wall_seconds": 361.0},
             "GA + gradients": {"best": 0.20 + d, "finer": 0.2, "generations": 20,
                                "refinements": 3, "wall_seconds": 420.0}}
            for s, d in enumerate((0.01, 0.02, -0.005))]
    text = gradients.report(rows)
    assert "hybrid ahead on 2 of 3 seeds, behind on 1" in text
    assert "(hybrid - GA): +0.83 cm" in text
    with pytest.raises(ValueError, match="no seed has run yet"):
        gradients.report([])


def test_seed_rows_resume_run_only_the_missing_seeds_and_refuse_other_settings(tmp_path, capsys):
    from experiments import outputs

    store = tmp_path / "runs.jsonl"
    ran = []

    def run(seed):
        ran.append(seed)
        return {"seed": seed, "value": 10 * seed, "setting": "a"}

    same = lambda row: row["setting"] == "a"
    show = lambda row: {"seed": row["seed"]}
    rows = outputs.seed_rows(store, [2, 0], run, same, "setting a", show)
    assert ran == [2, 0] and [r["seed"] for r in rows] == [0, 2]  # in seed order
    assert capsys.readouterr().out.splitlines() == ['{"seed": 2}', '{"seed": 0}']
    # a resumed run runs only what is missing, and returns every stored row
    rows = outputs.seed_rows(store, [0, 1, 2], run, same, "setting a", show)
    assert ran == [2, 0, 1] and [r["value"] for r in rows] == [0, 10, 20]
    with pytest.raises(SystemExit, match=r"holds seeds \[0, 1, 2\] run at other settings "
                                         r"than setting b"):
        outputs.seed_rows(store, [3], run, lambda row: row["setting"] == "b", "setting b",
                          show)
    assert ran == [2, 0, 1]  # refused before running anything
