"""The sampler's playback speeds (`SamplerConfig.tempo`, `sampler.retimed`): windows of a clip
played faster or slower, checked against exact frames, scipy's slerp, and the sample stream."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from model import view_train as VT
from model.library import MotionLibrary
from model.sampler import Sampler, SamplerConfig, retimed
from model.synthetic import walking_clip, walking_library


def _window(frames: int = 21, seed: int = 0):
    rng = np.random.default_rng(seed)
    # Smoothly turning joints: 3 degrees a frame about a random axis each, so neighbouring
    # frames are as close as mocap at 30 fps.
    axes = rng.normal(size=(17, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.radians(3.0) * np.arange(frames)[:, None, None]
    rot = Rotation.from_rotvec((angles * axes[None]).reshape(-1, 3))
    xyzw = rot.as_quat().reshape(frames, 17, 4)
    quats = np.concatenate([xyzw[..., 3:], xyzw[..., :3]], axis=-1)  # (w, x, y, z)
    root = np.stack([np.arange(frames) * 0.1, np.zeros(frames), np.arange(frames) ** 2 * 0.01], axis=1)
    contacts = (np.arange(frames)[:, None] % np.array([[4, 5]]) == 0).astype(np.float32)
    return quats, root, contacts


def test_same_length_is_the_window_itself():
    q, r, c = _window()
    q2, r2, c2 = retimed(q, r, c, q.shape[0])
    assert q2 is q and r2 is r and c2 is c


def test_twice_as_fast_takes_every_other_frame_exactly():
    q, r, c = _window(21)
    q2, r2, c2 = retimed(q, r, c, 11)  # 20 steps played in 10: speed 2
    np.testing.assert_allclose(q2, q[::2], atol=1e-12)
    np.testing.assert_allclose(r2, r[::2], atol=1e-12)
    np.testing.assert_array_equal(c2, c[::2])


def test_slower_playback_matches_slerp_and_keeps_the_ends():
    q, r, c = _window(21)
    q2, r2, c2 = retimed(q, r, c, 31)  # speed 2/3: frames land between the recorded ones
    t = np.linspace(0.0, 20.0, 31)
    for j in range(17):
        xyzw = np.concatenate([q[:, j, 1:], q[:, j, :1]], axis=-1)
        want = Slerp(np.arange(21.0), Rotation.from_quat(xyzw))(t)
        got = Rotation.from_quat(np.concatenate([q2[:, j, 1:], q2[:, j, :1]], axis=-1))
        # nlerp of frames 3 degrees apart is slerp to well under a hundredth of a degree
        assert np.degrees((want.inv() * got).magnitude()).max() < 0.01
    np.testing.assert_allclose(r2[[0, -1]], r[[0, -1]])
    np.testing.assert_allclose(r2[:, 0], t * 0.1, atol=1e-12)  # linear in time
    np.testing.assert_allclose(np.linalg.norm(q2, axis=-1), 1.0, atol=1e-12)
    # a contact is the nearest recorded frame's
    np.testing.assert_array_equal(c2, c[np.rint(t).astype(int)])


def test_quaternion_signs_do_not_break_the_interpolation():
    q, r, c = _window(11)
    flipped = q.copy()
    flipped[1::2] *= -1.0  # the same rotations, every other frame written with the other sign
    a, _, _ = retimed(q, r, c, 16)
    b, _, _ = retimed(flipped, r, c, 16)
    # The same rotations (up to sign) come out.
    dots = np.abs(np.sum(a * b, axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-12)


def test_a_tempo_draws_windows_of_the_asked_length_from_other_spans():
    lib = walking_library(3, 240, seed=1)
    plain = Sampler(lib, SamplerConfig(), seed=5).sample(4, frames=40, clean=True)
    fast = Sampler(lib, SamplerConfig(tempo=(1.5, 1.5)), seed=5).sample(4, frames=40, clean=True)
    assert fast.uv.shape == plain.uv.shape == (4, 40, 17, 2)
    # At 1.5x a walk covers about 1.5x the ground in as many frames.
    travel = lambda b: float(np.linalg.norm(b.root[:, -1, [0, 2]] - b.root[:, 0, [0, 2]], axis=-1).mean())  # noqa: E731
    assert travel(fast) > 1.2 * travel(plain)


def test_no_tempo_keeps_the_older_sample_stream():
    lib = walking_library(2, 120, seed=2)
    a = Sampler(lib, SamplerConfig(), seed=9).sample(3, frames=30, clean=True)
    b = Sampler(lib, SamplerConfig(tempo=None), seed=9).sample(3, frames=30, clean=True)
    np.testing.assert_array_equal(a.uv.numpy(), b.uv.numpy())


def test_a_fast_tempo_on_short_clips_never_asks_for_more_than_the_longest():
    clips = tuple(walking_clip(n, heading_deg=40.0 * i, name=f"w{i}") for i, n in enumerate((30, 34)))
    sampler = Sampler(MotionLibrary(clips), SamplerConfig(tempo=(2.0, 2.0), balance_lengths=True), seed=3)
    for _ in range(10):
        batch = sampler.sample(2)
        assert batch.uv.shape[1] == sampler.last_frames
    assert sampler._tempo_span(30, 34) == 34  # 59 frames wanted, 34 there


def test_view_training_passes_the_tempo_to_its_sampler():
    lib = walking_library(1, 60, seed=0)
    cameras = VT.ViewTrainConfig().cameras
    assert VT._sampler(lib, cameras, seed=0, tempo=(0.8, 1.25)).config.tempo == (0.8, 1.25)
    assert VT._sampler(lib, cameras, seed=0).config.tempo is None
    assert VT._sampler(lib, cameras, seed=0, evaluation=True, tempo=(0.8, 1.25)).config.tempo is None


@pytest.mark.parametrize("bad", ["1.2", "0,1", "1.3,1.1", "fast,slow"])
def test_view_training_refuses_a_bad_tempo(bad, capsys):
    with pytest.raises(SystemExit) as e:
        VT.main(["--data", "nowhere", "--out", "nowhere", "--tempo", bad])
    assert e.value.code == 2
    assert "--tempo" in capsys.readouterr().err

