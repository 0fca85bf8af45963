"""The tetrahedral mesh pytree shared by growth, physics and export.

A `TetMesh` is a frozen dataclass registered as a JAX pytree. Every array is padded to a
fixed capacity and carries a mask, so that meshes of different sizes (grown bodies, or one
caterpillar at several resolutions padded to one shape) batch under `jax.vmap` and one
compiled function serves them all. Padded entries are masked and never read: padded
vertices have zero inverse mass in the solver, padded index rows point at vertex 0.

Derived topology (edges, exposed surface faces, hanging-node ties) is computed once, on the
host, with NumPy (`TetMesh.build`), or by the jittable growth, which writes the same fields.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

__all__ = ["TET_EDGES", "TET_FACES", "TetMesh", "colour_constraints", "exposed_faces",
           "orient_tets", "pad", "place_on_ground", "signed_volumes", "stack", "translate",
           "unique_edges"]

# The six edges and four faces of a tet (v0, v1, v2, v3), by local vertex index. Each face
# is opposite the vertex it lacks and wound counter-clockwise seen from outside for a
# positively oriented tet (det[v1-v0, v2-v0, v3-v0] > 0).
TET_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]], dtype=np.int32)
TET_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]], dtype=np.int32)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TetMesh:
    """A padded tetrahedral mesh.

    Attributes:
        vertices: rest positions in metres, `f32[max_vertices, 3]`.
        tets: vertex indices, positively oriented, `i32[max_tets, 4]`.
        vertex_mask: which vertex rows are real, `bool[max_vertices]`.
        tet_mask: which tet rows are real, `bool[max_tets]`.
        edges: unique undirected edges `(i, j)` with `i < j`, `i32[max_edges, 2]`.
        edge_mask: `bool[max_edges]`.
        faces: exposed surface triangles wound counter-clockwise seen from outside,
            `i32[max_faces, 3]`.
        face_mask: `bool[max_faces]`.
        ties: hanging nodes `(h, a, b)`: vertex `h` is held at the midpoint of edge `(a, b)`
            of a neighbouring tet that was not subdivided, `i32[max_ties, 3]`.
        tie_mask: `bool[max_ties]`.
        edge_colours: optional graph colouring of the edges for the Gauss-Seidel solver:
            row `c` lists the edge rows of colour `c` (no two share a vertex), padded with -1.
        tet_colours: likewise for the tets. Both None where the colouring was not derived
            (e.g. inside the jittable growth); the solver then falls back to Jacobi.
    """

    vertices: Float[Array, "max_vertices 3"]
    tets: Int[Array, "max_tets 4"]
    vertex_mask: Bool[Array, " max_vertices"]
    tet_mask: Bool[Array, " max_tets"]
    edges: Int[Array, "max_edges 2"]
    edge_mask: Bool[Array, " max_edges"]
    faces: Int[Array, "max_faces 3"]
    face_mask: Bool[Array, " max_faces"]
    ties: Int[Array, "max_ties 3"]
    tie_mask: Bool[Array, " max_ties"]
    edge_colours: Int[Array, "num_edge_colours edge_colour_width"] | None = None
    tet_colours: Int[Array, "num_tet_colours tet_colour_width"] | None = None

    # ---------------------------------------------------------------- construction (host)
    @classmethod
    def build(cls, vertices, tets, ties=None) -> TetMesh:
        """Build an unpadded mesh from vertices and tets, deriving edges and faces on the host.

        Args:
            vertices: `f[num_vertices, 3]` positions in metres.
            tets: `i[num_tets, 4]`; negatively oriented tets are reordered to be positive.
            ties: optional `i[num_ties, 3]` hanging-node ties `(h, a, b)`.

        Raises:
            ValueError: on wrong shapes, non-finite vertices or out-of-range indices.
        """
        vertices = np.asarray(vertices, dtype=np.float64)
        tets = np.asarray(tets)
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise ValueError(f"vertices must have shape (num_vertices, 3), got {vertices.shape}")
        if tets.ndim != 2 or tets.shape[1] != 4:
            raise ValueError(f"tets must have shape (num_tets, 4), got {tets.shape}")
        if not np.issubdtype(tets.dtype, np.integer):
            raise ValueError(f"tets must hold integers, got dtype {tets.dtype}")
        if not np.all(np.isfinite(vertices)):
            raise ValueError("vertices contain non-finite values")
        if tets.size and (tets.min() < 0 or tets.max() >= len(vertices)):
            raise ValueError(f"tets index vertices in [{tets.min()}, {tets.max()}], "
                             f"expected [0, {len(vertices) - 1}]")
        tets = orient_tets(vertices, tets.astype(np.int64))
        if ties is None:
            ties = np.zeros((0, 3), dtype=np.int64)
        ties = np.asarray(ties, dtype=np.int64).reshape(-1, 3)
        edges = unique_edges(tets)
        faces = exposed_faces(tets)
        num_v = len(vertices)
        edge_colours = colour_constraints(edges, num_v)
        tet_colours = colour_constraints(tets, num_v)
        return cls(
            vertices=jnp.asarray(vertices, dtype=jnp.float32),
            tets=jnp.asarray(tets, dtype=jnp.int32),
            vertex_mask=jnp.asarray(np.ones(num_v, dtype=bool)),
            tet_mask=jnp.asarray(np.ones(len(tets), dtype=bool)),
            edges=jnp.asarray(edges, dtype=jnp.int32),
            edge_mask=jnp.asarray(np.ones(len(edges), dtype=bool)),
            faces=jnp.asarray(faces, dtype=jnp.int32),
            face_mask=jnp.asarray(np.ones(len(faces), dtype=bool)),
            ties=jnp.asarray(ties, dtype=jnp.int32),
            tie_mask=jnp.asarray(np.ones(len(ties), dtype=bool)),
            edge_colours=jnp.asarray(edge_colours),
            tet_colours=jnp.asarray(tet_colours),
        )

    # ---------------------------------------------------------------- sizes
    @property
    def max_vertices(self) -> int:
        return self.vertices.shape[-2]

    @property
    def max_tets(self) -> int:
        return self.tets.shape[-2]

    @property
    def num_vertices(self):
        return jnp.sum(self.vertex_mask, axis=-1)

    @property
    def num_tets(self):
        return jnp.sum(self.tet_mask, axis=-1)

    def compact(self) -> TetMesh:
        """Drop the padding (host only): the real vertices, tets, edges, faces and ties.

        Vertices keep their order, so indices stay valid when every real vertex precedes
        the padding (as `pad` and the growth both guarantee); otherwise they are remapped.
        """
        vmask = np.asarray(self.vertex_mask)
        remap = np.cumsum(vmask) - 1
        pick = lambda a, m: remap[np.asarray(a)[np.asarray(m)]]
        return TetMesh(
            vertices=jnp.asarray(np.asarray(self.vertices)[vmask]),
            tets=jnp.asarray(pick(self.tets, self.tet_mask), dtype=jnp.int32),
            vertex_mask=jnp.asarray(np.ones(int(vmask.sum()), dtype=bool)),
            tet_mask=jnp.asarray(np.ones(int(np.sum(self.tet_mask)), dtype=bool)),
            edges=jnp.asarray(pick(self.edges, self.edge_mask), dtype=jnp.int32).reshape(-1, 2),
            edge_mask=jnp.asarray(np.ones(int(np.sum(self.edge_mask)), dtype=bool)),
            faces=jnp.asarray(pick(self.faces, self.face_mask), dtype=jnp.int32).reshape(-1, 3),
            face_mask=jnp.asarray(np.ones(int(np.sum(self.face_mask)), dtype=bool)),
            ties=jnp.asarray(pick(self.ties, self.tie_mask), dtype=jnp.int32).reshape(-1, 3),
            tie_mask=jnp.asarray(np.ones(int(np.sum(self.tie_mask)), dtype=bool)),
            edge_colours=None if self.edge_colours is None else _compact_colours(
                self.edge_colours, self.edge_mask),
            tet_colours=None if self.tet_colours is None else _compact_colours(
                self.tet_colours, self.tet_mask),
        )


def _compact_colours(colours, mask):
    """Colour table restricted to real rows, renumbered as `compact` renumbers them."""
    mask = np.asarray(mask)
    remap = np.where(mask, np.cumsum(mask) - 1, -1)
    c = np.asarray(colours)
    out = np.where(c >= 0, remap[np.maximum(c, 0)], -1)
    return jnp.asarray(_pack_colour_rows(out), dtype=jnp.int32)


def _pack_colour_rows(table) -> np.ndarray:
    """Move the -1 padding of each colour row to its end and drop empty colours/columns."""
    rows = [r[r >= 0] for r in np.asarray(table)]
    rows = [r for r in rows if len(r)]
    width = max((len(r) for r in rows), default=1)
    out = np.full((max(len(rows), 1), width), -1, dtype=np.int32)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out


def colour_constraints(rows, num_vertices: int, balance: float = 1.05) -> np.ndarray:
    """Balanced greedy graph colouring of constraints: no two of one colour share a vertex.

    Constraints of one colour can then be projected at once without conflicting writes
    (Gauss-Seidel between colours, parallel within one). A greedy pass (lowest free colour)
    fixes the number of colours `C`; a rebalancing pass then moves rows out of colours
    holding more than `balance * N / C` into the emptiest colour free at all their vertices,
    so the padded table `[colours, width]` wastes little work on padding.

    Args:
        rows: `i[num_constraints, k]` vertex indices of each constraint.
        num_vertices: number of vertices.
        balance: slack of the per-colour target over a perfectly even split (>= 1).

    Returns:
        `i32[num_colours, width]`: row `c` lists the constraints of colour `c`, padded with -1.
    """
    rows = np.asarray(rows)
    if len(rows) == 0:
        return np.full((1, 1), -1, dtype=np.int32)
    listed = rows.tolist()
    used = [0] * num_vertices  # bitmask of the colours taken at each vertex (unbounded ints)
    colour = np.empty(len(rows), dtype=np.int64)
    for i, r in enumerate(listed):
        taken = 0
        for v in r:
            taken |= used[v]
        c = (~taken & (taken + 1)).bit_length() - 1
        colour[i] = c
        for v in r:
            used[v] |= 1 << c
    num_colours = int(colour.max()) + 1
    counts = np.bincount(colour, minlength=num_colours)
    target = int(np.ceil(balance * len(rows) / num_colours))
    for i in reversed(range(len(rows))):
        c = int(colour[i])
        if counts[c] <= target:
            continue
        taken = 0
        for v in listed[i]:
            taken |= used[v]
        free = [k for k in range(num_colours) if not (taken >> k) & 1 and counts[k] < target]
        if not free:
            continue
        k = min(free, key=lambda k: counts[k])
        for v in listed[i]:
            used[v] = (used[v] & ~(1 << c)) | (1 << k)
        counts[c] -= 1
        counts[k] += 1
        colour[i] = k
    order = np.argsort(colour, kind="stable")
    out = np.full((num_colours, counts.max()), -1, dtype=np.int32)
    start = 0
    for c, n in enumerate(counts):
        out[c, :n] = order[start : start + n]
        start += n
    return out


# -------------------------------------------------------------------- host-side topology
def signed_volumes(vertices, tets) -> np.ndarray:
    """Signed volumes `det[v1-v0, v2-v0, v3-v0] / 6` (NumPy, host)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    p = vertices[np.asarray(tets)]
    d = p[:, 1:] - p[:, :1]
    return np.linalg.det(d) / 6.0


