"""Genomes of the face-encoding L-system: the rule table, its text form and its GA operators.

A ruleset over K labels (`A`, `B`, ...) is an `i32[K, 5]` array, one row per label, in label
order. A row is `[op, l1, l2, l3, l4]`:

| op | rule | labels used | text |
|---|---|---|---|
| 0 | relabel | l1 | `D -> relabel (D)` |
| 1 | grow | l1 l2 l3 | `A -> grow {DBF}` |
| 2 | divide | l1 l2 l3 l4 | `F -> divide [DDDG]` |

Unused label slots are ignored by growth and kept at 0 (the canonical form that every function
here returns). Rieffel et al. (Artificial Life, 2014, sec. 5) hard-code the seed's four face
labels as `ABCD` and propose making them part of the genome; an *extended* genome does that:
it has one more row, `[3, a, b, c, d]`, the labels of the seed faces A..D (text form
`seed -> [ABCD]`). Every function here recognises an extended genome by that last row's op 3,
so both kinds go through the same code (jit compiles each shape once).

The operators are pure `jnp`, take `key` first, and jit and vmap.
"""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["LETTERS", "MAX_LABELS", "NUM_USED", "OPS", "OP_DISTANCE", "TABLE2", "check_genome",
           "crossover", "edit_distance", "mutate", "parse", "random_genome", "split_seed",
           "to_text"]

RELABEL, GROW, DIVIDE, SEED = 0, 1, 2, 3
OPS = ("relabel", "grow", "divide")
# Labels a row of each op uses (relabel, grow, divide, seed row).
NUM_USED = np.array([1, 3, 4, 4], dtype=np.int32)
_BRACKETS = {"relabel": "()", "grow": "{}", "divide": "[]", "seed": "[]"}
LETTERS = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
MAX_LABELS = len(LETTERS)
# Edit distance charged for a rule whose op differs (docs/design.md, "Evolution").
OP_DISTANCE = 5

_TABLE2_TEXT = """\
A -> grow {DBF}
B -> grow {ADF}
C -> grow {EDF}
D -> relabel (D)
E -> grow {DCF}
F -> divide [DDDG]
G -> grow {DDG}
"""


# -------------------------------------------------------------------- text form (host)
_LINE = re.compile(r"^\s*(\S+?)\s*->\s*(.*?)\s*$")
_RHS = re.compile(r"^([a-z]*)\s*(.*)$")


