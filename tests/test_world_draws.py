"""bench/world_draws.py: bench_world runs of several camera draws summarised, checked against
numbers worked out by hand."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"


@pytest.fixture(scope="module")
def draws():
    spec = importlib.util.spec_from_file_location("world_draws", BENCH / "world_draws.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["world_draws"] = module
    spec.loader.exec_module(module)
    return module


def _run(seed: int, lean: float, clip_leans: tuple[float, float], clean: bool = True) -> dict:
    metrics = {key: lean + i for i, (key, _) in enumerate(
        (("lean_from_vertical_error_deg", 0), ("torso_lean_error_deg", 0), ("gravity_mpjpe_mm", 0), ("pmpjpe_mm", 0),
         ("up_error_deg", 0), ("floor_error_mm", 0), ("contact_f1_right", 0), ("contact_f1_left", 0)))}
    per_clip = [{"clip": "a", "frames": 30, "lean_from_vertical_deg": clip_leans[0]},
                {"clip": "b", "frames": 10, "lean_from_vertical_deg": clip_leans[1]}]
    return {"clips": 2, "frames": 40, "clean": clean, "fit": "", "gravity_weights": "g.pt", "high_view_weights": None,
            "focal_scale": [0.8, 1.25], "off_centre": [0.35, 0.18], "seed": seed,
            "variants": {"gravity+contacts": {**metrics, "per_clip": per_clip}, "oracle": dict(metrics)}}


def test_mean_and_spread_over_draws_by_hand(draws):
    summary = draws.summarise([_run(1, 4.0, (2.0, 20.0)), _run(2, 5.0, (3.0, 1.0)), _run(3, 3.0, (1.0, 1.0))])
    lean = summary["variants"]["gravity+contacts"]["lean_from_vertical_error_deg"]
    assert lean["draws"] == [4.0, 5.0, 3.0]
    assert lean["mean"] == pytest.approx(4.0)
    assert lean["sd"] == pytest.approx(1.0)  # sample sd of 4, 5, 3
    assert summary["variants"]["oracle"]["floor_error_mm"]["mean"] == pytest.approx(9.0)  # 4 + 5 offsets
    assert summary["variants"]["oracle"]["contact_f1_left"]["draws"] == [11.0, 12.0, 10.0]  # lean + 7
    assert summary["seeds"] == [1, 2, 3]


def test_the_heaviest_clip_is_the_one_carrying_most_frame_weighted_lean(draws):
    summary = draws.summarise([_run(1, 4.0, (2.0, 20.0)), _run(2, 5.0, (3.0, 1.0))])
    heaviest = summary["variants"]["gravity+contacts"]["heaviest"]
    # seed 1: a carries 30 x 2 / 40 = 1.5, b 10 x 20 / 40 = 5.0; seed 2: a 2.25, b 0.25
    assert heaviest[0] == {"clip": "b", "lean_deg": 20.0, "share_deg": pytest.approx(5.0)}
    assert heaviest[1] == {"clip": "a", "lean_deg": 3.0, "share_deg": pytest.approx(2.25)}
    assert "heaviest" not in summary["variants"]["oracle"]  # no per-clip numbers there


def test_the_table_has_every_draw_and_the_mean(draws):
    text = draws.table(draws.summarise([_run(1, 4.0, (2.0, 20.0)), _run(2, 5.0, (3.0, 1.0))]))
    row = next(line for line in text.splitlines() if line.startswith("| gravity+contacts | issue lean"))
    assert row == "| gravity+contacts | issue lean (°) | 4.00 | 5.00 | 4.50 ± 0.71 |"
    assert "b 20.0° (5.00°)" in text


def test_runs_that_differ_in_more_than_the_seed_are_refused(draws):
    with pytest.raises(ValueError, match="clean"):
        draws.summarise([_run(1, 4.0, (1, 1)), _run(2, 4.0, (1, 1), clean=False)])
    with pytest.raises(ValueError, match="same seed"):
        draws.summarise([_run(1, 4.0, (1, 1)), _run(1, 4.0, (1, 1))])


def test_the_command_line_writes_the_summary(draws, tmp_path, capsys):
    paths = []
    for seed, lean in ((1, 4.0), (2, 6.0)):
        p = tmp_path / f"seed{seed}.json"
        p.write_text(json.dumps(_run(seed, lean, (1.0, 1.0))))
        paths.append(str(p))
    out = tmp_path / "summary.json"
    assert draws.main(paths + ["--json", str(out)]) == 0
    assert json.loads(out.read_text())["variants"]["gravity+contacts"]["lean_from_vertical_error_deg"]["mean"] == 5.0
    assert "issue lean" in capsys.readouterr().out
    assert draws.main([str(tmp_path / "missing.json")]) == 2
    assert "missing.json" in capsys.readouterr().err


def test_runs_with_and_without_the_jitter_are_not_pooled(draws):
    """A run with a real detector's jitter (`--jitter`) is another experiment; a run written
    before the setting existed reads as no jitter."""
    old, new = _run(1, 4.0, (2.0, 20.0)), {**_run(2, 5.0, (3.0, 1.0)), "jitter": 0.0}
    assert draws.summarise([old, new])["jitter"] == 0.0
    with pytest.raises(ValueError, match="jitter"):
        draws.summarise([old, {**_run(3, 3.0, (1.0, 1.0)), "jitter": 1.0}])
    assert draws.summarise([{**old, "jitter": 1.0}, {**new, "jitter": 1.0}])["jitter"] == 1.0
