"""Genomes of the face-encoding L-system: text form, validation and GA operators."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softjax import lsystem
from softjax.lsystem.genome import NUM_USED

PAPER_TABLE2 = """\
A -> grow {DBF}
B -> grow {ADF}
C -> grow {EDF}
D -> relabel (D)
E -> grow {DCF}
F -> divide [DDDG]
G -> grow {DDG}"""

DRAWS = 4000


def _keys(n, seed=0):
    return jax.random.split(jax.random.key(seed), n)


def _rule(op, *labels):
    return [op, *labels, *[0] * (4 - len(labels))]


@st.composite
def genomes(draw, num_labels=7, extended=False):
    """Canonical genomes drawn rule by rule."""
    rows = []
    for _ in range(num_labels):
        op = draw(st.integers(0, 2))
        labels = [draw(st.integers(0, num_labels - 1)) for _ in range(NUM_USED[op])]
        rows.append(_rule(op, *labels))
    if extended:
        rows.append([lsystem.SEED] + [draw(st.integers(0, num_labels - 1)) for _ in range(4)])
    return np.array(rows, dtype=np.int32)


# -------------------------------------------------------------------- text form
def test_table2_is_the_papers_ruleset():
    # Table 2 of Rieffel et al. 2014, transcribed by hand, rule by rule.
    expected = np.array([
        _rule(1, 3, 1, 5), _rule(1, 0, 3, 5), _rule(1, 4, 3, 5), _rule(0, 3),
        _rule(1, 3, 2, 5), _rule(2, 3, 3, 3, 6), _rule(1, 3, 3, 6)], dtype=np.int32)
    np.testing.assert_array_equal(lsystem.TABLE2, expected)
    assert lsystem.to_text(lsystem.TABLE2) == PAPER_TABLE2
    np.testing.assert_array_equal(lsystem.parse(PAPER_TABLE2), expected)


def test_parse_accepts_spacing_order_comments_and_blank_lines():
    text = "# Table 2, shuffled\n\n" + "\n".join(
        "  " + line.replace(" -> ", "->").replace(" {", "{")
        for line in reversed(PAPER_TABLE2.splitlines()))
    np.testing.assert_array_equal(lsystem.parse(text), lsystem.TABLE2)


@settings(max_examples=60, derandomize=True, deadline=None, database=None)
@given(genomes())
def test_format_parse_round_trip(genome):
    text = lsystem.to_text(genome)
    assert len(text.splitlines()) == 7
    np.testing.assert_array_equal(lsystem.parse(text), genome)


@settings(max_examples=30, derandomize=True, deadline=None, database=None)
@given(st.integers(1, 26).flatmap(lambda k: genomes(num_labels=k, extended=True)))
def test_extended_genome_round_trips_with_its_seed_line(genome):
    text = lsystem.to_text(genome)
    assert text.splitlines()[-1].startswith("seed -> [")
    np.testing.assert_array_equal(lsystem.parse(text), genome)


@pytest.mark.parametrize("text, problem", [
    (PAPER_TABLE2.replace("grow {DBF}", "grow [DBF]"), r"line 1: .*'\{\}'"),
    (PAPER_TABLE2.replace("relabel (D)", "relabel {D}"), r"line 4: .*'\(\)'"),
    (PAPER_TABLE2.replace("divide [DDDG]", "divide (DDDG)"), r"line 6: .*'\[\]'"),
    (PAPER_TABLE2.replace("grow {ADF}", "grow {AD}"), r"line 2: .*3 label\(s\), got 2"),
    (PAPER_TABLE2.replace("divide [DDDG]", "divide [DDDGG]"), r"line 6: .*4 label\(s\), got 5"),
    (PAPER_TABLE2.replace("grow {EDF}", "grow {EDZ}"), r"line 3: unknown label 'Z'"),
    (PAPER_TABLE2.replace("grow {EDF}", "grow {Ed F}"), r"line 3: .*unknown label 'd'"),
    (PAPER_TABLE2.replace("E -> grow", "C -> grow"), r"line 5: duplicate rule for 'C' .*line 3"),
    (PAPER_TABLE2.replace("C -> grow {EDF}\n", ""), r"missing rule for label\(s\) C"),
    (PAPER_TABLE2.replace("A -> grow", "A -> sprout"), r"line 1: .*unknown op 'sprout'"),
    (PAPER_TABLE2.replace("A -> grow {DBF}", "A grow {DBF}"), r"line 1: .*expected '<label> ->"),
    (PAPER_TABLE2 + "\nseed -> [ABC]", r"line 8: .*seed takes 4 label\(s\), got 3"),
    ("A -> relabel (A)\nB -> relabel (A)", r"at least 4 labels"),
    ("", r"no rule"),
])
def test_malformed_text_names_the_line_and_the_expectation(text, problem):
    with pytest.raises(ValueError, match=problem):
        lsystem.parse(text)


def test_format_rejects_invalid_genomes():
    with pytest.raises(ValueError, match="op 3"):
        lsystem.to_text(np.array([_rule(3, 0)] * 5 + [_rule(0, 1)], np.int32))
    with pytest.raises(ValueError, match="label 9"):
        lsystem.to_text(np.array([_rule(1, 0, 9, 1)] + [_rule(0, 1)] * 6, np.int32))
    with pytest.raises(ValueError, match="shape"):
        lsystem.to_text(np.zeros((7, 4), np.int32))


# -------------------------------------------------------------------- operators
def _is_canonical(genome):
    genome = np.asarray(genome)
    used = np.arange(4)[None, :] < NUM_USED[genome[:, 0]][:, None]
    return bool(np.all(np.where(used, True, genome[:, 1:] == 0)))


def test_random_genomes_are_valid_canonical_and_uniform():
    draws = np.asarray(jax.jit(jax.vmap(lsystem.random_genome))(_keys(DRAWS)))
    assert draws.shape == (DRAWS, 7, 5)
    assert all(_is_canonical(g) for g in draws[:200])
    for g in draws[:200]:
        lsystem.check_genome(g)
    ops = np.bincount(draws[:, :, 0].ravel(), minlength=3) / draws[:, :, 0].size
    np.testing.assert_allclose(ops, 1 / 3, atol=0.02)
    used = np.arange(4)[None, None, :] < NUM_USED[draws[:, :, 0]][..., None]
    labels = np.bincount(draws[:, :, 1:][used], minlength=7) / used.sum()
    np.testing.assert_allclose(labels, 1 / 7, atol=0.01)


def test_random_extended_genomes_carry_seed_labels():
    draws = np.asarray(jax.jit(jax.vmap(lambda k: lsystem.random_genome(k, 5, seed_labels=True)))(
        _keys(500)))
    assert draws.shape == (500, 6, 5)
    assert np.all(draws[:, -1, 0] == lsystem.SEED)
    assert draws[:, -1, 1:].min() == 0 and draws[:, -1, 1:].max() == 4
    with pytest.raises(ValueError, match="at least 4 labels"):
        lsystem.random_genome(jax.random.key(0), 3)


def test_mutation_changes_one_op_or_one_used_label():
    parent = jnp.asarray(lsystem.TABLE2)
    children = jax.jit(jax.vmap(lambda k: lsystem.mutate(k, parent)))(_keys(DRAWS))
    distances = np.asarray(jax.jit(jax.vmap(lambda c: lsystem.edit_distance(parent, c)))(
        children))
    parent, children = np.asarray(parent), np.asarray(children)
    op_changes = 0
    for child, distance in zip(children, distances, strict=True):
        assert _is_canonical(child)
        rows = np.flatnonzero(np.any(child != parent, axis=1))
        assert len(rows) == 1, "a mutation touches exactly one rule"
        r = rows[0]
        if child[r, 0] != parent[r, 0]:
            op_changes += 1
            kept = min(NUM_USED[child[r, 0]], NUM_USED[parent[r, 0]])
            np.testing.assert_array_equal(child[r, 1:1 + kept], parent[r, 1:1 + kept])
            assert distance == 5
        else:
            assert distance == 1
    # the two kinds, equally likely (sec. 5.3); every rule equally likely
    assert abs(op_changes / DRAWS - 0.5) < 0.04
    touched = np.bincount(np.argmax(np.any(children != parent, axis=2), axis=1), minlength=7)
    np.testing.assert_allclose(touched / DRAWS, 1 / 7, atol=0.03)


def test_mutation_of_an_extended_genome_never_changes_the_seed_op():
    parent = jnp.asarray(lsystem.parse(PAPER_TABLE2 + "\nseed -> [ABCD]"))
    children = np.asarray(jax.jit(jax.vmap(lambda k: lsystem.mutate(k, parent)))(_keys(2000)))
    assert np.all(children[:, -1, 0] == lsystem.SEED)
    seed_changed = np.any(children[:, -1] != np.asarray(parent)[-1], axis=1)
    assert abs(seed_changed.mean() - 1 / 8) < 0.03  # one row of eight
    assert np.all(children[:, -1, 1:] < 7)


def test_crossover_takes_a_prefix_from_one_parent_and_the_rest_from_the_other():
    a = jnp.asarray(lsystem.TABLE2)
    b = jnp.asarray([_rule(0, 6)] * 7)  # differs from every rule of a
    children = np.asarray(jax.jit(jax.vmap(lambda k: lsystem.crossover(k, a, b)))(_keys(DRAWS)))
    a, b = np.asarray(a), np.asarray(b)
    points = []
    for child in children:
        from_a = np.all(child == a, axis=1)
        from_b = np.all(child == b, axis=1)
        assert np.all(from_a | from_b)
        k = int(np.sum(from_a)) - 1
        assert from_a[: k + 1].all() and from_b[k + 1:].all()
        points.append(k)
    counts = np.bincount(points, minlength=6)
    assert len(counts) == 6  # k in 0..5: each parent gives at least one rule
    np.testing.assert_allclose(counts / DRAWS, 1 / 6, atol=0.03)
    with pytest.raises(ValueError, match="one shape"):
        lsystem.crossover(jax.random.key(0), a, np.zeros((8, 5), np.int32))


def test_edit_distance_counts_ops_and_used_labels():
    a = lsystem.TABLE2
    b = a.copy()
    b[0] = _rule(1, 3, 1, 6)  # one label of a grow
    b[3] = _rule(2, 3, 3, 3, 3)  # relabel -> divide
    b[5] = _rule(2, 0, 3, 3, 0)  # two labels of a divide
    assert int(lsystem.edit_distance(a, b)) == 1 + 5 + 2
    assert int(lsystem.edit_distance(b, a)) == 1 + 5 + 2
    assert int(lsystem.edit_distance(a, a)) == 0
    # unused slots are ignored even when not canonical
    c = a.copy()
    c[3, 2:] = 5
    assert int(lsystem.edit_distance(a, c)) == 0
    # seed rows count their differing labels
    ea = lsystem.parse(PAPER_TABLE2 + "\nseed -> [ABCD]")
    eb = lsystem.parse(PAPER_TABLE2 + "\nseed -> [ABBA]")
    assert int(lsystem.edit_distance(ea, eb)) == 2


@settings(max_examples=40, derandomize=True, deadline=None, database=None)
@given(genomes(), genomes())
def test_edit_distance_is_a_metric_on_canonical_genomes(a, b):
    d = int(lsystem.edit_distance(a, b))
    assert d == int(lsystem.edit_distance(b, a))
    assert (d == 0) == bool(np.array_equal(a, b))
    ops_differ = int(np.sum(a[:, 0] != b[:, 0]))
    assert 5 * ops_differ <= d <= 5 * ops_differ + 4 * (7 - ops_differ)
