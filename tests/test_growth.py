"""Growth of the face-encoding L-system: the jittable `grow` against the plain reference, cases
worked out by hand, capacity overflow, recompilation, and the validity of grown meshes.

Compilation dominates the cost of this file, so nearly everything uses one capacity (`CAP`)
and one of four compiled functions: `grow` on one genome (plain and extended genomes share
it), the two batched forms (per-genome iteration counts, as the developmental scheme uses,
and one count for the population, as the issue states), and `trajectory`.
"""

from __future__ import annotations

import collections
import os
import tempfile

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh
from hypothesis import Phase, given, settings
from hypothesis import strategies as st

from softjax import compiler, lsystem
from softjax import mesh as M
from softjax.lsystem.genome import NUM_USED
from softjax.lsystem.spec import MERGE_TOLERANCE, seed_vertices
from softjax.mesh.tetmesh import TET_FACES, TetMesh, exposed_faces, signed_volumes, unique_edges

CAP = lsystem.Capacity(256)
TINY = lsystem.Capacity(8, max_iterations=6)
BATCH = 64
EDGE = 0.1
REGULAR_VOLUME = EDGE**3 / (6 * np.sqrt(2))
A, B, C, D, E, F, G = range(7)  # labels

grow = lsystem.grow  # jit-compiled inside
# Per-genome iteration counts (what `coevo.developmental` does) ...
grow_each = jax.jit(jax.vmap(lsystem.grow, in_axes=(0, 0, None)), static_argnums=2)
# ... and one count for the whole population (the form).
grow_population = jax.jit(jax.vmap(lsystem.grow, in_axes=(0, None, None)), static_argnums=2)


def _rule(op, *labels):
    return [op, *labels, *[0] * (4 - len(labels))]


def _genome(*rules):
    """A 7-label genome: the given rules for A, B, ..., the rest relabel to themselves."""
    rows = list(rules) + [_rule(0, k) for k in range(len(rules), 7)]
    return np.array(rows, dtype=np.int32)


def _one(batch, i):
    return jax.tree.map(lambda a: a[i], batch)


def _real(grown):
    m = grown.mesh
    vm, tm = np.asarray(m.vertex_mask), np.asarray(m.tet_mask)
    fm, hm = np.asarray(m.face_mask), np.asarray(m.tie_mask)
    return dict(
        vertices=np.asarray(m.vertices, np.float64)[vm], tets=np.asarray(m.tets)[tm],
        edges=np.asarray(m.edges)[np.asarray(m.edge_mask)], faces=np.asarray(m.faces)[fm],
        labels=np.asarray(grown.face_labels)[fm], ties=np.asarray(m.ties)[hm],
        queue=np.asarray(grown.queue)[fm],
    )


def _labelled(grown):
    """{exposed face (a, b, c): label}."""
    r = _real(grown)
    return {tuple(f): int(l) for f, l in zip(r["faces"].tolist(), r["labels"], strict=True)}


def assert_same(fast, slow):
    """The jittable growth and the reference agree: tets and topology exactly, positions to
    float32 round-off (the jitted growth builds each apex from float32 corners, the reference
    in float64; over 40 generations of grows that is some 15 ulps, hence `rtol`)."""
    for name in ("tets", "vertices", "vertex_mask", "tet_mask", "edges", "edge_mask", "faces",
                 "face_mask", "ties", "tie_mask"):
        a, b = np.asarray(getattr(fast.mesh, name)), np.asarray(getattr(slow.mesh, name))
        if name == "vertices":
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=2e-6, err_msg=name)
        else:
            np.testing.assert_array_equal(a, b, err_msg=name)
    np.testing.assert_array_equal(fast.face_labels, slow.face_labels)
    np.testing.assert_array_equal(fast.queue, slow.queue)
    np.testing.assert_array_equal(fast.tets_per_iteration, slow.tets_per_iteration)
    assert bool(fast.overflowed) == bool(slow.overflowed)


