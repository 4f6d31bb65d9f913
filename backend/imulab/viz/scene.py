"""The 3D attitude scene: an ENU world with a compass and up to three sensor bodies.

Everything here works on a ``viser`` scene API (``server.scene`` or ``client.scene``) and on plain
numpy arrays, so the live view (:mod:`imulab.viz.server`) and the standalone HTML export
(:func:`export_html`) draw the same scene.

Conventions (also shown in the view): the world frame is ENU (x = East, y = North, z = Up);
quaternions are Hamilton scalar-first (w, x, y, z) and rotate sensor-frame vectors into ENU
(body to earth). viser's node orientation ``wxyz`` is the same convention (``R_parent_local``,
the parent being the ENU world), so the estimates go in unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import viser

from imulab.core.quaternion import qconj, qmul
from imulab.errors import InputError
from imulab.eval.metrics import error_angles_deg

CONVENTIONS_MD = (
    "**Conventions.** World frame **ENU** (x = East, y = North, z = Up). "
    "Quaternions **wxyz** (Hamilton, scalar first), **body to earth**: they rotate "
    "sensor-frame vectors into ENU. Body axes: x red, y green, z blue. "
    "Not NED: there z points down and yaw_NED = 90 deg - yaw_ENU (0 = North, clockwise)."
)
CONVENTIONS_LABEL = "ENU world (x East, y North, z Up) | q = wxyz, body -> ENU"

# Distinct colours (RGB 0-255) for the known tracks; others take the palette in order.
# the page's palette (frontend/format.js PALETTE, Okabe-Ito): reference black-grey, the estimate
# from raw signals orange, from filtered signals blue; further tracks take the remaining colours
TRACK_COLORS: dict[str, tuple[int, int, int]] = {
    "reference": (60, 60, 60),
    "raw": (179, 92, 0),
    "filtered": (0, 114, 178),
}
_PALETTE = ((204, 121, 167), (0, 158, 115), (86, 180, 233))
#: The panel's brand colour. viser makes a 10-shade palette with it as shade 8 and fills buttons
#: with the lighter shade 6: here #1465ba, 5.8:1 against their white text (viser's default blue
#: gives 3.55:1, which fails WCAG AA).
PANEL_BRAND_RGB = (12, 60, 110)
#: viser draws its control labels in Mantine's "dimmed" grey (#868e96, 3.32:1 on white); its
#: theme has no option for it, so the panel's first HTML element (rendered as markup inside the
#: panel's document) sets that colour to Mantine gray 7 (#495057, 8.2:1).
PANEL_STYLE_HTML = "<style>:root{--mantine-color-dimmed:#495057 !important}</style>"
TRACK_TITLES = {
    "reference": "reference",
    "raw": "estimate from raw signals",
    "filtered": "estimate from filtered signals",
}
MAX_TRACKS = 3
BODY_SPACING = 1.4  # m between the bodies' centres in the side-by-side layout
GROUND_Z = -0.55  # m, height of the grid and the compass
BOARD_DIMS = (0.9, 0.55, 0.06)  # m, the sensor board (x longer than y, thin in z)


@dataclass(frozen=True)
class AttitudeTrack:
    """One orientation time series to show as a body.

    Attributes:
        name: track name ("reference", "raw", "filtered" or an estimator's name).
        t: (n,) seconds, strictly increasing.
        q: (n, 4) unit quaternions wxyz, sensor to ENU; rows may be NaN (reference lost).
    """

    name: str
    t: np.ndarray
    q: np.ndarray

    @property
    def t_min(self) -> float:
        return float(self.t[0])

    @property
    def t_max(self) -> float:
        return float(self.t[-1])


def make_tracks(attitude: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> list[AttitudeTrack]:
    """Check and normalize ``{name: (t (n,), q (n, 4) wxyz)}`` into at most three tracks.

    The reference goes first when present. Quaternions are normalized row by row and their
    sign made continuous (q and -q are the same rotation; interpolation needs neighbours on
    the same hemisphere). Raises InputError naming the track and the problem.
    """
    if not attitude:
        raise InputError("no attitude to show: the dataset has neither a reference nor estimates")
    if len(attitude) > MAX_TRACKS:
        raise InputError(f"at most {MAX_TRACKS} attitude tracks can be shown, got {len(attitude)}")
    names = sorted(attitude, key=lambda n: (n != "reference", list(attitude).index(n)))
    tracks = []
    for name in names:
        t_raw, q_raw = attitude[name]
        t = np.ascontiguousarray(t_raw, dtype=np.float64)
        q = np.array(q_raw, dtype=np.float64, copy=True)
        if t.ndim != 1 or t.shape[0] < 1:
            raise InputError(f"attitude track {name!r}: t must have shape (n,), got {t.shape}")
        if q.shape != (t.shape[0], 4):
            raise InputError(
                f"attitude track {name!r}: q must have shape ({t.shape[0]}, 4), got {q.shape}"
            )
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise InputError(f"attitude track {name!r}: t must be finite and strictly increasing")
        norms = np.linalg.norm(q, axis=1)
        bad = ~np.isfinite(norms) | (norms < 1e-9)
        q[bad] = np.nan
        q[~bad] /= norms[~bad, None]
        _make_sign_continuous(q)
        tracks.append(AttitudeTrack(name=name, t=t, q=q))
    return tracks


def _make_sign_continuous(q: np.ndarray) -> None:
    """Flip rows in place so consecutive valid rows have a non-negative dot product."""
    valid = np.flatnonzero(np.isfinite(q[:, 0]))
    if valid.size < 2:
        return
    dots = np.einsum("ij,ij->i", q[valid[1:]], q[valid[:-1]])
    flips = np.concatenate(([1.0], np.cumprod(np.where(dots < 0.0, -1.0, 1.0))))
    q[valid] *= flips[:, None]


@dataclass(frozen=True)
class BodyHandles:
    """The scene nodes of one body: anchor (position), attitude (wxyz), board, label."""

    anchor: viser.FrameHandle
    attitude: viser.FrameHandle
    board: viser.BoxHandle
    label: viser.LabelHandle


def track_color(name: str, index: int) -> tuple[int, int, int]:
    """The RGB colour of a track: fixed for the known names, the palette otherwise."""
    return TRACK_COLORS.get(name, _PALETTE[index % len(_PALETTE)])


def quaternion_at(track: AttitudeTrack, t: float) -> np.ndarray:
    """The track's orientation at time ``t`` (s): slerp between the two bracketing samples.

    Clamped to the first / last sample outside the track. Returns (4,) wxyz, NaN when either
    bracketing sample is NaN (the reference was lost there).
    """
    i = int(np.searchsorted(track.t, t, side="right"))
    if i <= 0:
        return track.q[0].copy()
    if i >= track.t.shape[0]:
        return track.q[-1].copy()
    t0, t1 = track.t[i - 1], track.t[i]
    return slerp(track.q[i - 1], track.q[i], float((t - t0) / (t1 - t0)))


def slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
    """Spherical linear interpolation between unit quaternions (4,) at fraction u in [0, 1]."""
    dot = float(np.dot(q0, q1))
    if not math.isfinite(dot):
        return np.full(4, np.nan)
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 0.9995:  # nearly parallel: normalized lerp is exact to ~1e-7 rad here
        out = q0 + u * (q1 - q0)
        return np.asarray(out / np.linalg.norm(out))
    theta = math.acos(dot)
    s = math.sin(theta)
    return np.asarray(
        (math.sin((1.0 - u) * theta) * q0 + math.sin(u * theta) * q1) / s, dtype=np.float64
    )


def attitude_error_deg(q_est: np.ndarray, q_ref: np.ndarray) -> tuple[float, float, float]:
    """Total, inclination and heading error (degrees) of one estimate against the reference.

    BROAD's metric, :func:`imulab.eval.metrics.error_angles_deg` of q_est * conj(q_ref): the
    same formula as the RMSE table. NaN when either quaternion is NaN.
    """
    q_err = qmul(np.asarray(q_est, dtype=np.float64), qconj(np.asarray(q_ref, dtype=np.float64)))
    if not np.all(np.isfinite(q_err)):
        return (math.nan, math.nan, math.nan)
    total, heading, inclination = error_angles_deg(q_err)
    return (float(total), float(inclination), float(heading))


def error_readout_md(tracks: list[AttitudeTrack], t: float) -> str:
    """Markdown table of each estimate's error against the reference at time ``t`` (s)."""
    ref = next((tr for tr in tracks if tr.name == "reference"), None)
    estimates = [tr for tr in tracks if tr.name != "reference"]
    if ref is None or not estimates:
        return f"**Error at t = {t:.3f} s:** needs a reference and an estimate."
    q_ref = quaternion_at(ref, t)
    lines = [
        f"**Error at t = {t:.3f} s** (deg)",
        "",
        "| | total | inclination | heading |",
        "|---|---:|---:|---:|",
    ]
    for tr in estimates:
        total, incl, head = attitude_error_deg(quaternion_at(tr, t), q_ref)
        cells = " | ".join("n/a" if math.isnan(v) else f"{v:.2f}" for v in (total, incl, head))
        lines.append(f"| {tr.name} | {cells} |")
    return "\n".join(lines)


def body_node(name: str) -> str:
    """Scene-tree name of the rotating node of track ``name`` (its wxyz is the attitude)."""
    return f"/bodies/{name}/attitude"


def body_positions(n: int, layout: str) -> list[tuple[float, float, float]]:
    """Centres of n bodies: along East side by side, or all at the origin when overlaid."""
    if layout == "overlaid":
        return [(0.0, 0.0, 0.0)] * n
    offset = (n - 1) / 2.0
    return [((i - offset) * BODY_SPACING, 0.0, 0.0) for i in range(n)]


def build_world(scene: viser.SceneApi) -> None:
    """Add the ENU grid, world axes with E/N/U labels, a compass and the conventions label."""
    s = scene
    s.add_grid(
        "/world/grid",
        width=6.0,
        height=4.0,
        plane="xy",
        cell_size=0.25,
        section_size=1.0,
        position=(0.0, 0.0, GROUND_Z),
        shadow_opacity=0.0,
    )
    origin = (-2.7, -1.7, GROUND_Z)
    s.add_frame("/world/enu", axes_length=0.7, axes_radius=0.018, position=origin)
    for text, tip in (("E (x)", (0.85, 0, 0)), ("N (y)", (0, 0.85, 0)), ("U (z)", (0, 0, 0.85))):
        s.add_label(f"/world/enu/{text[0]}", text, position=tip, font_screen_scale=0.9)
    _add_compass(s, radius=1.9)
    s.add_label(
        "/world/conventions",
        CONVENTIONS_LABEL,
        position=(0.0, -2.25, GROUND_Z),
        font_screen_scale=0.8,
    )


def _add_compass(sc: viser.SceneApi, radius: float) -> None:
    """A ring on the ground with ticks every 30 deg and N / E / S / W labels (ENU: N is +y)."""
    angles = np.linspace(0.0, 2.0 * np.pi, 73)
    ring = np.stack((radius * np.cos(angles), radius * np.sin(angles), np.zeros_like(angles)), 1)
    segments = np.stack((ring[:-1], ring[1:]), axis=1)
    tick_angles = np.deg2rad(np.arange(0.0, 360.0, 30.0))
    inner = np.stack((0.92 * np.cos(tick_angles), 0.92 * np.sin(tick_angles)), 1) * radius
    outer = np.stack((np.cos(tick_angles), np.sin(tick_angles)), 1) * radius
    ticks = np.stack(
        (np.c_[inner, np.zeros(len(inner))], np.c_[outer, np.zeros(len(outer))]), axis=1
    )
    points = np.concatenate((segments, ticks)).astype(np.float32)
    sc.add_line_segments(
        "/world/compass/ring",
        points=points,
        colors=(110, 110, 110),
        thickness=1.5,
        thickness_units="screen",
        position=(0.0, 0.0, GROUND_Z),
    )
    north = np.array([[[0.0, 0.0, 0.0], [0.0, radius * 0.85, 0.0]]], dtype=np.float32)
    sc.add_line_segments(
        "/world/compass/north",
        points=north,
        colors=(200, 40, 40),
        thickness=3.0,
        thickness_units="screen",
        position=(0.0, 0.0, GROUND_Z),
    )
    r = radius * 1.1
    for text, xy in (("N", (0.0, r)), ("E", (r, 0.0)), ("S", (0.0, -r)), ("W", (-r, 0.0))):
        sc.add_label(f"/world/compass/{text}", text, position=(xy[0], xy[1], GROUND_Z))


def add_bodies(
    scene: viser.SceneApi, tracks: list[AttitudeTrack], layout: str = "side-by-side"
) -> dict[str, BodyHandles]:
    """Add one sensor board per track: anchor (position) -> attitude (wxyz) -> board geometry.

    The board is a thin box (x longer than y) in the track's colour with a dark chip on its +z
    face near +x, so the top and the front can be told apart; the attitude node shows the body
    axes. A label above the anchor names the track. Returns the handles per track name.
    """
    s = scene
    positions = body_positions(len(tracks), layout)
    handles = {}
    for i, (tr, pos) in enumerate(zip(tracks, positions, strict=True)):
        color = track_color(tr.name, i)
        anchor = s.add_frame(f"/bodies/{tr.name}", show_axes=False, position=pos)
        q0 = quaternion_at(tr, tr.t_min)
        attitude = s.add_frame(
            body_node(tr.name),
            axes_length=0.6,
            axes_radius=0.02,
            wxyz=tuple(q0) if np.all(np.isfinite(q0)) else (1.0, 0.0, 0.0, 0.0),
        )
        board = s.add_box(f"{body_node(tr.name)}/board", color=color, dimensions=BOARD_DIMS)
        s.add_box(
            f"{body_node(tr.name)}/chip",
            color=(35, 35, 35),
            dimensions=(0.2, 0.2, 0.04),
            position=(0.22, 0.0, BOARD_DIMS[2] / 2 + 0.02),
        )
        label = s.add_label(
            f"/bodies/{tr.name}/label",
            TRACK_TITLES.get(tr.name, tr.name),
            position=(0.0, 0.0, 0.75),
            visible=layout != "overlaid",
        )
        handles[tr.name] = BodyHandles(anchor=anchor, attitude=attitude, board=board, label=label)
    return handles


def set_initial_camera(server: viser.ViserServer) -> None:
    """Look at the bodies from the south-east, above the ground (ENU).

    The look-at point sits east of the bodies so they stay clear of viser's control panel,
    which floats over the right of the view.
    """
    cam = server.initial_camera
    cam.position = (1.9, -2.7, 1.5)
    cam.look_at = (0.7, 0.0, -0.3)
    cam.up = (0.0, 0.0, 1.0)


def legend_html(tracks: list[AttitudeTrack]) -> str:
    """An HTML legend: one colour swatch and title per track."""
    rows = []
    for i, tr in enumerate(tracks):
        r, g, b = track_color(tr.name, i)
        rows.append(
            '<div style="display:flex;align-items:center;gap:6px;margin:2px 0">'
            f'<span style="width:14px;height:14px;border-radius:3px;background:rgb({r},{g},{b})">'
            f"</span><span>{TRACK_TITLES.get(tr.name, tr.name)}</span></div>"
        )
    return '<div style="font-size:0.85em">' + "".join(rows) + "</div>"


def export_html(
    tracks: list[AttitudeTrack], fps: float = 30.0, max_frames: int = 3000, dark_mode: bool = False
) -> str:
    """A standalone HTML playback of the tracks (opens from a file, no server needed).

    Uses viser's scene serializer on a short-lived server bound to 127.0.0.1 on a free port:
    the scene is drawn once, then one frame per 1/fps seconds of the log (at most
    ``max_frames`` frames evenly spread over the log, played back in real time) sets each
    body's orientation. About 1 MB for 3,000 frames of three bodies.
    """
    if fps <= 0 or not math.isfinite(fps):
        raise InputError(f"fps must be a positive number, got {fps}")
    if max_frames < 2:
        raise InputError(f"max_frames must be at least 2, got {max_frames}")
    t0 = min(tr.t_min for tr in tracks)
    t1 = max(tr.t_max for tr in tracks)
    n_frames = int(min(max_frames, max(2, math.ceil((t1 - t0) * fps) + 1)))
    times = np.linspace(t0, t1, n_frames)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        server.request_share_url = _no_share_url  # type: ignore[method-assign]
        set_initial_camera(server)
        build_world(server.scene)
        bodies = add_bodies(server.scene, tracks)
        serializer = server.get_scene_serializer()
        dt = float(times[1] - times[0])
        for i, t in enumerate(times):
            for tr in tracks:
                q = quaternion_at(tr, float(t))
                if np.all(np.isfinite(q)):
                    bodies[tr.name].attitude.wxyz = q
            if i + 1 < n_frames:
                serializer.insert_sleep(dt)
        return serializer.as_html(dark_mode=dark_mode)
    finally:
        server.stop()


def _no_share_url(verbose: bool = True) -> None:
    """Replaces ViserServer.request_share_url: the share tunnel calls an outside service."""
    return None
