"""The `motionet` command line: help and version, the `motionet clip.mp4` shortcut, one-line
user errors (no traceback unless --debug), Ctrl-C handling with no partial outputs, and
end-to-end runs with a fake network (the real post-processing and exporters run; BVH files
are read back with the independent `bvhio` parser)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import bvhio
import numpy as np
import pytest
from test_cli_fakes import (
    FakePredictor,
    install_fake_predictor,
    install_fake_video_stack,
    make_tiny_weights,
    write_fake_video,
    write_openpose_folder,
)
from typer.testing import CliRunner

from motionet_cli import __version__
from motionet_cli.app import app, command_names, main, rewrite_argv

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _wide_terminal(monkeypatch):
    # Rich wraps at 80 columns when not on a terminal; long tmp paths would be folded.
    monkeypatch.setenv("COLUMNS", "250")


@pytest.fixture
def predictor(monkeypatch) -> FakePredictor:
    p = FakePredictor()
    install_fake_video_stack(monkeypatch, p)
    return p


def run(capsys, *args: str) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, err: str, *must_contain: str, exit_code: int = 2, alone: bool = True) -> None:
    """The error is one line `motionet: error: ...` at the end of stderr, with no traceback;
    `alone`: nothing else on stderr (errors found while validating, before any progress)."""
    assert code == exit_code, err
    lines = err.strip().splitlines()
    if alone:
        assert len(lines) == 1, err
    errors = [ln for ln in lines if ln.startswith("motionet: error: ")]
    assert errors == lines[-1:], err
    assert "Traceback" not in err
    for text in must_contain:
        assert text in lines[-1], (text, err)


def bvh_frames(path: Path) -> tuple[int, float]:
    """(frame count, frame time) as bvhio reads them, checked against the motion lines."""
    bvh = bvhio.readAsBvh(str(path))
    text = path.read_text().split("MOTION", 1)[1].strip().splitlines()
    motion_lines = [ln for ln in text[2:] if ln.strip()]
    assert len(motion_lines) == bvh.FrameCount
    return bvh.FrameCount, bvh.FrameTime


def listing(folder: Path) -> list[str]:
    """Every entry under `folder` (hidden ones too), relative."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


# ------------------------------------------------------------------------------ help/version


def test_version(capsys):
    code, out, _ = run(capsys, "--version")
    assert code == 0
    assert out.strip() == f"motionet {__version__}"


def test_every_command_help_has_an_example():
    runner = CliRunner()
    names = command_names()
    assert {"video", "keypoints"} <= names
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    assert "Examples" in result.output and "motionet dance.mp4 -o dance.bvh" in result.output
    for name in sorted(names):
        result = runner.invoke(app, [name, "--help"])
        assert result.exit_code == 0, (name, result.output)
        # An example is a command line of this very subcommand.
        assert f"motionet {name} " in result.output, (name, result.output)


# ---------------------------------------------------------------------------- argv rewriting


def test_rewrite_argv(tmp_path):
    commands = {"video", "keypoints", "train"}
    plain = tmp_path / "recording"  # an existing file without a video suffix
    plain.write_bytes(b"x")
    assert rewrite_argv(["clip.MP4", "-o", "a.bvh"], commands) == ["video", "clip.MP4", "-o", "a.bvh"]
    assert rewrite_argv(["-q", "--debug", "c.webm"], commands) == ["-q", "--debug", "video", "c.webm"]
    assert rewrite_argv([str(plain), "-o", "a.bvh"], commands) == ["video", str(plain), "-o", "a.bvh"]
    json_dir = tmp_path / "openpose"  # a folder of OpenPose frames: the keypoints command
    json_dir.mkdir()
    (json_dir / "clip_000000000000_keypoints.json").write_text("{}")
    assert rewrite_argv(["-q", str(json_dir), "--fps", "30"], commands) == ["-q", "keypoints", str(json_dir), "--fps", "30"]
    empty_dir = tmp_path / "empty"  # a folder without JSON files is left for typer to refuse
    empty_dir.mkdir()
    (empty_dir / "notes.txt").write_text("x")
    for unchanged in (["video", "c.mp4"], ["keypoints", "d/"], ["train"], ["--help"], ["nothing-here"], [],
                      [str(empty_dir)]):
        assert rewrite_argv(unchanged, commands) == unchanged


def test_video_file_as_first_argument(tmp_path, capsys, predictor):
    clip = write_fake_video(tmp_path / "dance.mp4", 7)
    out = tmp_path / "dance.bvh"
    code, _, err = run(capsys, "--quiet", clip, "-o", out)
    assert code == 0, err
    assert bvh_frames(out)[0] == 7


def test_detect_fps_detects_every_other_frame_and_keeps_every_output_frame(tmp_path, capsys, monkeypatch):
    seen: list[int] = []
    p = FakePredictor()
    install_fake_video_stack(monkeypatch, p, on_frame=seen.append)
    clip = write_fake_video(tmp_path / "dance.mp4", 31)  # the fake video is 30 fps
    out = tmp_path / "dance.bvh"
    code, _, err = run(capsys, "--quiet", clip, "-o", out, "--detect-fps", "15")
    assert code == 0, err
    assert seen == list(range(16))  # frames 0, 2, ..., 30
    assert p.calls[0]["frames"] == 31 and p.calls[0]["fps"] == 30.0
    assert "every 2nd frame" in p.calls[0]["kp"].source
    assert bvh_frames(out)[0] == 31


def test_detect_fps_must_be_positive(tmp_path, capsys, predictor):
    clip = write_fake_video(tmp_path / "dance.mp4", 5)
    code, _, err = run(capsys, "--quiet", clip, "-o", tmp_path / "a.bvh", "--detect-fps", "0")
    assert_one_line_error(code, err, "--detect-fps")
    assert listing(tmp_path) == ["dance.mp4"]


