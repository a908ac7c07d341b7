"""How much a world-frame score depends on the cameras drawn: several `bench_world.py` runs that
differ only in `--seed` (each draws one new widened camera per clip), summarised per variant as
the mean and spread over the draws, with the clip that carries most of each draw's lean.

A target scored on one draw of 57 cameras can hinge on one clip: a body seen from far above
whose depth the fit reads the wrong way carries a whole degree of the mean lean
(bench/RESULTS.md 19d, 34). The mean over draws is the better estimate of what a user's cameras
get; every draw's number is printed too, so the spread shows.

    for s in 2020 2021 2022; do
        python bench/bench_world.py --val ../shared/data/mocap/val --variants gravity+contacts,oracle \\
            --seed $s --per-clip --json runs/draws/seed$s.json
    done
    python bench/world_draws.py runs/draws/seed*.json [--json bench/results/world_draws.json]

The runs must agree in everything but the seed (clips, clean or noisy, weights, fit); a run
whose settings differ from the first is refused.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

# What must be equal for two runs to count as draws of one experiment.
SAME_IN_EVERY_DRAW = ("clips", "frames", "clean", "fit", "gravity_weights", "high_view_weights", "focal_scale",
                      "off_centre", "jitter")
# Settings that runs written before they existed lack: read as these.
SETTING_DEFAULTS = {"jitter": 0.0}
# Per-variant numbers summarised (`world_eval.WorldMetrics` field names), with their labels.
METRICS = (("lean_from_vertical_error_deg", "issue lean (°)"), ("torso_lean_error_deg", "strict lean (°)"),
           ("gravity_mpjpe_mm", "gravity-aligned MPJPE (mm)"), ("pmpjpe_mm", "P-MPJPE (mm)"),
           ("up_error_deg", "world up (°)"), ("floor_error_mm", "floor (mm)"),
           ("contact_f1_right", "contact F1 right"), ("contact_f1_left", "contact F1 left"))


def heaviest_clip(per_clip: list[dict]) -> tuple[str, float, float]:
    """The clip carrying most of a run's frame-weighted issue lean: (name, its lean in degrees,
    its share of the mean in degrees)."""
    frames = np.array([c["frames"] for c in per_clip], dtype=np.float64)
    lean = np.array([c["lean_from_vertical_deg"] for c in per_clip], dtype=np.float64)
    share = frames * lean / frames.sum()
    i = int(np.argmax(share))
    return per_clip[i]["clip"], float(lean[i]), float(share[i])


def summarise(runs: list[dict]) -> dict:
    """`bench_world.py` JSON results of one experiment's draws -> {variant: {metric: {"draws",
    "mean", "sd"}, "heaviest": [...]}} over the variants every run has."""
    first = runs[0]
    for run in runs[1:]:
        differ = [k for k in SAME_IN_EVERY_DRAW
                  if run.get(k, SETTING_DEFAULTS.get(k)) != first.get(k, SETTING_DEFAULTS.get(k))]
        if differ:
            raise ValueError(f"runs differ in {', '.join(differ)}, not only in the seed")
    seeds = [run.get("seed") for run in runs]
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"two runs have the same seed: {seeds}")
    variants = [v for v in first["variants"] if all(v in run["variants"] for run in runs)]
    out: dict = {"seeds": seeds, "clean": first.get("clean"), "clips": first.get("clips"),
                 "jitter": first.get("jitter", 0.0), "variants": {}}
    for v in variants:
        entry: dict = {}
        for key, _ in METRICS:
            values = np.array([run["variants"][v][key] for run in runs], dtype=np.float64)
            entry[key] = {"draws": [round(float(x), 4) for x in values], "mean": round(float(values.mean()), 4),
                          "sd": round(float(values.std(ddof=1)), 4) if len(values) > 1 else 0.0}
        if all("per_clip" in run["variants"][v] for run in runs):
            entry["heaviest"] = [dict(zip(("clip", "lean_deg", "share_deg"), heaviest_clip(run["variants"][v]["per_clip"])))
                                 for run in runs]
        out["variants"][v] = entry
    return out


def table(summary: dict) -> str:
    """Markdown: one row per variant and metric, the draws then their mean ± sd."""
    seeds = summary["seeds"]
    lines = ["| variant | metric | " + " | ".join(f"seed {s}" for s in seeds) + " | mean ± sd |",
             "|---|---|" + "---|" * len(seeds) + "---|"]
    for v, entry in summary["variants"].items():
        for key, label in METRICS:
            m = entry[key]
            digits = 3 if key.startswith("contact_f1") else 2  # F1 moves in the third decimal
            lines.append(f"| {v} | {label} | " + " | ".join(f"{x:.{digits}f}" for x in m["draws"])
                         + f" | {m['mean']:.{digits}f} ± {m['sd']:.{digits}f} |")
        if "heaviest" in entry:
            lines.append(f"| {v} | heaviest clip: its lean (its share of the mean) | "
                         + " | ".join(f"{h['clip']} {h['lean_deg']:.1f}° ({h['share_deg']:.2f}°)" for h in entry["heaviest"])
                         + " | |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="bench_world.py --json files, one per seed")
    ap.add_argument("--json", default=None, help="write the summary here too")
    a = ap.parse_args(argv)
    try:
        summary = summarise([json.loads(Path(p).read_text()) for p in a.runs])
    except (OSError, ValueError, KeyError) as e:
        print(f"world_draws: {e}", file=sys.stderr)
        return 2
    print(table(summary))
    if a.json:
        Path(a.json).write_text(json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
