"""Pipeline orchestration pieces: output planning and validation, all-or-nothing export, the
estimation stage's decisions (height, focal, world/camera space, foot IK floor), progress
reporters and the summary content. Expected values are computed by hand in each test."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console
from test_cli_fakes import BONES, FakePredictor, fake_keypoints

import motionet_cli.pipeline as P
import motionet_cli.outputs as O
import motionet_cli.plan as PL
from model import skeleton as S
from model.errors import InputError
from motionet_cli.errors import CliError, PipelineError, report_exception
from motionet_cli.progress import PlainReporter, Reporter, RichReporter, make_reporter
from motionet_cli.summary import summary_rows

# ------------------------------------------------------------------------------ plan_jobs


def test_folder_output_gives_stem_bvh_per_input(tmp_path):
    out = f"{tmp_path}/out/"  # does not exist yet: created at export time
    jobs = PL.plan_jobs([Path("clips/a.mp4"), Path("b.mov")], [out], keypoints_dir=tmp_path / "kp")
    assert [j.outputs for j in jobs] == [(tmp_path / "out" / "a.bvh",), (tmp_path / "out" / "b.bvh",)]
    assert [j.keypoints_dir for j in jobs] == [tmp_path / "kp" / "a", tmp_path / "kp" / "b"]
    assert not (tmp_path / "out").exists()


def test_existing_folder_without_slash_is_a_folder(tmp_path):
    (tmp_path / "out").mkdir()
    (job,) = PL.plan_jobs([Path("x/clip.mp4")], [str(tmp_path / "out"), str(tmp_path / "clip.glb")])
    assert job.outputs == (tmp_path / "out" / "clip.bvh", tmp_path / "clip.glb")
    assert job.keypoints_dir is None


def test_suffix_check_is_case_insensitive(tmp_path):
    (job,) = PL.plan_jobs([Path("a.mp4")], [str(tmp_path / "A.BVH")])
    assert job.outputs == (tmp_path / "A.BVH",)


@pytest.mark.parametrize(
    "inputs, outputs, message",
    [
        (["a.mp4"], ["{t}/a.usd"], "unsupported output format ('.usd')"),
        (["a.mp4"], ["{t}/a"], "unsupported output format (no suffix)"),
        (["a.mp4"], ["{t}/a.bvh", "{t}/a.bvh"], "the same output is given twice"),
        (["a.mp4", "b.mp4"], ["{t}/x.bvh"], "2 inputs need an output folder"),
        (["d1/a.mp4", "d2/a.mov"], ["{t}/"], "two inputs have the same name 'a'"),
        (["{t}/a.bvh"], ["{t}/a.bvh"], "output would overwrite an input"),
        (["a.mp4"], [], "no output given"),
    ],
)
def test_plan_jobs_errors(tmp_path, inputs, outputs, message):
    with pytest.raises(CliError, match=message.replace("(", r"\(").replace(")", r"\)")):
        PL.plan_jobs([Path(i.format(t=tmp_path)) for i in inputs], [o.format(t=tmp_path) for o in outputs])


def test_output_under_a_file_is_refused(tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    with pytest.raises(CliError) as e:
        PL.plan_jobs([Path("a.mp4")], [f"{blocker}/sub/"])
    assert str(blocker) in str(e.value)


def test_save_keypoints_folder_must_be_new_or_empty(tmp_path):
    (tmp_path / "kp").mkdir()
    PL.plan_jobs([Path("a.mp4")], [str(tmp_path / "a.bvh")], keypoints_dir=tmp_path / "kp")  # empty: fine
    (tmp_path / "kp" / "x_000000000000_keypoints.json").write_text("{}")
    with pytest.raises(CliError, match="not empty"):
        PL.plan_jobs([Path("a.mp4")], [str(tmp_path / "a.bvh")], keypoints_dir=tmp_path / "kp")


def test_parse_image_size():
    assert PL.parse_image_size("1920x1080") == (1920, 1080)
    assert PL.parse_image_size("640X480") == (640, 480)
    for bad in ("1920", "axb", "0x10", "1920x1080x3"):
        with pytest.raises(CliError):
            PL.parse_image_size(bad)


def test_check_video_and_keypoints_dir(tmp_path):
    with pytest.raises(CliError, match="no such file"):
        PL.check_video(tmp_path / "none.mp4")
    with pytest.raises(CliError, match="folder"):
        PL.check_video(tmp_path)
    with pytest.raises(CliError, match="no such folder"):
        PL.check_keypoints_dir(tmp_path / "none")
    (tmp_path / "f.json").write_text("{}")
    with pytest.raises(CliError, match="not a folder"):
        PL.check_keypoints_dir(tmp_path / "f.json")


# ---------------------------------------------------------------------------- resolution


def test_default_focal_is_the_image_diagonal():
    # 640 x 480: diagonal sqrt(640^2 + 480^2) = 800 exactly.
    assert P.resolve_focal(None, (640, 480)) == (800.0, "default")
    assert P.resolve_focal(1234.5, (640, 480)) == (1234.5, "given")


def test_a_focal_length_recorded_in_the_file_comes_after_the_users_and_before_the_diagonal():
    from detectors.video_metadata import RecordedCamera

    phone = RecordedCamera(make="Apple", model="iPhone 16", focal_35mm=26.0)
    assert P.resolve_focal(None, (1080, 1920), recorded=phone) == (pytest.approx(26.0 / 36.0 * 1920), "recorded")
    assert P.resolve_focal(None, (1080, 1920), 50.0, phone) == (pytest.approx(50.0 / 36.0 * 1920), "given")
    assert P.resolve_focal(900.0, (1080, 1920), None, phone) == (900.0, "given")
    assert P.resolve_focal(None, (640, 480), recorded=RecordedCamera(model="iPhone 16")) == (800.0, "default")


class SceneFocalPredictor(FakePredictor):
    """Sets `last_focal_px` / `last_scene_focal` as `Predictor.predict` does when the scene's
    walls give `wall_focal_px` (None: they give none) and it may use them."""

    def __init__(self, wall_focal_px):
        super().__init__()
        self.wall_focal_px = wall_focal_px

    def predict(self, kp, focal_px=None, height_m=1.75, progress=None, estimate_up=True, camera_tilt=None,
                scene_lines=None, pitch_from_lines=False, focal_from_scene=False):
        from model.scene_focal import SceneFocal

        motion = super().predict(kp, focal_px=focal_px, height_m=height_m, progress=progress,
                                 pitch_from_lines=pitch_from_lines, focal_from_scene=focal_from_scene)
        found = self.wall_focal_px is not None and not pitch_from_lines
        self.last_scene_focal = None if pitch_from_lines else SceneFocal(
            ratio=self.wall_focal_px / focal_px if found else None, focal_read_px=focal_px,
            up=np.array([0.0, 1.0, 0.0]), lines=30, frames_used=6, frames_read=8, log_error=0.01, spread=0.004)
        self.last_focal_px = self.wall_focal_px if found and focal_from_scene else focal_px
        return motion


@pytest.mark.parametrize("wall_focal_px", [None, 505.0])
def test_the_scenes_walls_still_replace_a_recorded_focal_length(wall_focal_px):
    """A recorded focal length is the lens's, not the frame's (bench/RESULTS.md 31): it replaces
    the diagonal, but the scene's walls come first, and without them the vertical edges only
    bound the pitch (`MotionReport.focal_known` False)."""
    from detectors.video_metadata import RecordedCamera

    kp = fake_keypoints(20)  # 640 x 480
    predictor = SceneFocalPredictor(wall_focal_px)
    recorded = RecordedCamera(make="Apple", model="iPhone 16", focal_35mm=26.0)
    _, report, _, _ = P.estimate_motion(kp, predictor, P.PipelineOptions(foot_ik=False), Reporter(), recorded=recorded)
    call = predictor.calls[-1]
    assert call["focal_px"] == pytest.approx(26.0 / 36.0 * 640) and not call["pitch_from_lines"]
    if wall_focal_px is None:
        assert report.focal == (pytest.approx(26.0 / 36.0 * 640), "recorded") and report.focal_35mm == 26.0
        assert not report.focal_known and not report.focal_is_default
        assert dict(summary_rows(_result(report=report)))["focal length"] == \
            "462 px (recorded in the file: 26 mm equivalent, Apple iPhone 16)"
    else:
        assert report.focal == (505.0, "scene") and report.focal_35mm is None and report.focal_known
        assert dict(summary_rows(_result(report=report)))["focal length"] == \
            "505 px (from the scene's horizontal edges, ±1%; --no-focal-from-scene for the one recorded in the file)"
    assert report.recorded_camera == recorded


class MirroringPredictor(FakePredictor):
    """Says it read frames 30-90 and 120-135 (MODEL_FPS) as their upright depth mirror."""

    def predict(self, kp, **kwargs):
        self.last_depth_mirror = [(30, 90), (120, 135)]
        return super().predict(kp, **kwargs)


def test_the_runs_read_as_their_depth_mirror_reach_the_report_and_summary():
    """`Predictor.last_depth_mirror` (frames at the model's 30 fps) becomes seconds in the
    report, and the summary says how much of the clip was read that way and why; a predictor
    that read none (or does not say) adds no line."""
    kp = fake_keypoints(150)
    _, report, _, _ = P.estimate_motion(kp, MirroringPredictor(), P.PipelineOptions(foot_ik=False), Reporter())
    assert report.depth_mirror_s == ((1.0, 3.0), (4.0, 4.5))
    rows = dict(summary_rows(_result(report=report)))
    assert rows["depth reading"] == ("2.5 s (1.0–3.0 s, 4.0–4.5 s) read as the upright mirror of the fit's reading: "
                                     "seen from far above, the 2D fits both")
    _, plain, _, _ = P.estimate_motion(kp, FakePredictor(), P.PipelineOptions(foot_ik=False), Reporter())
    assert plain.depth_mirror_s == () and "depth reading" not in dict(summary_rows(_result(report=plain)))


def test_default_height():
    from model.inference import DEFAULT_HEIGHT_M

    assert P.resolve_height(None) == (DEFAULT_HEIGHT_M, True)
    assert P.resolve_height(1.6) == (1.6, False)


# ------------------------------------------------------------------------------ estimation


class FixedHeightPredictor(FakePredictor):
    """A predictor that ignores the requested height (always 1.50 m): the pipeline must rescale."""

    def predict(self, kp, focal_px=None, height_m=1.75, progress=None, estimate_up=True, camera_tilt=None,
                scene_lines=None, pitch_from_lines=False, focal_from_scene=False):
        return super().predict(kp, focal_px=focal_px, height_m=1.5, progress=progress)


def test_rescales_when_the_predictor_misses_the_height():
    kp = fake_keypoints(20)
    opts = P.PipelineOptions(height_m=1.8, camera_space=True, foot_ik=False)
    raw = FixedHeightPredictor().predict(kp)
    motion, report, _, _ = P.estimate_motion(kp, FixedHeightPredictor(), opts, Reporter())
    assert report.rescaled and not report.height_is_default
    assert S.stature(motion.bones) == pytest.approx(1.8, rel=1e-9)
    # scale about the camera origin: root positions grow by 1.8 / 1.5
    np.testing.assert_allclose(motion.root_positions, raw.root_positions * 1.2, rtol=1e-9)


def test_camera_space_keeps_the_predictor_output():
    kp = fake_keypoints(15)
    pred = FakePredictor()
    motion, report, _, _ = P.estimate_motion(kp, pred, P.PipelineOptions(camera_space=True, foot_ik=False), Reporter())
    expected = FakePredictor().predict(kp, height_m=pred.calls[0]["height_m"])
    assert not report.rescaled and not report.world_aligned
    np.testing.assert_array_equal(motion.root_positions, expected.root_positions)
    np.testing.assert_array_equal(motion.rotations, expected.rotations)


def test_foot_ik_gets_the_floor_only_in_world_space(monkeypatch):
    import importlib

    FI = importlib.import_module("model.postprocess.feet")  # where the pipeline's foot IK is called
    seen = []
    real = FI.foot_ik

    def spy(motion, **kw):
        seen.append(kw.get("ground_y"))
        return real(motion, **kw)

    monkeypatch.setattr(FI, "foot_ik", spy)
    kp = fake_keypoints(30)
    for camera_space in (False, True):
        P.estimate_motion(kp, FakePredictor(), P.PipelineOptions(height_m=1.7, camera_space=camera_space), Reporter())
    # World space: the standing ankle centre is 3.9 % of stature above the floor.
    assert seen[0] == pytest.approx(0.039 * 1.7, rel=1e-9)
    assert seen[1] is None


def test_world_space_stands_on_the_floor():
    kp = fake_keypoints(30)
    motion, report, _, _ = P.estimate_motion(kp, FakePredictor(), P.PipelineOptions(foot_ik=False), Reporter())
    assert report.world_aligned and report.world_alignment is not None
    ankles = motion.positions()[:, list(S.FEET), 1]
    # The lowest ankle sits near the standing ankle height above y = 0 (not 4 m in front of a camera).
    assert abs(np.percentile(ankles.min(axis=1), 10) - 0.039 * 1.75) < 0.05


class TiltedGravityPredictor(FakePredictor):
    """A FakePredictor whose gravity estimate (`last_gravity`) is tilted by the next of `tilts_deg`
    about the camera's X axis on each call: one estimate per person lifted."""

    def __init__(self, tilts_deg):
        super().__init__()
        self.tilts = list(tilts_deg)
        self.last_gravity = None

    def predict(self, kp, focal_px=None, height_m=1.75, progress=None, estimate_up=True, camera_tilt=None,
                scene_lines=None, pitch_from_lines=False, focal_from_scene=False):
        from model.gravity import GravityEstimate

        tilt = np.deg2rad(self.tilts[len(self.calls)])
        self.last_gravity = GravityEstimate.from_up(np.array([0.0, np.cos(tilt), np.sin(tilt)]), spread_deg=1.0)
        return super().predict(kp, focal_px=focal_px, height_m=height_m, progress=progress)


def test_people_share_the_pooled_gravity_and_each_gets_contacts_and_foot_ik():
    """--person all: each person's own gravity estimate goes into world up (pooled, weighted by
    frames: 30 frames at 0 degrees and 10 at 8 degrees give 2 degrees), and each person goes
    through the single-person post-processing (motion contacts, foot IK)."""
    kps = [fake_keypoints(30), fake_keypoints(10)]
    placed = P.estimate_motions(kps, TiltedGravityPredictor([0.0, 8.0]), P.PipelineOptions(), Reporter())
    assert len(placed) == 2
    for motion, report, _, _ in placed:
        align = report.world_alignment
        assert align.ground_method == "gravity"
        up = np.asarray(align.gravity.up)
        assert np.degrees(np.arctan2(up[2], up[1])) == pytest.approx(2.0, abs=0.05)
        assert report.contact_report is not None and report.foot_ik_report is not None
    # one person: exactly what the network's estimate says, not pooled
    (_, alone, _, _), = P.estimate_motions(kps[1:], TiltedGravityPredictor([8.0]), P.PipelineOptions(), Reporter())
    up = np.asarray(alone.world_alignment.gravity.up)
    assert np.degrees(np.arctan2(up[2], up[1])) == pytest.approx(8.0, abs=1e-9)
    assert alone.world_alignment.gravity.spread_deg == 1.0
    # --camera-pitch: the given pitch holds for the camera everyone shares, over the pooled
    # estimates (2 degrees), and the pooled roll (0) is kept.
    from model.camera_tilt import CameraTilt

    given = P.estimate_motions(kps, TiltedGravityPredictor([0.0, 8.0]),
                               P.PipelineOptions(camera_tilt=CameraTilt(pitch_deg=30.0)), Reporter())
    for _, report, _, _ in given:
        gravity = report.world_alignment.gravity
        assert (gravity.pitch_deg, gravity.roll_deg) == pytest.approx((30.0, 0.0), abs=1e-9)
        assert gravity.given == ("pitch",)
        np.testing.assert_allclose(report.world_alignment.ground_normal, [0.0, np.cos(np.pi / 6), 0.5], atol=1e-9)


class OnABoxPredictor(FakePredictor):
    """A FakePredictor whose first person stands `box_m` higher than the others (camera +Y up)."""

    def __init__(self, box_m: float):
        super().__init__()
        self.box_m = box_m

    def predict(self, kp, **kw):
        m = super().predict(kp, **kw)
        if len(self.calls) == 1:
            m = m.with_(root_positions=m.root_positions + [0.0, self.box_m, 0.0])
        return m


def test_someone_on_a_box_keeps_their_feet_on_it():
    """--person all with the first person 0.8 m up (the Sports2D man on his shed): the shared floor
    is the second person's, the first stands on their own floor 0.8 m above it, their contact
    ankles stay there through foot IK (as without the box), and the report, summary and NPZ
    notes say so. Before, foot IK pulled the Sports2D man 2.2 m toward the shared floor."""
    kps = [fake_keypoints(30), fake_keypoints(30)]
    (box, box_report, _, _), (floor, floor_report, _, _) = P.estimate_motions(kps, OnABoxPredictor(0.8),
                                                                             P.PipelineOptions(), Reporter())
    assert box_report.own_floor_m == pytest.approx(0.8, abs=0.02) and floor_report.own_floor_m == 0.0
    ((alone, _, _, _),) = P.estimate_motions(kps[1:], FakePredictor(), P.PipelineOptions(), Reporter())
    feet = list(S.FEET)
    lift = box.positions()[:, feet, 1] - alone.positions()[:, feet, 1]
    np.testing.assert_allclose(lift, box_report.own_floor_m, atol=0.01)
    assert box_report.world_notes()["own_floor_m"] == pytest.approx(box_report.own_floor_m, abs=1e-3)
    assert "own_floor_m" not in floor_report.world_notes()
    rows = dict(summary_rows(_result(report=box_report)))
    assert rows["own floor"].startswith(f"{box_report.own_floor_m:+.2f} m from the shared floor")
    assert "own floor" not in dict(summary_rows(_result(report=floor_report)))


def test_summary_and_notes_name_the_other_floor_levels():
    """The stretches at another level (`postprocess.floor_levels`) get a summary line and a JSON
    note in seconds; a clip on one floor gets neither."""
    from dataclasses import replace

    report = replace(_result().report, floor_levels_s=((6.0, 7.667, -2.03),))
    rows = dict(summary_rows(_result(report=report)))
    assert rows["floor levels"] == ("-2.03 m from 6.0 to 7.7 s: the feet stood at another level there (stepped or "
                                    "jumped down or up); --floor-levels holds contacts there on it")
    held = dict(summary_rows(_result(report=replace(report, floor_levels_held=True))))
    assert held["floor levels"].endswith("(stepped or jumped down or up); contacts there are held on it")
    assert report.world_notes()["floor_levels"] == [[6.0, 7.667, -2.03]]
    assert "floor levels" not in dict(summary_rows(_result()))
    assert "floor_levels" not in _result().report.world_notes()


class SteppingDownPredictor(FakePredictor):
    """A FakePredictor whose person drops `drop_m` (camera -Y) from frame `at` on, seen by a
    level camera (its gravity estimate is camera +Y, so the floor is not fitted through both
    levels)."""

    def __init__(self, drop_m: float, at: int):
        super().__init__()
        self.drop_m, self.at = drop_m, at

    def predict(self, kp, **kw):
        from model.gravity import GravityEstimate

        self.last_gravity = GravityEstimate.from_up(np.array([0.0, 1.0, 0.0]))
        m = super().predict(kp, **kw)
        root = np.array(m.root_positions)
        root[self.at:, 1] -= self.drop_m
        return m.with_(root_positions=root)


def test_a_step_down_is_reported_and_held_with_floor_levels():
    """A person who steps 0.8 m down two thirds of the way in (so the one floor is the upper
    level's, where most contacts are): the level is found and reported either way; with
    --floor-levels (PipelineOptions.floor_levels) the contacts after the step stay 0.8 m down,
    without it foot IK lifts them toward the one floor."""
    kp = fake_keypoints(90)
    feet = list(S.FEET)
    ankle_h = 0.039 * 1.75
    out = {}
    for hold in (False, True):
        motion, report, _, _ = P.estimate_motion(kp, SteppingDownPredictor(0.8, 60),
                                                 P.PipelineOptions(floor_levels=hold), Reporter())
        assert len(report.floor_levels_s) == 1 and report.floor_levels_held is hold
        start_s, end_s, height = report.floor_levels_s[0]
        assert height == pytest.approx(-0.8, abs=0.02) and 1.7 <= start_s <= 2.0 and end_s == pytest.approx(3.0)
        contact = np.asarray(motion.contacts[66:]) > 0.5
        out[hold] = np.median(motion.positions()[66:, feet, 1][contact])
    assert out[True] == pytest.approx(ankle_h - 0.8, abs=0.02)
    assert out[False] > ankle_h - 0.4


def test_floor_levels_option_is_refused_in_camera_space():
    from motionet_cli.commands import Units, pipeline_options
    from motionet_cli.errors import CliError

    assert pipeline_options(None, None, Units.cm, True, False, floor_levels=True).floor_levels is True
    with pytest.raises(CliError, match="--floor-levels .* --camera-space"):
        pipeline_options(None, None, Units.cm, True, True, floor_levels=True)


def test_nan_motion_is_a_pipeline_error():
    class NanPredictor(FakePredictor):
        def predict(self, kp, **kw):
            m = super().predict(kp, **kw)
            root = m.root_positions.copy()
            root[3, 0] = np.nan
            return m.with_(root_positions=root)

    with pytest.raises(PipelineError, match="NaN"):
        P.estimate_motion(fake_keypoints(10), NanPredictor(), P.PipelineOptions(camera_space=True, foot_ik=False), Reporter())


# -------------------------------------------------------------------------------- export


def _motion(T=6):
    return FakePredictor().predict(fake_keypoints(T))


def test_write_outputs_moves_sidecars_and_overwrites(tmp_path):
    (tmp_path / "a.bvh").write_text("old")
    written = O.write_outputs(_motion(), [tmp_path / "a.bvh", tmp_path / "a.npz"], "cm")
    assert written == (tmp_path / "a.bvh", tmp_path / "a.npz", tmp_path / "a.json")
    assert (tmp_path / "a.bvh").read_text().startswith("HIERARCHY")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bvh", "a.json", "a.npz"]


def test_the_npz_json_names_the_network_beside_the_world_frame(tmp_path):
    """A clip the high-view network lifted says so in the NPZ's JSON, next to the gravity
    estimate that chose it; the default network adds nothing."""
    import json

    from model.postprocess.world import WorldAlignment

    align = WorldAlignment.identity()
    O.write_outputs(_motion(), [tmp_path / "high.npz"], "cm", world_alignment=align,
                    world_notes={"network": "high-view"})
    O.write_outputs(_motion(), [tmp_path / "plain.npz"], "cm", world_alignment=align)
    assert json.loads((tmp_path / "high.json").read_text())["world"]["network"] == "high-view"
    assert "network" not in json.loads((tmp_path / "plain.json").read_text())["world"]


def test_the_npz_json_gives_the_lens_distortion_the_scene_showed(tmp_path):
    """Where a scene was read, the NPZ's JSON gives the radial distortion its edges showed
    ("lens_k1", 0 when none was clear); without a scene nothing is added."""
    import json

    from model.postprocess.world import WorldAlignment

    align = WorldAlignment.identity()
    O.write_outputs(_motion(), [tmp_path / "bent.npz"], "cm", world_alignment=align, world_notes={"lens_k1": -0.095})
    O.write_outputs(_motion(), [tmp_path / "straight.npz"], "cm", world_alignment=align, world_notes={"lens_k1": 0.0})
    O.write_outputs(_motion(), [tmp_path / "none.npz"], "cm", world_alignment=align)
    assert json.loads((tmp_path / "bent.json").read_text())["world"]["lens_k1"] == -0.095
    assert json.loads((tmp_path / "straight.json").read_text())["world"]["lens_k1"] == 0.0
    assert "lens_k1" not in json.loads((tmp_path / "none.json").read_text())["world"]


def test_the_report_says_what_the_npz_keeps_beside_the_world_frame():
    """`MotionReport.world_notes`: the network and focal length always; the lens only where a
    scene was read; the depth-mirror runs and the camera the file names only where there are
    any, rounded as the JSON keeps them."""
    from dataclasses import replace

    from detectors.video_metadata import RecordedCamera
    from model.lens_distortion import LensDistortion

    report = _result().report
    assert report.world_notes() == {"focal_px": 800.0, "focal_from": "default"}
    phone = RecordedCamera(make="Apple", model="iPhone 16", lens_model="iPhone 16 back camera 5.96mm f/1.6",
                           focal_35mm=26.0)
    full = replace(report, network="high-view", focal_px=462.2222, focal_is_default=False, focal_recorded=True,
                   focal_35mm=26.0, recorded_camera=phone, scene_lens=LensDistortion(k1=-0.09512, chains=3),
                   depth_mirror_s=((1.0, 3.0333333),))
    assert full.world_notes() == {
        "network": "high-view", "focal_px": 462.22, "focal_from": "recorded", "lens_k1": -0.0951,
        "depth_mirror_s": [[1.0, 3.033]],
        "camera": {"make": "Apple", "model": "iPhone 16", "lens": "iPhone 16 back camera 5.96mm f/1.6", "focal_35mm": 26.0},
    }
    assert replace(report, recorded_camera=RecordedCamera()).world_notes() == report.world_notes()
    assert replace(report, recorded_camera=RecordedCamera(model="Pixel 9")).world_notes()["camera"] == {"model": "Pixel 9"}


def test_write_outputs_is_all_or_nothing(tmp_path, monkeypatch):
    import motionet_cli.export as export

    real = export.export_motion

    def fail_on_glb(motion, path, units="cm", **kwargs):
        if Path(path).suffix == ".glb":
            raise OSError("disk full")
        return real(motion, path, units=units, **kwargs)

    monkeypatch.setattr(export, "export_motion", fail_on_glb)
    with pytest.raises(OSError, match="disk full"):
        O.write_outputs(_motion(), [tmp_path / "a.bvh", tmp_path / "a.npz", tmp_path / "a.glb"], "cm")
    assert list(tmp_path.iterdir()) == []


def test_write_outputs_with_keypoints(tmp_path):
    from detectors.openpose_json import write_openpose_dir

    kp = fake_keypoints(5)
    written = O.write_outputs(_motion(5), [tmp_path / "a.bvh"], "m", kp, tmp_path / "kp", "clip")
    assert written == (tmp_path / "a.bvh",)
    names = sorted(p.name for p in (tmp_path / "kp").iterdir())
    assert names == [f"clip_{i:012d}_keypoints.json" for i in range(5)]
    # Same files as the writer makes on its own.
    write_openpose_dir(kp, tmp_path / "direct", stem="clip")
    for name in names:
        assert (tmp_path / "kp" / name).read_text() == (tmp_path / "direct" / name).read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bvh", "direct", "kp"]


# ------------------------------------------------------------------------------ progress


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_plain_reporter_lines():
    out, clock = io.StringIO(), Clock()
    rep = PlainReporter(out, clock)
    with rep.stage("detecting a.mp4", total=100) as update:
        for n in range(1, 101):
            clock.t = 0.2 * n  # 5 frames/s, 20 s in all
            update(n, 100)
    lines = out.getvalue().splitlines()
    # start, one line per 10 s (at 10 s and 20 s), end with the hand-computed rate
    assert lines == [
        "detecting a.mp4: 100 frames ...",
        "detecting a.mp4: 50/100 frames (50%)",
        "detecting a.mp4: 100/100 frames (100%)",
        "detecting a.mp4: done, 100 frames in 20.0 s, 5.0 frames/s",
    ]


def test_make_reporter_choice():
    assert type(make_reporter(True, io.StringIO())) is Reporter
    assert isinstance(make_reporter(False, io.StringIO()), PlainReporter)


def test_rich_reporter_on_a_terminal():
    buf = io.StringIO()
    rep = RichReporter(Console(file=buf, force_terminal=True, width=120, color_system=None))
    with rep.stage("network", total=10) as update:
        update(4, 10)  # the container announced 10 frames, 4 decoded
    text = buf.getvalue()
    assert "0/10" in text  # the live bar
    assert "✓ network" in text and "4/4" in text.rsplit("\r", 1)[-1]  # the kept line: done, 4 of 4


def test_quiet_reporter_accepts_progress(capsys):
    with Reporter().stage("x", total=3) as update:
        update(1, 3)
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""  # --quiet: no output at all


# ------------------------------------------------------------------------------- summary


def _result(**changes):
    report = P.MotionReport(height_m=1.75, height_is_default=True, focal_px=800.0, focal_is_default=True,
                            rescaled=False, world_aligned=True, foot_ik=False)
    base = dict(
        input=Path("clip.mp4"), kind="video", source="fake", frames=120, input_fps=30.0, output_fps=30.0,
        image_size=(640, 480), person=None, frames_missing=30, report=report,
        timings=P.StageTimings(keypoints_s=8.0, network_s=1.0, postprocess_s=0.5, export_s=0.5),
        outputs=(Path("clip.bvh"), Path("clip.glb")),
    )
    base.update(changes)
    return P.PipelineResult(**base)


def test_summary_rows():
    rows = dict(summary_rows(_result()))
    assert rows["frames"] == "120 (4.00 s)"  # 120 frames / 30 fps
    assert rows["frames without the person"].startswith("30 (25%)")
    assert "default" in rows["skeleton height"] and "1.75 m" in rows["skeleton height"]
    assert rows["total"] == "10.0 s (12.0 frames/s end to end)"  # 120 frames / 10 s
    assert rows["foot IK"].startswith("off")
    outputs = [v for k, v in summary_rows(_result()) if k in ("output", "")]
    assert outputs == ["[bold]clip.bvh[/]", "[bold]clip.glb[/]"]


def test_summary_says_where_world_up_came_from():
    """The new lines: which evidence set world up, the estimated camera pitch and roll, how far
    the contact floor was from gravity, and how many contacts the motion added."""
    from dataclasses import replace

    from model.gravity import GravityEstimate
    from model.postprocess.contacts import ContactReport
    from model.postprocess.world import WorldAlignment

    up = np.array([0.0, np.cos(np.deg2rad(35.0)), np.sin(np.deg2rad(35.0))])
    align = replace(WorldAlignment.identity(), ground_method="gravity", gravity=GravityEstimate.from_up(up))
    report = replace(_result().report, world_alignment=align, contact_report=ContactReport(40, 25))
    rows = dict(summary_rows(_result(report=report)))
    assert rows["space"] == "world, floor at y = 0 (up from the estimated gravity, level from the lowest ankle (no contacts))"
    still = replace(align, level_from="still ankles")
    rows_still = dict(summary_rows(_result(report=replace(report, world_alignment=still))))
    assert rows_still["space"].endswith("level from where a still foot stands (no contacts))")
    assert rows["camera"] == ("pitch +35.0° (+ looks down; estimated), roll +0.0° (estimated); "
                             "pass --camera-pitch / --camera-roll if known")
    assert rows["foot contacts"].startswith("40 (frame, foot) from the network, 25 added")
    align = replace(align, contact_frames_used=12, floor_gravity_angle_deg=3.25)
    rows = dict(summary_rows(_result(report=replace(report, world_alignment=align))))
    assert rows["space"].endswith("(up from the estimated gravity, level from the foot contacts)")
    assert rows["camera"].endswith("; floor plane 3.2° from it; pass --camera-pitch / --camera-roll if known")
    align = replace(WorldAlignment.identity(), ground_method="camera_up")
    rows = dict(summary_rows(_result(report=replace(report, world_alignment=align))))
    assert "no gravity estimate" in rows["space"] and "camera" not in rows
    assert "feet on the floor" not in rows  # no planted report: nothing said
    assert "network" not in rows  # the default network goes unsaid
    rows = dict(summary_rows(_result(report=replace(report, network="high-view"))))
    assert rows["network"] == "the high-view network (camera estimated to look down more than 30°)"
    # --camera-pitch / --camera-roll: the summary names what was given and what estimated.
    from model.camera_tilt import CameraTilt
    from model.gravity import with_known_tilt

    for tilt, sources, how in ((CameraTilt(35.0, 0.0), ("given", "given"), "up from the given camera tilt"),
                               (CameraTilt(pitch_deg=35.0), ("given", "estimated"),
                                "up from the given camera pitch and the estimate"),
                               (CameraTilt(roll_deg=0.0), ("estimated", "given"),
                                "up from the given camera roll and the estimate")):
        given = replace(WorldAlignment.identity(), ground_method="gravity",
                        gravity=with_known_tilt(GravityEstimate.from_up(up), tilt))
        rows = dict(summary_rows(_result(report=replace(report, world_alignment=given, network="high-view"))))
        hint = {2: "", 1: f"; pass --camera-{'roll' if 'pitch' in tilt.given else 'pitch'} if known"}[len(tilt.given)]
        assert rows["camera"] == f"pitch +35.0° (+ looks down; {sources[0]}), roll +0.0° ({sources[1]})" + hint
        assert rows["space"].startswith(f"world, floor at y = 0 ({how}, ")
        expected = "given" if "pitch" in tilt.given else "estimated"
        assert rows["network"] == f"the high-view network (camera {expected} to look down more than 30°)"
    # The scene's vertical edges: the roll theirs, the pitch bounded; a line on what they found.
    from model.gravity import with_scene_vertical
    from model.scene_lines import SceneVertical

    found = SceneVertical(up=np.array([0.0, 1.0, 0.0]), pitch_deg=0.0, roll_deg=0.0, edges=40, frames_used=7,
                          frames_read=8, spread_deg=0.3)
    edged = replace(WorldAlignment.identity(), ground_method="gravity",
                    gravity=with_scene_vertical(GravityEstimate.from_up(up), found, focal_known=False))
    rows = dict(summary_rows(_result(report=replace(report, world_alignment=edged, scene_vertical=found))))
    assert rows["camera"] == ("pitch +0.5° (+ looks down; bounded by the scene's edges), roll +0.0° (from the "
                              "scene's edges); pass --camera-pitch if known")
    assert rows["space"].startswith("world, floor at y = 0 (up from the estimated gravity and the scene's vertical edges, ")
    assert rows["scene edges"] == "40 vertical edges in 7 of 8 frames (agreeing within 0.3°)"
    unused = SceneVertical(None, frames_read=8, why_not="too few vertical edges")
    rows = dict(summary_rows(_result(report=replace(report, scene_vertical=unused))))
    assert rows["scene edges"] == "not used: too few vertical edges"


def test_summary_and_json_say_how_much_the_keypoints_shook():
    """The `keypoint jitter` line (`detector_jitter.clip_jitter`): the clip's figure beside the
    training 2D's and the real clips', whether the inputs were smoothed, a warning for a clip
    that shakes twice as much as the shakier real one; and the JSON's copy."""
    from dataclasses import replace

    base = _result().report
    assert "keypoint jitter" not in dict(summary_rows(_result()))  # not measured: no line
    assert "keypoint_jitter" not in base.world_notes()
    smoothed = replace(base, keypoint_jitter=0.0078, keypoint_window=7)
    assert dict(summary_rows(_result(report=smoothed)))["keypoint jitter"] == (
        "7.8‰ of body height a frame (training 2D 3.6‰, real detectors on the shared clips 6.3–8.8‰); "
        "smoothed over 7 frames before the network")
    assert smoothed.world_notes()["keypoint_jitter"] == {"median": 0.0078, "smoothed_frames": 7}
    shaky = dict(summary_rows(_result(report=replace(base, keypoint_jitter=0.02, keypoint_window=0))))
    assert shaky["keypoint jitter"].startswith("20.0‰ of body height a frame")
    assert "; not smoothed (--no-smooth-keypoints)" in shaky["keypoint jitter"] and "very shaky" in shaky["keypoint jitter"]
    # Only keypoints that do not shake at all are left unsmoothed by default (SMOOTH_ABOVE 0).
    steady = dict(summary_rows(_result(report=replace(base, keypoint_jitter=0.0, keypoint_window=0))))
    assert steady["keypoint jitter"].endswith("; steady enough, not smoothed")
    off = dict(summary_rows(_result(report=replace(base, keypoint_jitter=0.003, keypoint_window=0))))
    assert off["keypoint jitter"].endswith("; not smoothed (--no-smooth-keypoints)")


def test_summary_labels_leave_an_80_column_terminal_to_the_values():
    """The label column is as wide as its longest label, so every label is short (where a value
    came from is said in the value): a summary with the optional rows printed at 80 columns (a
    plain terminal, a CI log) gives the values at least 50 of them."""
    import re
    from dataclasses import replace

    from rich.console import Console

    from model.gravity import GravityEstimate, with_scene_vertical
    from model.lens_distortion import LensDistortion
    from model.postprocess.contacts import ContactReport
    from model.postprocess.sunk_feet import SunkFeetReport
    from model.postprocess.world import WorldAlignment
    from model.scene_focal import SceneFocal
    from model.scene_lines import SceneVertical
    from motionet_cli.summary import MAX_LABEL_CHARS, render_summary

    up = np.array([0.0, np.cos(np.deg2rad(35.0)), np.sin(np.deg2rad(35.0))])
    found = SceneVertical(up=np.array([0.0, 1.0, 0.0]), pitch_deg=0.0, roll_deg=0.0, edges=40, frames_used=7,
                          frames_read=8, spread_deg=0.3)
    align = replace(WorldAlignment.identity(), ground_method="gravity", contact_frames_used=12,
                    floor_gravity_angle_deg=3.0,
                    gravity=with_scene_vertical(GravityEstimate.from_up(up), found, focal_known=False))
    report = replace(_result().report, world_alignment=align, contact_report=ContactReport(40, 25), network="high-view",
                     scene_vertical=found, scene_lens=LensDistortion(k1=-0.095, chains=14, cost_share=0.2),
                     scene_focal=SceneFocal(None, 800.0, frames_read=8, why_not="no two wall directions at right angles"),
                     depth_mirror_s=((1.0, 3.0),), foot_ik=True,
                     sunk_feet_report=SunkFeetReport((12, 9), 64.0, 41.0))
    result = _result(report=report, person_choice="person 1 of 3 tracks", source="blazepose: person 1 of 3 tracks",
                     keypoints_dir=Path("clip_keypoints"))
    rows = summary_rows(result)
    labels = [label for label, _ in rows]
    assert {"camera", "lens", "scene edges", "focal from the scene", "network", "depth reading",
            "feet below the floor"} <= set(labels)
    assert dict(rows)["feet below the floor"] == ("12/9 frames (R/L) lifted onto the floor, from up to 64 mm below it; "
                                                  "body raised up to 41 mm")
    assert report.world_notes()["feet_lifted"] == {"frames": [12, 9], "deepest_mm": 64.0}
    no_lift = replace(report, sunk_feet_report=SunkFeetReport((0, 0), 0.0, 0.0))
    assert "feet below the floor" not in dict(summary_rows(_result(report=no_lift)))
    assert "feet_lifted" not in no_lift.world_notes()
    assert max(len(label) for label in labels) <= MAX_LABEL_CHARS, labels
    console = Console(width=80, record=True, color_system=None)
    console.print(render_summary(result))
    lines = console.export_text().splitlines()
    row = next(line for line in lines if line.lstrip().startswith("camera "))
    value_starts = re.search(r"camera +", row).end()
    assert 80 - value_starts >= 50, row


def test_summary_says_where_the_focal_length_came_from():
    """The focal line: given, the default, the default beside what the scene's horizontal edges
    give (and which flag uses it), or theirs; a line when they were searched and gave none. The
    NPZ's metadata names the source as "given", "default" or "scene"."""
    from dataclasses import replace

    from model.scene_focal import SceneFocal

    report = _result().report
    rows = dict(summary_rows(_result()))
    assert rows["focal length"] == ("800 px (default: image diagonal; pass --focal if known, e.g. --focal 26mm "
                                    "for a phone's main camera)")
    assert report.focal == (800.0, "default")
    rows = dict(summary_rows(_result(report=replace(report, focal_is_default=False))))
    assert rows["focal length"] == "800 px (--focal)"
    assert replace(report, focal_is_default=False).focal == (800.0, "given")
    found = SceneFocal(ratio=0.65, focal_read_px=800.0, up=np.array([0.0, 1.0, 0.0]), lines=30, frames_used=6,
                       frames_read=8, log_error=0.012, spread=0.004)
    rows = dict(summary_rows(_result(report=replace(report, scene_focal=found))))
    assert rows["focal length"] == ("800 px (default: image diagonal; the scene's horizontal edges give 520 px, "
                                    "which --focal-from-scene uses)")
    assert "focal from the scene" not in rows
    used = replace(report, focal_px=520.0, focal_is_default=False, focal_from_scene=True, scene_focal=found)
    rows = dict(summary_rows(_result(report=used)))
    assert rows["focal length"] == "520 px (from the scene's horizontal edges, ±1%; --no-focal-from-scene for the diagonal)"
    assert used.focal == (520.0, "scene")
    none = SceneFocal(None, 800.0, frames_read=8, why_not="no two wall directions at right angles")
    rows = dict(summary_rows(_result(report=replace(report, scene_focal=none))))
    assert rows["focal length"] == ("800 px (default: image diagonal; pass --focal if known, e.g. --focal 26mm "
                                    "for a phone's main camera)")
    assert rows["focal from the scene"] == "none: no two wall directions at right angles"


def test_summary_names_the_lens_distortion_taken_out_of_the_scene():
    """A lens the scene's bent edges showed gets its own line, which says what was done with
    it; none found (k1 = 0) or no scene read: no line. `MotionReport.lens_k1` is what the NPZ
    keeps."""
    from dataclasses import replace

    from model.lens_distortion import LensDistortion

    report = _result().report
    bent = replace(report, scene_lens=LensDistortion(k1=-0.095, chains=14, cost_share=0.2))
    rows = dict(summary_rows(_result(report=bent)))
    assert rows["lens"] == (
        "barrel distortion k1 -0.095 (corners moved 9.5% of the half-diagonal), read from 14 bent edges "
        "of the scene and taken out of them and of the keypoints")
    assert bent.lens_k1 == -0.095
    pincushion = replace(report, scene_lens=LensDistortion(k1=0.05, chains=9, cost_share=0.3))
    assert dict(summary_rows(_result(report=pincushion)))["lens"].startswith(
        "pincushion distortion k1 +0.050 (corners moved 5.0%")
    straight = replace(report, scene_lens=LensDistortion(chains=3))
    assert "lens" not in dict(summary_rows(_result(report=straight)))
    assert straight.lens_k1 == 0.0 and report.lens_k1 is None
    assert "lens" not in dict(summary_rows(_result()))


def test_summary_says_how_far_the_feet_moved_the_depth():
    from dataclasses import replace

    from model.postprocess.planted import PlantedReport

    rows = dict(summary_rows(_result(report=replace(_result().report, planted_report=PlantedReport(30, 42, 0.1234)))))
    assert rows["feet on the floor"] == ("body moved along the camera ray in 42 frames (max 123 mm) "
                                         "to stand the planted feet on the floor")
    rows = dict(summary_rows(_result(report=replace(_result().report, planted_report=PlantedReport(0, 0, 0.0)))))
    assert rows["feet on the floor"] == "no depth change needed"


def test_summary_escapes_markup_in_paths():
    from motionet_cli.summary import render_summary

    console = Console(file=io.StringIO(), width=200, color_system=None)
    console.print(render_summary(_result(input=Path("take[bold].mp4"), outputs=(Path("out[red].bvh"),))))
    text = console.file.getvalue()
    assert "take[bold].mp4" in text and "out[red].bvh" in text


# -------------------------------------------------------------------------------- errors


def test_report_exception_formats():
    err = io.StringIO()
    assert report_exception(InputError("bad\nthing", "f.json", 3), debug=False, stream=err) == 2
    assert err.getvalue() == "motionet: error: f.json:3: bad thing\n"
    err = io.StringIO()
    assert report_exception(KeyboardInterrupt(), debug=False, stream=err) == 130
    assert err.getvalue() == "motionet: interrupted\n"
    err = io.StringIO()
    assert report_exception(ZeroDivisionError("x"), debug=False, stream=err) == 1
    assert err.getvalue() == "motionet: error: ZeroDivisionError: x (run with --debug for the traceback)\n"
    try:
        raise ValueError("deep")
    except ValueError as exc:
        err = io.StringIO()
        assert report_exception(exc, debug=True, stream=err) == 1
    assert err.getvalue().startswith("Traceback (most recent call last)")
    assert err.getvalue().endswith("motionet: error: ValueError: deep\n")


def test_bones_fixture_is_plausible():
    # Guard for the fakes: the fake skeleton is an adult of about 1.7 m before scaling.
    assert 1.4 < S.stature(BONES) < 2.0
    assert math.isclose(S.stature(BONES * 2), 2 * S.stature(BONES))
