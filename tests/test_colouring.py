"""The jittable constraint colouring: a valid, complete colouring, or an honest overflow."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from softjax import physics
from softjax.mesh import TetMesh, box, caterpillar, pad, stack
from softjax.mesh.colouring import colour_rows, uncoloured_rows, with_colouring


@functools.cache
def bare(name):
    """A test mesh with its host colouring stripped, as the jittable growth delivers it."""
    mesh = {"box": lambda: box(4, 4, 4), "cat_low": lambda: caterpillar("low"),
            "cat_med": lambda: caterpillar("med")}[name]()
    return dataclasses.replace(mesh, edge_colours=None, tet_colours=None)


def reference_colouring(rows, mask, num_colours, width):
    """Second implementation (plain Python): greedy in row order with capped colour sizes."""
    used = {}  # vertex -> set of colours
    members = [[] for _ in range(num_colours)]
    overflow = False
    for i, (row, valid) in enumerate(zip(np.asarray(rows).tolist(), np.asarray(mask).tolist(),
                                         strict=True)):
        if not valid:
            continue
        taken = set().union(*(used.get(v, set()) for v in row))
        free = [c for c in range(num_colours) if c not in taken and len(members[c]) < width]
        if not free:
            overflow = True
            continue
        members[free[0]].append(i)
        for v in row:
            used.setdefault(v, set()).add(free[0])
    table = np.full((num_colours, width), -1)
    for c, m in enumerate(members):
        table[c, : len(m)] = m
    return table, overflow


def check_table(table, rows, mask, complete=True):
    """Every listed row is valid and listed once, colours share no vertex, rows ascend with
    the -1 padding at the end; with `complete`, every valid row is listed."""
    table, rows, mask = np.asarray(table), np.asarray(rows), np.asarray(mask)
    listed = table[table >= 0]
    assert len(np.unique(listed)) == len(listed), "a row is listed twice"
    assert mask[listed].all(), "a masked row was coloured"
    if complete:
        assert set(listed.tolist()) == set(np.flatnonzero(mask).tolist())
    for members in table:
        n = int(np.sum(members >= 0))
        assert (members[:n] >= 0).all() and (members[n:] == -1).all()
        assert (np.diff(members[:n]) > 0).all()
        verts = rows[members[:n]].ravel()
        assert len(np.unique(verts)) == len(verts), "two rows of one colour share a vertex"


@pytest.mark.parametrize("name", ["box", "cat_low", "cat_med"])
def test_defaults_colour_every_constraint(name):
    mesh = bare(name)
    coloured, overflow = jax.jit(with_colouring)(mesh)
    assert not bool(overflow)
    check_table(coloured.edge_colours, mesh.edges, mesh.edge_mask)
    check_table(coloured.tet_colours, mesh.tets, mesh.tet_mask)
    assert not np.asarray(uncoloured_rows(coloured.tet_colours, mesh.tet_mask)).any()
    # the table is only modestly larger than the mesh: the cap balances the colours
    assert coloured.tet_colours.size <= 2 * mesh.tets.shape[0]


def test_padded_rows_never_coloured():
    # Padding that points at real vertices 0..3 would conflict with real rows if it were read.
    mesh = pad(bare("box"), 200, 500)
    # Padded edges hold out-of-range garbage: masked rows may hold anything.
    mesh = dataclasses.replace(
        mesh, tets=jnp.where(mesh.tet_mask[:, None], mesh.tets, jnp.arange(4)),
        edges=jnp.where(mesh.edge_mask[:, None], mesh.edges, jnp.array([-7, 10**6])))
    coloured, overflow = with_colouring(mesh)
    assert not bool(overflow)
    check_table(coloured.tet_colours, mesh.tets, mesh.tet_mask)
    check_table(coloured.edge_colours, mesh.edges, mesh.edge_mask)


def test_matches_reference_with_holes_in_the_mask():
    mesh = bare("cat_low")
    mask = jax.random.bernoulli(jax.random.PRNGKey(3), 0.7, mesh.tet_mask.shape)
    for num_colours, width in ((48, 4), (24, 7), (64, 1000)):
        table, overflow = colour_rows(mesh.tets, mask, mesh.max_vertices, num_colours, width)
        expected, expected_overflow = reference_colouring(mesh.tets, mask, num_colours, width)
        np.testing.assert_array_equal(np.asarray(table), expected)
        assert bool(overflow) == expected_overflow


def test_unbounded_width_is_plain_greedy():
    # With no cap the colouring is the classic greedy: each row's colour is the lowest not
    # yet taken at its vertices, so colour c > 0 rows conflict with a row of each lower colour.
    mesh = bare("box")
    n = mesh.tets.shape[0]
    table, overflow = colour_rows(mesh.tets, mesh.tet_mask, mesh.max_vertices, 64, n)
    assert not bool(overflow)
    table, tets = np.asarray(table), np.asarray(mesh.tets)
    colour = np.full(n, -1)
    for c, members in enumerate(table):
        colour[members[members >= 0]] = c
    for i in range(n):
        earlier = [j for j in range(i) if set(tets[j]) & set(tets[i])]
        assert set(range(colour[i])) <= {colour[j] for j in earlier}


def fan(num_blades):
    """`num_blades` tets around the z axis, all sharing the axis edge (a grown body's fan)."""
    angle = 2 * np.pi * np.arange(num_blades) / num_blades
    ring = np.stack([np.cos(angle), np.sin(angle), np.zeros(num_blades)], 1)
    vertices = np.concatenate([[[0, 0, -1.0], [0, 0, 1.0]], ring])
    tets = [[0, 1, 2 + i, 2 + (i + 1) % num_blades] for i in range(num_blades)]
    return TetMesh.build(vertices, tets)


def test_overflow_when_colours_or_width_are_too_few():
    mesh = bare("box")
    rows, mask, nv = mesh.tets, mesh.tet_mask, mesh.max_vertices
    n = mesh.tets.shape[0]
    # a vertex of the box is in 32 tets, which then need 32 different colours
    assert bool(colour_rows(rows, mask, nv, 24, n)[1])
    # fewer slots than tets
    assert bool(colour_rows(rows, mask, nv, 48, n // 48)[1])
    # what is coloured is still conflict-free, and the missing rows are reported
    table, overflow = colour_rows(rows, mask, nv, 24, n)
    check_table(table, rows, mask, complete=False)
    missing = np.asarray(uncoloured_rows(table, mask))
    assert missing.any()
    assert np.sum(np.asarray(table) >= 0) + missing.sum() == n
    # 60 tets around one edge need exactly 60 colours (and the 61 edges at either end of
    # the axis 61)
    blades = fan(60)
    assert bool(with_colouring(blades, num_colours=59, colour_edges=False)[1])
    coloured, overflow = with_colouring(blades, num_colours=60, colour_edges=False)
    assert not bool(overflow)
    check_table(coloured.tet_colours, blades.tets, blades.tet_mask)
    assert bool(with_colouring(blades, num_colours=60)[1])
    assert not bool(with_colouring(blades, num_colours=61)[1])


def test_vmap_over_differently_padded_meshes_equals_single_calls():
    sources = [bare("box"), box(2, 3, 2), bare("cat_low")]
    meshes = [pad(dataclasses.replace(m, edge_colours=None, tet_colours=None), 160, 400)
              for m in sources]
    colour = functools.partial(with_colouring, num_colours=48, edge_width=40, tet_width=20)
    batched, overflow = jax.jit(jax.vmap(colour))(stack(meshes))
    for i, mesh in enumerate(meshes):
        single, single_overflow = colour(mesh)
        assert bool(overflow[i]) == bool(single_overflow)
        np.testing.assert_array_equal(batched.tet_colours[i], single.tet_colours)
        np.testing.assert_array_equal(batched.edge_colours[i], single.edge_colours)
        check_table(single.tet_colours, mesh.tets, mesh.tet_mask)
    assert not np.asarray(overflow).any()


def test_tets_only():
    mesh, overflow = with_colouring(bare("cat_low"), colour_edges=False)
    assert mesh.edge_colours is None and not bool(overflow)
    check_table(mesh.tet_colours, mesh.tets, mesh.tet_mask)


def test_bad_arguments_raise():
    mesh = bare("cat_low")
    with pytest.raises(ValueError, match="width"):
        colour_rows(mesh.tets, mesh.tet_mask, mesh.max_vertices, 48, 0)
    with pytest.raises(ValueError, match="num_colours"):
        colour_rows(mesh.tets, mesh.tet_mask, mesh.max_vertices, 2.5, 8)
    with pytest.raises(ValueError, match="row_mask"):
        colour_rows(mesh.tets, mesh.tet_mask[:-1], mesh.max_vertices, 48, 8)
    with pytest.raises(ValueError, match="index vertices"):
        colour_rows(mesh.tets, mesh.tet_mask, 10, 48, 8)
    with pytest.raises(ValueError, match="one mesh"):
        with_colouring(stack([mesh, mesh]))
    with pytest.raises(ValueError, match="colour_edges"):
        with_colouring(mesh, edge_width=8, colour_edges=False)


def test_gauss_seidel_on_jit_colours_is_as_stiff_as_host_colours():
    # A block at rest under its own weight: the colouring from the jit path must give the
    # same stiffness as the host colouring of TetMesh.build, and a mesh without a colouring
    # (coloured by the solver itself) the same again.
    sim = jax.jit(physics.simulate, static_argnames=("num_steps", "record_every"))
    host = box(4, 4, 4)
    coloured, overflow = with_colouring(bare("box"))
    assert not bool(overflow)

    def sag(mesh):
        r = sim(mesh, physics.Material(1.0, 1.0, 0.8, 0.5), 120)
        z = np.asarray(r.positions)[:, 2]
        return 1.0 - (z.max() - z.min()) / 0.4

    host_sag, jit_sag, auto_sag = sag(host), sag(coloured), sag(bare("box"))
    assert 0.0 < host_sag < 0.03
    assert jit_sag == pytest.approx(host_sag, rel=0.05)
    assert auto_sag == pytest.approx(jit_sag, rel=1e-4)