def assert_valid(grown, passing_through=False):
    """A grown body is a valid TetMesh: positive volumes, one vertex per place, ties at edge
    midpoints, on the ground, every real vertex used, faces wound outward.

    `passing_through`: the body grew into itself, so a vertex may lie at the midpoint of an
    edge of another part; such a vertex (sharing no tet with either end) need not be tied."""
    r = _real(grown)
    x, tets = r["vertices"], r["tets"]
    M.validate(grown.mesh)
    assert signed_volumes(x, tets).min() > 0
    gaps = np.linalg.norm(x[:, None] - x[None], axis=-1) + np.eye(len(x))
    assert gaps.min() > MERGE_TOLERANCE * EDGE
    assert abs(x[:, 2].min()) < 1e-7
    assert np.array_equal(np.unique(tets), np.arange(len(x)))
    h, a, b = r["ties"].T
    np.testing.assert_allclose(x[h], (x[a] + x[b]) / 2, atol=1e-6)
    # The tied segments are the live edges and, recursively, the halves of tied segments;
    # each of those with a vertex at its midpoint is tied, once (with `passing_through`, unless
    # that vertex shares no tet with either end: another part of the body passes through the
    # point, and no tie glues the parts).
    tie_of = {(int(p), int(q)): int(m) for m, p, q in r["ties"].tolist()}
    near = collections.defaultdict(set)
    for t in tets.tolist():
        for v in t:
            near[v].update(t)
    assert len(tie_of) == len(r["ties"]) and all(p < q for p, q in tie_of)
    segments, todo = set(), [tuple(e) for e in r["edges"].tolist()]
    while todo:
        p, q = todo.pop()
        if (p, q) in segments:
            continue
        segments.add((p, q))
        gap = np.linalg.norm(x - (x[p] + x[q]) / 2, axis=1)
        at_middle = [m for m in np.flatnonzero(gap < 1e-6)
                     if not passing_through or near[m] & {p, q}]
        assert len(at_middle) <= 1
        assert ((p, q) in tie_of) == (len(at_middle) == 1), (p, q)
        if len(at_middle):
            m = int(at_middle[0])
            assert tie_of[p, q] == m
            todo += [(min(p, m), max(p, m)), (min(m, q), max(m, q))]
    assert set(tie_of) <= segments
    # exposed faces are outward: each is a face of its tet, opposite the tet's other vertex
    for f in r["faces"][:50]:
        owner = [t for t in tets if set(f) <= set(t)]
        assert len(owner) >= 1
        other = x[[v for v in owner[0] if v not in f][0]]
        normal = np.cross(x[f[1]] - x[f[0]], x[f[2]] - x[f[0]])
        assert np.dot(normal, other - x[f[0]]) < 0


def assert_closed(grown):
    """The exposed faces, with their edges split at the hanging nodes (through the ties),
    close up: every directed boundary segment is matched by exactly one reverse segment, so
    the surface is watertight whatever triangulation an exporter picks."""
    r = _real(grown)
    tie_of = {(p, q): m for m, p, q in r["ties"].tolist()}

    def chain(u, v):  # the points from u up to (not including) v
        m = tie_of.get((min(u, v), max(u, v)))
        return [u] if m is None else chain(u, m) + chain(m, v)

    directed = collections.Counter()
    for f in r["faces"].tolist():
        for k in range(3):
            points = chain(f[k], f[(k + 1) % 3]) + [f[(k + 1) % 3]]
            directed.update(zip(points[:-1], points[1:], strict=True))
    assert all(count == 1 for count in directed.values())
    assert all(directed[v, u] == 1 for u, v in directed)


def assert_prints(grown, path):
    """`mesh.save_stl` writes a closed surface that encloses the tets' volume."""
    M.save_stl(grown.mesh, path, unit="m")
    printed = trimesh.load(path, file_type="stl")
    assert printed.is_watertight and printed.is_winding_consistent
    volume = signed_volumes(np.asarray(grown.mesh.vertices),
                            np.asarray(grown.mesh.tets)[np.asarray(grown.mesh.tet_mask)]).sum()
    assert printed.volume == pytest.approx(volume, rel=1e-4)


