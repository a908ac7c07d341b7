"""`motionet rig -o check.png`: one image of a rig with the 17 project joints it maps marked and
labelled, front and side views of one frame, so a user sees a wrong mapping at a glance (a
swapped side, a clavicle taken for a shoulder, a decoy). matplotlib with the Agg backend."""

from __future__ import annotations

import io
from pathlib import Path


from model import skeleton as S
from model.atomic import write_bytes_atomic
from model.mocap.rig_mapper import MappedClip

# marker colour per kind of source: a rig joint, a joint-map entry, derived, estimated
COLOURS = {"joint": "tab:red", "map": "tab:purple", "derived": "tab:blue", "estimated": "tab:orange"}


def _kind(how: str) -> str:
    return how.split(":", 1)[0]


def render_rig_check(mapped: MappedClip, frame: int = 0) -> bytes:
    """PNG bytes: the rig's bones (grey) and joints (dots) at `frame`, front (X-Y) and side (Z-Y),
    with the 17 mapped joints coloured by `COLOURS` and named."""
    # A bare Figure renders with Agg on savefig: no pyplot state, no display needed.
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    rig = mapped.rig_positions[frame]  # (J, 3) metres
    p17 = mapped.positions[frame]  # (17, 3)
    fig = Figure(figsize=(12, 8), dpi=100)
    axes = fig.subplots(1, 2, sharey=True, gridspec_kw={"width_ratios": (3, 2)})
    m = mapped.mapping
    for ax, (h, title) in zip(axes, ((0, "front (x right of viewer = performer's left)"), (2, "side (z)"))):
        for j, p in enumerate(mapped.parents):
            if p >= 0:
                ax.plot([rig[p, h], rig[j, h]], [rig[p, 1], rig[j, 1]], color="0.7", lw=1, zorder=1)
        ax.scatter(rig[:, h], rig[:, 1], s=6, color="0.45", zorder=2)
        for j, source in enumerate(m.sources):
            colour = COLOURS[_kind(source.how)]
            ax.scatter([p17[j, h]], [p17[j, 1]], s=40, color=colour, zorder=3, edgecolors="k", linewidths=0.5)
            if h == 2 and ("left" in S.JOINT_NAMES[j] or "right" in S.JOINT_NAMES[j]):
                continue  # sides overlap in the side view: labelled in the front view only
            label = S.JOINT_NAMES[j] + (f" = {source.rig}" if source.rig else "")
            left = "left" in S.JOINT_NAMES[j]
            ax.annotate(label, (p17[j, h], p17[j, 1]), fontsize=7, xytext=(6 if left or h == 2 else -6, 2),
                        textcoords="offset points", ha="left" if left or h == 2 else "right", color=colour)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("metres")
        ax.grid(alpha=0.3)
    handles = [Line2D([], [], marker="o", ls="", color=c, label=k) for k, c in COLOURS.items()]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=8)
    fig.suptitle(f"{mapped.path.name}: frame {frame}, {m.unit}, up {m.up_axis}, stature {m.stature_m:.2f} m"
                 + (f" (character x{m.scale:.2f})" if m.scale != 1.0 else ""), fontsize=10)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return buffer.getvalue()


def write_rig_check(mapped: MappedClip, path: Path, frame: int = 0) -> None:
    write_bytes_atomic(path, render_rig_check(mapped, frame))
