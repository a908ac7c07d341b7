"""How the training labels' foot contacts fall per performer and motion (issue #18's label review).

    python bench/contact_labels.py [--mocap ../shared/data/mocap] [--json bench/results/contact_labels.json]

For every HDM05 clip (train and val) and every CMU subject, at the file's own rate:
- the share of (frame, foot) the label rule calls a contact (`model.mocap.features.foot_contacts`:
  ankle within 20 mm of its ground level and slower than 0.12 m/s over 42 ms);
- the median rise of each ankle above that ground level, mm, and its median speed, m/s;
- the toes' median rise above their own ground level (the same lowest-20 % rule), mm.

Why: a contact head learns what the labels say. Where one performer's planted feet are labelled
in contact and another's are not, the head learns the training performers' version and is
scored against the validation performer's. HDM05 names the motion in each file, so motions in
which both feet stay on the floor by their nature (squats, arm rotations) show such
disagreements directly. The labels are read from the raw files, not the training cache, so this
also checks that the cache holds what the rule says.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
from model import skeleton as S  # noqa: E402
from model.errors import InputError  # noqa: E402
from model.mocap import read_mocap, to_skeleton17, toes  # noqa: E402
from model.mocap.features import foot_contacts, ground_height, lowest_level  # noqa: E402


def group_of(path: Path) -> tuple[str, str, str]:
    """(split, performer, motion): HDM05 files name their motion (`HDM_bk_squat1Reps_013_120`),
    CMU files only their subject and trial, so a CMU subject is one group."""
    split = "val" if "/val/" in path.as_posix() else "train"
    name = path.stem
    m = re.match(r"HDM_(\w\w)_(.+?)_\d+_\d+$", name)
    if m:
        return split, m.group(1), m.group(2)
    return split, path.parent.name, "(all CMU trials)"


def clip_numbers(path: Path) -> dict | None:
    """One file's label share and foot heights and speeds (None when it cannot be read)."""
    try:
        clip = read_mocap(path)
        positions = to_skeleton17(clip)
    except InputError:
        return None
    feet = positions[:, list(S.FEET)]
    rise = feet[..., 1] - ground_height(positions)
    speed = np.linalg.norm(np.gradient(feet, 1.0 / clip.fps, axis=0), axis=-1)
    try:
        toe = toes(clip)[..., 1]
        toe_rise = float(np.median(toe - lowest_level(toe)))
    except InputError:
        toe_rise = float("nan")
    return {"frames": int(positions.shape[0]), "label_share": float(foot_contacts(positions, clip.fps).mean()),
            "ankle_rise_mm": float(np.median(rise)) * 1000.0, "ankle_speed_mps": float(np.median(speed)),
            "toe_rise_mm": toe_rise * 1000.0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mocap", type=Path, default=common.REPO.parent / "shared" / "data" / "mocap")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    files = sorted(p for p in a.mocap.rglob("*") if p.suffix.lower() in (".amc", ".bvh")
                   and ("hdm05" in p.as_posix() or "cmu_asfamc" in p.as_posix()))
    groups: dict[tuple[str, str, str], list[dict]] = defaultdict(list)
    for path in files:
        numbers = clip_numbers(path)
        if numbers is not None:
            groups[group_of(path)].append(numbers)
    rows, out = [], []
    for (split, performer, motion), clips in sorted(groups.items(), key=lambda kv: (kv[0][2], kv[0][0], kv[0][1])):
        frames = np.array([c["frames"] for c in clips], dtype=float)
        mean = lambda key: float(np.average([c[key] for c in clips], weights=frames))  # noqa: E731
        entry = {"split": split, "performer": performer, "motion": motion, "clips": len(clips),
                 "frames": int(frames.sum()), **{k: mean(k) for k in ("label_share", "ankle_rise_mm",
                                                                      "ankle_speed_mps", "toe_rise_mm")}}
        out.append(entry)
        rows.append([motion, split, performer, len(clips), f"{entry['label_share']:.2f}",
                     f"{entry['ankle_rise_mm']:.0f}", f"{entry['ankle_speed_mps']:.2f}", f"{entry['toe_rise_mm']:.0f}"])
    common.print_table(["motion", "split", "performer", "clips", "labelled contact", "ankle rise (mm, median)",
                        "ankle speed (m/s, median)", "toe rise (mm, median)"], rows,
                       title="Foot-contact labels per performer and motion (frame-weighted over clips)")
    common.write_json(a.json, {"machine": common.machine_info(), "groups": out})


if __name__ == "__main__":
    main()