# -------------------------------------------------------------------- the paper's sizes
def test_table2_sizes_match_the_paper():
    # docs/design.md: Table 2 grows to 973 tets after 20 iterations and 3163 after 40.
    grown = lsystem.grow_reference(lsystem.TABLE2, 40, lsystem.Capacity(4096, max_iterations=40))
    stages = np.asarray(grown.tets_per_iteration)
    assert stages[20] == 973 and stages[40] == 3163
    assert not bool(grown.overflowed)


@pytest.mark.slow
def test_table2_sizes_jitted_and_equal_to_the_reference():
    capacity = lsystem.Capacity(4096)
    grown = grow(lsystem.TABLE2, 40, capacity)
    stages = np.asarray(grown.tets_per_iteration)
    assert stages[20] == 973 and stages[40] == 3163
    assert_same(grown, lsystem.grow_reference(lsystem.TABLE2, 40, capacity))
    assert_valid(grown)


@pytest.mark.parametrize("iterations", [0, 1, 2, 5, 9, 12])
def test_table2_jit_equals_reference(iterations):
    assert_same(grow(lsystem.TABLE2, iterations, CAP),
                lsystem.grow_reference(lsystem.TABLE2, iterations, CAP))


def test_grown_table2_is_a_valid_mesh_and_prints(tmp_path):
    grown = grow(lsystem.TABLE2, 8, CAP)
    assert int(grown.mesh.tie_mask.sum()) > 0  # hanging nodes: the T-junction path is used
    assert_valid(grown)
    assert_closed(grown)
    assert_prints(grown, tmp_path / "table2.stl")


# A random genome (key 0, member 50) whose body grows into itself: at its 6th iteration a
# divide's midpoint lands on the midpoint of another part's edge. Merging the two (as before
# 2026-12-16) left that vertex tied to one edge only, so the other edge's neighbour had a
# crack there; now the divide is blocked, as a grow whose apex lands on a vertex is.
SELF_TOUCHING = """A -> grow {DCE}
B -> divide [CGBG]
C -> relabel (F)
D -> grow {FFE}
E -> relabel (D)
F -> relabel (D)
G -> grow {EBE}"""


def test_a_body_that_grows_into_itself_stays_closed_and_prints(tmp_path):
    capacity = lsystem.Capacity(512)
    genome = lsystem.parse(SELF_TOUCHING)
    slow = lsystem.grow_reference(genome, 6, capacity)
    fast = grow(genome, 6, capacity)
    assert_same(fast, slow)
    assert int(np.asarray(fast.mesh.tet_mask).sum()) == 482  # 488 if the divide merged
    assert not bool(fast.overflowed)
    assert_valid(fast, passing_through=True)
    assert_closed(fast)
    assert_prints(fast, tmp_path / "self_touching.stl")


def test_topology_matches_the_host_derivation():
    r = _real(grow(lsystem.TABLE2, 8, CAP))
    np.testing.assert_array_equal(r["edges"], unique_edges(r["tets"]))
    ours = {tuple(np.roll(f, -np.argmin(f))) for f in r["faces"].tolist()}
    host = {tuple(np.roll(f, -np.argmin(f))) for f in exposed_faces(r["tets"]).tolist()}
    # Same winding for every face. The host also lists the faces that hanging nodes leave
    # with one owner although they are covered: an undivided tet's face (its edges are
    # tied) and its divided neighbour's sub-faces on it (they hold hanging nodes).
    assert ours <= host and len(host - ours) > 0
    tied = {tuple(e) for e in r["ties"][:, 1:].tolist()}
    hanging = set(r["ties"][:, 0].tolist())
    for f in host - ours:
        assert any(tuple(sorted((f[i], f[(i + 1) % 3]))) in tied for i in range(3)) or (
            hanging & set(f))
    built = TetMesh.build(r["vertices"], r["tets"], r["ties"])
    np.testing.assert_array_equal(np.asarray(built.tets), r["tets"])  # already positive


# -------------------------------------------------------------------- cases by hand
# The seed's faces, by docs/design.md: A = (v1, v2, v3), B = (v0, v3, v2), C = (v0, v1, v3),
# D = (v0, v2, v1).
SEED_FACES = {(1, 2, 3): A, (0, 3, 2): B, (0, 1, 3): C, (0, 2, 1): D}


