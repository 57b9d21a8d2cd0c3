"""Pictures of planned grasps: a PNG (matplotlib, Agg backend) and a self-contained interactive HTML view.

Both show the object points, the completion points and the top grasps as Panda gripper shapes (a
light-weight wireframe: the stem from the hand base to the palm, the palm bar at the finger joints and
the two fingers as outlines at the grasp's opening), the best grasp in red.

- :func:`save_png` draws a 3-D view and a top view with matplotlib's Agg backend (no display needed).
- :func:`save_html` writes one HTML file with the data inline as JSON and a small canvas-based 3-D viewer
  in plain JavaScript (no CDN, no network access, no dependencies): drag to rotate, wheel to zoom,
  shift-drag to pan, check boxes for the layers and a slider for the number of grasps shown.

Frames: the inputs are in one frame F (e.g. the camera frame of
:class:`~pcfgrasp.inference.result.PlanResult`). ``T_display`` maps F into the displayed frame, whose +z
is drawn up: :func:`display_transform` gives the robot base frame when ``T_robot_camera`` is known and
otherwise turns the OpenCV camera frame (y down, z forward) so that the image's up is up. Gripper frame:
ACRONYM Panda (+z approach, +x closing).
Lengths in metres.
"""

from __future__ import annotations

import html
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pcfgrasp.gripper import PANDA, PandaGripper

__all__ = [
    "CAMERA_TO_DISPLAY",
    "display_transform",
    "gripper_segments",
    "save_html",
    "save_png",
]

#: (4, 4) the OpenCV camera frame (x right, y down, z forward) shown with z up: display = (x, z, -y).
CAMERA_TO_DISPLAY: np.ndarray = np.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)

_BEST = "#e41a1c"
_POINTS = "#4a6fa5"
_COMPLETION = "#b0b0b0"


def display_transform(T_robot_camera: np.ndarray | None = None) -> np.ndarray:
    """(4, 4) transform from the camera frame to the displayed frame (z up).

    The robot base frame (``T_robot_camera``) when given, else :data:`CAMERA_TO_DISPLAY`.
    """
    if T_robot_camera is None:
        return CAMERA_TO_DISPLAY.copy()
    T = np.asarray(T_robot_camera, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"T_robot_camera: expected a finite (4, 4) transform, got shape {T.shape}")
    return T


