"""`gait.classify`: the stated rule for gait types, on gaits built to sit on each side of
its thresholds."""

import numpy as np
import pytest

from softjax import gait as gaitlib
from softjax import mesh as meshlib
from softjax.coevo import gait_material


@pytest.fixture(scope="module")
def body():
    mesh = gait_material.body("low")
    pairs = np.asarray(meshlib.gait_material_muscles(mesh))
    mid = np.asarray(mesh.vertices)[pairs].mean(1)
    return mesh, pairs, mid


def gait_of(mid, phase_of, period=60.0, periods=None):
    """A gait whose phase (in periods) is `phase_of(segment, left)` for each muscle."""
    left = mid[:, 1] > 0
    rank = np.zeros(len(mid), int)
    for side in (left, ~left):
        idx = np.flatnonzero(side)
        rank[idx[np.argsort(mid[idx, 0])]] = np.arange(len(idx))
    per = np.full(len(mid), period) if periods is None else np.asarray(periods, float)
    phase = np.array([phase_of(r, bool(s)) for r, s in zip(rank, left, strict=True)]) % 1.0
    return np.stack([per, phase * per, np.full(len(mid), 0.5)], 1)


def test_the_reference_wave_is_an_in_step_wave_to_the_head(body):
    mesh, pairs, _ = body
    kind = gaitlib.classify(mesh, pairs, gaitlib.peristaltic(mesh, pairs))
    assert kind["kind"] == "in step, to the head" and kind["wave_lag"] == pytest.approx(0.25)


@pytest.mark.parametrize("lag, expected", [(0.1, "in step"), (0.2, "offset"),
                                           (0.3, "offset"), (0.45, "alternating"),
                                           (0.5, "alternating"), (0.9, "in step")])
def test_left_right_lag_classes_on_either_side_of_the_thresholds(body, lag, expected):
    mesh, pairs, mid = body
    g = gait_of(mid, lambda seg, left: (lag if left else 0.0))
    kind = gaitlib.classify(mesh, pairs, g)
    assert kind["left_right"] == expected
    assert kind["left_right_lag"] == pytest.approx(min(lag, 1 - lag))  # circular
    assert kind["wave"] == "synchronous"


@pytest.mark.parametrize("step, expected", [(0.03, "synchronous"), (0.1, "to the head"),
                                            (-0.1, "to the tail"), (0.9, "to the tail")])
def test_wave_direction_from_the_lag_of_each_segment_to_the_next(body, step, expected):
    mesh, pairs, mid = body
    kind = gaitlib.classify(mesh, pairs, gait_of(mid, lambda seg, left: step * seg))
    assert kind["wave"] == expected and kind["left_right"] == "in step"


def test_muscles_of_different_rhythms_have_no_lags(body):
    mesh, pairs, mid = body
    periods = [60.0] * (len(mid) - 1) + [60.0 * 1.2]
    kind = gaitlib.classify(mesh, pairs, gait_of(mid, lambda seg, left: 0.0, periods=periods))
    assert kind["kind"] == "mixed rhythm" and kind["wave_lag"] is None
    near = [60.0] * (len(mid) - 1) + [60.0 * 1.05]  # within SAME_PERIOD: one rhythm
    assert gaitlib.classify(mesh, pairs, gait_of(mid, lambda s, l: 0.0, periods=near))[
        "rhythm"] == "common"


def test_muscles_not_in_left_right_pairs_are_refused(body):
    mesh, pairs, mid = body
    with pytest.raises(ValueError, match="left-right pairs"):
        gaitlib.classify(mesh, pairs[:3], gait_of(mid, lambda s, l: 0.0)[:3])


def _path(dx, dy, steps=50):
    t = np.linspace(0.0, 1.0, steps)[:, None]
    return np.concatenate([t * dx, t * dy, np.full_like(t, 0.02)], 1) + [0.1, -0.2, 0.0]


@pytest.mark.parametrize("dx, dy, direction, heading", [
    (0.10, 0.0, "along the axis", "head first"),
    (-0.10, 0.02, "along the axis", "tail first"),
    (0.05, 0.049, "along the axis", "head first"),  # 44.4 degrees: just along
    (-0.05, 0.051, "sideways", None),  # 45.6 degrees: just sideways
    (0.0, -0.08, "sideways", None)])