def test_hand_relabel_only_keeps_the_seed_and_rotates_its_labels():
    # A -> B -> C -> D -> A: each iteration relabels all four faces and re-enqueues them in
    # order, so after n iterations face k carries (k + n) mod 4 and nothing is built.
    genome = _genome(_rule(0, B), _rule(0, C), _rule(0, D), _rule(0, A))
    for n in (0, 1, 2, 3, 5):
        grown = grow(genome, n, CAP)
        r = _real(grown)
        assert len(r["tets"]) == 1 and not bool(grown.overflowed)
        np.testing.assert_array_equal(r["faces"], np.arange(4)[TET_FACES])
        np.testing.assert_array_equal(r["labels"], (np.arange(4) + n) % 4)
        np.testing.assert_array_equal(r["queue"], np.arange(4))
        np.testing.assert_allclose(r["vertices"], seed_vertices(EDGE), atol=1e-7)
        assert_same(grown, lsystem.grow_reference(genome, n, CAP))


def test_hand_one_grow_reflects_the_seed_across_face_a():
    # A -> grow {EFG}, every other label relabels to itself. Iteration 1 builds (v1, v2, v3,
    # apex) on A and exposes (v1, v2, apex) E, (v2, v3, apex) F, (v3, v1, apex) G, enqueued
    # before the re-enqueued B, C, D; later iterations change nothing.
    genome = _genome(_rule(1, E, F, G))
    seed = seed_vertices(EDGE)
    for n in (0, 1, 2, 3):
        grown = grow(genome, n, CAP)
        r = _real(grown)
        assert_same(grown, lsystem.grow_reference(genome, n, CAP))
        assert_valid(grown)
        if n == 0:
            assert _labelled(grown) == SEED_FACES and len(r["tets"]) == 1
            continue
        # the apex over a regular tet's face is the opposite vertex mirrored through it
        np.testing.assert_allclose(r["vertices"][4], 2 * seed[1:].mean(axis=0) - seed[0],
                                   atol=1e-6)
        np.testing.assert_array_equal(r["tets"], [[0, 1, 2, 3], [1, 2, 3, 4]])
        np.testing.assert_array_equal(grown.tets_per_iteration[:n + 1], [1] + [2] * n)
        assert signed_volumes(r["vertices"], r["tets"]) == pytest.approx([REGULAR_VOLUME] * 2)
        assert _labelled(grown) == {(0, 3, 2): B, (0, 1, 3): C, (0, 2, 1): D,
                                    (1, 2, 4): E, (2, 3, 4): F, (3, 1, 4): G}
        queue_faces = [tuple(r["faces"][q]) for q in r["queue"]]
        assert queue_faces == [(1, 2, 4), (2, 3, 4), (3, 1, 4), (0, 3, 2), (0, 1, 3), (0, 2, 1)]
        assert len(r["ties"]) == 0 and len(r["edges"]) == 9


