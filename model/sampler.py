"""On-the-fly training samples: a random window of a library clip, re-posed on a random real
skeleton with per-bone scaling, optionally mirrored, seen by a random camera, projected, and
corrupted like a real detector (paper, sections 3.3 and 4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from . import camera as C
from . import detector_jitter as DJ
from . import detector_noise as DN
from .keypoint_smoothing import smooth_keypoints
from . import kinematics as K
from . import quaternion as Q
from . import skeleton as S
from .library import LibraryClip, MotionLibrary
from .mocap.features import mirror_rotations

_ROTATED = list(S.ROTATED_JOINTS)
UPPER_BODY = list(S.UPPER_BODY)
# Detectors run on a crop about 1.3 x the person's height resized to 256 px (BlazePose, RTMPose);
# the paper's beta = 6 px is read at that working resolution.
CROP_PIXELS = 256.0
CROP_MARGIN = 1.3
# With `SamplerConfig.balance_lengths`, a batch cut to a short clip's length draws from clips up
# to this many times as long: close enough in length that the short ones get most of the draws.
# 1.25 was the closest to frame-uniform of 1.25 / 1.5 / 2 on the shared training set.
LENGTH_NEIGHBOURHOOD = 1.25


@dataclass(frozen=True)
class SamplerConfig:
    clip_frames: tuple[int, int] = (60, 200)
    bone_scale: tuple[float, float] = (0.88, 1.12)  # per bone type, on top of a real skeleton
    own_skeleton_probability: float = 0.5
    mirror_probability: float = 0.5
    clean_probability: float = 0.2  # share of samples with perfect 2D (confidence 1, no noise)
    # The fitted delta (missing-joint rate) of the clean shared clips is ~0.003; real footage
    # loses joints to occlusion and frame edges far more often, so training uses at least this.
    missing_floor: float = 0.03
    camera: C.CameraRanges = C.CameraRanges()
    # A second camera range, seen by a random `second_camera_share` of the samples (their view
    # rotation and off-centre turn come from it; depth and focal error stay `camera`'s). Training
    # on both the default and the widened cameras keeps the fixed-camera accuracy while the
    # network learns high and tilted views. None draws no random number, keeping older streams.
    second_camera: C.CameraRanges | None = None
    second_camera_share: float = 0.5
    # Share of samples that hold one random frame of their window still (standing, balancing,
    # waiting: motion gives no cue then). 0 draws no random number, keeping older streams.
    hold_probability: float = 0.0
    # Give clips shorter than the drawn window their share of the batches (`Sampler.sample`).
    # Without it a clip shorter than the window is never drawn: with windows of 60-200 frames
    # HDM05's short clips in the shared training set (23 % of its frames: squats, hops, kicks,
    # lie-downs) made 3 % of the samples. False keeps older streams.
    balance_lengths: bool = True
    # Share of samples whose upper body (spine and everything above it: torso, head, arms) is
    # taken from another window of the same length: new combinations of arm and leg poses, a
    # cheap stand-in for more performers (the learning curve in weights/README.md is still
    # falling at all the data). Legs, root and contacts stay the first clip's, so the contact
    # labels stay true. 0 draws no random number, keeping older streams.
    upper_body_swap_probability: float = 0.0
    # Playback speed of each window, log-uniform in (slowest, fastest): a window of n frames is
    # resampled from about n x speed frames of its clip (`retimed`), so the same motion is seen
    # done faster or slower, as another performer would do it. None draws no random number,
    # keeping older streams.
    tempo: tuple[float, float] | None = None
    # White frame-to-frame jitter added to the noisy (not the clean) samples on top of the
    # paper's displacement, at a real detector's measured level (`detector_jitter`, issue #18).
    # Drawn from a generator of its own, so a run with it sees the same cameras and poses as one
    # without it; None keeps older streams.
    jitter: DJ.DetectorJitter | None = None
    # Frames of the smoothing inference gives the model inputs (`keypoint_smoothing`,
    # `Predictor.keypoint_window`), applied to every sample's 2D after the simulated detector, so
    # a network trained on it reads what it will be given; 0: the 2D as drawn. Draws nothing.
    smooth_window: int = 0


def retimed(rotations: np.ndarray, root: np.ndarray, contacts: np.ndarray, frames: int):
    """A window `rotations (T, J, 4)`, `root (T, 3)`, `contacts (T, 2)` resampled to `frames`
    frames spread evenly over the same span: the motion played at (T - 1) / (frames - 1) times
    its speed. Rotations are interpolated per joint by normalised lerp of the neighbouring
    frames' quaternions, sign-aligned (within a frame step the angles are small, so this is
    slerp to well under 0.1 %; `tests/test_sampler_tempo.py`), the root linearly, and a contact
    is the nearest frame's."""
    n = rotations.shape[0]
    if frames == n:
        return rotations, root, contacts
    t = np.linspace(0.0, n - 1.0, frames)
    i0 = np.minimum(np.floor(t).astype(int), n - 1)
    i1 = np.minimum(i0 + 1, n - 1)
    w = (t - i0)[:, None]
    q0, q1 = rotations[i0], rotations[i1]
    q1 = np.where((np.sum(q0 * q1, axis=-1) < 0.0)[..., None], -q1, q1)
    q = (1.0 - w[..., None]) * q0 + w[..., None] * q1
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    r = (1.0 - w) * root[i0] + w * root[i1]
    return q.astype(rotations.dtype), r.astype(root.dtype), contacts[np.rint(t).astype(int)]


