"""A camera tilt the user knows (`--camera-pitch`, `--camera-roll`): the angles -> world up,
their checks, how they replace the gravity estimate angle by angle, that the predictor then
skips the gravity network and picks its network by the given pitch, and the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from model import camera as C
from model import inference as I
from model import view_experts as V
from model.camera_tilt import CameraTilt
from model.gravity import GravityEstimate, with_known_tilt


def test_up_from_pitch_and_roll_by_hand_and_as_the_inverse_of_pitch_roll_deg():
    # Looking down 30 degrees, level: up leans toward the viewer (+Z) by 30 degrees.
    np.testing.assert_allclose(C.up_from_pitch_roll(30.0, 0.0), [0.0, np.cos(np.pi / 6), 0.5], atol=1e-12)
    # Rolled 90 degrees (counter-clockwise as the camera sees it), level: up is the image's -X.
    np.testing.assert_allclose(C.up_from_pitch_roll(0.0, 90.0), [-1.0, 0.0, 0.0], atol=1e-12)
    assert not np.signbit(C.up_from_pitch_roll(10.0, 0.0)[0])  # no "-0.0" in the JSON
    for pitch in (-60.0, -5.0, 0.0, 22.5, 59.0, 89.0):
        for roll in (-170.0, -15.0, 0.0, 7.5, 180.0):
            up = C.up_from_pitch_roll(pitch, roll)
            assert np.linalg.norm(up) == pytest.approx(1.0)
            p, r = C.pitch_roll_deg(up)
            assert float(p) == pytest.approx(pitch, abs=1e-9)
            assert (float(r) - roll + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("pitch, roll, word", [(90.0, None, "pitch"), (-95.0, None, "pitch"), (float("nan"), None, "pitch"),
                                               (None, 181.0, "roll"), (None, float("inf"), "roll")])
def test_out_of_range_angles_are_refused(pitch, roll, word):
    with pytest.raises(ValueError, match=f"camera {word}"):
        CameraTilt(pitch, roll)


def test_given_angles_replace_the_estimates_one_by_one():
    estimate = GravityEstimate.from_up(C.up_from_pitch_roll(12.0, -4.0), spread_deg=3.0)
    assert with_known_tilt(estimate, CameraTilt()) is estimate  # nothing given: untouched
    assert with_known_tilt(None, CameraTilt()) is None
    pitch_only = with_known_tilt(estimate, CameraTilt(pitch_deg=40.0))
    assert (pitch_only.pitch_deg, pitch_only.roll_deg) == pytest.approx((40.0, -4.0))
    assert pitch_only.given == ("pitch",) and pitch_only.spread_deg == 3.0  # the roll is still an estimate
    roll_only = with_known_tilt(estimate, CameraTilt(roll_deg=5.0))
    assert (roll_only.pitch_deg, roll_only.roll_deg) == pytest.approx((12.0, 5.0)) and roll_only.given == ("roll",)
    both = with_known_tilt(estimate, CameraTilt(0.0, 0.0))
    np.testing.assert_allclose(both.up, [0.0, 1.0, 0.0], atol=1e-12)
    assert both.given == ("pitch", "roll") and both.spread_deg == 0.0
    no_estimate = with_known_tilt(None, CameraTilt(pitch_deg=25.0))  # no gravity network: roll 0
    assert (no_estimate.pitch_deg, no_estimate.roll_deg) == pytest.approx((25.0, 0.0))
    assert with_known_tilt(estimate, CameraTilt(pitch_deg=40.0)).to_dict()["given"] == ["pitch"]


def _keypoints():
    from model.keypoints import Keypoints2D

    rng = np.random.default_rng(3)
    T = 40
    uv = 0.01 * rng.standard_normal((T, 17, 2)) + np.linspace(-0.15, 0.15, 17)[None, :, None] * [0.3, 1.0]
    size, focal = (1920, 1080), 1000.0
    px = C.normalised_to_pixels(uv, size, focal)
    return Keypoints2D(np.concatenate([px, np.full((T, 17, 1), 0.9)], axis=-1), 30.0, size), focal


def test_the_predictor_uses_the_given_tilt_for_world_up_and_the_network(monkeypatch):
    """Both angles given: the gravity network is not run, `last_gravity` is the given up, and a
    given pitch above 30 degrees picks the high-view network (an estimate of 5 degrees would
    not). One angle given: the network runs once and the other angle comes from it."""
    import torch

    from model.gravity import GravityConfig, GravityNet
    from model.network import MotioNet, NetworkConfig

    torch.manual_seed(0)
    nets = [MotioNet(NetworkConfig(channels=16, stages=2)).eval() for _ in range(2)]
    pred = I.Predictor(nets[0], refine=None, gravity=GravityNet(GravityConfig(channels=8, dilations=(1,))),
                       high_view=V.HighViewNetwork(nets[1]))
    calls = []

    def fake(net, u, c):
        calls.append(u.shape)
        return GravityEstimate.from_up(C.up_from_pitch_roll(5.0, 3.0))

    monkeypatch.setattr(I, "estimate_gravity", fake)
    kp, focal = _keypoints()
    pred.predict(kp, focal_px=focal, camera_tilt=CameraTilt(45.0, -2.0))
    assert calls == []
    assert (pred.last_gravity.pitch_deg, pred.last_gravity.roll_deg) == pytest.approx((45.0, -2.0))
    assert pred.last_network == V.HIGH_VIEW_NETWORK
    pred.predict(kp, focal_px=focal, camera_tilt=CameraTilt(roll_deg=1.0))
    assert len(calls) == 1 and pred.last_network == V.DEFAULT_NETWORK
    assert (pred.last_gravity.pitch_deg, pred.last_gravity.roll_deg) == pytest.approx((5.0, 1.0))
    pred.predict(kp, focal_px=focal, estimate_up=False, camera_tilt=CameraTilt(45.0, 0.0))
    assert pred.last_gravity is None  # camera space has no world up to set


def test_the_command_line_reports_the_given_tilt(tmp_path, capsys, monkeypatch):
    """`motionet keypoints ... --camera-pitch 40 --camera-roll 0`: the world frame stands on the
    given up (the NPZ JSON's gravity says so, and which angles were given), the summary says
    the camera's angles were given; bad values and --camera-space are refused in one line."""
    from motionet_cli.app import main
    from test_cli_fakes import FakePredictor, install_fake_predictor, write_openpose_folder

    install_fake_predictor(monkeypatch, FakePredictor())
    folder = write_openpose_folder(tmp_path / "kp", 12)
    out = tmp_path / "walk.npz"
    code = main(["keypoints", str(folder), "-o", str(out), "--fps", "30", "--camera-pitch", "40", "--camera-roll", "0"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    world = json.loads(out.with_suffix(".json").read_text())["world"]
    assert world["gravity"]["given"] == ["pitch", "roll"]
    assert world["gravity"]["pitch_deg"] == pytest.approx(40.0) and world["gravity"]["roll_deg"] == pytest.approx(0.0)
    np.testing.assert_allclose(world["ground_normal_camera"], C.up_from_pitch_roll(40.0, 0.0), atol=1e-6)
    text = " ".join(captured.out.split())  # the summary table wraps long values
    assert "camera pitch +40.0° (+ looks down; given), roll +0.0° (given)" in text
    assert "up from the given camera tilt" in text
    for args, word in ((["--camera-pitch", "90"], "--camera-pitch"), (["--camera-roll", "-200"], "--camera-roll"),
                       (["--camera-pitch", "0", "--camera-space"], "--camera-space")):
        code = main(["keypoints", str(folder), "-o", str(tmp_path / "x.bvh"), "--fps", "30", *args])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and err[0].startswith("motionet: error:") and word in err[0], err
