"""Fitness on synthetic centroid trajectories: toppling must not pay, crawling must."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from softjax.coevo import fitness, operators

STEPS = 4000  # the paper's developmental horizon
PERIOD = 200  # the paper's stiffness-cycle period


def _path(x_of_t, y_of_t=None, z=0.05):
    t = np.arange(STEPS + 1, dtype=float)
    x = x_of_t(t)
    y = np.zeros_like(t) if y_of_t is None else y_of_t(t)
    return jnp.asarray(np.stack([x, y, np.full_like(t, z)], axis=1), jnp.float32)


def _topple(start=0, duration=100, height=0.1):
    """A quick 0.1 m fall over `duration` steps from `start`, then still."""
    return lambda t: height * np.clip((t - start) / duration, 0.0, 1.0)


def _crawl(total=0.1):
    return lambda t: total * t / STEPS


def test_toppling_scores_below_steady_crawl_although_distance_says_equal():
    topple, crawl = _path(_topple()), _path(_crawl())
    # Plain distance cannot tell them apart: both end 0.1 m from where they started.
    assert np.isclose(fitness.distance(topple), 0.1, rtol=1e-5)
    assert np.isclose(fitness.distance(crawl), 0.1, rtol=1e-5)
    t_score, c_score = fitness.cycle_distance(topple), fitness.cycle_distance(crawl)
    assert t_score < 0.1 * c_score
    assert np.isclose(c_score, 0.1, rtol=1e-4)


@pytest.mark.parametrize("start", [0, 150, 1900, 3850])
def test_a_topple_anywhere_is_filtered_out_of_a_crawl(start):
    # A fall straddling a cycle boundary (150..250) spans two cycles; still rejected. The
    # crawl's own 0.05 m survives unchanged, whatever the topple adds.
    body = _path(lambda t: _crawl(0.05)(t) + _topple(start)(t))
    assert np.isclose(fitness.cycle_distance(body), 0.05, rtol=1e-3)
    assert np.isclose(fitness.distance(body), 0.15, rtol=1e-4)


def test_steady_straight_motion_scores_its_distance():
    # Diagonal, with a ratcheting wobble inside every cycle that a cycle sample cannot see.
    wobble = lambda t: 0.01 * np.sin(2 * np.pi * t / PERIOD)
    body = _path(lambda t: 0.3 * t / STEPS + wobble(t), lambda t: -0.4 * t / STEPS)
    assert np.isclose(fitness.distance(body), 0.5, rtol=1e-5)
    assert np.isclose(fitness.cycle_distance(body), 0.5, rtol=1e-4)
    assert np.isclose(fitness.cycle_distance(body, filter="none"), 0.5, rtol=1e-4)
    assert np.isclose(fitness.forward_distance(body), 0.3, rtol=1e-5)


def test_vertical_motion_does_not_count():
    t = np.arange(STEPS + 1, dtype=float)
    sinking = jnp.asarray(np.stack([0 * t, 0 * t, 0.2 - 1e-5 * t], 1), jnp.float32)
    assert fitness.distance(sinking) == 0.0
    assert fitness.cycle_distance(sinking) == 0.0


def test_linear_low_pass_does_not_reject_toppling():
    # The reason for the median: a unit-gain linear filter keeps the sum of its input, so
    # the early topple keeps nearly all its 0.1 m while the late crawl is cut by the delay.
    topple, crawl = _path(_topple()), _path(_crawl())
    t_score = fitness.cycle_distance(topple, filter="exponential", alpha=0.2)
    c_score = fitness.cycle_distance(crawl, filter="exponential", alpha=0.2)
    assert t_score > c_score
    assert np.isclose(t_score, 0.1 * (1 - 0.8**20), rtol=1e-4)  # geometric tail cut off


def test_running_median_rejects_short_bursts_and_passes_steps():
    x = jnp.array([[0.0], [3.0], [3.0], [0.0], [0.0], [0.0], [1.0], [1.0], [1.0], [1.0]])
    out = np.asarray(fitness.running_median(x, 5))[:, 0]
    np.testing.assert_allclose(out, [0, 0, 0, 0, 0, 0, 1, 1, 1, 1])


def test_failed_rollouts_score_minus_infinity_and_rank_last():
    good = _path(_crawl())
    broken = good.at[1234, 0].set(jnp.nan)
    scores = jnp.stack([
        fitness.cycle_distance(broken),
        fitness.cycle_distance(good),
        fitness.distance(good, failed=True),
        fitness.distance(_path(lambda t: 0 * t)),
    ])
    assert np.isneginf(scores[0]) and np.isneginf(scores[2])
    assert list(np.asarray(operators.rank_order(scores))[-2:]) == [0, 2]


def test_batched_under_jit_and_vmap():
    bodies = jnp.stack([_path(_crawl(d)) for d in (0.0, 0.1, 0.2)])
    scores = jax.jit(jax.vmap(fitness.cycle_distance))(bodies)
    np.testing.assert_allclose(scores, [0.0, 0.1, 0.2], rtol=1e-4, atol=1e-7)


def test_bad_arguments_raise():
    body = _path(_crawl())
    with pytest.raises(ValueError, match="filter"):
        fitness.cycle_distance(body, filter="butterworth")
    with pytest.raises(ValueError, match="window"):
        fitness.cycle_distance(body, window=4)
    with pytest.raises(ValueError, match="cycles"):
        fitness.cycle_distance(body[:401])  # 2 cycles: the 5-cycle median would pass nothing
    with pytest.raises(ValueError, match="no whole cycle"):
        fitness.cycle_displacements(body[:100], 200)
    with pytest.raises(ValueError, match="centroid"):
        fitness.distance(jnp.zeros((10, 2)))


def _cyclic_crawl(steps=600, speed=0.001, amplitude=0.002, period=60):
    t = np.arange(steps + 1)
    c = np.zeros((steps + 1, 3))
    c[:, 0] = speed * t + amplitude * np.sin(2 * np.pi * t / period)
    c[:, 1] = 0.5 * speed * t
    return c


def test_steady_scores_a_cyclic_crawl_at_its_speed_over_the_window():
    c = _cyclic_crawl()
    window = 600 - fitness.STEADY_SETTLE
    speed = 0.001 * np.hypot(1.0, 0.5)
    # an oscillation cut at the window's ends moves the slope by at most its amplitude
    assert float(fitness.steady(c)) == pytest.approx(speed * window, abs=0.002)
    loco = fitness.locomotion(c, 1 / 60)
    assert loco["kind"] == "gait"
    assert loco["steady_speed"] == pytest.approx(speed * 60, rel=0.02)


def test_steady_gives_a_lean_and_a_timed_finish_almost_nothing():
    # a body that leans 5 cm in the first 100 steps, rests, and jumps 3 cm on the very last
    # step: `distance` pays 8 cm, `steady` well under 1 cm, and it is a transient
    c = np.zeros((601, 3))
    c[:100, 0] = np.linspace(0.0, 0.05, 100)
    c[100:, 0] = 0.05
    c[-1, 0] = 0.08
    assert float(fitness.distance(c)) == pytest.approx(0.08, rel=1e-5)
    assert float(fitness.steady(c)) < 0.01
    assert fitness.locomotion(c, 1 / 60)["kind"] == "transient"


def test_steady_refuses_a_settle_time_longer_than_the_horizon():
    with pytest.raises(ValueError, match="settle must be an int"):
        fitness.steady(_cyclic_crawl(steps=50))
    assert float(fitness.steady(_cyclic_crawl(steps=50), settle=0)) > 0