def test_hand_divide_next_to_a_grown_tet_leaves_hanging_nodes(tmp_path):
    # A -> grow {EEE}, B -> divide [CCCC]. Iteration 1: A grows (2 tets, apex = vertex 4);
    # then B divides the seed (9 tets; midpoints 5..10 appended in edge order m01, m02, m03,
    # m12, m13, m23). Face A is interior by then, so the midpoints on it (m12, m13, m23)
    # hang on the grown tet's edges. B's sub-faces take C, C's and D's keep C and D; C's and
    # D's own entries later in the iteration find their face gone. Iteration 2 only
    # relabels (C, D, E to themselves).
    genome = _genome(_rule(1, E, E, E), _rule(2, C, C, C, C))
    seed = seed_vertices(EDGE)
    for n in (0, 1, 2):
        grown = grow(genome, n, CAP)
        r = _real(grown)
        x = r["vertices"]
        assert_same(grown, lsystem.grow_reference(genome, n, CAP))
        assert_valid(grown)
        if n == 0:
            assert _labelled(grown) == SEED_FACES
            continue
        np.testing.assert_array_equal(grown.tets_per_iteration[:n + 1], [1, 9, 9][:n + 1])
        assert len(r["tets"]) == 9 and len(x) == 11
        for v, (i, j) in zip(range(5, 11), [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)],
                             strict=True):
            np.testing.assert_allclose(x[v], (x[i] + x[j]) / 2, atol=1e-7)
        np.testing.assert_array_equal(r["tets"][:2], [[0, 5, 6, 7], [1, 2, 3, 4]])
        assert signed_volumes(x, r["tets"]).sum() == pytest.approx(2 * REGULAR_VOLUME)
        np.testing.assert_array_equal(r["ties"], [[8, 1, 2], [9, 1, 3], [10, 2, 3]])
        # 3 faces of the grown tet, 4 sub-faces each of the seed's faces B, C, D
        assert len(r["faces"]) == 15
        for f, label in _labelled(grown).items():
            on = [k for k in range(4) if abs(np.dot(
                x[list(f)].mean(axis=0) - seed[TET_FACES[k][0]],
                np.cross(*(seed[TET_FACES[k][1:]] - seed[TET_FACES[k][0]])))) < 1e-9]
            assert label == {1: C, 2: C, 3: D}.get(on[0] if on else None, E), (f, label)
        # queue: E E E (the grow), then B's four, then C's and D's (both still waiting)
        np.testing.assert_array_equal(r["labels"][r["queue"]], [E] * 3 + [C] * 8 + [D] * 4)
    assert_closed(grown)
    assert_prints(grown, tmp_path / "hanging.stl")


def test_hand_second_divide_next_to_an_undivided_tet_ties_quarter_points(tmp_path):
    # A -> grow {EEE}, B -> divide [CCCC], C -> divide [DDDD]. Iteration 1 as in the test
    # above (9 tets; C's own entry finds its face gone). Iteration 2: the four sub-faces of
    # B (label C) lie on four different children (the corners at v0, v3, v2 and one
    # octahedron piece; the cut diagonal is m01-m23, the first of three equal ones), and of
    # C's four the corner at v1 and another octahedron piece are still undivided: 6 divides,
    # 9 + 6 * 7 = 51 tets. The corners at v1, v2, v3 touch the grown tet's base (v1, v2,
    # v3): their new midpoints on it are quarter points of its edges, on the halves
    # (vk, mkj) that no tet has as an edge any more, and tied there.
    genome = _genome(_rule(1, E, E, E), _rule(2, C, C, C, C), _rule(2, D, D, D, D))
    grown = grow(genome, 2, CAP)
    assert_same(grown, lsystem.grow_reference(genome, 2, CAP))
    np.testing.assert_array_equal(grown.tets_per_iteration[:3], [1, 9, 51])
    r = _real(grown)
    x, live = r["vertices"], {tuple(e) for e in r["edges"].tolist()}
    m12, m13, m23 = 8, 9, 10  # midpoints in edge order after vertex 4 (the apex)
    quarter = {tuple(t[1:]): t[0] for t in r["ties"].tolist() if tuple(t[1:]) not in live}
    assert set(quarter) == {(1, m12), (1, m13), (2, m12), (2, m23), (3, m13), (3, m23)}
    for (a, b), h in quarter.items():
        np.testing.assert_allclose(x[h], (x[a] + x[b]) / 2, atol=1e-7)
    assert_valid(grown)
    assert_closed(grown)
    assert_prints(grown, tmp_path / "quarter.stl")


def test_hand_queue_order_of_a_divided_tets_other_faces():
    # A relabels to E first (re-enqueued), then B divides the seed: the other faces go in
    # queue order, those still waiting (C, D) before the re-enqueued A.
    genome = _genome(_rule(0, E), _rule(2, F, F, F, F))
    grown = grow(genome, 1, CAP)
    r = _real(grown)
    assert len(r["tets"]) == 8 and len(r["ties"]) == 0 and len(r["faces"]) == 16
    np.testing.assert_array_equal(r["labels"][r["queue"]], [F] * 4 + [C] * 4 + [D] * 4 + [E] * 4)
    # and within a parent face the sub-face order (a, mab, mca), (b, mbc, mab), (c, mca, mbc),
    # (mab, mbc, mca): B = (v0, v3, v2); the midpoints are vertices 4.. in edge order, so
    # m03 = 6, m23 = 9, m02 = 5
    np.testing.assert_array_equal(r["faces"][r["queue"][:4]],
                                  [[0, 6, 5], [3, 9, 6], [2, 5, 9], [6, 9, 5]])
    assert_same(grown, lsystem.grow_reference(genome, 1, CAP))