def test_max_people_reaches_the_detector(tmp_path, capsys, monkeypatch):
    install_fake_video_stack(monkeypatch, FakePredictor())
    made = sys.modules["detectors.base"].made
    clip = write_fake_video(tmp_path / "dance.mp4", 5)
    for extra, expected in (([], (None, None)), (["--max-people", "2"], (2, None)), (["--person", "3"], (None, None)),
                            (["--parallel-frames", "1"], (None, 1))):
        made.clear()
        code, _, err = run(capsys, "--quiet", clip, "-o", tmp_path / "a.bvh", *extra)
        assert code == 0, err
        assert [(m["max_people"], m["parallel_frames"]) for m in made] == [expected], extra


def test_video_reads_the_clip_once_unless_choose_first_or_person_all(tmp_path, capsys, monkeypatch):
    """The default keeps the one-reading path (every tile tracks everyone; faster with one
    person in view); --choose-first and --person all hand the detector frames it can read
    twice (choose, then follow)."""
    install_fake_video_stack(monkeypatch, FakePredictor())
    seen = sys.modules["detectors.base"].rereadable
    clip = write_fake_video(tmp_path / "dance.mp4", 5)
    for extra, expected in (([], [False]), (["--choose-first"], [True]), (["--detect-fps", "15"], [False]),
                            (["--choose-first", "--detect-fps", "15"], [True]), (["--person", "all"], [True])):
        seen.clear()
        out = [f"{tmp_path / 'all'}/"] if "all" in extra else [tmp_path / "a.bvh"]
        code, _, err = run(capsys, "--quiet", clip, "-o", *out, *extra)
        assert code == 0, err
        assert seen == expected, extra


def test_choose_every_reaches_the_detector_and_needs_a_choose_pass(tmp_path, capsys, monkeypatch):
    install_fake_video_stack(monkeypatch, FakePredictor())
    made = sys.modules["detectors.base"].made
    clip = write_fake_video(tmp_path / "dance.mp4", 5)
    for extra, expected in ((["--choose-first"], None), (["--choose-first", "--choose-every", "15"], 15),
                            (["--person", "all", "--choose-every", "3"], 3)):
        made.clear()
        out = [f"{tmp_path / 'all'}/"] if "all" in extra else [tmp_path / "a.bvh"]
        code, _, err = run(capsys, "--quiet", clip, "-o", *out, *extra)
        assert code == 0, err
        assert [m["choose_every"] for m in made] == [expected], extra
    for extra, words in ((["--choose-every", "15"], ["--choose-every", "--choose-first"]),
                         (["--choose-first", "--choose-every", "0"], ["--choose-every", "1 or more"])):
        code, _, err = run(capsys, clip, "-o", tmp_path / "b.bvh", *extra)
        assert_one_line_error(code, err, *words)
    assert not (tmp_path / "b.bvh").exists()


def test_choose_first_is_blazepose_only(tmp_path, capsys, predictor):
    clip = write_fake_video(tmp_path / "clip.mp4", 3)
    code, _, err = run(capsys, "video", clip, "-o", tmp_path / "a.bvh", "--choose-first", "--detector", "onnx")
    assert_one_line_error(code, err, "--choose-first", "blazepose")
    assert not (tmp_path / "a.bvh").exists()


@pytest.mark.parametrize("option", ["--max-people", "--parallel-frames"])
def test_detector_counts_must_be_positive(tmp_path, capsys, predictor, option):
    clip = write_fake_video(tmp_path / "dance.mp4", 5)
    code, _, err = run(capsys, "--quiet", clip, "-o", tmp_path / "a.bvh", option, "0")
    assert_one_line_error(code, err, option, "1 or more")
    assert listing(tmp_path) == ["dance.mp4"]


@pytest.mark.parametrize("extra, expected", [
    (["--dilations", "1,x"], "--dilations"),
    (["--dilations", "1,0"], "--dilations"),
    (["--dropout", "1.5"], "--dropout"),
    (["--ema", "1"], "--ema"),
    (["--precision", "fp16"], "--precision"),
    (["--cameras", "fisheye"], "--cameras"),
    (["--upper-body-swap", "1.5"], "--upper-body-swap"),
    (["--minutes", "0"], "--minutes"),
    (["--init-from", "{tmp}/missing.pt"], "missing.pt"),
    (["--processes", "0"], "--processes"),
    (["--snapshot-every", "-1"], "--snapshot-every"),
    (["--export-average", "--snapshot-every", "2"], "--export-average"),
    (["--export-average", "--export", "{tmp}/w.pt"], "--export-average"),
])
def test_train_option_errors_are_one_line_before_any_data_loads(tmp_path, capsys, extra, expected):
    extra = [e.replace("{tmp}", str(tmp_path)) for e in extra]
    code, _, err = run(capsys, "train", "--data", tmp_path, "--out", tmp_path / "run", *extra)
    assert_one_line_error(code, err, expected.replace("{tmp}", str(tmp_path)))
    assert not (tmp_path / "run").exists()


def _walking_mocap(folder):
    """Two synthetic 90-frame walks as BVH in `folder`: a tiny training set."""
    from model.motion import Motion
    from model.synthetic import walking_clip
    from motionet_cli.export import write_bvh

    folder.mkdir()
    for i in range(2):
        c = walking_clip(90, heading_deg=50.0 * i, name=f"walk{i}")
        write_bvh(Motion(bones=c.bones.astype(float), rotations=c.rotations.astype(float),
                         root_positions=c.root_positions.astype(float), contacts=c.contacts.astype(float), fps=30.0),
                  folder / f"walk{i}.bvh")
    return folder


