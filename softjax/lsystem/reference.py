"""Reference growth: the face-encoding L-system in plain Python and NumPy, written to be read.

This is the executable form of docs/design.md's "Growth" section; `softjax.lsystem.grow` is the
jittable implementation and the tests hold the two equal, tet for tet. Where the spec leaves a
choice open, the choice is made here, in one place:

- **One queue.** All exposed faces wait in one FIFO queue. An iteration pops as many entries
  as the queue held when it began; what it enqueues is processed by the next iteration.
  Every entry is a face; it applies only if the face is still alive (its tet was not divided)
  and still exposed.
- **Queue order of a divided tet's other faces.** "In their queue order" means their order in
  that single queue at the moment of the divide: first those still waiting in this
  iteration's part (front to back), then those already re-enqueued for the next iteration
  (relabelled, or skipped, earlier in this iteration), in the order they were re-enqueued.
- **Skipped applications.** A grow or divide that would not fit the capacity (tets, vertices
  or exposed faces) is skipped and marks `overflowed`; its face keeps its label and is
  re-enqueued, so every exposed face stays in the queue.
- **Coincident vertices.** A new vertex is never put where one already is (within
  `MERGE_TOLERANCE` of the seed edge). A midpoint reuses the vertex at its place when that
  vertex is the recorded midpoint of the same edge (this is how a neighbour's hanging node is
  found). A grow whose apex would land on an existing vertex is *blocked*: nothing is built,
  the face keeps its label and is re-enqueued; this is not an overflow. So is a divide whose
  midpoint would land on any other vertex (an apex, or the midpoint of another edge: parts of
  a body that grew into each other). We do not merge, because a merged apex would make the
  new tet's faces coincide with existing faces and the mesh stop being a simple complex, and
  a merged midpoint would sit on two edges but could be tied to one (the other edge's
  neighbour would then have a crack there). Capacity is checked first: an application that
  neither fits nor could be placed counts as skipped.
- **Octahedron diagonal.** The inner octahedron of a divide is cut along its shortest
  diagonal; diagonals within `DIAGONAL_TIE` (relative) of the shortest count as equal and the
  first in the order (m01, m23), (m02, m13), (m03, m12) wins (`mij` the midpoint of the
  parent's local vertices i and j).
- **Row and vertex order.** A grow appends its tet `(a, b, c, apex)` and the apex vertex. A
  divide puts its first child (the corner at the parent's first vertex) in the parent's row
  and appends the other seven (corners at vertices 1, 2, 3, then the four octahedron pieces
  in order around the diagonal); new midpoints are appended in the parent's edge order
  `TET_EDGES`.
- **Ties.** Every applied divide records, for each of its six midpoint vertices (new or
  reused), the parent edge `(a, b)` it is the midpoint of. A live edge `(a, b)` whose
  recorded midpoint `h` exists yields the tie `(h, a, b)`, and so does, recursively, each
  half `(a, h)`, `(h, b)` of a tied segment. The halves matter when a tet next to an
  undivided neighbour is divided again: its new midpoints on the shared face sit at quarter
  points of the neighbour's edges (on halves that are no tet's edge any more), and without
  their ties the neighbour's surface would have a crack there. A vertex that lies on an
  edge only by coincidence (an apex that lands on another tet's edge) is not tied: bodies
  that grow into each other are not glued. Ties are listed in order of their segment
  `(a, b)`, `a < b`.
"""

from __future__ import annotations

import collections
import itertools
import math

import jax.numpy as jnp
import numpy as np

from softjax.lsystem.genome import DIVIDE, GROW, RELABEL, check_genome, split_seed
from softjax.lsystem.spec import (
    DIAGONAL_TIE,
    MERGE_TOLERANCE,
    MIN_EDGE,
    SEED_EDGE,
    Capacity,
    Grown,
    seed_vertices,
)
from softjax.mesh.tetmesh import TET_EDGES, TET_FACES, TetMesh, unique_edges