def parse(text: str, num_labels: int | None = None) -> np.ndarray:
    """Parse the paper's Table 2 notation into a canonical genome.

    One rule per line, e.g. `A -> grow {DBF}`, `D -> relabel (D)`, `F -> divide [DDDG]`;
    optionally one `seed -> [ABCD]` line, which makes an extended genome. Blank lines and
    lines starting with `#` are skipped. Rules may come in any order but every label needs
    exactly one.

    Args:
        text: the ruleset.
        num_labels: K; by default the number of labels up to the last rule's head.

    Returns:
        `np.ndarray i32[K, 5]`, or `i32[K + 1, 5]` with a seed line.

    Raises:
        ValueError: naming the line and what was expected, for a malformed line, a wrong
            bracket for the op, a wrong number of labels, an unknown label, or a missing or
            duplicate rule.
    """
    if not isinstance(text, str):
        raise ValueError(f"text must be a str, got {type(text).__name__}")
    entries = []  # (line number, head index or "seed", op, labels)
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        match = _LINE.match(line)
        if match is None:
            raise ValueError(
                f"line {number}: {line!r}: expected '<label> -> <op> <labels>', "
                "e.g. 'A -> grow {DBF}'"
            )
        head, rhs = match.groups()
        if head == "seed":
            op_name, body = "seed", rhs
        elif len(head) == 1 and head in LETTERS:
            op_match = _RHS.match(rhs)
            op_name, body = op_match.group(1), op_match.group(2).strip()
            if op_name not in OPS:
                raise ValueError(
                    f"line {number}: {line!r}: unknown op {op_name!r}, expected one of "
                    f"{', '.join(OPS)}"
                )
        else:
            raise ValueError(
                f"line {number}: {line!r}: the head must be one capital letter A..Z or "
                f"'seed', got {head!r}"
            )
        opening, closing = _BRACKETS[op_name]
        if len(body) < 2 or body[0] != opening or body[-1] != closing:
            example = {"relabel": "(D)", "grow": "{DBF}", "divide": "[DDDG]", "seed": "[ABCD]"}
            raise ValueError(
                f"line {number}: {line!r}: {op_name} takes its labels in "
                f"'{opening}{closing}' brackets, e.g. {example[op_name]}, got {body!r}"
            )
        labels = body[1:-1].replace(" ", "")
        op = SEED if op_name == "seed" else OPS.index(op_name)
        if len(labels) != NUM_USED[op]:
            raise ValueError(
                f"line {number}: {line!r}: {op_name} takes {NUM_USED[op]} label(s), "
                f"got {len(labels)} ({labels!r})"
            )
        for letter in labels:
            if letter not in LETTERS:
                raise ValueError(
                    f"line {number}: {line!r}: unknown label {letter!r}, expected a capital "
                    "letter"
                )
        entries.append((number, "seed" if head == "seed" else LETTERS.index(head), op, labels))

    heads = [e[1] for e in entries if e[1] != "seed"]
    if not heads:
        raise ValueError("text holds no rule, expected one line per label, e.g. 'A -> grow {DBF}'")
    if num_labels is None:
        num_labels = max(heads) + 1
    _check_num_labels(num_labels, extended=True)
    genome = np.zeros((num_labels, 5), dtype=np.int32)
    seed_row = None
    first_line = {}
    for number, head, op, labels in entries:
        if head in first_line:
            name = "seed" if head == "seed" else LETTERS[head]
            raise ValueError(
                f"line {number}: duplicate rule for {name!r} (first given on line "
                f"{first_line[head]}), expected one rule per label"
            )
        first_line[head] = number
        if head != "seed" and head >= num_labels:
            raise ValueError(
                f"line {number}: unknown label {LETTERS[head]!r}, expected one of "
                f"A..{LETTERS[num_labels - 1]} (num_labels={num_labels})"
            )
        values = [LETTERS.index(c) for c in labels]
        for letter, value in zip(labels, values, strict=True):
            if value >= num_labels:
                raise ValueError(
                    f"line {number}: unknown label {letter!r}, expected one of "
                    f"A..{LETTERS[num_labels - 1]} (num_labels={num_labels})"
                )
        row = [op] + values + [0] * (4 - len(values))
        if head == "seed":
            seed_row = row
        else:
            genome[head] = row
    missing = [LETTERS[k] for k in range(num_labels) if k not in first_line]
    if missing:
        raise ValueError(
            f"missing rule for label(s) {', '.join(missing)}: expected one rule per label "
            f"A..{LETTERS[num_labels - 1]}"
        )
    if seed_row is None and num_labels < 4:
        raise ValueError(
            f"num_labels={num_labels}: the seed's faces are labelled A..D, so a genome without "
            "a 'seed -> [....]' line needs at least 4 labels"
        )
    if seed_row is not None:
        genome = np.concatenate([genome, np.asarray([seed_row], dtype=np.int32)])
    return genome


def to_text(genome) -> str:
    """The text form of a genome, one rule per line in label order (`parse` reads it back).

    Raises:
        ValueError: `genome` is not a valid genome (see `check_genome`).
    """
    genome = check_genome(genome)
    rules, seed = split_seed(genome)
    lines = []
    for label, (op, *labels) in enumerate(rules.tolist()):
        name = OPS[op]
        opening, closing = _BRACKETS[name]
        body = "".join(LETTERS[v] for v in labels[: NUM_USED[op]])
        lines.append(f"{LETTERS[label]} -> {name} {opening}{body}{closing}")
    if seed is not None:
        lines.append("seed -> [" + "".join(LETTERS[v] for v in seed.tolist()) + "]")
    return "\n".join(lines)