def gripper_segments(
    poses: np.ndarray, openings: np.ndarray | float, gripper: PandaGripper = PANDA
) -> np.ndarray:
    """Line segments of a Panda gripper wireframe at each pose.

    Per gripper: the stem (hand base to the palm at ``finger_joint_z``), the palm bar between the fingers,
    and each finger as a rectangle in the gripper's x-z plane from its pad (at x = +-opening / 2) outward
    by ``finger_thickness / 2``, from the finger joints to the tips: 10 segments.

    Args:
        poses: (M, 4, 4) gripper poses in a frame F.
        openings: (M,) finger openings in metres (or one value), clipped into [0, max_opening].
        gripper: the hand dimensions.

    Returns:
        (M, 10, 2, 3) float64 segment end points in F.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses: expected shape (M, 4, 4), got {poses.shape}")
    m = len(poses)
    op = np.broadcast_to(np.asarray(openings, dtype=np.float64), (m,))
    if not np.isfinite(op).all():
        raise ValueError("openings: contains NaN or inf")
    half = np.clip(op, 0.0, gripper.max_opening) / 2
    z0, z1 = gripper.finger_joint_z, gripper.finger_tip_z
    t = gripper.finger_thickness / 2
    local = np.zeros((m, 10, 2, 3))
    local[:, 0] = [[0, 0, 0], [0, 0, z0]]
    local[:, 1, 0] = np.stack([-half - t, 0 * half, np.full(m, z0)], axis=1)
    local[:, 1, 1] = np.stack([half + t, 0 * half, np.full(m, z0)], axis=1)
    for j, sign in enumerate((1.0, -1.0)):
        inner = sign * half
        outer = sign * (half + t)
        corners = np.stack(
            [
                np.stack([inner, 0 * half, np.full(m, z0)], axis=1),
                np.stack([inner, 0 * half, np.full(m, z1)], axis=1),
                np.stack([outer, 0 * half, np.full(m, z1)], axis=1),
                np.stack([outer, 0 * half, np.full(m, z0)], axis=1),
            ],
            axis=1,
        )  # (m, 4, 3)
        for e in range(4):
            local[:, 2 + 4 * j + e, 0] = corners[:, e]
            local[:, 2 + 4 * j + e, 1] = corners[:, (e + 1) % 4]
    R, p = poses[:, :3, :3], poses[:, :3, 3]
    return np.einsum("mij,msej->msei", R, local) + p[:, None, None, :]


def _transform(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ T[:3, :3].T + T[:3, 3]


def _check_cloud(points: object, name: str, allow_none: bool = False) -> np.ndarray | None:
    if points is None:
        if allow_none:
            return None
        raise ValueError(f"{name}: expected an (N, 3) array, got None")
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (N, 3), got {arr.shape}")
    return arr[np.isfinite(arr).all(axis=1)]


def _grasp_inputs(
    poses: object, openings: object, scores: object, top: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    P = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4) if np.size(poses) else np.zeros((0, 4, 4))
    m = len(P)
    op = np.broadcast_to(np.asarray(openings, dtype=np.float64), (m,)) if m else np.zeros(0)
    sc = np.asarray(scores, dtype=np.float64).reshape(-1) if m else np.zeros(0)
    if sc.shape != (m,):
        raise ValueError(f"scores: expected shape ({m},), got {sc.shape}")
    if isinstance(top, bool) or not isinstance(top, (int, np.integer)) or top < 0:
        raise ValueError(f"top: expected a non-negative integer, got {top!r}")
    n = min(int(top), m)
    return P[:n], np.array(op[:n]), sc[:n]


def _score_colour(rank: int, n: int) -> str:
    """Colour of the grasp of ``rank`` (0 = best, red); the others from green (good) to blue."""
    if rank == 0:
        return _BEST
    f = (rank - 1) / max(n - 2, 1)
    r, g, b = int(40 + 20 * f), int(170 - 80 * f), int(60 + 160 * f)
    return f"#{r:02x}{g:02x}{b:02x}"


# ------------------------------------------------------------------------------------------------- PNG


def save_png(
    path: str | Path,
    points: np.ndarray,
    poses: np.ndarray,
    openings: np.ndarray | float,
    scores: np.ndarray,
    completion: np.ndarray | None = None,
    T_display: np.ndarray | None = None,
    top: int = 10,
    title: str | None = None,
    dpi: int = 110,
) -> Path:
    """Draw the points, completion and the ``top`` grasps (best first, in red) into a PNG.

    Two panels: a 3-D view and a top view (looking down the displayed -z). Uses matplotlib's Agg backend
    (no display needed; the global backend is not changed).

    Args:
        path: output ``.png`` file.
        points: (N, 3) object points in frame F, metres.
        poses: (M, 4, 4) grasp poses in F, best first.
        openings: (M,) finger openings in metres.
        scores: (M,) scores shown in the legend.
        completion: optional (C, 3) completion points in F.
        T_display: (4, 4) F -> displayed frame (z up); default :data:`CAMERA_TO_DISPLAY`.
        top: grasps drawn.
        title: figure title.
        dpi: resolution.

    Returns:
        The path written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    T = CAMERA_TO_DISPLAY if T_display is None else np.asarray(T_display, dtype=np.float64)
    pts = _transform(T, _check_cloud(points, "points"))  # type: ignore[arg-type]
    comp = _check_cloud(completion, "completion", allow_none=True)
    comp = None if comp is None else _transform(T, comp)
    P, op, sc = _grasp_inputs(poses, openings, scores, top)
    segs = gripper_segments(T @ P, op) if len(P) else np.zeros((0, 10, 2, 3))

    fig = Figure(figsize=(11, 5.2), dpi=dpi)
    FigureCanvasAgg(fig)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    allp = [pts] + ([comp] if comp is not None else []) + ([segs.reshape(-1, 3)] if len(segs) else [])
    cloud = np.concatenate(allp)
    lo, hi = cloud.min(axis=0), cloud.max(axis=0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-3) * 1.05

    if comp is not None:
        ax3.scatter(*comp.T, s=1.5, c=_COMPLETION, depthshade=False, label="completion")
        ax2.scatter(comp[:, 0], comp[:, 1], s=1.5, c=_COMPLETION)
    ax3.scatter(*pts.T, s=2.0, c=_POINTS, depthshade=False, label="object points")
    ax2.scatter(pts[:, 0], pts[:, 1], s=2.0, c=_POINTS)
    n = len(segs)
    for i in reversed(range(n)):  # the best last, on top
        colour = _score_colour(i, n)
        lw = 2.4 if i == 0 else 1.0
        for a, b in segs[i]:
            ax3.plot(*np.stack([a, b]).T, color=colour, lw=lw)
            ax2.plot([a[0], b[0]], [a[1], b[1]], color=colour, lw=lw)
    if n:
        ax3.plot([], [], color=_BEST, lw=2.4, label=f"best grasp (score {sc[0]:.3f})")
        if n > 1:
            ax3.plot([], [], color=_score_colour(1, n), lw=1.0, label=f"next {n - 1} grasps")
    for axis, c in zip("xyz", centre, strict=True):
        getattr(ax3, f"set_{axis}lim")(c - half, c + half)
        getattr(ax3, f"set_{axis}label")(f"{axis} (m)", fontsize=8)
    ax3.tick_params(labelsize=6)
    ax3.set_box_aspect((1, 1, 1))
    ax3.view_init(elev=25, azim=-60)
    ax3.legend(loc="upper left", fontsize=7)
    ax3.set_title("3-D view", fontsize=9)
    ax2.set_xlim(centre[0] - half, centre[0] + half)
    ax2.set_ylim(centre[1] - half, centre[1] + half)
    ax2.set_aspect("equal")
    ax2.set_xlabel("x (m)")
    ax2.set_ylabel("y (m)")
    ax2.set_title("top view", fontsize=9)
    ax2.grid(True, lw=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png")
    return out


# ------------------------------------------------------------------------------------------------ HTML


def _round(a: np.ndarray, digits: int = 4) -> list:
    return np.round(np.asarray(a, dtype=np.float64), digits).tolist()


def save_html(
    path: str | Path,
    points: np.ndarray,
    poses: np.ndarray,
    openings: np.ndarray | float,
    scores: np.ndarray,
    completion: np.ndarray | None = None,
    T_display: np.ndarray | None = None,
    top: int = 20,
    title: str = "pcfgrasp grasps",
    notes: Sequence[str] = (),
    final_scores: np.ndarray | None = None,
) -> Path:
    """Write a self-contained interactive 3-D view (one HTML file, inline JavaScript, no network access).

    Args:
        path: output ``.html`` file.
        points: (N, 3) object points in frame F, metres.
        poses: (M, 4, 4) grasp poses in F, best first.
        openings: (M,) finger openings in metres.
        scores: (M,) network scores.
        completion: optional (C, 3) completion points in F.
        T_display: (4, 4) F -> displayed frame (z up); default :data:`CAMERA_TO_DISPLAY`.
        top: grasps included (the best in red).
        title: page title.
        notes: lines of text shown above the view (e.g. a warning about untrained weights).
        final_scores: (M,) scores after the score filter, shown in the grasp list.

    Returns:
        The path written.
    """
    T = CAMERA_TO_DISPLAY if T_display is None else np.asarray(T_display, dtype=np.float64)
    pts = _transform(T, _check_cloud(points, "points"))  # type: ignore[arg-type]
    comp = _check_cloud(completion, "completion", allow_none=True)
    comp = None if comp is None else _transform(T, comp)
    P, op, sc = _grasp_inputs(poses, openings, scores, top)
    fs = sc if final_scores is None else np.asarray(final_scores, dtype=np.float64).reshape(-1)[: len(P)]
    segs = gripper_segments(T @ P, op) if len(P) else np.zeros((0, 10, 2, 3))
    grasps = [
        {
            "rank": i,
            "score": round(float(sc[i]), 4),
            "final": round(float(fs[i]), 4),
            "opening": round(float(op[i]), 4),
            "position": _round(P[i, :3, 3]),
            "color": _score_colour(i, len(P)),
            "segments": _round(segs[i]),
        }
        for i in range(len(P))
    ]
    data = {
        "points": _round(pts),
        "completion": None if comp is None else _round(comp),
        "grasps": grasps,
    }
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    note_html = "".join(f"<p class='note'>{html.escape(str(n))}</p>" for n in notes)
    page = (
        _HTML.replace("@@TITLE@@", html.escape(title))
        .replace("@@NOTES@@", note_html)
        .replace("@@DATA@@", payload)
        .replace("@@NGRASPS@@", str(len(grasps)))
    )
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page, encoding="utf-8")
    return out


