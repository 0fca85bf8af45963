"""Interactive 3D views of rollouts: plotly figures that play in a browser or in Jupyter.

`clip` turns one rollout (the rest mesh, its recorded frames, the centroid track, and the
muscles or the stiffness cycle that drove it) into a `Clip`; `figure` draws one or more
clips as a plotly `Figure` with play and pause buttons, a time slider and a readout of the
frame, the time and the distance moved so far; `write_html` saves it as one self-contained
page (plotly.js inlined: it opens from disk with no network and no server). In Jupyter or
Colab, `figure(...)` displays inline as any plotly figure does.

What is drawn:
  - the body's exposed surface triangles (orbit, zoom and pan are plotly's own);
  - muscles (gait schemes) as lines between their two vertices: thick red while they fire,
    thin grey while idle;
  - the stiffness cycle (developmental): the body is dark blue at full stiffness and light
    orange in the cycle's soft half, and the readout gives the factor;
  - the centroid's track on the ground (grey), the centroid now (a black dot) and the start
    line (red, through the first centroid, across the direction of travel);
  - the ground at z = 0 with a line every 5 cm.
Each clip that moved at least 1 cm is turned about the vertical through its first centroid
so that it travels along +x (forward to the right, as in the GIF); several clips are laid
out side by side in lanes along y, all on one timeline, so that robots of several
generations race each other.
Coordinates are shown in centimetres.

Size. plotly.js is about 4.8 MB; what else a page holds is almost all the frames' vertex
positions. They are stored as float32 (plotly's base64 typed arrays, 4 bytes a coordinate:
about 1/10 mm resolution at 1 m, far below what the eye sees), only for the vertices of the
surface, and the number of frames is thinned evenly (the first and the last always kept) so
that the frames take at most `frame_bytes` (default 4 MB); no other quantisation (the sizes
of real pages are in docs/app.md, "Watching the robots: the viewer"). The written page is
checked against `max_bytes` (10 MB): an oversized one is an error.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np

__all__ = ["Clip", "FRAME_BYTES", "PAGE_LIMIT_BYTES", "TICK_SPACING", "TURN_ABOVE", "clip",
           "figure", "muscle_firing", "write_html"]

PAGE_LIMIT_BYTES = 10_000_000  # the most a written page may take (write_html checks it)
FRAME_BYTES = 4_000_000  # budget for the animated data of all frames together
TICK_SPACING = 0.05  # m between the ground lines

_BODY = "rgb(70, 120, 190)"  # full stiffness, or no cycle
_SOFT = "rgb(240, 165, 90)"  # the cycle's soft half
_FIRING = "rgb(215, 30, 30)"
_IDLE = "rgb(120, 120, 120)"
_GROUND = "rgb(228, 224, 212)"
_TICKS = "rgb(175, 170, 155)"


@dataclasses.dataclass(frozen=True)
class Clip:
    """One rollout as the viewer draws it (build it with `clip`).

    Attributes:
        label: shown beside the lane and in the readout.
        vertices: positions of the surface vertices in each frame, metres, `f32[T, N, 3]`.
        triangles: surface triangles as rows of `vertices`, `i32[K, 3]`.
        steps: the simulator step of each frame, `int[T]`, increasing.
        centroid: the centroid after every step, `f[S, 3]` with `S > steps[-1]`.
        dt: seconds per step.
        muscle_ends: positions of each drawn muscle's two ends, `f32[T, M, 2, 3]`, or None.
        firing: which drawn muscles fire in each frame, `bool[T, M]`, or None.
        stiffness: the stiffness cycle's factor in each frame, `f[T]`, or None.
    """

    label: str
    vertices: np.ndarray
    triangles: np.ndarray
    steps: np.ndarray
    centroid: np.ndarray
    dt: float
    muscle_ends: np.ndarray | None = None
    firing: np.ndarray | None = None
    stiffness: np.ndarray | None = None


def _surface(mesh) -> tuple[np.ndarray, np.ndarray]:
    """(vertex rows used by the surface, triangles renumbered to them)."""
    faces = np.asarray(mesh.faces)[np.asarray(mesh.face_mask, bool)]
    if len(faces) == 0:
        raise ValueError("the mesh has no exposed surface faces (face_mask is all False)")
    used = np.unique(faces)
    remap = np.full(int(np.asarray(mesh.vertices).shape[0]), -1, np.int64)
    remap[used] = np.arange(len(used))
    return used, remap[faces].astype(np.int32)


def clip(mesh, frames, frame_steps, centroid, dt: float, *, muscles=None,
         stiffness_cycle=None, label: str = "") -> Clip:
    """A `Clip` of one rollout.

    Args:
        mesh: the rest `TetMesh` (its surface `faces`/`face_mask` are drawn).
        frames: positions `f[T, V, 3]` (metres), e.g. `physics.Rollout.frames`.
        frame_steps: the simulator step of each frame, `int[T]` (for `record_every=r`,
            `arange(T) * r`).
        centroid: the centroid after every step `f[S, 3]`, `physics.Rollout.centroid`.
        dt: seconds per step (`SimConfig.dt`).
        muscles: optional `physics.Muscles` (hard square waves, as the simulator uses);
            inactive ones (both ends on one vertex, or `active` False) are not drawn.
        stiffness_cycle: optional `physics.StiffnessCycle`.
        label: the clip's name in the figure.

    Raises:
        ValueError: shapes that do not fit together, steps that do not increase or run past
            the centroid track, a non-positive `dt`, or both muscles and a stiffness cycle.
    """
    frames = np.asarray(frames, np.float64)
    steps = np.asarray(frame_steps)
    centroid = np.asarray(centroid, np.float64)
    vertices = np.asarray(mesh.vertices)
    if frames.ndim != 3 or frames.shape[0] < 1 or frames.shape[1:] != vertices.shape:
        raise ValueError(f"frames must have shape (T >= 1, {vertices.shape[0]}, 3) to match "
                         f"the mesh, got {frames.shape}")
    if steps.shape != (frames.shape[0],) or not np.issubdtype(steps.dtype, np.integer):
        raise ValueError(f"frame_steps must be {frames.shape[0]} integers (one per frame), "
                         f"got {steps.dtype} of shape {steps.shape}")
    if np.any(np.diff(steps) <= 0) or steps[0] < 0:
        raise ValueError(f"frame_steps must start at >= 0 and increase, got {steps[:5]}...")
    if centroid.ndim != 2 or centroid.shape[1] != 3 or centroid.shape[0] <= steps[-1]:
        raise ValueError(f"centroid must have shape (S, 3) with S > the last frame step "
                         f"{int(steps[-1])}, got {centroid.shape}")
    if not (isinstance(dt, int | float | np.floating) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if muscles is not None and stiffness_cycle is not None:
        raise ValueError("a clip draws muscles (gait schemes) or a stiffness cycle "
                         "(developmental), not both; got both")
    used, triangles = _surface(mesh)
    ends = firing = stiffness = None
    if muscles is not None:
        pairs = np.asarray(muscles.pairs)
        drawn = np.asarray(muscles.active, bool) & (pairs[:, 0] != pairs[:, 1])
        ends = frames[:, pairs[drawn]].astype(np.float32)  # [T, M, 2, 3]
        firing = muscle_firing(muscles, steps)[:, drawn]
    if stiffness_cycle is not None:
        period = float(stiffness_cycle.period)
        stiffness = np.where(np.mod(steps, period) >= period / 2,
                             float(stiffness_cycle.low), 1.0)
    return Clip(label, frames[:, used].astype(np.float32), triangles, steps.astype(np.int64),
                centroid, float(dt), ends, firing, stiffness)


def muscle_firing(muscles, steps) -> np.ndarray:
    """`bool[len(steps), M]`: which muscles fire at each step (the simulator's hard square
    wave: on when `t >= phase` and `(t - phase) mod period < duty * period`)."""
    t = np.asarray(steps, np.float32)[:, None]
    period = np.asarray(muscles.period, np.float32)[None]
    phase = np.asarray(muscles.phase, np.float32)[None]
    duty = np.asarray(muscles.duty, np.float32)[None]
    on = (t >= phase) & (np.mod(t - phase, period) < duty * period)
    return on & np.asarray(muscles.active, bool)[None]


# -------------------------------------------------------------------- layout of the scene
TURN_ABOVE = 0.01  # m: a clip is turned to travel along +x only if it moved this far


def _heading(centroid) -> np.ndarray:
    """Unit horizontal direction of travel, first to last centroid; +x (no turn) if it moved
    less than `TURN_ABOVE` (the direction of a near-standstill is noise)."""
    d = centroid[-1, :2] - centroid[0, :2]
    n = float(np.linalg.norm(d))
    return d / n if n >= TURN_ABOVE else np.array([1.0, 0.0])


@dataclasses.dataclass
class _Placed:
    """A clip turned to travel along +x from x = 0 and shifted into its lane (metres)."""

    clip: Clip
    turned: bool  # turned so that it travels along +x
    transform: object  # f[..., 3] -> f[..., 3]
    vertices: np.ndarray
    track: np.ndarray  # the centroid at every step, placed
    moved: np.ndarray  # horizontal distance of the centroid from its start, every step, m


def _place(clips) -> list[_Placed]:
    placed, lane_y = [], 0.0
    for c in clips:
        u = _heading(c.centroid)
        rot = np.array([[u[0], u[1], 0.0], [-u[1], u[0], 0.0], [0.0, 0.0, 1.0]])
        start = np.array([c.centroid[0, 0], c.centroid[0, 1], 0.0])

        def turn(p, rot=rot, start=start):
            return (np.asarray(p, np.float64) - start) @ rot.T

        v = turn(c.vertices)
        lo, hi = v[..., 1].min(), v[..., 1].max()
        shift = np.array([0.0, lane_y - lo, 0.0])
        lane_y += (hi - lo) + 0.05

        def transform(p, turn=turn, shift=shift):
            return turn(p) + shift

        track = transform(c.centroid)
        moved = np.hypot(*(c.centroid[:, :2] - c.centroid[0, :2]).T)
        turned = bool(moved[-1] >= TURN_ABOVE)  # as _heading decides
        placed.append(_Placed(c, turned, transform, v + shift, track, moved))
    return placed


def _frame_indices(count: int, per_frame_bytes: float, frame_bytes: int,
                   max_frames: int | None) -> np.ndarray:
    keep = count
    if max_frames is not None:
        keep = min(keep, max_frames)
    keep = min(keep, max(2, int(frame_bytes // max(per_frame_bytes, 1.0))))
    if keep >= count:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, keep).round().astype(int))


def _segments(ends) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Line segments `[M, 2, 3]` as x, y, z with a gap (NaN) after each (cm, float32)."""
    if len(ends) == 0:
        return (np.zeros(0, np.float32),) * 3
    gap = np.full((len(ends), 1, 3), np.nan)
    pts = (100.0 * np.concatenate([ends, gap], 1)).reshape(-1, 3).astype(np.float32)
    return pts[:, 0], pts[:, 1], pts[:, 2]


