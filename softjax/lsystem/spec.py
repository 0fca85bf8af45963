"""What the jittable growth (`softjax.lsystem.growth`) and the plain reference
(`softjax.lsystem.reference`) share: the constants of the semantics, the seed, the buffer
sizes and the result type.

Both implementations import these from here, so the reference depends on nothing in the code
it checks.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np
from jaxtyping import Array, Bool, Int

from softjax.mesh.tetmesh import TetMesh

__all__ = ["Capacity", "DIAGONAL_TIE", "Grown", "MERGE_TOLERANCE", "MIN_EDGE", "SEED_EDGE",
           "seed_vertices"]

SEED_EDGE = 0.1
"""Default edge length of the seed tetrahedron, metres."""
MERGE_TOLERANCE = 1e-4
"""Two points closer than this fraction of the seed edge are one place."""
MIN_EDGE = 0.01
"""A divide whose children would have an edge shorter than this fraction of the seed edge is
blocked (without it, a corner divided again and again shrinks below float precision)."""
DIAGONAL_TIE = 1e-4
"""Octahedron diagonals within this relative length of the shortest count as equally short."""


def seed_vertices(edge: float = SEED_EDGE) -> np.ndarray:
    """The seed tetrahedron: `v0 v1 v2` counter-clockwise seen from above on `z = 0`, `v3` on
    top, regular with edge `edge` metres, `f64[4, 3]`."""
    s3 = math.sqrt(3.0)
    return np.array(
        [
            [-edge / 2, -edge * s3 / 6, 0.0],
            [edge / 2, -edge * s3 / 6, 0.0],
            [0.0, edge * s3 / 3, 0.0],
            [0.0, 0.0, edge * math.sqrt(2.0 / 3.0)],
        ]
    )


@dataclasses.dataclass(frozen=True)
class Capacity:
    """Static buffer sizes of a growth (hashable: pass it as a static argument).

    Attributes:
        max_tets: tets that fit.
        max_vertices: vertices that fit; default `max_tets + 3`, which never binds before
            `max_tets` (a grow adds 1 tet and at most 1 vertex, a divide 7 tets and at most 6).
        max_faces: exposed faces that fit (also the queue length); default `2 * max_tets + 2`,
            which never binds first either (a grow adds 2 exposed faces, a divide at most 9
            per 7 tets after the lone seed's 12).
        max_iterations: the largest `iterations` a compiled growth accepts.
    """

    max_tets: int = 4096
    max_vertices: int | None = None
    max_faces: int | None = None
    max_iterations: int = 100

    def __post_init__(self):
        def check(name, value, lowest):
            if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < lowest:
                raise ValueError(f"Capacity.{name} must be an int >= {lowest}, got {value!r}")

        check("max_tets", self.max_tets, 1)
        if self.max_vertices is None:
            object.__setattr__(self, "max_vertices", int(self.max_tets) + 3)
        if self.max_faces is None:
            object.__setattr__(self, "max_faces", 2 * int(self.max_tets) + 2)
        check("max_vertices", self.max_vertices, 4)
        check("max_faces", self.max_faces, 4)
        check("max_iterations", self.max_iterations, 0)
        for name in ("max_tets", "max_vertices", "max_faces", "max_iterations"):
            object.__setattr__(self, name, int(getattr(self, name)))

    @property
    def max_edges(self) -> int:
        """Unique edges that can occur: at most 3 new a grow, 25 new per 7 tets a divide."""
        return 4 * self.max_tets + 4

    @property
    def max_ties(self) -> int:
        """Ties that can occur: a vertex is tied at most once."""
        return self.max_vertices

    @classmethod
    def of(cls, capacity) -> Capacity:
        """`capacity` as a Capacity; an int is `max_tets`."""
        if isinstance(capacity, Capacity):
            return capacity
        if isinstance(capacity, int | np.integer) and not isinstance(capacity, bool):
            return cls(max_tets=int(capacity))
        raise ValueError(f"capacity must be a Capacity or an int max_tets, got {capacity!r}")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Grown:
    """A grown body.

    Attributes:
        mesh: the padded `TetMesh`, lowest point on `z = 0`; `faces` are the exposed faces,
            in the order of their tets' rows and local face index.
        face_labels: label of each face of `mesh.faces`, `i32[max_faces]`, -1 where padded.
        queue: the growth queue, front first, as indices into `mesh.faces`,
            `i32[max_faces]`, -1 where padded.
        overflowed: some rule application was skipped for lack of room, `bool[]`.
        tets_per_iteration: tets after `i` iterations, `i32[max_iterations + 1]`; entries
            past the last iteration repeat the final count.
    """

    mesh: TetMesh
    face_labels: Int[Array, " max_faces"]
    queue: Int[Array, " max_faces"]
    overflowed: Bool[Array, ""]
    tets_per_iteration: Int[Array, " stages"]
