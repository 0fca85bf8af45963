"""Voxel-built tetrahedral bodies: a box, the caterpillar and the lozenge of the paper.

Every shape is an implicit function (an inside test) sampled at cube centres of a regular
grid; each filled cube becomes 5 tets (the split alternates with the parity of `i + j + k`
so neighbouring cubes share their face diagonals, a conforming mesh) or 6 tets (the Kuhn
split along the main diagonal, the same in every cube). Shared grid vertices are stored
once. The caterpillar and the lozenge come at five resolutions, `RESOLUTIONS`, one pitch
each, so the gait-material scheme can change resolution during a run (Rieffel et al. 2014,
section 3.2) while the body keeps its shape.

Host-side NumPy only; nothing here is jitted.
"""

from __future__ import annotations

import numpy as np

from softjax.mesh.tetmesh import TetMesh

__all__ = ["CATERPILLAR_HEIGHT", "CATERPILLAR_LEG_HEIGHT", "CATERPILLAR_LENGTH",
           "CATERPILLAR_PITCH", "CATERPILLAR_SEGMENTS", "CATERPILLAR_WIDTH", "LOZENGE_HEIGHT",
           "LOZENGE_LENGTH", "LOZENGE_PITCH", "LOZENGE_WIDTH", "RESOLUTIONS", "box", "caterpillar",
           "lozenge", "voxels"]

RESOLUTIONS = ("low", "medlow", "med", "high", "max")

# Cube corners by local index c = dx + 2 dy + 4 dz.
_CORNERS = np.array([[(c >> 0) & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)])

# The 5-tet split of a cube whose corner (0, 0, 0) is "even": a central tet on the four even
# corners (coordinate sum even) and one corner tet cut off at each odd corner. Mirroring the
# cube in any axis swaps even and odd, so alternating by the parity of i + j + k makes both
# cubes on either side of a face cut that face along the same diagonal.
_FIVE_EVEN = np.array([[0, 3, 5, 6], [1, 0, 3, 5], [2, 0, 6, 3], [4, 0, 5, 6], [7, 3, 6, 5]])
_FIVE_ODD = np.array([[1, 2, 4, 7], [0, 1, 4, 2], [3, 1, 2, 7], [5, 1, 7, 4], [6, 2, 4, 7]])
# The Kuhn (Freudenthal) split: six tets around the diagonal (0,0,0)-(1,1,1), one per order
# in which the path 0 -> 7 raises the coordinates. Translation-invariant, hence conforming.
_SIX = np.array([[0, 1, 3, 7], [0, 1, 5, 7], [0, 2, 3, 7], [0, 2, 6, 7], [0, 4, 5, 7],
                 [0, 4, 6, 7]])


def _grid_tets(occupancy, tets_per_cube):
    """Tets of the filled cubes, as indices into the (nx+1, ny+1, nz+1) grid of vertices."""
    nx, ny, nz = occupancy.shape
    cubes = np.argwhere(occupancy)
    # Global grid index of every corner of every filled cube, raveled in C order.
    corners = cubes[:, None, :] + _CORNERS[None, :, :]
    corner_ids = np.ravel_multi_index(tuple(corners.transpose(2, 0, 1)), (nx + 1, ny + 1, nz + 1))
    if tets_per_cube == 5:
        even = (cubes.sum(axis=1) % 2 == 0)[:, None, None]
        local = np.where(even, _FIVE_EVEN[None], _FIVE_ODD[None])
    elif tets_per_cube == 6:
        local = np.broadcast_to(_SIX[None], (len(cubes), 6, 4))
    else:
        raise ValueError(f"tets_per_cube must be 5 or 6, got {tets_per_cube!r}")
    return np.take_along_axis(corner_ids, local.reshape(len(cubes), -1), axis=1).reshape(-1, 4)