__all__ = ["apex", "grow_reference"]

# The inner octahedron's three diagonals, as pairs of the parent's local edges, and for each
# the four other midpoints in order around it (neighbours in the ring are octahedron edges).
_BLOCK = list(itertools.product((0, 1), repeat=3))
_DIAGONALS = [((0, 1), (2, 3)), ((0, 2), (1, 3)), ((0, 3), (1, 2))]
_RINGS = [
    [(0, 2), (0, 3), (1, 3), (1, 2)],
    [(0, 1), (0, 3), (2, 3), (1, 2)],
    [(0, 1), (0, 2), (2, 3), (1, 3)],
]


# Small 3-vector arithmetic on tuples: plain Python is much faster than NumPy at this size.
def _sub(p, q):
    return (p[0] - q[0], p[1] - q[1], p[2] - q[2])


def _mid(p, q):
    return ((p[0] + q[0]) / 2, (p[1] + q[1]) / 2, (p[2] + q[2]) / 2)


def _cross(u, v):
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


def _dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def apex(pa, pb, pc):
    """Apex of a grow on face `(a, b, c)`: `centroid + n * sqrt(2/3) * mean_edge`, with `n`
    the unit normal on the side the face is wound counter-clockwise from."""
    normal = _cross(_sub(pb, pa), _sub(pc, pa))
    length = math.sqrt(_dot(normal, normal))
    mean_edge = (math.dist(pa, pb) + math.dist(pb, pc) + math.dist(pc, pa)) / 3
    height = math.sqrt(2.0 / 3.0) * mean_edge / length
    return tuple((pa[i] + pb[i] + pc[i]) / 3 + normal[i] * height for i in range(3))


def _volume6(p0, p1, p2, p3):
    return _dot(_sub(p1, p0), _cross(_sub(p2, p0), _sub(p3, p0)))


class _Face:
    """A face slot of a tet: its vertices in the spec's order, label and state."""

    __slots__ = ("verts", "row", "label", "exposed", "alive", "ticket")

    def __init__(self, verts, row, label=0, exposed=False):
        self.verts = tuple(int(v) for v in verts)
        self.row = row
        self.label = int(label)
        self.exposed = exposed
        self.alive = True
        self.ticket = -1  # when it was last enqueued: queue order is ticket order


