"""Headless export of a rollout: an animated GIF, a ParaView time series and an STL.

The GIF is an orthographic side view of the exposed surface triangles, drawn with Pillow
(painter's algorithm, back faces culled, Lambert shading): no display, no OpenGL, a few
milliseconds a frame. The camera looks at the body from its right-hand side relative to the
direction it travelled, slightly from above, so forward motion is to the right; the ground
carries a tick every 5 cm from the start, labelled in cm, and a red line marks where the
centroid started. Text is drawn in DejaVu Sans (the TrueType font matplotlib ships; Pillow's
built-in bitmap font runs words together).

`write_viewer` and `write_generations_viewer` write the interactive pages (`softjax.viz`):
`viewer.html`, the best robot's rollout, and `viewer_generations.html`, the best robots of
several generations side by side on one timeline.
"""

from __future__ import annotations

import functools
from pathlib import Path

import imageio.v3 as iio
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from softjax import mesh as meshlib
from softjax import physics

__all__ = ["GENERATIONS_VIEWER", "VIEWER", "export_settings", "muscle_activity", "pick_generations",
           "render_gif", "robot_clip", "save_paraview", "travel_direction", "write_viewers"]

_ELEVATION = np.deg2rad(20.0)
_LIGHT = np.array([0.3, -0.5, 0.8])
_BODY = np.array([90, 140, 200], float)
_MUSCLE_ON = (215, 40, 40)
_MUSCLE_OFF = (70, 70, 70)


@functools.lru_cache(maxsize=4)
def _font(size: int):
    from matplotlib import font_manager

    return ImageFont.truetype(font_manager.findfont("DejaVu Sans"), size)


def _camera(forward_xy):
    """Orthonormal (right, up, depth) axes for a view with `forward_xy` pointing right."""
    u = np.array([forward_xy[0], forward_xy[1], 0.0])
    u = u / np.linalg.norm(u) if np.linalg.norm(u) > 1e-9 else np.array([1.0, 0.0, 0.0])
    left = np.array([-u[1], u[0], 0.0])
    depth = np.cos(_ELEVATION) * left - np.sin(_ELEVATION) * np.array([0.0, 0.0, 1.0])
    up = np.cross(u, depth)
    return u, up, depth


def travel_direction(centroid) -> np.ndarray:
    """Unit horizontal direction from the first to the last centroid (+x if it barely moved)."""
    d = np.asarray(centroid[-1, :2] - centroid[0, :2], float)
    return d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-6 else np.array([1.0, 0.0])


def muscle_activity(muscles: physics.Muscles | None, steps) -> np.ndarray | None:
    """`bool[len(steps), M]`: which muscles fire at each step (hard square wave)."""
    if muscles is None:
        return None
    t = np.asarray(steps, np.float32)[:, None]
    on = np.asarray(physics.square_wave(t, np.asarray(muscles.period)[None],
                                        np.asarray(muscles.phase)[None],
                                        np.asarray(muscles.duty)[None])) > 0
    return on & np.asarray(muscles.active)[None]