def _bytes_per_frame(clips) -> float:
    """Estimated bytes of one frame's JSON: base64 float32 vertices (4/3 x 4 bytes per
    coordinate), the muscles' segments and per-trace overhead."""
    total = 400.0
    for c in clips:
        total += 16.0 * c.vertices.shape[1] + 300.0
        if c.muscle_ends is not None:
            total += 2 * (16.0 * 3 * c.muscle_ends.shape[1]) + 400.0
    return total


def _cm(x) -> np.ndarray:
    return (100.0 * np.asarray(x)).astype(np.float32)


# -------------------------------------------------------------------- the figure
def figure(clips, *, title: str = "", frame_bytes: int = FRAME_BYTES,
           max_frames: int | None = None, height: int = 600):
    """A plotly `Figure` that plays `clips` (one `Clip` or a list) on one timeline.

    Args:
        clips: a `Clip` or a non-empty sequence of them, with the same `steps` and `dt`
            (one rollout setting); several are drawn side by side in lanes along y.
        title: the figure's title.
        frame_bytes: budget for the frames' animated data; frames are thinned evenly (first
            and last kept) to fit it.
        max_frames: optionally keep at most this many frames (>= 2).
        height: pixels.

    Returns:
        `plotly.graph_objects.Figure`, with `frames`, a slider and play/pause buttons.

    Raises:
        ValueError: no clips, clips on different timelines, or a bad budget.
    """
    import plotly.graph_objects as go

    clips = [clips] if isinstance(clips, Clip) else list(clips)
    if not clips or not all(isinstance(c, Clip) for c in clips):
        raise ValueError(f"clips must be a Clip or a non-empty sequence of Clips, got "
                         f"{[type(c).__name__ for c in clips]}")
    first = clips[0]
    for c in clips[1:]:
        if not np.array_equal(c.steps, first.steps) or c.dt != first.dt:
            raise ValueError(f"every clip must have the same frame steps and dt: "
                             f"{c.label!r} has {len(c.steps)} frames, dt {c.dt} but "
                             f"{first.label!r} has {len(first.steps)} frames, dt {first.dt}")
    if not (isinstance(frame_bytes, int) and frame_bytes > 0):
        raise ValueError(f"frame_bytes must be a positive int, got {frame_bytes!r}")
    if max_frames is not None and not (isinstance(max_frames, int) and max_frames >= 2):
        raise ValueError(f"max_frames must be an int >= 2 or None, got {max_frames!r}")

    placed = _place(clips)
    kept = _frame_indices(len(first.steps), _bytes_per_frame(clips), frame_bytes, max_frames)
    steps, dt = first.steps[kept], first.dt

    # Static scenery: ground, 5 cm lines, start lines, tracks, labels.
    allv = np.concatenate([p.vertices[kept].reshape(-1, 3) for p in placed]
                          + [p.track for p in placed])
    lo, hi = allv.min(0), allv.max(0)
    x0, x1 = lo[0] - 0.03, hi[0] + 0.03
    y0, y1 = lo[1] - 0.02, hi[1] + 0.02
    static = [go.Mesh3d(x=_cm([x0, x1, x1, x0]), y=_cm([y0, y0, y1, y1]), z=_cm([0, 0, 0, 0]),
                        i=[0, 0], j=[1, 2], k=[2, 3], color=_GROUND, opacity=1.0,
                        hoverinfo="skip", name="ground", showlegend=False, flatshading=True)]
    ticks = np.arange(math.ceil(x0 / TICK_SPACING), math.floor(x1 / TICK_SPACING) + 1)
    tick_ends = np.array([[[t * TICK_SPACING, y0, 0.0], [t * TICK_SPACING, y1, 0.0]]
                          for t in ticks]).reshape(-1, 2, 3)
    tx, ty, tz = _segments(tick_ends)
    static.append(go.Scatter3d(x=tx, y=ty, z=tz, mode="lines", name="5 cm lines",
                               line=dict(color=_TICKS, width=2), hoverinfo="skip"))
    for n, p in enumerate(placed):
        c = p.clip
        ly0, ly1 = p.vertices[..., 1].min() - 0.01, p.vertices[..., 1].max() + 0.01
        sx, sy, sz = _segments(np.array([[[0.0, ly0, 0.0], [0.0, ly1, 0.0]]]))
        static.append(go.Scatter3d(x=sx, y=sy, z=sz, mode="lines", name="start line",
                                   line=dict(color="rgb(200, 30, 30)", width=5),
                                   legendgroup="start", showlegend=n == 0, hoverinfo="skip"))
        every = max(1, len(p.track) // 400)
        track = p.track[::every] * np.array([1.0, 1.0, 0.0])
        static.append(go.Scatter3d(x=_cm(track[:, 0]), y=_cm(track[:, 1]),
                                   z=_cm(track[:, 2]), mode="lines", name="centroid track",
                                   line=dict(color="rgb(90, 90, 90)", width=3),
                                   legendgroup="track", showlegend=n == 0, hoverinfo="skip"))
        if len(clips) > 1 and c.label:
            above = p.vertices[..., 2].max() + 0.01
            static.append(go.Scatter3d(x=_cm([p.vertices[0, :, 0].min()]),
                                       y=_cm([0.5 * (ly0 + ly1)]), z=_cm([above]),
                                       mode="text", text=[c.label],
                                       textposition="top right", showlegend=False,
                                       hoverinfo="skip", textfont=dict(size=13)))

    # Animated traces, per clip: body, muscles firing, muscles idle, centroid now.
    def animated(i):
        out = []
        for p in placed:
            c = p.clip
            v = _cm(p.vertices[i])
            colour = _BODY
            if c.stiffness is not None and c.stiffness[i] < 1.0:
                colour = _SOFT
            out.append(go.Mesh3d(x=v[:, 0], y=v[:, 1], z=v[:, 2], color=colour))
            if c.muscle_ends is not None:
                ends = p.transform(c.muscle_ends[i])
                on = c.firing[i]
                for mask in (on, ~on):
                    mx, my, mz = _segments(ends[mask])
                    out.append(go.Scatter3d(x=mx, y=my, z=mz))
            now = _cm(p.track[c.steps[i]] * np.array([1.0, 1.0, 0.0]))
            out.append(go.Scatter3d(x=now[:1], y=now[1:2], z=now[2:]))
        return out

    top = max(float(p.moved.max()) for p in placed)
    scale, unit = (1000.0, "mm") if top < 0.01 else (100.0, "cm")

    def readout(i):
        step = int(first.steps[i])
        parts = [f"<b>{title}</b>   " if title else "",
                 f"frame {int(np.searchsorted(kept, i)) + 1}/{len(kept)}",
                 f"t = {step * dt:.2f} s"]
        for p in placed:
            c = p.clip
            name = f"{c.label}: " if len(clips) > 1 and c.label else ""
            text = f"{name}moved {scale * p.moved[step]:.2f} {unit}"
            if c.firing is not None:
                text += f", {int(c.firing[i].sum())}/{c.firing.shape[1]} muscles firing"
            if c.stiffness is not None:
                text += f", stiffness {100 * c.stiffness[i]:.0f} %"
            parts.append(text)
        return dict(text=parts[0] + "   ".join(parts[1:3]) + "<br>" + "<br>".join(parts[3:]),
                    x=0.0, y=1.0, xref="paper", yref="paper", xanchor="left",
                    yanchor="bottom", showarrow=False, align="left",
                    font=dict(size=13, family="monospace"))

    base = []  # the animated traces' full definitions at the first frame
    for n, p in enumerate(placed):
        c = p.clip
        v = _cm(p.vertices[kept[0]])
        base.append(go.Mesh3d(x=v[:, 0], y=v[:, 1], z=v[:, 2], i=c.triangles[:, 0],
                              j=c.triangles[:, 1], k=c.triangles[:, 2], color=_BODY,
                              flatshading=True, name=c.label or "body", hoverinfo="name",
                              # see-through where muscles run inside the body
                              opacity=0.55 if c.muscle_ends is not None else 1.0,
                              lighting=dict(ambient=0.45, diffuse=0.7, specular=0.1),
                              lightposition=dict(x=100, y=-200, z=400), showlegend=False))
        if c.muscle_ends is not None:
            base.append(go.Scatter3d(mode="lines", line=dict(color=_FIRING, width=9),
                                     name="muscle firing", legendgroup="firing",
                                     showlegend=n == 0, hoverinfo="skip", connectgaps=False))
            base.append(go.Scatter3d(mode="lines", line=dict(color=_IDLE, width=3),
                                     name="muscle idle", legendgroup="idle",
                                     showlegend=n == 0, hoverinfo="skip", connectgaps=False))
        base.append(go.Scatter3d(mode="markers", marker=dict(color="black", size=4),
                                 name="centroid now", legendgroup="now", showlegend=n == 0,
                                 hoverinfo="skip"))
    for trace, now in zip(base, animated(kept[0]), strict=True):
        trace.update(x=now.x, y=now.y, z=now.z)
        if isinstance(now, go.Mesh3d):
            trace.update(color=now.color)
    moving = list(range(len(static), len(static) + len(base)))
    frames = [go.Frame(name=str(n), data=animated(i), traces=moving,
                       layout=dict(annotations=[readout(i)]))
              for n, i in enumerate(kept)]

    interval = float(np.median(np.diff(steps))) * dt if len(steps) > 1 else 0.1
    duration = max(30, int(round(1000 * interval)))  # ms a frame: real time, or 33 fps
    play = dict(frame=dict(duration=duration, redraw=True), transition=dict(duration=0),
                fromcurrent=True, mode="immediate")
    pause = dict(frame=dict(duration=0, redraw=False), transition=dict(duration=0),
                 mode="immediate")
    slider = dict(
        active=0, x=0.2, len=0.78, y=0.0, yanchor="top", pad=dict(t=30, b=10),
        currentvalue=dict(prefix="t = ", suffix=" s", font=dict(size=13)),
        font=dict(color="rgba(0, 0, 0, 0)", size=1),  # no per-step labels: the readout
        ticklen=0, minorticklen=0,
        steps=[dict(method="animate", label=f"{int(s) * dt:.2f}",
                    args=[[str(n)], dict(frame=dict(duration=0, redraw=True),
                                         transition=dict(duration=0), mode="immediate")])
               for n, s in enumerate(steps)])
    buttons = dict(type="buttons", direction="left", x=0.0, y=0.0, xanchor="left",
                   yanchor="top", pad=dict(t=38, r=8), showactive=False,
                   buttons=[dict(label="▶ play", method="animate", args=[None, play]),
                            dict(label="❚❚ pause", method="animate",
                                 args=[[None], pause])])
    span = np.maximum(hi - lo, 1e-3)
    pad = 0.03 * span.max()
    axis = dict(backgroundcolor="rgb(250, 250, 247)", gridcolor="rgb(225, 225, 225)",
                showspikes=False)
    scene = dict(
        aspectmode="data",
        xaxis=dict(title="forward (cm)" if all(p.turned for p in placed) else "x (cm)",
                   range=[100 * x0, 100 * x1], **axis),
        yaxis=dict(title="side (cm)", range=[100 * y0, 100 * y1], **axis),
        zaxis=dict(title="up (cm)", range=[0.0, 100 * (hi[2] + pad)], nticks=3, **axis),
        camera=dict(eye=dict(x=0.5, y=-2.2, z=1.1) if len(clips) == 1 else
                    dict(x=0.4, y=-2.3, z=2.3), up=dict(x=0, y=0, z=1)))
    fig = go.Figure(data=static + base, frames=frames)
    fig.update_layout(height=height, scene=scene,  # the title heads the readout
                      margin=dict(l=0, r=0, t=14 + 18 * (1 + len(clips)), b=90),
                      annotations=[readout(kept[0])], sliders=[slider],
                      updatemenus=[buttons],
                      legend=dict(x=1.0, xanchor="right", y=1.0, bgcolor="rgba(255,255,255,0.7)"),
                      paper_bgcolor="white", uirevision="softjax")
    return fig


def write_html(fig, path, *, max_bytes: int = PAGE_LIMIT_BYTES, page_title: str = "") -> int:
    """Write `fig` as one self-contained HTML page (plotly.js inlined, works from `file://`
    with no network) and return its size in bytes.

    Raises:
        ValueError: the page came out larger than `max_bytes` (the file is removed).
    """
    path = Path(path)
    height = fig.layout.height
    fig.layout.height = None  # the page fills the window instead
    try:
        html = fig.to_html(include_plotlyjs=True, full_html=True, auto_play=False,
                           div_id="softjax-viewer", default_height="94vh",
                           config=dict(displaylogo=False, responsive=True))
    finally:
        fig.layout.height = height
    if page_title:
        import html as htmllib

        html = html.replace("<head>", f"<head><title>{htmllib.escape(page_title)}</title>", 1)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(html, encoding="utf-8")
    size = tmp.stat().st_size
    if size > max_bytes:
        tmp.unlink()
        raise ValueError(f"the page for {os.fspath(path)!r} would take {size} bytes, more "
                         f"than max_bytes={max_bytes}; pass a smaller frame_bytes or "
                         f"max_frames to figure()")
    os.replace(tmp, path)
    return size