def split_seed(genome) -> tuple[np.ndarray, np.ndarray | None]:
    """(rules `i32[K, 5]`, seed labels `i32[4]` or None) of a concrete genome (host)."""
    genome = np.asarray(genome)
    if genome.shape[0] >= 1 and genome[-1, 0] == SEED:
        return genome[:-1], genome[-1, 1:5]
    return genome, None


def check_genome(genome) -> np.ndarray:
    """Validate a concrete genome on the host and return it canonical (unused slots zero).

    Raises:
        ValueError: wrong shape or dtype, an op outside 0..2 (3 only in the last row), or a
            label outside `0..K-1`.
    """
    array = np.asarray(genome)
    if array.ndim != 2 or array.shape[1] != 5 or array.shape[0] < 1:
        raise ValueError(f"genome must have shape (K, 5), got {array.shape}")
    if not np.issubdtype(array.dtype, np.integer):
        raise ValueError(f"genome must hold integers, got dtype {array.dtype}")
    rules, seed = split_seed(array)
    num_labels = len(rules)
    _check_num_labels(num_labels, extended=seed is not None)
    ops = rules[:, 0]
    if np.any((ops < 0) | (ops > DIVIDE)):
        bad = int(ops[(ops < 0) | (ops > DIVIDE)][0])
        raise ValueError(f"genome holds op {bad}, expected 0 (relabel), 1 (grow) or 2 (divide)")
    used = np.arange(4)[None, :] < NUM_USED[ops][:, None]
    labels = np.where(used, rules[:, 1:], 0)
    if np.any((labels < 0) | (labels >= num_labels)):
        raise ValueError(
            f"genome holds label {int(labels[(labels < 0) | (labels >= num_labels)][0])}, "
            f"expected 0..{num_labels - 1}"
        )
    out = np.concatenate([ops[:, None], labels], axis=1).astype(np.int32)
    if seed is not None:
        if np.any((seed < 0) | (seed >= num_labels)):
            raise ValueError(f"seed labels {seed.tolist()} must lie in 0..{num_labels - 1}")
        out = np.concatenate([out, np.asarray([[SEED, *seed.tolist()]], dtype=np.int32)])
    return out


def _check_num_labels(num_labels, extended: bool) -> None:
    if not isinstance(num_labels, int | np.integer) or not 1 <= num_labels <= MAX_LABELS:
        raise ValueError(f"num_labels must be an int in 1..{MAX_LABELS}, got {num_labels!r}")
    if not extended and num_labels < 4:
        raise ValueError(
            f"num_labels={num_labels}: the seed's faces are labelled A..D, so a genome without "
            "seed labels needs at least 4 labels"
        )


TABLE2 = parse(_TABLE2_TEXT)
"""The example ruleset of the paper's Table 2, `i32[7, 5]`."""


# -------------------------------------------------------------------- GA operators (jnp)
def _num_rules(genome):
    """K (traced): the number of rule rows, one less than the rows of an extended genome."""
    rows = genome.shape[0]
    return rows - (genome[-1, 0] == SEED).astype(jnp.int32)


def _canonical(genome):
    used = jnp.arange(4)[None, :] < jnp.asarray(NUM_USED)[genome[:, 0]][:, None]
    return genome.at[:, 1:].set(jnp.where(used, genome[:, 1:], 0))


def random_genome(key, num_labels: int = 7, seed_labels: bool = False):
    """A uniformly random canonical genome: each rule's op, then its used labels.

    Args:
        key: JAX PRNG key.
        num_labels: K (static), 4..26, or 1..26 with `seed_labels`.
        seed_labels: also draw the seed's four face labels (extended genome, `[K + 1, 5]`).

    Returns:
        `i32[K, 5]` (or `i32[K + 1, 5]`).
    """
    _check_num_labels(num_labels, extended=seed_labels)
    key_op, key_labels, key_seed = jax.random.split(key, 3)
    ops = jax.random.randint(key_op, (num_labels,), 0, 3, dtype=jnp.int32)
    labels = jax.random.randint(key_labels, (num_labels, 4), 0, num_labels, dtype=jnp.int32)
    genome = _canonical(jnp.concatenate([ops[:, None], labels], axis=1))
    if seed_labels:
        seed = jax.random.randint(key_seed, (4,), 0, num_labels, dtype=jnp.int32)
        genome = jnp.concatenate([genome, jnp.concatenate([jnp.array([SEED]), seed])[None]])
    return genome