def _voxelise(occupancy, xs, ys, zs, tets_per_cube, ground=False) -> TetMesh:
    """Tet mesh of the filled cubes of a grid whose vertex planes are at `xs`, `ys`, `zs`.

    With `ground`, the mesh is moved down or up so that its lowest vertex is at z = 0.
    """
    occupancy = np.asarray(occupancy, dtype=bool)
    if not occupancy.any():
        raise ValueError("occupancy has no filled cube, expected at least one")
    tets = _grid_tets(occupancy, tets_per_cube)
    used, tets = np.unique(tets, return_inverse=True)
    tets = tets.reshape(-1, 4)
    i, j, k = np.unravel_index(used, (len(xs), len(ys), len(zs)))
    vertices = np.stack([xs[i], ys[j], zs[k]], axis=1)
    if ground:
        vertices[:, 2] -= vertices[:, 2].min()
    return TetMesh.build(vertices, tets)


def voxels(occupancy, pitch: float, origin=(0.0, 0.0, 0.0), tets_per_cube: int = 5) -> TetMesh:
    """A tet mesh of the filled cubes of a voxel grid.

    Cube `(i, j, k)` spans `origin + pitch * [i, i+1] x [j, j+1] x [k, k+1]`. The cubes are
    used exactly as given: cubes that touch only along an edge or at a corner give a valid
    tet mesh whose surface is not a manifold (the shapes below remove such contacts first).

    Args:
        occupancy: `bool[nx, ny, nz]`, which cubes are filled.
        pitch: cube edge in metres, > 0.
        origin: position of the grid corner `(0, 0, 0)` in metres.
        tets_per_cube: 5 (alternating split) or 6 (Kuhn split).

    Returns:
        An unpadded `TetMesh` with positively oriented tets and no duplicate vertices.

    Raises:
        ValueError: on a non-3D occupancy, a non-positive pitch, an origin that is not 3
            numbers, an unknown `tets_per_cube` or no filled cube.
    """
    occupancy = np.asarray(occupancy)
    if occupancy.ndim != 3:
        raise ValueError(f"occupancy must be 3-dimensional (nx, ny, nz), got shape "
                         f"{occupancy.shape}")
    if not (np.isfinite(pitch) and pitch > 0):
        raise ValueError(f"pitch must be a positive number of metres, got {pitch!r}")
    origin = np.asarray(origin, dtype=np.float64)
    if origin.shape != (3,) or not np.all(np.isfinite(origin)):
        raise ValueError(f"origin must be 3 finite numbers, got {origin!r}")
    if tets_per_cube not in (5, 6):
        raise ValueError(f"tets_per_cube must be 5 or 6, got {tets_per_cube!r}")
    planes = [origin[a] + pitch * np.arange(n + 1) for a, n in enumerate(occupancy.shape)]
    return _voxelise(occupancy.astype(bool), *planes, tets_per_cube)


def box(nx: int, ny: int, nz: int, cell: float = 0.1, tets_per_cube: int = 5,
        origin=(0.0, 0.0, 0.0)) -> TetMesh:
    """A block of `nx * ny * nz` cubes of edge `cell` metres with its lowest corner at `origin`.

    Raises:
        ValueError: a count is not a positive integer, or as `voxels`.
    """
    for name, n in (("nx", nx), ("ny", ny), ("nz", nz)):
        if not (isinstance(n, int | np.integer) and n >= 1):
            raise ValueError(f"{name} must be a positive integer, got {n!r}")
    return voxels(np.ones((nx, ny, nz), dtype=bool), cell, origin, tets_per_cube)


# -------------------------------------------------------------------- voxel clean-up
def _critical_table() -> np.ndarray:
    """For each of the 256 fillings of the 8 cubes around a grid vertex: is it critical?

    A vertex is critical when the filled cubes around it, or the empty ones, fall apart into
    more than one face-connected group inside the 2x2x2 block: two cubes meeting only at an
    edge or a corner. Without critical vertices the voxel surface is a closed 2-manifold
    (a "well-composed" picture).
    """
    table = np.zeros(256, dtype=bool)
    for config in range(256):
        for fill in (True, False):
            members = [c for c in range(8) if bool((config >> c) & 1) == fill]
            if not members:
                continue
            seen, todo = {members[0]}, [members[0]]
            while todo:
                c = todo.pop()
                for bit in (1, 2, 4):
                    n = c ^ bit
                    if n in members and n not in seen:
                        seen.add(n)
                        todo.append(n)
            if len(seen) != len(members):
                table[config] = True
    return table