def test_train_init_from_fine_tunes_and_grows_from_the_command_line(tmp_path, capsys):
    import torch

    from model import checkpoint as CK
    data = _walking_mocap(tmp_path / "mocap")
    common = ["train", "--data", data, "--val", data, "--channels", "16", "--batch-size", "2", "--epochs", "1",
              "--steps-per-epoch", "2", "--threads", "1", "--quiet"]
    code, _, err = run(capsys, *common, "--out", tmp_path / "base", "--stages", "1")
    assert code == 0, err
    # A learning rate of 1e-9 leaves every trained parameter where the file had it (Adam moves
    # each by about lr per step), so this checks that the grown run really started from the file.
    code, _, err = run(capsys, *common, "--out", tmp_path / "grown", "--dilations", "1,3", "--dropout", "0",
                       "--lr", "1e-9", "--init-from", tmp_path / "base" / "last.pt")
    assert code == 0, err
    base, grown = (CK.load_dict(tmp_path / name / "last.pt") for name in ("base", "grown"))
    assert grown["network_config"]["dilations"] == [1, 3] and grown["network_config"]["dropout"] == 0.0
    assert grown["train_config"]["init_from"] == str(tmp_path / "base" / "last.pt")
    params = {name for name, _ in CK.network_from_dict(base).named_parameters()}
    for name in params:
        assert torch.allclose(grown["model"][name], base["model"][name], atol=1e-7), name
    assert torch.equal(grown["model"]["norm.mean"], base["model"]["norm.mean"])
    assert "rotation.stages.1.0.0.weight" in grown["model"] and "rotation.stages.1.0.0.weight" not in base["model"]


def test_train_keeps_snapshots_and_exports_their_mean(tmp_path, capsys):
    import torch

    from model import checkpoint as CK
    data = _walking_mocap(tmp_path / "mocap")
    run_dir, weights = tmp_path / "run", tmp_path / "mean.pt"
    code, _, err = run(capsys, "train", "--data", data, "--val", data, "--channels", "16", "--stages", "1",
                       "--batch-size", "2", "--epochs", "3", "--steps-per-epoch", "2", "--threads", "1", "--quiet",
                       "--dropout", "0", "--out", run_dir, "--snapshot-every", "2", "--export", weights, "--export-average")
    assert code == 0, err
    snapshots = sorted((run_dir / "snapshots").glob("*.pt"))
    assert [p.name for p in snapshots] == ["step_00000002.pt", "step_00000004.pt", "step_00000006.pt"]
    last = CK.load_dict(run_dir / "last.pt")
    torch.testing.assert_close(CK.load_dict(snapshots[-1])["model"]["rotation.head.weight"],
                               last["model"]["rotation.head.weight"])  # the last snapshot is the final network
    states = [CK.load_dict(p)["model"] for p in snapshots]
    exported = CK.load_dict(weights)
    assert exported["metadata"]["averaged_from"] == [str(p) for p in snapshots]
    for name in ("rotation.head.weight", "skeleton.body.0.0.weight"):  # weights: the mean (fp16 file)
        mean = sum(s[name] for s in states) / len(states)
        torch.testing.assert_close(exported["model"][name].float(), mean, rtol=0, atol=2e-3)
    assert not torch.allclose(states[0]["rotation.head.weight"], states[-1]["rotation.head.weight"])
    CK.network_from_dict(exported, weights)


# ------------------------------------------------------------------------------- user errors


def test_missing_video(tmp_path, capsys, predictor):
    missing = tmp_path / "nope.mp4"
    code, _, err = run(capsys, "video", missing, "-o", tmp_path / "a.bvh")
    assert_one_line_error(code, err, str(missing), "no such file")
    assert not (tmp_path / "a.bvh").exists()


def test_not_a_video_fake_decoder(tmp_path, capsys, predictor):
    notes = tmp_path / "notes.txt"
    notes.write_text("hello")
    # Through the shortcut: an existing file as first argument is taken as a video.
    code, _, err = run(capsys, notes, "-o", tmp_path / "a.bvh")
    assert_one_line_error(code, err, str(notes), "not a video")


def test_not_a_video_real_decoder(tmp_path, capsys, monkeypatch):
    pytest.importorskip("detectors.video")
    install_fake_predictor(monkeypatch, FakePredictor())
    fake = tmp_path / "broken.mp4"
    fake.write_bytes(b"this is not a video stream" * 10)
    code, _, err = run(capsys, "video", fake, "-o", tmp_path / "a.bvh")
    assert_one_line_error(code, err, str(fake))


def test_detector_options_fail_before_the_network_loads(tmp_path, capsys, monkeypatch):
    """Real decoder and detector factory: a bad detector choice is reported before any
    progress output (nothing else on stderr), naming the model file where there is one."""
    cv2 = pytest.importorskip("cv2")
    install_fake_predictor(monkeypatch, FakePredictor())
    clip = tmp_path / "tiny.mp4"
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"mp4v"), 30, (64, 48))
    for i in range(3):
        writer.write(np.full((48, 64, 3), 50 * i, np.uint8))
    writer.release()
    model = tmp_path / "pose.onnx"
    model.write_bytes(b"not onnx")
    code, _, err = run(capsys, "video", clip, "-o", tmp_path / "a.bvh", "--detector", "onnx")
    assert_one_line_error(code, err, "onnx")
    code, _, err = run(capsys, "video", clip, "-o", tmp_path / "a.bvh", "--detector-model", model)
    assert_one_line_error(code, err, str(model), "onnx")
    code, _, err = run(capsys, "video", clip, "-o", tmp_path / "a.bvh", "--detector", "onnx", "--detector-model", model)
    assert_one_line_error(code, err, str(model))