def mutate(key, genome):
    """One mutation, the paper's two kinds with equal probability (sec. 5.3).

    A rule (or the seed row of an extended genome) is picked uniformly. Either its op changes
    to one of the other two (labels it keeps using stay, labels it newly uses are drawn at
    random, labels it no longer uses are zeroed), or one of its used labels changes to a
    different random label. The seed row has no op, so it always takes the label kind.

    Args:
        key: JAX PRNG key.
        genome: `i32[R, 5]` canonical genome (R = K, or K + 1 when extended).

    Returns:
        The mutated canonical genome, same shape.
    """
    genome = jnp.asarray(genome, dtype=jnp.int32)
    rows = genome.shape[0]
    num_rules = _num_rules(genome)
    key_row, key_kind, key_op, key_fresh, key_slot, key_shift = jax.random.split(key, 6)
    # Every row is equally likely; in an extended genome that includes the seed row.
    row = jax.random.randint(key_row, (), 0, rows, dtype=jnp.int32)
    rule = genome[row]
    op = rule[0]
    is_seed_row = op == SEED
    change_op = jax.random.bernoulli(key_kind) & ~is_seed_row

    new_op = (op + jax.random.randint(key_op, (), 1, 3, dtype=jnp.int32)) % 3
    fresh = jax.random.randint(key_fresh, (4,), 0, num_rules, dtype=jnp.int32)
    kept = jnp.arange(4) < jnp.asarray(NUM_USED)[op]
    with_new_op = jnp.concatenate([new_op[None], jnp.where(kept, rule[1:], fresh)])

    slot = jax.random.randint(key_slot, (), 0, jnp.asarray(NUM_USED)[op], dtype=jnp.int32)
    shift = jax.random.randint(key_shift, (), 1, jnp.maximum(num_rules, 2), dtype=jnp.int32)
    relabelled = rule.at[1 + slot].set((rule[1 + slot] + shift) % num_rules)

    new_rule = jnp.where(change_op, with_new_op, relabelled)
    return _canonical(genome.at[row].set(new_rule))


def crossover(key, a, b):
    """Single-point crossover: rows `0..k` from `a`, the rest from `b`, `k` uniform in
    `0..R-2` so each parent gives at least one row (the seed row counts as the last row).

    Raises:
        ValueError: the parents' shapes differ.
    """
    a = jnp.asarray(a, dtype=jnp.int32)
    b = jnp.asarray(b, dtype=jnp.int32)
    if a.shape != b.shape:
        raise ValueError(f"crossover parents must have one shape, got {a.shape} and {b.shape}")
    rows = a.shape[0]
    point = jax.random.randint(key, (), 0, max(rows - 1, 1), dtype=jnp.int32)
    return jnp.where((jnp.arange(rows) <= point)[:, None], a, b)


def edit_distance(a, b):
    """Edit distance: 5 for each rule whose op differs, else 1 per differing used label.

    The seed rows of two extended genomes (same op 3) count their differing labels.

    Raises:
        ValueError: the genomes' shapes differ.
    """
    a = jnp.asarray(a, dtype=jnp.int32)
    b = jnp.asarray(b, dtype=jnp.int32)
    if a.shape != b.shape:
        raise ValueError(f"edit_distance needs genomes of one shape, got {a.shape} and {b.shape}")
    same_op = a[:, 0] == b[:, 0]
    used = jnp.arange(4)[None, :] < jnp.asarray(NUM_USED)[a[:, 0]][:, None]
    label_diff = jnp.sum(used & (a[:, 1:] != b[:, 1:]), axis=1)
    return jnp.sum(jnp.where(same_op, label_diff, OP_DISTANCE)).astype(jnp.int32)