# -------------------------------------------------------------------- capacity
def test_tiny_capacity_skips_what_does_not_fit_and_keeps_going():
    # Table 2 by hand: iteration 1 grows A, B, C (4 tets); iteration 2 grows B (5), skips F
    # (a divide needs 7 more), grows A (6), skips F, grows E (7), skips F; iteration 3 fills
    # the last row.
    grown = grow(lsystem.TABLE2, 6, TINY)
    np.testing.assert_array_equal(grown.tets_per_iteration, [1, 4, 7, 8, 8, 8, 8])
    assert bool(grown.overflowed)
    assert grown.mesh.tets.shape == (8, 4) and grown.mesh.vertices.shape == (11, 3)
    # Nothing was written past the buffers: the result is the reference's, whose lists
    # cannot grow past a capacity, and every index stays inside the buffers.
    assert_same(grown, lsystem.grow_reference(lsystem.TABLE2, 6, TINY))
    assert_valid(grown)
    r = _real(grown)
    assert r["tets"].max() < int(grown.mesh.num_vertices) <= TINY.max_vertices
    assert r["queue"].max() < len(r["faces"]) <= TINY.max_faces
    assert not bool(grow(lsystem.TABLE2, 1, TINY).overflowed)


@pytest.mark.parametrize("capacity, after_one", [
    (lsystem.Capacity(64, max_vertices=6, max_iterations=6), 3),  # C's apex does not fit
    (lsystem.Capacity(64, max_faces=7, max_iterations=6), 2),  # B's 2 more faces do not fit
])
def test_vertex_and_face_capacities_bind_too(capacity, after_one):
    # Table 2, iteration 1, by hand: A, B and C would each grow one tet, one vertex and two
    # exposed faces (seed: 4 vertices, 4 faces).
    grown = lsystem.grow_reference(lsystem.TABLE2, 1, capacity)
    assert int(grown.mesh.num_tets) == after_one and bool(grown.overflowed)
    assert int(grown.mesh.num_vertices) <= capacity.max_vertices
    assert int(grown.mesh.face_mask.sum()) <= capacity.max_faces


@pytest.mark.slow
@pytest.mark.parametrize("capacity", [
    lsystem.Capacity(64, max_vertices=40, max_iterations=12),
    lsystem.Capacity(64, max_faces=60, max_iterations=12),
])
def test_vertex_and_face_capacities_jit_equals_reference(capacity):
    population = np.asarray(jax.vmap(lsystem.random_genome)(
        jax.random.split(jax.random.key(5), 32)))
    grown = grow_population(population, 12, capacity)
    assert np.asarray(grown.overflowed).sum() > 0
    for i, genome in enumerate(population):
        assert_same(_one(grown, i), lsystem.grow_reference(genome, 12, capacity))


# -------------------------------------------------------------------- many genomes
@st.composite
def genomes(draw):
    rows = []
    for _ in range(7):
        op = draw(st.integers(0, 2))
        rows.append(_rule(op, *[draw(st.integers(0, 6)) for _ in range(NUM_USED[op])]))
    return np.array(rows, dtype=np.int32)


# No shrinking: a batch of 64 shrinks for many minutes; the failure names its genome.
@settings(max_examples=4, derandomize=True, deadline=None, database=None,
          phases=[Phase.explicit, Phase.generate])
