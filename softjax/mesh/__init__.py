"""Tetrahedral meshes: the `TetMesh` pytree, shape generators, import and export."""

from softjax.mesh.colouring import colour_rows, uncoloured_rows, with_colouring  # noqa: F401, E402
from softjax.mesh.io import (  # noqa: F401, E402
    from_surface,
    save_pvd,
    save_stl,
    save_vtu,
    surface,
)
from softjax.mesh.muscles import (  # noqa: F401, E402
    caterpillar_ventral_muscles,
    gait_material_muscles,
    gait_muscle_initial,
    mirror_pairs_error,
    muscles_to_mesh,
    nearest_vertex,
    surface_vertices,
)
from softjax.mesh.shapes import (  # noqa: F401, E402
    RESOLUTIONS,
    box,
    caterpillar,
    lozenge,
    voxels,
)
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
from softjax.mesh.validate import validate  # noqa: F401, E402

__all__ = sorted(n for n, v in dict(globals()).items()
                 if not n.startswith("_") and getattr(v, "__module__", "").startswith("softjax")
                 or n.isupper() and not n.startswith("_"))