def render_gif(mesh, frames, path, frame_steps, centroid, dt: float, *, muscles=None,
               width: int = 480, height: int = 300, fps: int = 12, title: str = "",
               strip_path=None) -> int:
    """Write an animated GIF of `frames` and return the number of frames written.

    Args:
        mesh: the rest mesh (topology: `faces`, `face_mask`, `vertex_mask`).
        frames: positions `f[F, V, 3]`, metres.
        path: output file.
        frame_steps: the simulator step of each frame, `int[F]`.
        centroid: the centroid at every step `f[S, 3]` (trail, travel direction, distance).
        dt: seconds per step.
        muscles: optional `physics.Muscles`, drawn as lines, red while firing.
        width, height: pixels.
        fps: frames per second.
        title: text at the top left.
        strip_path: optional PNG of four frames (first, two between, last), a 2 x 2 grid.

    Raises:
        ValueError: no frames, or frames and frame_steps of different lengths.
    """
    frames = np.asarray(frames, float)
    frame_steps = np.asarray(frame_steps, int)
    if frames.ndim != 3 or len(frames) < 1:
        raise ValueError(f"frames must have shape (F, V, 3) with F >= 1, got {frames.shape}")
    if len(frame_steps) != len(frames):
        raise ValueError(f"got {len(frames)} frames but {len(frame_steps)} frame_steps")
    faces = np.asarray(mesh.faces)[np.asarray(mesh.face_mask, bool)]
    real = np.asarray(mesh.vertex_mask, bool)
    centroid = np.asarray(centroid, float)
    right, up, depth = _camera(travel_direction(centroid))
    side = np.array([-right[1], right[0], 0.0])
    activity = muscle_activity(muscles, frame_steps)

    # One viewport for the whole clip (body and ground), so the body moves across it.
    pts = frames[:, real].reshape(-1, 3)
    x0, x1 = (pts @ right).min() - 0.01, (pts @ right).max() + 0.01
    s_lo, s_hi = (pts @ side).min(), (pts @ side).max()
    corners = np.array([a * right + b * side for a in (x0, x1) for b in (s_lo, s_hi)])
    ys = np.concatenate([pts @ up, corners @ up])
    y0, y1 = ys.min(), ys.max()
    top_text, bottom_text, margin = 20, 14, 10
    scale = min((width - 2 * margin) / max(x1 - x0, 1e-6),
                (height - 2 * margin - top_text - bottom_text) / max(y1 - y0, 1e-6))
    ox = 0.5 * width - scale * 0.5 * (x0 + x1)
    oy = 0.5 * (height + top_text - bottom_text) + scale * 0.5 * (y0 + y1)

    def screen(p):
        return [tuple(q) for q in np.stack([ox + scale * (p @ right), oy - scale * (p @ up)],
                                           -1).reshape(-1, 2)]

    start = centroid[0] @ right
    flat = np.array([1.0, 1.0, 0.0])
    font = _font(11)
    # Ticks every 5 cm from the start line, labelled below the ground's near edge.
    near = s_lo if (s_lo * side) @ up < (s_hi * side) @ up else s_hi
    ticks = [k for k in range(int(np.ceil((x0 - start) / 0.05)),
                              int(np.floor((x1 - start) / 0.05)) + 1)]
    label_every = max(1, int(np.ceil(42 / (scale * 0.05))))  # labels >= 42 px apart
    images = []
    for i, x in enumerate(frames):
        img = Image.new("RGB", (width, height), (248, 248, 245))
        draw = ImageDraw.Draw(img)
        # Ground at z = 0 under the body, a tick every 5 cm, the start line in red.
        draw.polygon(screen(corners[[0, 2, 3, 1]]), fill=(225, 222, 210))
        for k in ticks:
            tick = start + 0.05 * k
            draw.line(screen(np.stack([tick * right + s_lo * side, tick * right + s_hi * side])),
                      fill=(185, 180, 165), width=1)
            if k % label_every:
                continue
            (px, py), = screen(tick * right + near * side)
            draw.text((px, py + 2), f"{5 * k:+d} cm" if k else "0", fill=(110, 105, 95),
                      font=font, anchor="mt")
        draw.line(screen(np.stack([start * right + s_lo * side, start * right + s_hi * side])),
                  fill=(200, 40, 40), width=2)
        step = min(int(frame_steps[i]), len(centroid) - 1)
        if step > 0:
            draw.line(screen(centroid[: step + 1] * flat), fill=(200, 40, 40), width=1)

        # Faces: cull those facing away, sort far to near, shade by the light.
        tri = x[faces]  # [F, 3, 3]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
        facing = normal @ depth < 0
        tri, normal = tri[facing], normal[facing]
        shade = 0.35 + 0.65 * np.clip(normal @ (_LIGHT / np.linalg.norm(_LIGHT)), 0, 1)
        for j in np.argsort(-(tri.mean(1) @ depth)):
            draw.polygon(screen(tri[j]), fill=tuple(int(c) for c in _BODY * shade[j]),
                         outline=(40, 60, 90))
        if muscles is not None:
            for m, pair in enumerate(np.asarray(muscles.pairs)):
                if activity is None or not bool(np.asarray(muscles.active)[m]):
                    continue
                on = bool(activity[i, m])
                draw.line(screen(x[pair]), fill=_MUSCLE_ON if on else _MUSCLE_OFF,
                          width=3 if on else 1)
        moved = (centroid[step] - centroid[0]) @ right
        head = f"{title}    " if title else ""
        draw.text((6, 4), f"{head}t = {step * dt:.1f} s    moved {100 * moved:+.1f} cm",
                  fill=(20, 20, 20), font=font)
        images.append(np.asarray(img))
    iio.imwrite(Path(path), np.stack(images), duration=1000.0 / fps, loop=0)
    if strip_path is not None:
        pick = [images[i] for i in np.linspace(0, len(images) - 1, 4).round().astype(int)]
        grid = np.concatenate([np.concatenate(pick[:2], 1), np.concatenate(pick[2:], 1)], 0)
        Image.fromarray(grid).save(Path(strip_path))
    return len(images)