class _Growth:
    def __init__(self, genome, capacity: Capacity, seed_edge: float):
        rules, seed = split_seed(check_genome(genome))
        self.rules = rules.tolist()
        self.capacity = capacity
        self.tolerance = MERGE_TOLERANCE * seed_edge
        self.min_edge = MIN_EDGE * seed_edge
        self.cell = 4 * self.tolerance  # a point's 2x2x2 block of cells covers its tolerance
        self.vertices: list[tuple[float, float, float]] = []
        self.cells = collections.defaultdict(list)
        self.parents: dict[int, tuple[int, int]] = {}  # midpoint vertex -> its parent edge
        for point in seed_vertices(seed_edge):
            self.add_vertex(point)
        self.tets = [[0, 1, 2, 3]]
        seed_labels = [0, 1, 2, 3] if seed is None else seed.tolist()
        self.faces = [
            [_Face(TET_FACES[k], 0, seed_labels[k], True) for k in range(4)]
        ]
        self.queue: collections.deque[_Face] = collections.deque()
        self.next_ticket = 0
        for face in self.faces[0]:  # A, B, C, D
            self.enqueue(face)
        self.num_exposed = 4
        self.overflowed = False
        self.tets_per_iteration = [1]

    # ---------------------------------------------------------------- bookkeeping
    def enqueue(self, face: _Face):
        face.ticket = self.next_ticket
        self.next_ticket += 1
        self.queue.append(face)

    def find_vertex(self, point):
        """The lowest-numbered vertex within tolerance of `point`, or None."""
        x, y, z = (math.floor(c / self.cell - 0.5) for c in point)
        found = []
        for dx, dy, dz in _BLOCK:
            for v in self.cells.get((x + dx, y + dy, z + dz), ()):
                if math.dist(self.vertices[v], point) <= self.tolerance:
                    found.append(v)
        return min(found) if found else None

    def add_vertex(self, point) -> int:
        point = tuple(float(c) for c in point)
        self.vertices.append(point)
        self.cells[tuple(math.floor(c / self.cell) for c in point)].append(len(self.vertices) - 1)
        return len(self.vertices) - 1

    def fits(self, tets, vertices, faces) -> bool:
        return (
            len(self.tets) + tets <= self.capacity.max_tets
            and len(self.vertices) + vertices <= self.capacity.max_vertices
            and self.num_exposed + faces <= self.capacity.max_faces
        )

    def new_tet_faces(self, row, tet, exposed_faces):
        """The 4 face slots of a new tet; `exposed_faces` maps a vertex triple in the spec's
        order to its label, every other slot is interior."""
        by_set = {frozenset(verts): (verts, label) for verts, label in exposed_faces}
        slots = []
        for k in range(4):
            outward = tuple(tet[j] for j in TET_FACES[k])
            verts, label = by_set.pop(frozenset(outward), (outward, None))
            if label is not None:
                assert _is_rotation(verts, outward), "an exposed face must be wound outward"
            slots.append(_Face(verts, row, 0 if label is None else label, label is not None))
        assert not by_set, "every exposed face must be a face of the new tet"
        return slots

    # ---------------------------------------------------------------- the three rules
    def iterate(self):
        for _ in range(len(self.queue)):
            face = self.queue.popleft()
            if not (face.alive and face.exposed):
                continue  # its tet was divided earlier: its sub-faces are already queued
            op, *labels = self.rules[face.label]
            if op == RELABEL:
                face.label = labels[0]
                self.enqueue(face)
            elif op == GROW:
                self.grow(face, labels[:3])
            elif op == DIVIDE:
                self.divide(face, labels)
        self.tets_per_iteration.append(len(self.tets))

    def grow(self, face: _Face, labels):
        a, b, c = face.verts
        if not self.fits(tets=1, vertices=1, faces=2):
            self.overflowed = True
            self.enqueue(face)
            return
        point = apex(*(self.vertices[v] for v in (a, b, c)))
        if self.find_vertex(point) is not None:
            self.enqueue(face)  # blocked: there is a vertex where the apex would go
            return
        p = self.add_vertex(point)
        row = len(self.tets)
        new_faces = [((a, b, p), labels[0]), ((b, c, p), labels[1]), ((c, a, p), labels[2])]
        tet = [a, b, c, p]
        self.tets.append(tet)
        self.faces.append(self.new_tet_faces(row, tet, new_faces))
        face.exposed = False
        self.num_exposed += 2
        for verts, _ in new_faces:
            self.enqueue(self.face_of(row, verts))

    def divide(self, face: _Face, labels):
        row = face.row
        parent = self.tets[row]
        if not self.fits(tets=7, vertices=0, faces=0):
            self.overflowed = True  # (cheap early exit; the full check follows)
            self.enqueue(face)
            return
        points = [self.vertices[v] for v in parent]
        edges = [tuple(e) for e in TET_EDGES.tolist()]
        m = {(i, j): self.find_vertex(_mid(points[i], points[j])) for i, j in edges}
        num_new = sum(v is None for v in m.values())
        others = sorted(
            (g for g in self.faces[row] if g is not face and g.exposed), key=lambda g: g.ticket
        )
        if not self.fits(tets=7, vertices=num_new, faces=3 * (1 + len(others))):
            self.overflowed = True
            self.enqueue(face)
            return
        # The children's shortest edge: half the parent's shortest, or the cut diagonal.
        lengths = [
            math.dist(_mid(*(points[k] for k in d0)), _mid(*(points[k] for k in d1)))
            for d0, d1 in _DIAGONALS
        ]
        diagonal = next(i for i, x in enumerate(lengths) if x <= min(lengths) * (1 + DIAGONAL_TIE))
        shortest = min(min(math.dist(points[i], points[j]) for i, j in edges) / 2, min(lengths))
        if shortest < self.min_edge:
            self.enqueue(face)  # blocked: the children would be too small
            return
        ends = {(i, j): tuple(sorted((parent[i], parent[j]))) for i, j in edges}
        if any(v is not None and self.parents.get(v) != ends[e] for e, v in m.items()):
            self.enqueue(face)  # blocked: a midpoint lands on a vertex of another edge
            return
        for i, j in edges:
            if m[i, j] is None:
                m[i, j] = self.add_vertex(_mid(points[i], points[j]))
            self.parents[m[i, j]] = ends[i, j]  # for the ties

        corners = [
            [parent[0], m[0, 1], m[0, 2], m[0, 3]],
            [m[0, 1], parent[1], m[1, 2], m[1, 3]],
            [m[0, 2], m[1, 2], parent[2], m[2, 3]],
            [m[0, 3], m[1, 3], m[2, 3], parent[3]],
        ]
        d0, d1 = _DIAGONALS[diagonal]
        ring = [m[e] for e in _RINGS[diagonal]]
        pieces = [[m[d0], m[d1], ring[i], ring[(i + 1) % 4]] for i in range(4)]
        children = [self.oriented(t) for t in corners + pieces]

        def mid(u, v):  # the midpoint vertex between the parent's vertices u and v
            return m[tuple(sorted((parent.index(u), parent.index(v))))]

        # Every exposed face of the parent splits into 4 exposed sub-faces: the divided face's
        # take the rule's labels, the others inherit theirs; interior faces stay interior.
        exposed = {}
        for g, sub_labels in [(face, labels)] + [(g, [g.label] * 4) for g in others]:
            a, b, c = g.verts
            mab, mbc, mca = mid(a, b), mid(b, c), mid(c, a)
            subs = [(a, mab, mca), (b, mbc, mab), (c, mca, mbc), (mab, mbc, mca)]
            for verts, label in zip(subs, sub_labels, strict=True):
                exposed[frozenset(verts)] = (verts, label)
        for g in self.faces[row]:
            g.alive = False
        rows = [row] + list(range(len(self.tets), len(self.tets) + 7))
        for child_row, child in zip(rows, children, strict=True):
            sides = [frozenset(child[k] for k in TET_FACES[j]) for j in range(4)]
            on_surface = [exposed[f] for f in sides if f in exposed]
            slots = self.new_tet_faces(child_row, child, on_surface)
            if child_row == row:
                self.tets[row], self.faces[row] = child, slots
            else:
                self.tets.append(child)
                self.faces.append(slots)
        self.num_exposed += 3 * (1 + len(others))
        owner = {frozenset(g.verts): g for r in rows for g in self.faces[r] if g.exposed}
        for verts, _ in exposed.values():  # dicts keep insertion order: the enqueue order
            self.enqueue(owner[frozenset(verts)])

    def oriented(self, tet):
        """`tet` with its last two vertices swapped if its volume is negative."""
        if _volume6(*(self.vertices[v] for v in tet)) < 0:
            return [tet[0], tet[1], tet[3], tet[2]]
        return list(tet)

    def face_of(self, row, verts):
        return next(g for g in self.faces[row] if g.verts == tuple(verts))

    # ---------------------------------------------------------------- result
    def result(self, iterations: int) -> Grown:
        cap = self.capacity
        vertices = np.array(self.vertices)
        tets = np.array(self.tets, dtype=np.int64)
        edges = unique_edges(tets)
        faces, labels, index_of = [], [], {}
        for row in range(len(self.tets)):
            for g in self.faces[row]:
                if g.exposed:
                    index_of[id(g)] = len(faces)
                    faces.append(g.verts)
                    labels.append(g.label)
        queue = [index_of[id(g)] for g in self.queue if g.alive and g.exposed]
        assert len(queue) == len(faces) == self.num_exposed
        # Ties: the recorded midpoint of a live edge, then (a hanging node split its edge
        # in two) the recorded midpoint of a half of a tied segment, and so on down.
        midpoint_of = {segment: h for h, segment in self.parents.items()}
        seen = {tuple(e) for e in edges.tolist()}  # the live edges, then their halves
        ties, segments = [], sorted(seen)
        while segments:
            halves = []
            for a, b in segments:
                h = midpoint_of.get((a, b))
                if h is not None:
                    ties.append((h, a, b))
                    halves += [(min(a, h), max(a, h)), (min(h, b), max(h, b))]
            segments = [half for half in dict.fromkeys(halves) if half not in seen]
            seen.update(segments)
        ties.sort(key=lambda tie: tie[1:])
        assert len(ties) <= cap.max_ties  # each vertex is the midpoint of one segment
        overflowed = self.overflowed
        vertices[:, 2] -= vertices[:, 2].min()  # lowest point on the ground

        def padded(rows, width, size, fill=0, dtype=np.int32):
            out = np.full((size, width), fill, dtype=dtype)
            rows = np.asarray(rows, dtype=dtype).reshape(-1, width)
            out[: len(rows)] = rows
            mask = np.arange(size) < len(rows)
            return jnp.asarray(out), jnp.asarray(mask)

        v, vmask = padded(vertices, 3, cap.max_vertices, dtype=np.float32)
        t, tmask = padded(tets, 4, cap.max_tets)
        e, emask = padded(edges, 2, cap.max_edges)
        f, fmask = padded(faces, 3, cap.max_faces)
        h, hmask = padded(ties, 3, cap.max_ties)
        face_labels = np.full(cap.max_faces, -1, np.int32)
        face_labels[: len(labels)] = labels
        queue_out = np.full(cap.max_faces, -1, np.int32)
        queue_out[: len(queue)] = queue
        stages = self.tets_per_iteration + [len(self.tets)] * (cap.max_iterations - iterations)
        return Grown(
            mesh=TetMesh(v, t, vmask, tmask, e, emask, f, fmask, h, hmask),
            face_labels=jnp.asarray(face_labels),
            queue=jnp.asarray(queue_out),
            overflowed=jnp.asarray(overflowed),
            tets_per_iteration=jnp.asarray(stages, dtype=jnp.int32),
        )