@given(st.lists(st.tuples(genomes(), st.integers(0, 12)), min_size=BATCH, max_size=BATCH))
def test_random_genomes_jit_equals_reference(examples):
    # 4 batches of 64: 256 random genomes, each with its own iteration count (the batch's
    # members stop at different iterations).
    population = np.stack([g for g, _ in examples])
    iterations = np.array([n for _, n in examples], np.int32)
    grown = grow_each(population, iterations, CAP)
    for i, (genome, n) in enumerate(examples):
        try:
            assert_same(_one(grown, i), lsystem.grow_reference(genome, int(n), CAP))
            assert_closed(_one(grown, i))
        except AssertionError as error:
            text = lsystem.to_text(genome)
            raise AssertionError(f"member {i}, {n} iterations:\n{text}") from error
    for i in range(0, BATCH, 16):  # a few of them checked for validity in full, and printed
        assert_valid(_one(grown, i))
        with tempfile.TemporaryDirectory() as folder:
            assert_prints(_one(grown, i), os.path.join(folder, "member.stl"))


def test_a_population_grown_in_one_call_equals_one_by_one():
    population = jax.vmap(lsystem.random_genome)(jax.random.split(jax.random.key(3), BATCH))
    grown = grow_population(population, 7, CAP)
    assert grown.mesh.tets.shape == (BATCH, CAP.max_tets, 4)
    overflowed = np.asarray(grown.overflowed)
    assert 0 < overflowed.sum() < BATCH  # both kinds in the batch
    for i in (0, 17, int(np.argmax(overflowed)), int(np.argmin(overflowed)), 63):
        assert_same(_one(grown, i), grow(population[i], 7, CAP))
        assert_same(_one(grown, i), lsystem.grow_reference(np.asarray(population[i]), 7, CAP))


def test_the_reference_takes_nothing_from_the_code_it_checks():
    import ast
    import inspect

    from softjax.lsystem import reference
    tree = ast.parse(inspect.getsource(reference))
    modules = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    modules |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert "softjax.lsystem.spec" in modules
    assert not {m for m in modules if m.startswith("softjax.lsystem.growth")}, modules


def test_changing_iterations_does_not_recompile():
    population = jax.vmap(lsystem.random_genome)(jax.random.split(jax.random.key(4), BATCH))
    extended = lsystem.parse(lsystem.to_text(lsystem.TABLE2) + "\nseed -> [BADC]")
    grow(lsystem.TABLE2, 1, CAP)
    grow_population(population, 1, CAP)
    grow_each(population, jnp.ones(BATCH, jnp.int32), CAP)
    counts = [0, 2, 3, 7, 12]
    # the arguments made first: building them runs (and compiles) small jnp programs
    args = [(n, jnp.int32(n), np.asarray(population[n]), (jnp.arange(BATCH) + n) % 13)
            for n in counts]
    jax.block_until_ready(args)
    with compiler.count_compiles() as compiled:
        for n, traced_n, one, each in args:
            grow(lsystem.TABLE2, n, CAP)
            grow(lsystem.TABLE2, traced_n, CAP)
            grow(one, n, CAP)
            grow(extended, n, CAP)  # plain and extended genomes share the compilation
            grow_population(population, n, CAP)
            grow_each(population, each, CAP)
    assert compiled.count == 0


def test_trajectory_holds_every_stage():
    stages = lsystem.trajectory(lsystem.TABLE2, 4, CAP)
    assert stages.mesh.tets.shape == (5, CAP.max_tets, 4)
    counts = np.asarray(stages.mesh.num_tets)
    assert np.all(np.diff(counts) > 0)  # Table 2 builds every iteration
    for n in range(5):
        assert_same(_one(stages, n), lsystem.grow_reference(lsystem.TABLE2, n, CAP))