def save_paraview(mesh, frames, times, folder, stem: str = "rollout") -> list[Path]:
    """One `.vtu` per frame and a `.pvd` collection (`folder/stem.pvd`) listing them.

    Returns:
        The written files, the `.pvd` last.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rest = np.asarray(mesh.vertices, float)
    paths = []
    for i, x in enumerate(np.asarray(frames)):
        p = folder / f"{stem}_{i:04d}.vtu"
        meshlib.save_vtu(mesh, p, positions=x, point_data={"displacement": x - rest})
        paths.append(p)
    pvd = folder / f"{stem}.pvd"
    meshlib.save_pvd(paths, times, pvd)
    return paths + [pvd]


# -------------------------------------------------------------------- interactive pages
VIEWER = "viewer.html"
GENERATIONS_VIEWER = "viewer_generations.html"


def robot_clip(robot, rollout, frame_steps, label: str = ""):
    """The `softjax.viz.Clip` of a robot's rollout (`experiments.robots`): its muscles
    (gait schemes) or its stiffness cycle (developmental)."""
    from softjax import viz

    return viz.clip(robot.mesh, rollout.frames, frame_steps, rollout.centroid, robot.sim.dt,
                    muscles=robot.muscles, stiffness_cycle=robot.cycle, label=label)


def pick_generations(history: list[dict], count: int = 6) -> list[dict]:
    """Up to `count` of the bests in `history` (one per generation, in order): the first,
    the last, and between them, evenly spaced, generations whose best differs from the
    generation's before (a best carried over unchanged would show the same robot twice).

    Raises:
        ValueError: `count` < 2.
    """
    if not (isinstance(count, int) and count >= 2):
        raise ValueError(f"count must be an int >= 2, got {count!r}")

    def robot(best):
        return {k: v for k, v in best.items() if k not in ("generation", "fitness")}

    changed = [b for i, b in enumerate(history)
               if i in (0, len(history) - 1) or robot(b) != robot(history[i - 1])]
    if len(changed) <= count:
        return changed
    return [changed[i] for i in np.unique(np.linspace(0, len(changed) - 1, count).round()
                                          .astype(int))]


def export_settings(render_conf, horizon: int) -> tuple[int, int]:
    """`(steps, record_every)` of the exported rollout: `render.steps` (None: the
    evaluation `horizon`) sampled about `render.frames` times."""
    steps = render_conf.steps or horizon
    return steps, max(1, steps // max(render_conf.frames, 1))


def _fitness_text(x) -> str:
    from experiments import outputs

    if x is None or not np.isfinite(x):
        return "failed"
    scale, unit = outputs.length_unit([x])
    return f"{scale * x:.2f} {unit}"


def write_viewers(name: str, config, robot, rollout, frame_steps, folder, *, title: str,
                  history, steps: int, record_every: int, generations: int = 6) -> dict:
    """`folder/viewer.html` (the best robot's rollout) and, from the run's
    `generations.jsonl` (`history`), `folder/viewer_generations.html`: the bests of up to
    `generations` generations, each simulated as the best was (same steps and frames),
    side by side on one timeline.

    Returns:
        `{"files": [names written in folder], "viewer": {...}}`: the pages, their sizes in
        bytes, the frames kept, and the generations shown (or why there is no page of them:
        a history of fewer than two generations, e.g. a run older than generations.jsonl).
    """
    import logging

    from experiments import outputs, robots
    from softjax import viz

    log = logging.getLogger("experiments")
    folder = Path(folder)
    fig = viz.figure(robot_clip(robot, rollout, frame_steps, label="best"), title=title)
    size = viz.write_html(fig, folder / VIEWER, page_title=title)
    info = {"page": f"best/{VIEWER}", "bytes": size, "frames": len(fig.frames)}
    files = [VIEWER]
    bests = outputs.read_rows(history)
    picks = pick_generations(bests, generations) if len(bests) >= 2 else []
    if not picks:
        info["generations_page"] = None
        info["generations_note"] = (f"{history} holds {len(bests)} generation(s); the "
                                    f"generations page needs at least 2")
        log.warning("no %s: %s", GENERATIONS_VIEWER, info["generations_note"])
        return {"files": files, "viewer": info}
    clips = []
    for best in picks:
        g = int(best["generation"])
        one = robots.best_robot(name, best, config)
        out, _ = robots.rollout(one, steps, record_every)
        steps_of = np.arange(len(out.frames)) * record_every
        clips.append(robot_clip(one, out, steps_of, label=f"generation {g}: "
                                f"{_fitness_text(best.get('fitness'))}"))
    shown = [int(b["generation"]) for b in picks]
    page_title = f"{title}: the best of generations {', '.join(map(str, shown))}"
    fig = viz.figure(clips, title=page_title, height=720)
    size = viz.write_html(fig, folder / GENERATIONS_VIEWER, page_title=page_title)
    info.update(generations_page=f"best/{GENERATIONS_VIEWER}", generations_bytes=size,
                generations_frames=len(fig.frames), generations=shown)
    files.append(GENERATIONS_VIEWER)
    return {"files": files, "viewer": info}