def _is_rotation(a, b) -> bool:
    return tuple(a) in (tuple(b), tuple(b[1:]) + tuple(b[:1]), tuple(b[2:]) + tuple(b[:2]))


_DEFAULT_CAPACITY = Capacity()


def grow_reference(genome, iterations: int, capacity=_DEFAULT_CAPACITY,
                   seed_edge: float = SEED_EDGE):
    """Grow a body from the seed with the plain-Python reference (same result as `grow`).

    Args:
        genome: `i[K, 5]` or extended `i[K + 1, 5]` genome (concrete).
        iterations: growth iterations, `0..capacity.max_iterations`.
        capacity: a `Capacity` or an int `max_tets`.
        seed_edge: edge of the seed tetrahedron, metres.

    Returns:
        A `Grown` padded to `capacity`.

    Raises:
        ValueError: an invalid genome, capacity or iteration count.
    """
    capacity = Capacity.of(capacity)
    if (not isinstance(iterations, int | np.integer) or isinstance(iterations, bool)
            or not 0 <= iterations <= capacity.max_iterations):
        raise ValueError(
            f"iterations must be an int in 0..{capacity.max_iterations}, got {iterations!r}"
        )
    if not seed_edge > 0:
        raise ValueError(f"seed_edge must be positive (metres), got {seed_edge!r}")
    growth = _Growth(genome, capacity, float(seed_edge))
    for _ in range(int(iterations)):
        growth.iterate()
    return growth.result(int(iterations))
