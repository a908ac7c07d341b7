"""`--plots DIR`: PNG plots of a reconstructed motion for judging it without a 3D viewer:
the root's path seen from above, its height over time, the foot-contact timeline and every
joint's rotation speed. matplotlib with the Agg backend (no display needed); the numbers come
from the pure functions below.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from model import quaternion as Q
from model import skeleton as S
from model.atomic import write_bytes_atomic

PLOT_NAMES: tuple[str, ...] = ("trajectory_top.png", "root_height.png", "foot_contacts.png", "rotation_speed.png")


def rotation_speed_deg_s(rotations: np.ndarray, fps: float) -> np.ndarray:
    """Angular speed `(T - 1, J)` degrees per second of local rotations `(T, J, 4)` (w, x, y, z)
    between consecutive frames: the angle of q_t^-1 q_{t+1} times fps (sign-free, so q and -q
    are the same rotation)."""
    q = Q.np_qnormalize(np.asarray(rotations, dtype=np.float64))
    if q.shape[0] < 2:
        return np.zeros((0,) + q.shape[1:-1])
    # |<q_t, q_t+1>| = |w| of the relative rotation = cos(angle / 2).
    dot = np.abs(np.sum(q[:-1] * q[1:], axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0))) * fps


@dataclass(frozen=True)
class PlotData:
    """The series plotted, all per frame: time `(T,)` s, root `(T, 3)` m, contacts `(T, 2)`
    (right, left), speed `(T - 1, R)` deg/s of the rotated joints `speed_joints` `(R,)`."""

    time: np.ndarray
    root: np.ndarray
    contacts: np.ndarray
    speed: np.ndarray
    speed_joints: tuple[int, ...]


def plot_data(motion) -> PlotData:
    """The series of a `model.motion.Motion`."""
    joints = tuple(S.ROTATED_JOINTS)
    speed = rotation_speed_deg_s(np.asarray(motion.rotations)[:, list(joints)], motion.fps)
    return PlotData(time=np.arange(motion.num_frames) / motion.fps, root=np.asarray(motion.root_positions, float),
                    contacts=np.asarray(motion.contacts, float), speed=speed, speed_joints=joints)


def _colour(name: str) -> str:
    from .draw import joint_side

    return {1: "tab:blue", -1: "tab:red", 0: "0.35"}[joint_side(name)]


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def write_plots(motion, folder: str | Path, title: str = "") -> list[Path]:
    """Write the four PLOT_NAMES into `folder` (created if needed), each atomically; returns
    their paths. Needs matplotlib."""
    # A bare Figure renders with Agg on savefig: no pyplot state, no display, and the
    # process's matplotlib backend is left alone.
    from matplotlib.figure import Figure

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    d = plot_data(motion)
    suffix = f" - {title}" if title else ""
    written: list[Path] = []

    def save(fig, name: str) -> None:
        fig.tight_layout()
        target = folder / name
        write_bytes_atomic(target, _png(fig))
        written.append(target)

    fig = Figure(figsize=(6, 6))
    ax = fig.add_subplot()
    ax.plot(d.root[:, 0], d.root[:, 2], color="0.3", lw=1)
    sc = ax.scatter(d.root[:, 0], d.root[:, 2], c=d.time, s=6, cmap="viridis")
    ax.plot(d.root[:1, 0], d.root[:1, 2], "o", color="tab:green", label="start")
    ax.plot(d.root[-1:, 0], d.root[-1:, 2], "s", color="tab:red", label="end")
    fig.colorbar(sc, ax=ax, label="time (s)")
    ax.set_xlabel("x (m)  (performer's left at the start: +x)")
    ax.set_ylabel("z (m)  (facing at the start: +z)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    ax.set_title("root trajectory seen from above" + suffix)
    save(fig, PLOT_NAMES[0])

    fig = Figure(figsize=(8, 3.5))
    ax = fig.add_subplot()
    ax.plot(d.time, d.root[:, 1], color="tab:purple")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("root height y (m)")
    ax.grid(True, alpha=0.3)
    ax.set_title("root height over time" + suffix)
    save(fig, PLOT_NAMES[1])

    fig = Figure(figsize=(8, 3))
    ax = fig.add_subplot()
    for row, (k, colour) in enumerate(((1, "tab:blue"), (0, "tab:red"))):  # rows: left, right foot
        c = d.contacts[:, k]
        ax.fill_between(d.time, row, row + 0.8 * c, step="mid", color=colour, alpha=0.35)
        on = c > 0.5
        ax.fill_between(d.time, row, row + 0.8, where=on, step="mid", color=colour, alpha=0.6, lw=0)
    ax.set_yticks([0.4, 1.4], ["left", "right"])
    ax.set_ylim(-0.1, 2.0)
    ax.set_xlabel("time (s)")
    ax.set_title("foot contact (solid: contact > 0.5; light: probability)" + suffix)
    ax.grid(True, axis="x", alpha=0.3)
    save(fig, PLOT_NAMES[2])

    # A heat map (joint x time) reads better than twelve overlapping curves; the colour scale
    # stops at the 99th percentile so one spike does not wash out the rest.
    fig = Figure(figsize=(9, 4.5))
    ax = fig.add_subplot()
    names = [S.JOINT_NAMES[j] for j in d.speed_joints]
    top = float(np.percentile(d.speed, 99)) if d.speed.size else 1.0
    t_end = d.time[-1] if len(d.time) > 1 else 1.0
    im = ax.imshow(d.speed.T, aspect="auto", origin="lower", cmap="magma", vmin=0.0, vmax=max(top, 1.0),
                   extent=(0.0, t_end, -0.5, len(names) - 0.5), interpolation="nearest")
    ax.set_yticks(range(len(names)), names)
    for label in ax.get_yticklabels():
        label.set_color(_colour(label.get_text()))
    fig.colorbar(im, ax=ax, label="deg/s")
    ax.set_xlabel("time (s)")
    ax.set_title("per-joint local rotation speed" + suffix)
    save(fig, PLOT_NAMES[3])
    return written