# The viewer: plain JavaScript on a 2-D canvas. Points are projected with a perspective camera orbiting
# the data's centre (yaw about the displayed z axis, pitch above the x-y plane), sorted back to front and
# drawn as small squares; gripper segments are drawn as lines on top.
_HTML = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>@@TITLE@@</title>
<style>
body { font-family: sans-serif; margin: 0; background: #fafafa; color: #222; }
header { padding: 8px 14px; }
h1 { font-size: 17px; margin: 4px 0; }
.note { margin: 2px 0; color: #b00; font-weight: bold; }
#wrap { display: flex; gap: 12px; padding: 0 14px 14px 14px; }
canvas { background: #fff; border: 1px solid #ccc; cursor: grab; }
#side { font-size: 12px; min-width: 280px; }
#side table { border-collapse: collapse; }
#side td, #side th { padding: 1px 6px; text-align: right; }
#side tr.sel { background: #fde0dc; }
label { display: block; margin: 3px 0; }
.sw { display: inline-block; width: 10px; height: 10px; margin-right: 4px; }
</style>
</head>
<body>
<header><h1>@@TITLE@@</h1>@@NOTES@@
<small>drag: rotate &middot; shift-drag: pan &middot; wheel: zoom &middot; double-click: reset.
Displayed frame: z up.</small></header>
<div id="wrap">
<canvas id="view" width="760" height="600"></canvas>
<div id="side">
<label><input type="checkbox" id="showPoints" checked>
<span class="sw" style="background:#4a6fa5"></span>object points</label>
<label><input type="checkbox" id="showCompletion" checked>
<span class="sw" style="background:#b0b0b0"></span>completion points</label>
<label><input type="checkbox" id="showGrasps" checked>
<span class="sw" style="background:#e41a1c"></span>grasps (best in red)</label>
<label>grasps shown: <input type="range" id="nGrasps" min="0" max="@@NGRASPS@@" value="@@NGRASPS@@">
<span id="nGraspsVal">@@NGRASPS@@</span></label>
<table id="list"><thead><tr><th>rank</th><th>final</th><th>score</th><th>opening</th></tr></thead>
<tbody></tbody></table>
</div>
</div>
<script id="data" type="application/json">@@DATA@@</script>
<script>
"use strict";
(function () {
  const data = JSON.parse(document.getElementById("data").textContent);
  const canvas = document.getElementById("view");
  const ctx = canvas.getContext("2d");
  const all = data.points.concat(data.completion || []);
  data.grasps.forEach(g => g.segments.forEach(s => { all.push(s[0]); all.push(s[1]); }));
  const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  all.forEach(p => {
    for (let i = 0; i < 3; i++) { lo[i] = Math.min(lo[i], p[i]); hi[i] = Math.max(hi[i], p[i]); }
  });
  const centre = [0, 1, 2].map(i => (lo[i] + hi[i]) / 2);
  const radius = Math.max(1e-3, 0.5 * Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]));
  const state = { yaw: -0.9, pitch: 0.45, zoom: 1.0, panX: 0, panY: 0, selected: 0 };
  const initial = Object.assign({}, state);
  function project(p) {
    const x = p[0] - centre[0], y = p[1] - centre[1], z = p[2] - centre[2];
    const cy = Math.cos(state.yaw), sy = Math.sin(state.yaw);
    const cp = Math.cos(state.pitch), sp = Math.sin(state.pitch);
    const xr = cy * x - sy * y, yr = sy * x + cy * y;           // yaw about z
    const depth = cp * yr - sp * z, up = sp * yr + cp * z;      // pitch: the eye above the x-y plane
    const dist = 4.0 * radius;
    const s = 0.4 * Math.min(canvas.width, canvas.height) / radius * state.zoom * dist / (dist + depth);
    return [canvas.width / 2 + xr * s + state.panX, canvas.height / 2 - up * s + state.panY, depth];
  }
  function draw() {
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    const items = [];
    if (document.getElementById("showCompletion").checked && data.completion)
      data.completion.forEach(p => items.push([project(p), "#b0b0b0"]));
    if (document.getElementById("showPoints").checked)
      data.points.forEach(p => items.push([project(p), "#4a6fa5"]));
    items.sort((a, b) => b[0][2] - a[0][2]);
    items.forEach(it => { ctx.fillStyle = it[1]; ctx.fillRect(it[0][0] - 1.5, it[0][1] - 1.5, 3, 3); });
    if (document.getElementById("showGrasps").checked) {
      const n = parseInt(document.getElementById("nGrasps").value, 10);
      for (let i = Math.min(n, data.grasps.length) - 1; i >= 0; i--) {
        const g = data.grasps[i];
        ctx.strokeStyle = g.color;
        ctx.lineWidth = (i === 0 ? 3 : 1.3) + (i === state.selected && i !== 0 ? 1.2 : 0);
        ctx.beginPath();
        g.segments.forEach(s => { const a = project(s[0]), b = project(s[1]);
          ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); });
        ctx.stroke();
      }
    }
    drawAxes();
  }
  function drawAxes() {
    const o = [40, canvas.height - 40], L = 28, names = ["x", "y", "z"], cols = ["#c00", "#080", "#00c"];
    const cy = Math.cos(state.yaw), sy = Math.sin(state.yaw);
    const cp = Math.cos(state.pitch), sp = Math.sin(state.pitch);
    for (let i = 0; i < 3; i++) {
      const e = [0, 0, 0]; e[i] = 1;
      const xr = cy * e[0] - sy * e[1], yr = sy * e[0] + cy * e[1], up = sp * yr + cp * e[2];
      ctx.strokeStyle = cols[i]; ctx.fillStyle = cols[i]; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.moveTo(o[0], o[1]); ctx.lineTo(o[0] + xr * L, o[1] - up * L); ctx.stroke();
      ctx.fillText(names[i], o[0] + xr * (L + 6) - 3, o[1] - up * (L + 6) + 3);
    }
  }
  function fillList() {
    const body = document.querySelector("#list tbody");
    body.innerHTML = "";
    data.grasps.forEach((g, i) => {
      const tr = document.createElement("tr");
      tr.innerHTML = "<td><span class='sw' style='background:" + g.color + "'></span>" + g.rank +
        "</td><td>" + g.final.toFixed(3) + "</td><td>" + g.score.toFixed(3) + "</td><td>" +
        g.opening.toFixed(3) + "</td>";
      tr.onclick = () => { state.selected = i; mark(); draw(); };
      body.appendChild(tr);
    });
    mark();
  }
  function mark() {
    document.querySelectorAll("#list tbody tr").forEach((tr, i) => {
      tr.className = i === state.selected ? "sel" : "";
    });
  }
  let drag = null;
  canvas.addEventListener("mousedown", e => { drag = { x: e.clientX, y: e.clientY, shift: e.shiftKey }; });
  window.addEventListener("mouseup", () => { drag = null; });
  window.addEventListener("mousemove", e => {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX; drag.y = e.clientY;
    if (drag.shift) { state.panX += dx; state.panY += dy; }
    else { state.yaw -= dx * 0.01; state.pitch = Math.max(-1.5, Math.min(1.5, state.pitch + dy * 0.01)); }
    draw();
  });
  canvas.addEventListener("wheel", e => { e.preventDefault();
    state.zoom *= Math.exp(-e.deltaY * 0.001); draw(); }, { passive: false });
  canvas.addEventListener("dblclick", () => { Object.assign(state, initial); draw(); });
  ["showPoints", "showCompletion", "showGrasps"].forEach(id => document.getElementById(id).onchange = draw);
  document.getElementById("nGrasps").oninput = e => {
    document.getElementById("nGraspsVal").textContent = e.target.value; draw(); };
  fillList();
  draw();
})();
</script>
</body>
</html>
"""