_CRITICAL = _critical_table()


def _fill_edge_contacts(occ: np.ndarray) -> bool:
    """Fill the two empty cubes around every edge shared by exactly two diagonal cubes.

    Returns whether anything was filled. Works in place on `occ`.
    """
    changed = False
    for axis in range(3):
        o = np.moveaxis(occ, axis, 0)  # a view: edges along `axis`, 2x2 in the last two axes
        a, b, c, d = o[:, :-1, :-1], o[:, 1:, :-1], o[:, :-1, 1:], o[:, 1:, 1:]
        diagonal = (a & d & ~b & ~c) | (b & c & ~a & ~d)
        if diagonal.any():
            changed = True
            for view in (o[:, :-1, :-1], o[:, 1:, :-1], o[:, :-1, 1:], o[:, 1:, 1:]):
                view |= diagonal
    return changed


def _make_manifold(occupancy: np.ndarray, max_rounds: int = 64) -> tuple[np.ndarray, int]:
    """Fill empty cubes at edge and corner contacts until none is left.

    Two cubes that share only an edge get the other two cubes around that edge; a grid
    vertex that is still critical gets all eight cubes around it. Filling is the choice
    that keeps the body in one piece; each rule is applied to all contacts at once, so a
    mirror-symmetric occupancy stays symmetric. Filling may reach beyond the grid, so the
    result is padded with empty cubes.

    Returns:
        `(occupancy, margin)`: the filled occupancy, `margin` cubes larger on every side.
    """
    occ, margin = np.asarray(occupancy, dtype=bool), 0
    for _ in range(max_rounds):
        # Keep an empty outer layer so that every vertex next to a filled cube is checked.
        border = np.ones(occ.shape, dtype=bool)
        border[1:-1, 1:-1, 1:-1] = False
        if margin == 0 or (occ & border).any():
            occ, margin = np.pad(occ, 1), margin + 1
            continue
        if _fill_edge_contacts(occ):
            continue
        code = np.zeros(tuple(n - 1 for n in occ.shape), dtype=np.int64)
        for c, (dx, dy, dz) in enumerate(_CORNERS):
            code |= occ[dx:dx + code.shape[0], dy:dy + code.shape[1],
                        dz:dz + code.shape[2]].astype(np.int64) << c
        critical = _CRITICAL[code]
        if not critical.any():
            return occ, margin
        for dx, dy, dz in _CORNERS:
            occ[dx:dx + code.shape[0], dy:dy + code.shape[1], dz:dz + code.shape[2]] |= critical
    raise ValueError(f"could not remove edge and corner contacts in {max_rounds} rounds")


def _extend_planes(planes: np.ndarray, margin: int, pitch: float) -> np.ndarray:
    """Grid planes with `margin` more on either side (exact mirror images stay so)."""
    steps = pitch * np.arange(margin, 0, -1)
    return np.concatenate([planes[0] - steps, planes, planes[-1] + steps[::-1]])


def _clean(occupancy, planes, pitch):
    """Manifold, one-piece occupancy and its grid planes: joins contacts, keeps the largest."""
    occ, margin = _make_manifold(occupancy)
    return _largest_component(occ), [_extend_planes(p, margin, pitch) for p in planes]


def _largest_component(occupancy: np.ndarray) -> np.ndarray:
    """The largest face-connected group of filled cubes."""
    from scipy import ndimage  # imported here: `import softjax` does not pay for scipy

    labels, count = ndimage.label(occupancy)  # default structure: face neighbours
    if count <= 1:
        return occupancy
    sizes = np.bincount(labels.ravel())[1:]
    return labels == 1 + int(np.argmax(sizes))