def test_motion_is_along_the_axis_or_sideways_by_the_angle_of_the_net_displacement(
        dx, dy, direction, heading):
    m = gaitlib.motion(_path(dx, dy))
    assert m["direction"] == direction and m["heading"] == heading
    assert m["distance"] == pytest.approx(np.hypot(dx, dy))
    assert m["angle"] == pytest.approx(np.degrees(np.arctan2(abs(dy), abs(dx))))
    # only the net displacement counts: a detour on the way changes nothing
    wobbly = _path(dx, dy)
    wobbly[10:40, 1] += 0.3
    assert gaitlib.motion(wobbly) == m


def test_motion_of_a_still_body_has_no_direction_and_bad_paths_are_refused():
    assert gaitlib.motion(np.zeros((5, 3)))["direction"] is None
    with pytest.raises(ValueError, match=r"shape \(T, 3\)"):
        gaitlib.motion(np.zeros((5, 2)))


def test_the_sweep_report_counts_each_type_per_cell():
    from experiments.gait_types import report

    row = dict(fitness=0.02, resolution="low", rhythm="mixed", locomotion="gait")
    rows = [dict(row, seed=0, cell="low", switches=0, phases="mixed rhythm",
                 direction="along the axis", heading="tail first", angle=10.0),
            dict(row, seed=1, cell="low", switches=0, phases="mixed rhythm",
                 direction="sideways", heading=None, angle=70.0),
            dict(row, seed=0, cell="med", switches=1, phases="in step, to the head",
                 direction="along the axis", heading="tail first", angle=2.0)]
    text = report(rows)
    assert ("| low:0 | 2 | mixed rhythm 2 | along the axis 1, sideways 1 | tail first 1 | 40 "
            "| gait 2 |") in text
    assert "| med:1 | 1 | in step, to the head 1 | along the axis 1 | tail first 1 | 2 |" in text


def test_the_random_gaits_null_counts_moving_sideways_and_the_furthest():
    from experiments.gait_types import random_report, random_summary
    from experiments.lozenge import MOVED

    def path(dx, dy):  # a centroid path from the origin to (dx, dy)
        return gaitlib.motion(np.array([[0.0, 0.0, 0.1], [dx, dy, 0.1]]))

    rows = [dict(path(0.03, 0.001), failed=False),  # along, the furthest
            dict(path(0.001, 0.02), failed=False),  # sideways, second
            dict(path(0.0, 0.5), failed=True),  # failed: not counted however far
            dict(path(MOVED / 2, 0.0), failed=False),  # below MOVING: not moving
            dict(path(-0.012, -0.012 * np.tan(np.radians(46))), failed=False),  # just sideways
            dict(path(-0.06, 0.0), failed=False)]  # the wave, last: not a random gait
    s = random_summary(rows, top=2)
    assert (s["gaits"], s["moving"], s["sideways"]) == (5, 3, 2)
    assert (s["top"], s["top_sideways"]) == (2, 1)
    assert s["furthest_along"] == pytest.approx(np.hypot(0.03, 0.001))
    assert s["median_sideways"] == pytest.approx(np.median(
        [np.hypot(0.001, 0.02), 0.012 / np.cos(np.radians(46))]))
    assert not s["wave_sideways"] and s["wave_angle"] == pytest.approx(0.0)
    assert "| low | 5 | 3 | 2 | 2 of 3 |" in random_report({"low": rows})


@pytest.mark.parametrize("resolution", ["low", "medlow", "med"])
def test_the_caterpillar_and_its_muscles_are_left_right_mirror_images(resolution):
    # no handedness of the mesh (its tets included) or of the muscles can turn a gait: a
    # gait that goes sideways does so by its own asymmetry (the gait types in RESULTS.md)
    mesh = gait_material.body(resolution)
    v = np.asarray(mesh.vertices, np.float64)
    real = np.asarray(mesh.vertex_mask)
    mid = 0.5 * (v[real, 1].min() + v[real, 1].max())
    key = lambda p: tuple(np.round(p * 1e6).astype(np.int64))
    index = {key(p): i for i, p in enumerate(v) if real[i]}
    mirror = np.full(len(v), -1)
    for i in np.flatnonzero(real):
        mirror[i] = index.get(key(v[i] * [1, -1, 1] + [0, 2 * mid, 0]), -1)
    assert np.all(mirror[real] >= 0)
    tets = np.asarray(mesh.tets)[np.asarray(mesh.tet_mask)]
    as_set = lambda ts: {tuple(sorted(t)) for t in ts}
    assert as_set(mirror[tets]) == as_set(tets)
    pairs = np.asarray(meshlib.gait_material_muscles(mesh))
    np.testing.assert_array_equal(mirror[pairs[:4]], pairs[4:])  # rows 4..7 mirror 0..3