@dataclass(frozen=True)
class Batch:
    """Network inputs and targets. Units: skeleton units (mean bone length 1) unless noted."""

    uv: torch.Tensor  # (B, T, 17, 2) normalised image coordinates, as the detector would give
    confidence: torch.Tensor  # (B, T, 17)
    bones: torch.Tensor  # (B, 10)
    quats: torch.Tensor  # (B, T, 12, 4) local rotations, root in the camera frame
    positions: torch.Tensor  # (B, T, 17, 3) camera frame, root-relative
    root: torch.Tensor  # (B, T, 3) camera frame
    depth: torch.Tensor  # (B, T)
    contacts: torch.Tensor  # (B, T, 2) float 0/1
    metres_per_unit: torch.Tensor  # (B,)
    up: torch.Tensor | None = None  # (B, 3) world up (gravity reversed) in the camera frame
    # (B,) how much the assumed focal length overstates the true one: `root` is where the root
    # would be for the assumed focal; the true camera-frame root is root * (1, 1, focal_scale).
    focal_scale: torch.Tensor | None = None

    def true_root(self) -> torch.Tensor:
        """`(B, T, 3)` the root's real camera-frame position (skeleton units)."""
        if self.focal_scale is None:
            return self.root
        return self.root * torch.stack([torch.ones_like(self.focal_scale), torch.ones_like(self.focal_scale),
                                        self.focal_scale], dim=-1)[:, None]


def mean_bone_length(bones: np.ndarray) -> np.ndarray:
    """Mean length of the 16 bones `(...)` from bone vectors `(..., 10)`."""
    return S.per_joint_lengths(bones)[..., 1:].mean(axis=-1)


def mirror_clip(rotations: np.ndarray, root: np.ndarray, contacts: np.ndarray):
    """Left/right mirror across the YZ plane: joints swapped, quaternions (w, x, -y, -z), root x negated."""
    rot = mirror_rotations(rotations)
    return rot, root * np.array([-1.0, 1.0, 1.0]), contacts[:, ::-1]


def with_upper_body(rotations: np.ndarray, donor_rotations: np.ndarray) -> np.ndarray:
    """`rotations (T, 17, 4)` with the local rotations of the spine and every joint above it
    replaced by `donor_rotations (T, 17, 4)`'s. The root and legs, and so the feet and their
    contacts, are untouched; the donor's torso keeps its angle to the pelvis."""
    out = rotations.copy()
    out[:, UPPER_BODY] = donor_rotations[:, UPPER_BODY]
    return out