def orient_tets(vertices, tets) -> np.ndarray:
    """Swap two vertices of every negatively oriented tet so all volumes are positive."""
    tets = np.array(tets, copy=True)
    neg = signed_volumes(vertices, tets) < 0
    tets[neg, 2], tets[neg, 3] = tets[neg, 3].copy(), tets[neg, 2].copy()
    return tets


def unique_edges(tets) -> np.ndarray:
    """Unique undirected edges `(i, j)`, `i < j`, sorted lexicographically."""
    tets = np.asarray(tets)
    if len(tets) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    e = tets[:, TET_EDGES].reshape(-1, 2)
    e = np.sort(e, axis=1)
    return np.unique(e, axis=0)


def exposed_faces(tets) -> np.ndarray:
    """Faces that belong to exactly one tet, wound outward (for positively oriented tets)."""
    tets = np.asarray(tets)
    if len(tets) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    f = tets[:, TET_FACES].reshape(-1, 3)
    key = np.sort(f, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return f[counts[inverse.reshape(-1)] == 1]


# -------------------------------------------------------------------- padding
def _pad_rows(a, rows: int, name: str, fill=0):
    a = np.asarray(a)
    if len(a) > rows:
        raise ValueError(f"{name}: {len(a)} rows do not fit into a capacity of {rows}")
    out = np.full((rows,) + a.shape[1:], fill, dtype=a.dtype)
    out[: len(a)] = a
    return out


def pad(
    mesh: TetMesh,
    max_vertices: int,
    max_tets: int,
    max_edges: int | None = None,
    max_faces: int | None = None,
    max_ties: int | None = None,
    colour_shapes: tuple[tuple[int, int], tuple[int, int]] | None = None,
) -> TetMesh:
    """Pad a mesh (host) to fixed capacities so meshes of different sizes batch together.

    Capacities left as None default to the bounds implied by `max_tets`: 6 edges and 4
    faces a tet, and as many ties as vertices. Real rows are kept first, in their order.

    Raises:
        ValueError: a part of the mesh does not fit its capacity.
    """
    m = mesh.compact()
    max_edges = 6 * max_tets if max_edges is None else max_edges
    max_faces = 4 * max_tets if max_faces is None else max_faces
    max_ties = max_vertices if max_ties is None else max_ties

    def padded(a, mask, rows, name):
        return (
            jnp.asarray(_pad_rows(np.asarray(a), rows, name)),
            jnp.asarray(_pad_rows(np.asarray(mask), rows, name, fill=False)),
        )

    vertices, vertex_mask = padded(m.vertices, m.vertex_mask, max_vertices, "vertices")
    tets, tet_mask = padded(m.tets, m.tet_mask, max_tets, "tets")
    edges, edge_mask = padded(m.edges, m.edge_mask, max_edges, "edges")
    faces, face_mask = padded(m.faces, m.face_mask, max_faces, "faces")
    ties, tie_mask = padded(m.ties, m.tie_mask, max_ties, "ties")
    edge_colours, tet_colours = m.edge_colours, m.tet_colours
    if colour_shapes is not None and edge_colours is not None:
        edge_colours = _pad_table(edge_colours, colour_shapes[0], "edge_colours")
        tet_colours = _pad_table(tet_colours, colour_shapes[1], "tet_colours")
    return TetMesh(vertices, tets, vertex_mask, tet_mask, edges, edge_mask, faces, face_mask,
                   ties, tie_mask, edge_colours, tet_colours)


def _pad_table(table, shape, name):
    table = np.asarray(table)
    if table.shape[0] > shape[0] or table.shape[1] > shape[1]:
        raise ValueError(f"{name}: a colour table of shape {table.shape} does not fit {shape}")
    out = np.full(shape, -1, dtype=np.int32)
    out[: table.shape[0], : table.shape[1]] = table
    return jnp.asarray(out)


def stack(meshes) -> TetMesh:
    """Stack meshes of one padded shape into a batch (leading axis), for `jax.vmap`."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *meshes)


def translate(mesh: TetMesh, offset) -> TetMesh:
    """The mesh moved by `offset` (metres); padded vertices move too, harmlessly."""
    return dataclasses.replace(mesh, vertices=mesh.vertices + jnp.asarray(offset, jnp.float32))


def place_on_ground(mesh: TetMesh, height: float = 0.0) -> TetMesh:
    """The mesh moved so that its lowest real vertex is at `z = height` (jittable)."""
    z = jnp.where(mesh.vertex_mask, mesh.vertices[..., 2], jnp.inf)
    lowest = jnp.min(z, axis=-1, keepdims=True)
    shift = jnp.concatenate([jnp.zeros_like(lowest), jnp.zeros_like(lowest), height - lowest], -1)
    return dataclasses.replace(mesh, vertices=mesh.vertices + shift[..., None, :])