# -------------------------------------------------------------------- implicit bodies
# Caterpillar (Manduca sexta larva, simplified), metres. Body along +x with the head at +x,
# left side y > 0. The body is an elliptic tube over prolegs that hold it off the ground.
CATERPILLAR_LENGTH = 0.30
CATERPILLAR_WIDTH = 0.05
CATERPILLAR_HEIGHT = 0.04
CATERPILLAR_LEG_HEIGHT = 0.015
CATERPILLAR_SEGMENTS = 8
_CAT_CONSTRICTION = 0.25   # fractional loss of radius at a segment boundary
_CAT_CONSTRICTION_WIDTH = 0.007  # metres, Gaussian width of a constriction
# Prolegs: four abdominal pairs under segments 2..5 (counting from the rear, 0-based) and
# the anal pair under segment 0; the front segments (thorax, head) carry none.
_CAT_LEG_SEGMENTS = (0, 2, 3, 4, 5)
_CAT_LEG_Y = 0.014           # |y| of a leg's axis
_CAT_LEG_RADIUS = (0.011, 0.0085)  # semi-axes of a leg's footprint in x and y


def _caterpillar_inside(x, y, z):
    """Inside test of the caterpillar, rear at x = -L/2, head at +L/2, ground at z = 0."""
    half = 0.5 * CATERPILLAR_LENGTH
    s = (x + half) / CATERPILLAR_LENGTH  # 0 at the tail, 1 at the head
    seg = CATERPILLAR_LENGTH / CATERPILLAR_SEGMENTS
    # Rounded ends: a superellipse profile along the body.
    taper = np.clip(1.0 - np.abs(2.0 * s - 1.0) ** 4, 0.0, None) ** 0.25
    boundary = np.round(s * CATERPILLAR_SEGMENTS) * seg - half  # nearest segment boundary
    interior = (np.round(s * CATERPILLAR_SEGMENTS) > 0) & (
        np.round(s * CATERPILLAR_SEGMENTS) < CATERPILLAR_SEGMENTS)
    pinch = 1.0 - _CAT_CONSTRICTION * interior * np.exp(
        -(((x - boundary) / _CAT_CONSTRICTION_WIDTH) ** 2))
    scale = taper * pinch
    ry = 0.5 * CATERPILLAR_WIDTH * scale
    rz = 0.5 * CATERPILLAR_HEIGHT * scale
    zc = CATERPILLAR_LEG_HEIGHT + 0.5 * CATERPILLAR_HEIGHT
    with np.errstate(divide="ignore", invalid="ignore"):
        body = (y / ry) ** 2 + ((z - zc) / rz) ** 2 < 1.0
    body &= scale > 0
    legs = np.zeros_like(body)
    for i in _CAT_LEG_SEGMENTS:
        xc = -half + (i + 0.5) * seg
        foot = ((x - xc) / _CAT_LEG_RADIUS[0]) ** 2 + (
            (np.abs(y) - _CAT_LEG_Y) / _CAT_LEG_RADIUS[1]) ** 2 < 1.0
        legs |= foot & (z > 0) & (z < zc)
    return body | legs


LOZENGE_LENGTH = 0.20
LOZENGE_WIDTH = 0.10
LOZENGE_HEIGHT = 0.04
_LOZ_EXPONENT = 1.5  # < 2: a rounded diamond in plan view


def _lozenge_inside(x, y, z):
    """Inside test of the lozenge, centred on x = y = 0, resting on z = 0."""
    a, b, c = 0.5 * LOZENGE_LENGTH, 0.5 * LOZENGE_WIDTH, 0.5 * LOZENGE_HEIGHT
    plan = (np.abs(x) / a) ** _LOZ_EXPONENT + (np.abs(y) / b) ** _LOZ_EXPONENT
    return plan ** (2.0 / _LOZ_EXPONENT) + ((z - c) / c) ** 2 < 1.0


