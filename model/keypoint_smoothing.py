"""Temporal smoothing of 2D keypoints before any network reads them (issue #18).

Real detectors shake each joint from frame to frame 2-3 times more than the paper's detector
model (`detector_jitter`, bench/RESULTS.md 42). The networks and the 2D fit then follow the
shake: the planted feet slide and the body jitters. A Savitzky-Golay filter (scipy.signal)
fits a low-order polynomial over a short window of frames, so steady motion, and any motion
that is close to a parabola over the window, passes through unchanged while frame-to-frame
noise is averaged away.

The filter runs over each joint's runs of frames in which it is seen: a missed joint
(confidence 0) has no position to average, and a window that crossed it would mix real and
placeholder coordinates. Runs shorter than the window are left as they are.
"""

from __future__ import annotations

import numpy as np

from . import skeleton as S
from .mask_runs import true_runs

# Real detectors shake each joint from frame to frame 2-3 times more than the detector model the
# networks were trained with (`model.detector_jitter`). Smoothing the model inputs over 7 frames
# (0.23 s at the model's 30 fps) with a quadratic Savitzky-Golay filter halved the root's
# acceleration error and cut the planted feet's slide by a third at the measured jitter, on
# training subjects and validation alike (bench/RESULTS.md 42c).
WINDOW_FRAMES = 7
# Clips whose inputs shake no more than this (`detector_jitter.clip_jitter`, a fraction of body
# height a frame) are read unsmoothed. 0: every clip is smoothed. Smoothing only above 5 per
# mille (between the training 2D's 95th percentile, 4.9, and the real clips' 6.3-8.8) lost the
# gain smoothing gave the paper's noisy 2D on the training subjects (RESULTS 42d), so all are.
SMOOTH_ABOVE = 0.0


def smooth_keypoints(uv: np.ndarray, confidence: np.ndarray, window: int, polyorder: int = 2) -> np.ndarray:
    """`uv (T, 17, 2)` Savitzky-Golay filtered in time over `window` frames (odd, > polyorder)
    along every run of frames in which a joint is seen (`confidence (T, 17)` > 0), as
    `scipy.signal.savgol_filter(..., mode="interp")` filters each run. Frames where a joint is
    missing keep their values, and so do runs shorter than the window. window 1 or less
    returns a copy.

    Vectorised by hand rather than one `savgol_filter` call per run: a clip with many short
    gaps has thousands of runs (10 minutes with a gap every 50 frames: 4 s that way, against
    milliseconds here). Frames whose whole window is seen take scipy's centre coefficients;
    the first and last `window // 2` frames of each run take the polynomial fitted to the
    run's first or last `window` frames, as "interp" does. `tests/test_keypoint_smoothing.py`
    checks it against `savgol_filter` run by run."""
    from scipy.ndimage import correlate1d, uniform_filter1d
    from scipy.signal import savgol_coeffs  # lazy: scipy.signal costs 0.7 s to import

    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim != 3 or uv.shape[1:] != (S.NUM_JOINTS, 2) or np.shape(confidence) != uv.shape[:2]:
        raise ValueError(f"uv must be (T, 17, 2) and confidence (T, 17), got {uv.shape}, {np.shape(confidence)}")
    out = uv.copy()
    if window <= 1:
        return out
    if window % 2 == 0 or window <= polyorder:
        raise ValueError(f"window must be odd and larger than polyorder, got {window} and {polyorder}")
    T, half = uv.shape[0], window // 2
    if T < window:
        return out
    seen = np.asarray(confidence) > 0
    # Frames whose whole window is seen: the filter is one correlation there.
    whole = uniform_filter1d(seen.astype(np.float64), window, axis=0, mode="constant", cval=0.0) * window > window - 0.5
    centre = correlate1d(uv, savgol_coeffs(window, polyorder, use="dot"), axis=0, mode="nearest")
    out[whole] = centre[whole]
    # The ends of each run: the least-squares polynomial through its first / last `window`
    # frames, evaluated at the frames it ends with.
    steps = np.arange(window, dtype=np.float64)
    vander = np.vander(steps, polyorder + 1, increasing=True)
    fit = np.linalg.pinv(vander)  # (polyorder + 1, window)
    first, last = vander[:half] @ fit, vander[window - half:] @ fit  # (half, window) each
    offsets = np.arange(window)
    for j in range(S.NUM_JOINTS):
        starts, ends = true_runs(seen[:, j])
        long = ends - starts >= window
        if not long.any():
            continue
        head = starts[long, None] + offsets  # (runs, window) frames
        tail = ends[long, None] - window + offsets
        out[head[:, :half], j] = np.einsum("hw,nwc->nhc", first, uv[head, j])
        out[tail[:, window - half:], j] = np.einsum("hw,nwc->nhc", last, uv[tail, j])
    return out


def smooth_if_shaky(uv: np.ndarray, confidence: np.ndarray, window: int,
                    above: float) -> tuple[np.ndarray, float | None, bool]:
    """The model inputs `uv (T, 17, 2)` smoothed over `window` frames (`smooth_keypoints`) only
    where they shake more than `above` (`detector_jitter.clip_jitter`, a fraction of the body's
    height a frame): 2D as steady as the networks' training 2D is left as they learnt it.
    Returns (uv, the clip's jitter or None where it cannot be measured, whether it was smoothed)."""
    from .detector_jitter import clip_jitter

    jitter = clip_jitter(np.concatenate([np.asarray(uv, dtype=np.float64),
                                         np.asarray(confidence, dtype=np.float64)[..., None]], axis=-1))
    if window <= 1 or jitter is None or jitter <= above:
        return np.asarray(uv, dtype=np.float64).copy(), jitter, False
    return smooth_keypoints(uv, confidence, window), jitter, True