def test_decoder_crash_becomes_one_line_error(tmp_path, capsys, predictor, monkeypatch):
    def explode(path):
        raise RuntimeError("cv2 error: moov atom not found")

    monkeypatch.setattr(sys.modules["detectors.video"], "open_video", explode)
    clip = write_fake_video(tmp_path / "clip.mp4", 3)
    code, _, err = run(capsys, "video", clip, "-o", tmp_path / "a.bvh")
    assert_one_line_error(code, err, str(clip), "not a readable video", "moov atom")


def test_unsupported_output_suffix(tmp_path, capsys, predictor):
    clip = write_fake_video(tmp_path / "clip.mp4", 3)
    bad = tmp_path / "clip.usd"
    code, _, err = run(capsys, "video", clip, "-o", tmp_path / "clip.bvh", "-o", bad)
    assert_one_line_error(code, err, str(bad), ".usd", ".bvh")
    assert listing(tmp_path) == ["clip.mp4"]  # validated before anything was written


def test_missing_output_folder(tmp_path, capsys, predictor):
    clip = write_fake_video(tmp_path / "clip.mp4", 3)
    code, _, err = run(capsys, "video", clip, "-o", tmp_path / "no" / "such" / "clip.bvh")
    assert_one_line_error(code, err, str(tmp_path / "no" / "such"), "does not exist")


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux /proc")
def test_unwritable_output_folder_proc(tmp_path, capsys, predictor):
    # /proc refuses new files even for root, so this works in containers too.
    clip = write_fake_video(tmp_path / "clip.mp4", 3)
    code, _, err = run(capsys, "video", clip, "-o", "/proc/clip.bvh")
    assert_one_line_error(code, err, "/proc", "not writable")


def test_unwritable_output_folder_chmod(tmp_path, capsys, predictor):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        if os.access(locked, os.W_OK):
            pytest.skip("running as root: permissions do not stop writes")
        clip = write_fake_video(tmp_path / "clip.mp4", 3)
        code, _, err = run(capsys, "video", clip, "-o", locked / "clip.bvh")
        assert_one_line_error(code, err, str(locked), "not writable")
    finally:
        locked.chmod(0o755)


def test_several_inputs_need_an_output_folder(tmp_path, capsys, predictor):
    a = write_fake_video(tmp_path / "a.mp4", 3)
    b = write_fake_video(tmp_path / "b.mp4", 3)
    code, _, err = run(capsys, "video", a, b, "-o", tmp_path / "x.bvh")
    assert_one_line_error(code, err, str(tmp_path / "x.bvh"), "folder")


def test_height_in_centimetres_is_caught(tmp_path, capsys, predictor):
    clip = write_fake_video(tmp_path / "clip.mp4", 3)
    code, _, err = run(capsys, "video", clip, "-o", tmp_path / "a.bvh", "--height", "178")
    assert_one_line_error(code, err, "--height", "1.78")
    code, _, err = run(capsys, "video", clip, "-o", tmp_path / "a.bvh", "--height", "7")
    assert_one_line_error(code, err, "--height", "2.5")


def test_empty_keypoints_folder(tmp_path, capsys, predictor):
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = run(capsys, "keypoints", empty, "-o", tmp_path / "a.bvh", "--fps", "30")
    assert_one_line_error(code, err, str(empty))
    assert predictor.calls == []


def test_malformed_json(tmp_path, capsys, predictor):
    folder = write_openpose_folder(tmp_path / "kp", 4)
    bad = folder / "clip_000000000002_keypoints.json"
    bad.write_text('{"version": 1.3,\n "people": [ {"pose_keypoints_2d": [1, 2,, 3]} ]}')
    code, _, err = run(capsys, "keypoints", folder, "-o", tmp_path / "a.bvh", "--fps", "30")
    assert_one_line_error(code, err, str(bad), "JSON")
    assert f"{bad}:2:" in err  # the line of the syntax error
    assert not (tmp_path / "a.bvh").exists()


def test_debug_shows_the_traceback(tmp_path, capsys, predictor):
    missing = tmp_path / "nope.mp4"
    for args in (["video", missing, "--debug"], ["--debug", "video", missing]):
        code, _, err = run(capsys, *args, "-o", tmp_path / "a.bvh")
        assert code == 2
        assert "Traceback (most recent call last)" in err
        assert err.strip().splitlines()[-1].startswith(f"motionet: error: {missing}")


def test_unexpected_error_is_one_line_with_a_hint(tmp_path, capsys, monkeypatch):
    install_fake_video_stack(monkeypatch, FakePredictor(raise_in_predict=RuntimeError("boom")))
    clip = write_fake_video(tmp_path / "clip.mp4", 3)
    code, _, err = run(capsys, "video", clip, "-o", tmp_path / "a.bvh", "-q")
    assert_one_line_error(code, err, "RuntimeError: boom", "--debug", exit_code=1)
    assert listing(tmp_path) == ["clip.mp4"]


# ------------------------------------------------------------------------------------ Ctrl-C


def test_interrupt_during_detection_leaves_nothing(tmp_path, capsys, monkeypatch):
    def on_frame(i):
        if i == 2:
            raise KeyboardInterrupt

    install_fake_video_stack(monkeypatch, FakePredictor(), on_frame=on_frame)
    clip = write_fake_video(tmp_path / "clip.mp4", 10)
    code, _, err = run(capsys, "video", clip, "-o", tmp_path / "a.bvh", "--save-keypoints", tmp_path / "kp")
    assert code == 130
    assert err.strip().splitlines()[-1] == "motionet: interrupted"
    assert "Traceback" not in err
    assert listing(tmp_path) == ["clip.mp4"]