class Sampler:
    """Draws `Batch`es from a MotionLibrary with its own seeded generators."""

    def __init__(self, library: MotionLibrary, config: SamplerConfig = SamplerConfig(),
                 noise: DN.DetectorNoise | None = None, seed: int = 0):
        self.library = library
        self.config = config
        self.noise = noise if noise is not None else DN.load_default()
        self.bank = library.skeleton_bank()
        self.rng = np.random.default_rng(seed)
        self.jitter_rng = np.random.default_rng([seed, 1])  # only `SamplerConfig.jitter` draws from it
        self.generator = torch.Generator().manual_seed(seed)
        self.lengths = np.array([c.num_frames for c in library.clips])
        self.last_frames = 0

    # -- state, so that --resume continues the exact sample stream
    def state_dict(self) -> dict:
        return {"numpy": self.rng.bit_generator.state, "torch": self.generator.get_state(),
                "jitter": self.jitter_rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["numpy"]
        self.generator.set_state(state["torch"])
        if "jitter" in state:  # states saved before the jitter existed have none
            self.jitter_rng.bit_generator.state = state["jitter"]

    def _pick(self, frames: int, pool: np.ndarray | None = None) -> tuple[LibraryClip, int]:
        """A clip of at least `frames` frames (among `pool`, a boolean mask over the clips, if
        given), drawn in proportion to its window starts, and a start frame."""
        weights = np.clip(self.lengths - frames + 1, 0, None).astype(np.float64)
        if pool is not None:
            weights = np.where(pool, weights, 0.0)
        i = int(self.rng.choice(len(weights), p=weights / weights.sum()))
        start = int(self.rng.integers(0, self.lengths[i] - frames + 1))
        return self.library.clips[i], start

    def _skeleton(self, clip: LibraryClip) -> np.ndarray:
        cfg = self.config
        if clip.real_skeleton and self.rng.random() < cfg.own_skeleton_probability:
            bones = clip.bones.astype(np.float64)
        else:
            bones = self.bank[self.rng.integers(len(self.bank))].astype(np.float64)
        return bones * self.rng.uniform(*cfg.bone_scale, size=S.NUM_BONES)

    def _balanced_window(self, frames: int) -> tuple[int, np.ndarray | None]:
        """The batch's window length and clip pool when clip lengths are balanced.

        A reference frame is drawn uniformly over the library. If its clip is at least `frames`
        long, the batch is drawn as usual (all clips that long). Otherwise the window shrinks
        to that clip's length and the batch is drawn from the clips of similar length (up to
        `LENGTH_NEIGHBOURHOOD` times longer), so that short clips are not crowded out by long
        ones that merely have more window starts. On the shared training set this raises HDM05's
        share of the samples from 3 % to 19 % (its share of the frames: 23 %), and the mean
        window falls from 129 to 112 frames."""
        ref = int(self.rng.choice(len(self.lengths), p=self.lengths / self.lengths.sum()))
        if self.lengths[ref] >= frames:
            return frames, None
        frames = int(self.lengths[ref])
        return frames, self.lengths <= np.ceil(frames * LENGTH_NEIGHBOURHOOD)

    def sample(self, batch_size: int, frames: int | None = None, clean: bool | None = None) -> Batch:
        """`batch_size` windows of one length: `frames`, or drawn from `config.clip_frames` (and
        then, with `config.balance_lengths`, shortened to a short clip's length for its share of
        the batches)."""
        cfg = self.config
        pool = None
        if frames is None:
            frames = int(self.rng.integers(cfg.clip_frames[0], cfg.clip_frames[1] + 1))
            if cfg.balance_lengths:
                frames, pool = self._balanced_window(frames)
        frames = min(frames, int(self.lengths.max()))
        self.last_frames = frames
        parts = []
        longest = int(self.lengths.max() if pool is None else self.lengths[pool].max())
        for _ in range(batch_size):
            span = self._tempo_span(frames, longest)
            clip, start = self._pick(span, pool)
            parts.append(self._prepare(clip, slice(start, start + span), frames))
        return self._assemble(parts, clean)

    def _tempo_span(self, frames: int, longest: int) -> int:
        """Frames of the clip that a window of `frames` is played from (`config.tempo`): `frames`
        itself without a tempo; never more than the `longest` clip that may be drawn."""
        if self.config.tempo is None:
            return frames
        lo, hi = self.config.tempo
        speed = float(np.exp(self.rng.uniform(np.log(lo), np.log(hi))))
        return int(min(max(round((frames - 1) * speed) + 1, 2), longest))

    def sample_clip(self, clip: LibraryClip, clean: bool) -> Batch:
        """The whole clip as one sample (for evaluation: use a config without augmentation)."""
        self.last_frames = clip.num_frames
        return self._assemble([self._prepare(clip, slice(0, clip.num_frames))], clean)

    def _prepare(self, clip: LibraryClip, window: slice, frames: int | None = None):
        """One sample's rotations, root (units), contacts, bones (units) and metres per unit;
        `frames`: the window resampled to this many frames (`retimed`), None keeps its own."""
        rot, root, con = clip.rotations[window], clip.root_positions[window], clip.contacts[window]
        p_swap = self.config.upper_body_swap_probability
        if p_swap > 0 and self.rng.random() < p_swap:
            donor, start = self._pick(rot.shape[0])
            rot = with_upper_body(rot, donor.rotations[start:start + rot.shape[0]])
        if frames is not None and frames != rot.shape[0]:
            rot, root, con = retimed(rot, root, con, frames)
        if self.config.hold_probability > 0 and self.rng.random() < self.config.hold_probability:
            k = int(self.rng.integers(rot.shape[0]))
            rot, root, con = (np.repeat(a[k:k + 1], a.shape[0], axis=0) for a in (rot, root, con))
        b = self._skeleton(clip)
        # Re-posing on other legs: the root height and stride scale with leg length.
        leg_ratio = (b[1] + b[2]) / float(clip.bones[1] + clip.bones[2])
        root = root * leg_ratio
        if self.rng.random() < self.config.mirror_probability:
            rot, root, con = mirror_clip(rot, root, con)
        m = float(mean_bone_length(b))
        return rot, root / m, con, b / m, m

    def _assemble(self, parts, clean: bool | None) -> Batch:
        rots, roots, contacts, bones, scale = zip(*parts)
        rot_t = torch.tensor(np.stack(rots), dtype=torch.float32)
        root_t = torch.tensor(np.stack(roots), dtype=torch.float32)
        bones_t = torch.tensor(np.stack(bones), dtype=torch.float32)
        world = K.forward_kinematics(bones_t, rot_t, root_t)  # (B, T, 17, 3)
        return self._view(world, rot_t, bones_t, torch.tensor(np.stack(contacts), dtype=torch.float32),
                          torch.tensor(scale, dtype=torch.float32), clean)

    def sample_tpose(self, batch_size: int, frames: int = 32) -> Batch:
        """Static T-poses of random real skeletons seen by random cameras (for the T-pose loss)."""
        bones = np.stack([self._skeleton(self.library.clips[0]) for _ in range(batch_size)])
        bones = bones / mean_bone_length(bones)[:, None]
        bones_t = torch.tensor(bones, dtype=torch.float32)
        rot = Q.qidentity((batch_size, frames, S.NUM_JOINTS))
        world = K.forward_kinematics(bones_t, rot)
        contacts = torch.ones(batch_size, frames, 2)
        return self._view(world, rot, bones_t, contacts, torch.ones(batch_size), clean=None)

    def _view(self, world, rot, bones, contacts, scale, clean) -> Batch:
        cfg = self.config
        B, T = world.shape[:2]
        g = self.generator
        q_view = C.random_view_rotation(B, cfg.camera, g)
        second = None
        if cfg.second_camera is not None:
            second = torch.rand(B, generator=g) < cfg.second_camera_share  # (B,) bool
            q_view = torch.where(second[:, None], C.random_view_rotation(B, cfg.second_camera, g), q_view)
        centre = world[:, :, 0].mean(dim=1)  # (B, 3)
        cam = Q.qrotate(q_view[:, None, None], world - centre[:, None, None])
        lo, hi = cfg.camera.depth
        d0 = lo + (hi - lo) * torch.rand(B, generator=g)
        # Keep every joint well in front of the camera even for clips that travel far.
        nearest = (d0[:, None, None] - cam[..., 2]).amin(dim=(1, 2))
        d0 = d0 + (0.5 * d0 - nearest).clamp_min(0.0)
        cam = cam - torch.stack([torch.zeros(B), torch.zeros(B), d0], dim=-1)[:, None, None]
        q_off = C.random_off_centre_rotation(B, cfg.camera, g)
        if second is not None:
            q_off_second = C.random_off_centre_rotation(B, cfg.second_camera, g)
            if q_off_second is not None:
                q_first = q_off if q_off is not None else Q.qidentity((B,))
                q_off = torch.where(second[:, None], q_off_second, q_first)
        if q_off is not None:  # turn the camera about its centre: the subject moves off-axis
            q_view = Q.qmul(q_off, q_view)
            cam = Q.qrotate(q_off[:, None, None], cam)
        uv, depth = C.project(cam)
        f_lo, f_hi = cfg.camera.focal_scale
        focal_scale = torch.exp(torch.empty(B).uniform_(np.log(f_lo), np.log(f_hi), generator=g))
        uv = uv * focal_scale[:, None, None, None]
        root_depth = depth[:, :, 0] / focal_scale[:, None]
        root = torch.cat([uv[:, :, 0] * root_depth[..., None], -root_depth[..., None]], dim=-1)
        uv, confidence = self._corrupt(uv, clean)
        quats = rot[:, :, _ROTATED].clone()
        quats[:, :, 0] = Q.qmul(q_view[:, None], rot[:, :, 0])
        return Batch(
            uv=uv, confidence=confidence, bones=bones, quats=quats,
            positions=cam - cam[:, :, :1], root=root, depth=root_depth,
            contacts=contacts, metres_per_unit=scale, up=C.up_in_camera(q_view),
            focal_scale=focal_scale,
        )

    def _corrupt(self, uv: torch.Tensor, clean: bool | None):
        """Simulated detector: per-joint confidence (delta at 0 or clipped Gaussian) and a
        displacement of uniform direction and magnitude up to beta * (1 - c) crop pixels."""
        B, T = uv.shape[:2]
        if clean is None:
            clean_mask = self.rng.random(B) < self.config.clean_probability
        else:
            clean_mask = np.full(B, bool(clean))
        conf = DN.sample_confidence(self.noise, (B, T), self.rng)
        floor_missing = self.rng.random(conf.shape) < np.clip(self.config.missing_floor - self.noise.delta, 0.0, None)
        conf[floor_missing] = 0.0
        conf[clean_mask] = 1.0
        disp = DN.displacement(conf, self.noise.beta_px, self.rng)  # crop pixels (B, T, 17, 2)
        height = (uv[..., 1].amax(dim=2) - uv[..., 1].amin(dim=2)).median(dim=1).values  # (B,)
        px_to_norm = (CROP_MARGIN * height / CROP_PIXELS).numpy()[:, None, None, None]
        noisy = uv + torch.tensor(disp * px_to_norm, dtype=torch.float32)
        conf_t = torch.tensor(conf, dtype=torch.float32)
        if self.config.jitter is not None and not clean_mask.all():
            shaken = DJ.add_jitter(noisy.numpy(), conf, self.config.jitter, self.jitter_rng)
            noisy = torch.where(torch.tensor(~clean_mask)[:, None, None, None],
                                torch.tensor(shaken, dtype=torch.float32), noisy)
        if self.config.smooth_window > 1:
            smoothed = [smooth_keypoints(noisy[b].numpy(), conf[b], self.config.smooth_window) for b in range(B)]
            noisy = torch.tensor(np.stack(smoothed), dtype=torch.float32)
        noisy = noisy * (conf_t > 0)[..., None]
        return noisy, conf_t