def _symmetric_planes(extent, pitch):
    """Grid planes covering [-extent/2, extent/2] with an even cube count, symmetric about 0.

    An even count puts a grid plane at 0 and computes each coordinate as `(j - n/2) * pitch`,
    so the planes are exact mirror images in floating point and so is the voxelisation.
    """
    n = 2 * int(np.ceil(0.5 * extent / pitch)) + 2
    return (np.arange(n + 1) - n // 2) * pitch


def _implicit_body(inside, extents, pitch, tets_per_cube=5) -> TetMesh:
    """Voxelise an implicit body: symmetric grid in x and y, z planes from 0 up."""
    xs = _symmetric_planes(extents[0], pitch)
    ys = _symmetric_planes(extents[1], pitch)
    zs = pitch * np.arange(int(np.ceil(extents[2] / pitch)) + 2)
    cx, cy, cz = (0.5 * (p[1:] + p[:-1]) for p in (xs, ys, zs))
    # The centres at +-y are computed as exact negatives of each other, as the planes are.
    occ = inside(cx[:, None, None], cy[None, :, None], cz[None, None, :])
    occ, planes = _clean(occ, (xs, ys, zs), pitch)
    return _voxelise(occ, *planes, tets_per_cube, ground=True)


# Pitches in metres, chosen for about 150 / 400 / 1000 / 3000 / 8000 tets.
CATERPILLAR_PITCH = {"low": 0.0235, "medlow": 0.0162, "med": 0.013, "high": 0.0089,
                     "max": 0.0064}
LOZENGE_PITCH = {"low": 0.0235, "medlow": 0.0165, "med": 0.0125, "high": 0.00855, "max": 0.0061}


def _check_resolution(resolution):
    if resolution not in RESOLUTIONS:
        raise ValueError(f"resolution must be one of {RESOLUTIONS}, got {resolution!r}")


def caterpillar(resolution: str = "med") -> TetMesh:
    """The caterpillar body, a simplified Manduca sexta larva, at one of five resolutions.

    About 0.30 m long along +x (head at +x, left side y > 0), an elliptic tube 0.05 m wide
    and 0.04 m tall in 8 segments with gentle constrictions between them, held 0.015 m off
    the ground by 5 pairs of prolegs (4 abdominal pairs and the anal pair at the rear).
    The grid is centred on x = y = 0 with a plane at y = 0, so the mesh is an exact mirror
    image of itself about y = 0; the lowest point is at z = 0. Cubes meeting only at an edge
    or a corner are joined by filling, and only the largest connected piece is kept.

    | resolution | pitch (m) | tets | vertices |
    |---|---|---|---|
    | low    | 0.02350 |   170 |   105 |
    | medlow | 0.01620 |   410 |   201 |
    | med    | 0.01300 |  1030 |   470 |
    | high   | 0.00890 |  2980 |  1123 |
    | max    | 0.00640 |  7930 |  2532 |

    At "low" the body is one cube tall and two wide and neighbouring legs may merge; the
    segments show from "high" on.

    Args:
        resolution: one of `RESOLUTIONS`.

    Raises:
        ValueError: an unknown resolution.
    """
    _check_resolution(resolution)
    extents = (CATERPILLAR_LENGTH, CATERPILLAR_WIDTH,
               CATERPILLAR_LEG_HEIGHT + CATERPILLAR_HEIGHT)
    return _implicit_body(_caterpillar_inside, extents, CATERPILLAR_PITCH[resolution])


def lozenge(resolution: str = "med") -> TetMesh:
    """A flattened rounded-diamond slab, 0.20 m long (x), 0.10 m wide (y), 0.04 m tall.

    Plan view `(|x|/a)^1.5 + (|y|/b)^1.5 = 1`, elliptic in height; mirror-symmetric about
    x = 0 and y = 0, lowest point at z = 0.

    | resolution | pitch (m) | tets | vertices |
    |---|---|---|---|
    | low    | 0.02350 |   160 |    89 |
    | medlow | 0.01650 |   400 |   181 |
    | med    | 0.01250 |   980 |   376 |
    | high   | 0.00855 |  2960 |   946 |
    | max    | 0.00610 |  8020 |  2276 |

    Args:
        resolution: one of `RESOLUTIONS`.

    Raises:
        ValueError: an unknown resolution.
    """
    _check_resolution(resolution)
    extents = (LOZENGE_LENGTH, LOZENGE_WIDTH, LOZENGE_HEIGHT)
    return _implicit_body(_lozenge_inside, extents, LOZENGE_PITCH[resolution])