def test_interrupt_during_export_leaves_no_output(tmp_path, capsys, predictor, monkeypatch):
    """Ctrl-C after the first of three outputs is complete: none of them appears."""
    import motionet_cli.export as export

    real = export.export_motion
    calls = []

    def export_then_interrupt(motion, path, units="cm", **kwargs):
        calls.append(Path(path))
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(motion, path, units=units, **kwargs)

    monkeypatch.setattr(export, "export_motion", export_then_interrupt)
    clip = write_fake_video(tmp_path / "clip.mp4", 5)
    code, _, err = run(
        capsys, "video", clip, "-o", tmp_path / "a.bvh", "-o", tmp_path / "a.npz", "-o", tmp_path / "a.glb", "-q"
    )
    assert code == 130 and "motionet: interrupted" in err
    assert len(calls) == 3
    assert listing(tmp_path) == ["clip.mp4"]  # no outputs, no sidecars, no staging folders


def test_real_sigint_in_a_child_process(tmp_path):
    """A real SIGINT while the network runs: exit 130, the message, no traceback, no output."""
    child = (
        "import sys, time\n"
        "from motionet_cli import app as A, pipeline as P\n"
        "class Slow:\n"
        "    def predict(self, kp, **kw):\n"
        "        sys.stderr.write('READY\\n'); sys.stderr.flush(); time.sleep(60)\n"
        "P.load_predictor = lambda weights, refine=True, high_view=None: Slow()\n"
        f"sys.exit(A.main(['keypoints', {str(tmp_path / 'kp')!r}, '-o', {str(tmp_path / 'a.bvh')!r}, '--fps', '30']))\n"
    )
    write_openpose_folder(tmp_path / "kp", 3)
    # Restore SIGINT's default: shells without job control (CI) start jobs with it ignored.
    proc = subprocess.Popen([sys.executable, "-c", child], stderr=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, cwd=REPO, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        lines = []
        for line in proc.stderr:
            lines.append(line)
            if line.strip() == "READY":
                break
        proc.send_signal(signal.SIGINT)
        out, rest = proc.communicate(timeout=60)
    finally:
        proc.kill()
    err = "".join(lines) + rest
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "motionet: interrupted"
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kp"]


# ---------------------------------------------------------------------------- end to end runs


def test_keypoints_end_to_end_with_several_outputs(tmp_path, capsys, predictor):
    folder = write_openpose_folder(tmp_path / "walk_kp", 12)
    out = tmp_path / "out"
    out.mkdir()
    code, stdout, err = run(
        capsys, "keypoints", folder, "-o", out / "walk.bvh", "-o", out / "walk.glb", "-o", out / "walk.npz",
        "--fps", "25", "--height", "1.6", "--units", "m",
    )
    assert code == 0, err
    frames, frame_time = bvh_frames(out / "walk.bvh")
    assert frames == 12
    assert frame_time == pytest.approx(1 / 25, abs=1e-6)
    assert (out / "walk.glb").read_bytes()[:4] == b"glTF"
    with np.load(out / "walk.npz") as z:
        assert z["rotations"].shape == (12, 17, 4)
        assert float(z["fps"]) == 25.0
    assert json.loads((out / "walk.json").read_text())["frames"] == 12  # the NPZ's sidecar
    assert sorted(p.name for p in out.iterdir()) == ["walk.bvh", "walk.glb", "walk.json", "walk.npz"]
    # The predictor got the requested height and the default focal (image diagonal).
    call = predictor.calls[0]
    assert call["height_m"] == 1.6 and call["fps"] == 25
    from detectors.openpose_json import read_openpose_dir

    w, h = read_openpose_dir(folder, 25).image_size
    assert call["focal_px"] == pytest.approx(np.hypot(w, h))
    # The summary names frames, the height source and every output.
    assert "skeleton height" in stdout and "1.60 m (--height)" in stdout
    assert "12 (0.48 s)" in stdout
    for name in ("walk.bvh", "walk.glb", "walk.npz", "walk.json"):
        assert name in stdout


def test_focal_in_pixels_or_as_a_35mm_equivalent_length(tmp_path, capsys, predictor, monkeypatch):
    """`--focal 26mm` is the 35 mm-equivalent length a phone maker quotes: 26 / 36 of the frame's
    long side, in pixels, reaches the predictor, and the summary says how it was given; pixels
    are taken as they are; anything else, or a length that is not positive, is one line and
    exit 2. Without --focal the summary suggests the phone's value."""
    from detectors.openpose_json import read_openpose_dir

    monkeypatch.setenv("COLUMNS", "250")
    folder = write_openpose_folder(tmp_path / "kp", 6)
    w, h = read_openpose_dir(folder, 30).image_size
    out = tmp_path / "o.bvh"
    code, stdout, err = run(capsys, "keypoints", folder, "-o", out, "--fps", "30", "--focal", "26mm")
    assert code == 0, err
    assert predictor.calls[-1]["focal_px"] == pytest.approx(26.0 / 36.0 * max(w, h))
    assert f"{26.0 / 36.0 * max(w, h):.0f} px (--focal 26mm, 35 mm equivalent)" in stdout
    code, stdout, err = run(capsys, "keypoints", folder, "-o", out, "--fps", "30", "--focal", "1390")
    assert code == 0 and predictor.calls[-1]["focal_px"] == 1390.0 and "1390 px (--focal)" in stdout
    code, stdout, _ = run(capsys, "keypoints", folder, "-o", out, "--fps", "30")
    assert code == 0 and "pass --focal if known, e.g. --focal 26mm for a phone's main camera" in stdout
    for bad, says in (("abc", "--focal must be pixels (e.g. 1390) or a 35 mm-equivalent length (e.g. 26mm), got 'abc'"),
                      ("0mm", "--focal must be a positive length, got '0mm'"),
                      ("-5", "--focal must be a positive number of pixels, got '-5'"),
                      ("inf", "--focal must be a positive number of pixels, got 'inf'")):
        code, _, err = run(capsys, "keypoints", folder, "-o", out, "--fps", "30", "--focal", bad)
        assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err


def test_the_focal_length_a_phone_recorded_in_the_video_is_used(tmp_path, capsys, predictor, monkeypatch):
    """A video whose track records its lens's 35 mm-equivalent focal length (recent iPhones do)
    is read with it: 26 / 36 of the frame's long side reaches the predictor in place of the
    diagonal, still as a default the scene's walls may replace (so the vertical edges only bound
    the pitch with it, bench/RESULTS.md 31), the summary says where it came from, and the NPZ's
    JSON says "recorded". `--focal` still comes first. A phone that names itself but not its
    lens gets the diagonal, and the summary's hint names the phone."""
    from detectors.video_metadata import FOCAL_35MM_KEY, LENS_MODEL_KEY

    monkeypatch.setenv("COLUMNS", "250")
    lens = "iPhone 16 back camera 5.96mm f/1.6"
    clip = write_fake_video(tmp_path / "IMG_0001.mov", 12, {"com.apple.quicktime.make": "Apple",
                                                            "com.apple.quicktime.model": "iPhone 16",
                                                            LENS_MODEL_KEY: lens, FOCAL_35MM_KEY: "26"})
    out = tmp_path / "a.npz"
    code, stdout, err = run(capsys, "video", clip, "-o", out)
    assert code == 0, err
    expected = 26.0 / 36.0 * 640  # the fake decoder's frames are 640 x 480
    call = predictor.calls[-1]
    assert call["focal_px"] == pytest.approx(expected) and call["focal_from_scene"] and not call["pitch_from_lines"]
    assert f"{expected:.0f} px (recorded in the file: 26 mm equivalent, {lens})" in stdout
    world = json.loads(out.with_suffix(".json").read_text())["world"]
    assert world["focal_from"] == "recorded" and world["focal_px"] == pytest.approx(expected, abs=0.01)
    assert world["camera"] == {"make": "Apple", "model": "iPhone 16", "lens": lens, "focal_35mm": 26.0}
    code, stdout, _ = run(capsys, "video", clip, "-o", out, "--focal", "1390")
    assert code == 0 and predictor.calls[-1]["focal_px"] == 1390.0 and "1390 px (--focal)" in stdout

    pixel = write_fake_video(tmp_path / "PXL_1.mp4", 12, {"com.android.manufacturer": "Google",
                                                          "com.android.model": "Pixel 9", "com.android.version": "15"})
    code, stdout, _ = run(capsys, "video", pixel, "-o", out)
    assert code == 0 and predictor.calls[-1]["focal_px"] == pytest.approx(800.0)  # the 640 x 480 diagonal
    assert not predictor.calls[-1]["pitch_from_lines"]
    assert ("800 px (default: image diagonal; the file names its camera, Google Pixel 9, but not the lens's "
            "focal length: --focal 26mm for a phone's main camera)") in stdout
    assert json.loads(out.with_suffix(".json").read_text())["world"]["focal_from"] == "default"
    # Keypoints of that clip read it from the video their scene comes from.
    folder = write_openpose_folder(tmp_path / "kp", 12)
    code, stdout, err = run(capsys, "keypoints", folder, "--fps", "30", "-o", out, "--scene-video", clip)
    assert code == 0, err
    assert predictor.calls[-1]["focal_px"] == pytest.approx(expected) and "recorded in the file" in stdout


def test_no_depth_mirror_turns_the_second_fit_off(tmp_path, capsys, predictor):
    """`--no-depth-mirror` keeps the first fit's depth reading (`Predictor.depth_mirror` None,
    `model.depth_mirror`); by default the predictor keeps its own setting."""
    folder = write_openpose_folder(tmp_path / "kp", 6)
    code, _, err = run(capsys, "keypoints", folder, "-o", tmp_path / "a.bvh", "--fps", "30")
    assert code == 0, err
    assert not hasattr(predictor, "depth_mirror")
    code, _, err = run(capsys, "video", write_fake_video(tmp_path / "clip.mp4", 8), "-o", tmp_path / "b.bvh",
                       "--no-depth-mirror")
    assert code == 0, err
    assert predictor.depth_mirror is None


def test_35mm_equivalent_focal_by_hand():
    """26 mm over a 36 mm-wide frame: 0.722 of the long side, landscape or portrait alike:
    1386.7 px for 1920 x 1080 and 1080 x 1920, 0.63 of the 16:9 diagonal."""
    from model.camera import focal_px_from_35mm

    assert focal_px_from_35mm(26.0, (1920, 1080)) == pytest.approx(1386.667, abs=1e-3)
    assert focal_px_from_35mm(26.0, (1080, 1920)) == pytest.approx(1386.667, abs=1e-3)
    assert focal_px_from_35mm(26.0, (1920, 1080)) / np.hypot(1920, 1080) == pytest.approx(0.629, abs=1e-3)
    from motionet_cli.pipeline import resolve_focal

    assert resolve_focal(None, (1920, 1080), 26.0) == (pytest.approx(1386.667, abs=1e-3), "given")
    assert resolve_focal(1000.0, (1920, 1080), None) == (1000.0, "given")


def test_bvh_units_follow_the_option(tmp_path, capsys, predictor):
    folder = write_openpose_folder(tmp_path / "kp", 4)
    offsets = {}
    for units in ("cm", "m"):
        path = tmp_path / f"{units}.bvh"
        assert run(capsys, "keypoints", folder, "-o", path, "--fps", "30", "--units", units, "-q")[0] == 0
        text = path.read_text()
        line = text.split("JOINT", 1)[1].split("OFFSET", 1)[1].splitlines()[0]
        offsets[units] = np.array(line.split(), dtype=float)
    np.testing.assert_allclose(offsets["cm"], 100 * offsets["m"], rtol=0, atol=1e-4)  # 6 printed decimals


def test_default_height_is_reported(tmp_path, capsys, predictor):
    from model.inference import DEFAULT_HEIGHT_M

    folder = write_openpose_folder(tmp_path / "kp", 5)
    code, stdout, err = run(capsys, "keypoints", folder, "-o", tmp_path / "a.bvh", "--fps", "30")
    assert code == 0, err
    assert predictor.calls[0]["height_m"] == DEFAULT_HEIGHT_M
    assert f"{DEFAULT_HEIGHT_M:.2f} m (default" in stdout
    assert "estimated from the keypoints" in stdout  # no --image-size given


def test_help_states_the_real_default_height():
    from model.inference import DEFAULT_HEIGHT_M

    result = CliRunner().invoke(app, ["video", "--help"], env={"COLUMNS": "250"})
    assert f"{DEFAULT_HEIGHT_M:.2f} m" in result.output


def test_quiet_prints_nothing(tmp_path, capsys, predictor):
    folder = write_openpose_folder(tmp_path / "kp", 3)
    code, stdout, err = run(capsys, "-q", "keypoints", folder, "-o", tmp_path / "a.bvh", "--fps", "30")
    assert (code, stdout, err) == (0, "", "")


def test_video_folder_output_for_several_inputs(tmp_path, capsys, predictor):
    a = write_fake_video(tmp_path / "a.mp4", 5)
    b = write_fake_video(tmp_path / "b.mp4", 8)
    code, stdout, err = run(capsys, "video", a, b, "-o", f"{tmp_path}/out/", "--save-keypoints", tmp_path / "kp")
    assert code == 0, err
    assert bvh_frames(tmp_path / "out" / "a.bvh")[0] == 5
    assert bvh_frames(tmp_path / "out" / "b.bvh")[0] == 8
    from detectors.openpose_json import read_openpose_dir

    # One keypoint subfolder per input, named after the video like OpenPose's own output.
    assert read_openpose_dir(tmp_path / "kp" / "b", 30).num_frames == 8
    assert (tmp_path / "kp" / "a" / "a_000000000004_keypoints.json").is_file()
    assert not any(p.name.startswith(".") for p in tmp_path.rglob("*"))
    assert stdout.count("motionet: ") == 2  # one summary per input
    assert "loading the network" in err  # plain progress lines (stderr is not a terminal)


def test_unusable_weights(tmp_path, capsys):
    """The real loader: a file that is not a checkpoint is a one-line error naming it."""
    folder = write_openpose_folder(tmp_path / "kp", 3)
    fake = tmp_path / "weights.pt"
    fake.write_text("not a checkpoint")
    code, _, err = run(capsys, "keypoints", folder, "-o", tmp_path / "a.bvh", "--fps", "30", "--weights", fake)
    # Found when the network loads, after the "loading" progress line.
    assert_one_line_error(code, err, str(fake), "checkpoint", alone=False)
    assert not (tmp_path / "a.bvh").exists()


def test_missing_weights_file(tmp_path, capsys, predictor):
    folder = write_openpose_folder(tmp_path / "kp", 3)
    code, _, err = run(capsys, "keypoints", folder, "-o", tmp_path / "a.bvh", "--fps", "30", "--weights", tmp_path / "w.pt")
    assert_one_line_error(code, err, str(tmp_path / "w.pt"), "no such file")


def test_high_view_option_reaches_the_loader(tmp_path, capsys, monkeypatch, predictor):
    """--high-view: a missing file is a one-line error before any work; "none" and a file are
    handed to the network loader as given."""
    import motionet_cli.pipeline as P

    folder = write_openpose_folder(tmp_path / "kp", 3)
    code, _, err = run(capsys, "keypoints", folder, "-o", tmp_path / "a.bvh", "--fps", "30", "--high-view", tmp_path / "h.pt")
    assert_one_line_error(code, err, str(tmp_path / "h.pt"), "no such file")
    seen = []
    monkeypatch.setattr(P, "load_predictor", lambda weights, refine=True, high_view=None: seen.append(high_view) or predictor)
    (tmp_path / "h.pt").write_bytes(b"x")
    for value in ("none", str(tmp_path / "h.pt")):
        code, _, err = run(capsys, "keypoints", folder, "-o", tmp_path / "a.bvh", "--fps", "30", "--high-view", value, "-q")
        assert code == 0, err
    assert seen == ["none", str(tmp_path / "h.pt")]


def test_person_counts_from_one_for_keypoints(tmp_path, capsys, predictor):
    folder = write_openpose_folder(tmp_path / "kp", 6, second_person=True)
    spans = {}
    for person in ("1", "2"):
        code, _, err = run(capsys, "keypoints", folder, "-o", tmp_path / "a.bvh", "--fps", "30", "--person", person, "-q")
        assert code == 0, err
        xy = predictor.calls[-1]["kp"].xy
        spans[person] = (float(np.ptp(xy[..., 1])), float(np.mean(xy[..., 0])))  # (height px, mean x)
    # 1 = the big person near x = 320, 2 = the half-size one near x = 560.
    assert spans["1"][1] == pytest.approx(320, abs=30) and spans["2"][1] == pytest.approx(560, abs=30)
    assert spans["2"][0] == pytest.approx(0.5 * spans["1"][0], rel=0.1)
    code, _, err = run(capsys, "keypoints", folder, "-o", tmp_path / "a.bvh", "--fps", "30", "--person", "0")
    assert_one_line_error(code, err, "--person", "from 1")


def test_save_keypoints_refuses_a_non_empty_folder(tmp_path, capsys, predictor):
    clip = write_fake_video(tmp_path / "clip.mp4", 3)
    (tmp_path / "kp").mkdir()
    (tmp_path / "kp" / "old.txt").write_text("x")
    code, _, err = run(capsys, "video", clip, "-o", tmp_path / "a.bvh", "--save-keypoints", tmp_path / "kp")
    assert_one_line_error(code, err, str(tmp_path / "kp"), "not empty")


def test_installed_entry_point(tmp_path):
    """The real console script (or `python -m motionet_cli.app`) with real weights of a tiny
    random network: keypoints -> real predictor -> post-processing -> BVH."""
    weights = make_tiny_weights(tmp_path / "tiny.pt")
    folder = write_openpose_folder(tmp_path / "kp", 20)

    script = Path(sys.executable).with_name("motionet")
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "motionet_cli.app"]
    env = dict(os.environ, COLUMNS="250")
    proc = subprocess.run(cmd + ["--version"], capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == f"motionet {__version__}"

    out = tmp_path / "walk.bvh"
    proc = subprocess.run(
        cmd + ["keypoints", str(folder), "-o", str(out), "--fps", "30", "--weights", str(weights), "--threads", "1"],
        capture_output=True, text=True, env=env, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert bvh_frames(out)[0] == 20
    assert "walk.bvh" in proc.stdout

    proc = subprocess.run(cmd + ["video", str(tmp_path / "missing.mp4"), "-o", str(out)],
                          capture_output=True, text=True, env=env, timeout=60)
    assert_one_line_error(proc.returncode, proc.stderr, str(tmp_path / "missing.mp4"))



def test_refine_is_on_by_default_and_no_refine_keeps_the_network_output(tmp_path, capsys, monkeypatch):
    """Shipped weights through `motionet keypoints`: the summary reports the 2D fit, the fit
    moves the rotations, and --no-refine gives the raw network's."""
    monkeypatch.setenv("COLUMNS", "200")
    folder = write_openpose_folder(tmp_path / "kp", 30)
    rotations = {}
    for flag in ("--refine", "--no-refine"):
        out = tmp_path / f"{flag.strip('-')}.npz"
        code, stdout, err = run(capsys, "keypoints", folder, "-o", out, "--fps", "30", "--threads", "1", flag)
        assert code == 0, err
        assert ("2D fit" in stdout) == (flag == "--refine")
        if flag == "--refine":
            before, after = (float(x) for x in stdout.split("reprojection ")[1].split("% of body")[0].split("% → "))
            assert after < before
        with np.load(out) as z:
            rotations[flag] = z["rotations"]
    angle = 2 * np.arccos(np.clip(np.abs(np.sum(rotations["--refine"] * rotations["--no-refine"], axis=-1)), 0, 1))
    assert np.degrees(angle).max() > 1.0


def test_person_all_writes_one_output_per_person_and_summarises_each(tmp_path, capsys, predictor):
    clip = write_fake_video(tmp_path / "clip.mp4", 5)
    code, out, err = run(capsys, "video", clip, "-o", f"{tmp_path / 'out'}/", "-o", tmp_path / "scene.npz",
                         "--person", "all", "--save-keypoints", tmp_path / "kp")
    assert code == 0, err
    for k in (1, 2):
        assert (tmp_path / "out" / f"clip_person{k}.bvh").is_file()
        assert (tmp_path / f"scene_person{k}.npz").is_file()
        assert len(list((tmp_path / "kp" / f"person{k}").glob(f"clip_person{k}_*_keypoints.json"))) == 5
    assert not (tmp_path / "out" / "clip.bvh").exists()
    assert len(predictor.calls) == 2  # the network ran once per person
    assert out.count("clip_person1.bvh") == 1 and out.count("clip_person2.bvh") == 1  # a summary each
    assert not list(tmp_path.rglob("*.partial"))


def test_person_all_writes_one_preview_of_everyone_and_plots_per_person(tmp_path, capsys, predictor):
    """--person all --preview: one video of the scene, in the people's colours
    (render.preview.PERSON_COLOURS; the fake predictor puts both on the same spot, so the one
    drawn last shows: tests/test_render.py checks two people apart); --plots: a subfolder each."""
    import cv2

    from motionet_cli.render.preview import person_colours

    pytest.importorskip("matplotlib")
    clip = write_fake_video(tmp_path / "clip.mp4", 5)
    code, out, err = run(capsys, "video", clip, "-o", f"{tmp_path / 'out'}/", "--person", "all",
                         "--preview", tmp_path / "all.mp4", "--plots", tmp_path / "plots")
    assert code == 0, err
    cap = cv2.VideoCapture(str(tmp_path / "all.mp4"))  # the real OpenCV: the fixture fakes detectors.video
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 5
    cap.set(cv2.CAP_PROP_POS_FRAMES, 2)
    ok, frame = cap.read()
    cap.release()
    assert ok
    height, total = frame.shape[:2]
    width = (total - height) // 2  # input | camera view | side view (square), the first two equally wide
    camera_view = frame[:, width:2 * width].astype(int)
    last = person_colours(1, ("spine",))[0].astype(int)  # person 2's midline colour
    assert (np.abs(camera_view - last).sum(axis=-1) < 30).sum() > 10
    for k in (1, 2):
        assert len(list((tmp_path / "plots" / f"person{k}").glob("*.png"))) == 4
    assert out.count("all.mp4") == 1  # listed once, with person 1's outputs


@pytest.mark.parametrize("args, words", [
    (["--person", "two"], ["--person", "'all'"]),
    (["--person", "0"], ["--person", "from 1"]),
    (["--person", "all", "--detector", "onnx"], ["--person all", "blazepose"]),
])
def test_person_all_and_bad_person_values_are_one_line_errors(tmp_path, capsys, predictor, args, words):
    clip = write_fake_video(tmp_path / "clip.mp4", 3)
    code, _, err = run(capsys, "video", clip, "-o", tmp_path / "a.bvh", *args)
    assert_one_line_error(code, err, *words)
    assert not (tmp_path / "a.bvh").exists()