def test_seed_labels_in_the_genome():
    # seed -> [AAAA]: all four seed faces grow, where the plain genome grows only face A
    rules = lsystem.to_text(_genome(_rule(1, E, E, E)))
    seeded = lsystem.parse(rules + "\nseed -> [AAAA]")
    plain = grow(lsystem.parse(rules), 1, CAP)
    grown = grow(seeded, 1, CAP)
    assert int(plain.mesh.num_tets) == 2 and int(grown.mesh.num_tets) == 5
    assert set(_labelled(grown).values()) == {E}  # every exposed face is a new one
    assert_same(grown, lsystem.grow_reference(seeded, 1, CAP))
    # the default labels written out give the plain growth
    abcd = lsystem.parse(lsystem.to_text(lsystem.TABLE2) + "\nseed -> [ABCD]")
    plain4 = lsystem.grow_reference(lsystem.TABLE2, 4, CAP)
    assert_same(lsystem.grow_reference(abcd, 4, CAP), plain4)
    assert_same(grow(abcd, 4, CAP), grow(lsystem.TABLE2, 4, CAP))
    # seed -> [DDDD]: D relabels to itself, so nothing ever grows
    dddd = lsystem.parse(lsystem.to_text(lsystem.TABLE2) + "\nseed -> [DDDD]")
    still = grow(dddd, 4, CAP)
    assert int(still.mesh.num_tets) == 1 and _labelled(still) == dict.fromkeys(SEED_FACES, D)
    assert_same(still, lsystem.grow_reference(dddd, 4, CAP))


@pytest.mark.parametrize("call, named", [
    (lambda: grow(lsystem.TABLE2, CAP.max_iterations + 1, CAP), "got 101"),
    (lambda: grow(lsystem.TABLE2, -1, CAP), "got -1"),
    (lambda: grow(lsystem.TABLE2, 2.5, CAP), "got 2.5"),
    (lambda: lsystem.trajectory(lsystem.TABLE2, 2.0, CAP), "got 2.0"),
    (lambda: lsystem.grow_reference(lsystem.TABLE2, 101, CAP), "got 101"),
    (lambda: grow(np.array([_rule(0, 7)] * 7, np.int32), 1, CAP), "label 7"),
    (lambda: grow(np.array([_rule(4, 0)] * 7, np.int32), 1, CAP), "op 4"),
    (lambda: grow(np.zeros((7, 4), np.int32), 1, CAP), r"\(7, 4\)"),
    (lambda: grow(lsystem.TABLE2, 1, "large"), "'large'"),
    (lambda: grow(lsystem.TABLE2, 1, CAP, seed_edge=-0.1), "-0.1"),
    (lambda: lsystem.Capacity(0), "max_tets.*got 0"),
    (lambda: lsystem.Capacity(16, max_faces=2), "max_faces.*got 2"),
])
def test_invalid_arguments_raise_naming_the_value(call, named):
    with pytest.raises(ValueError, match=named):
        call()


def test_capacity_defaults():
    assert lsystem.Capacity.of(300) == lsystem.Capacity(300)
    assert lsystem.Capacity(300).max_vertices == 303
    assert lsystem.Capacity(300).max_faces == 602


# -------------------------------------------------------------------- physics
@pytest.mark.slow
def test_a_grown_body_simulates_stably_under_the_stiffness_cycle():
    from softjax import physics

    grown = grow(lsystem.TABLE2, 8, CAP)
    steps = 600  # three stiffness cycles of 200 steps
    out = jax.jit(physics.simulate, static_argnames=("num_steps",))(
        grown.mesh, physics.Material.best_guess(), num_steps=steps,
        stiffness_cycle=physics.StiffnessCycle())
    assert not bool(out.failed)
    x = np.asarray(out.positions)
    tets = np.asarray(grown.mesh.tets)[np.asarray(grown.mesh.tet_mask)]
    rest = signed_volumes(np.asarray(grown.mesh.vertices), tets)
    now = signed_volumes(x, tets)
    assert now.min() > 0  # no tet inverted
    # a soft body under its own weight (and 20 % softer half the time) loses some volume
    assert now.sum() == pytest.approx(rest.sum(), rel=0.1)
    # Resting on the ground, not jumping, not running off: stiffness cycling alone makes a
    # body creep (the developmental scheme's gait), by centimetres in these 10 s.
    vm = np.asarray(grown.mesh.vertex_mask)
    assert x[vm, 2].min() > -1e-3
    centroid = np.asarray(out.centroid)
    assert centroid[:, 2].max() < centroid[0, 2] + 0.01
    assert np.linalg.norm(centroid[-1, :2] - centroid[0, :2]) < 0.2
    assert np.abs(np.asarray(out.velocities)[vm]).max() < 1.0
