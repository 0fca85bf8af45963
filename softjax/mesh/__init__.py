"""Tetrahedral meshes: the `TetMesh` pytree, shape generators, import and export."""

from softjax.mesh.tetmesh import (  # noqa: F401
    TET_EDGES,
    TET_FACES,
    TetMesh,
    exposed_faces,
    orient_tets,
    pad,
    place_on_ground,
    signed_volumes,
    stack,
    translate,
    unique_edges,
)
