"""Training and scoring of the view networks (`model.view_net`): the gravity network
(`model.gravity`) and the contact network (`model.contact_net`), on mocap seen by the widened
random cameras (`camera.WIDE_CAMERAS`), with simulated detector noise, exactly as inference sees
keypoints: rectified to a virtual camera that looks at the performer.

`python -m model.view_train --task gravity|contacts --data DIR --out RUN [--val DIR] [--minutes M]
[--resume]` writes RUN/last.pt (resumable: network, optimiser, step, sampler streams) every
`--checkpoint-every` steps and RUN/gravity.pt or RUN/contacts.pt (weights only, what inference
loads) at the end.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from . import camera as C
from .contact_net import ContactNet, estimate_contacts, load_contacts, save_contacts
from .gravity import GravityNet, angle_deg, load_gravity, pool, save_gravity
from .library import MotionLibrary, build_library
from .preprocess import feature_missing_mask, make_features
from .sampler import Batch, Sampler, SamplerConfig
from .view_net import ViewNet, ViewNetConfig, with_appended_inputs


@dataclass(frozen=True)
class ViewTrainConfig:
    steps: int = 20000
    batch_size: int = 32
    lr: float = 1e-3
    minutes: float | None = None  # stop (and end the cosine) after this much training time
    checkpoint_every: int = 250
    seed: int = 0
    cameras: C.CameraRanges = C.WIDE_CAMERAS
    hold_probability: float | None = None  # share of still windows; None: the task's (`ViewTask`)
    # Share of windows whose spine, head and arms come from a second window
    # (`SamplerConfig.upper_body_swap_probability`): new poses, while the root, the legs, the
    # world up and the contact labels stay the first window's, so every label stays true.
    upper_body_swap: float = 0.0
    # Playback speeds the windows are drawn at (`SamplerConfig.tempo`); None: as recorded.
    tempo: tuple[float, float] | None = None
    # A real detector's jitter on the noisy windows, this many times the measured level
    # (`SamplerConfig.jitter`); 0: the paper's noise only.
    jitter: float = 0.0
    # Every window's 2D smoothed over this many frames as inference smooths it
    # (`SamplerConfig.smooth_window`), the validation score's too; 0: as drawn.
    smooth_window: int = 0


def rectified(batch: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A batch's keypoints and world up in each clip's virtual camera (`camera.rectify_to_subject`):
    uv `(B, T, 17, 2)`, confidence `(B, T, 17)`, up `(B, 3)`."""
    uv = batch.uv.numpy().astype(np.float64)
    conf = batch.confidence.numpy()
    up = batch.up.numpy().astype(np.float64)
    out_uv, out_up = np.empty_like(uv), np.empty_like(up)
    for b in range(uv.shape[0]):
        out_uv[b], turn = C.rectify_to_subject(uv[b], conf[b])
        out_up[b] = turn.T @ up[b]
    return (torch.tensor(out_uv, dtype=torch.float32), batch.confidence,
            torch.tensor(out_up, dtype=torch.float32))


def _sampler(library: MotionLibrary, cameras: C.CameraRanges, seed: int, evaluation: bool = False,
             hold_probability: float = 0.0, upper_body_swap: float = 0.0,
             tempo: tuple[float, float] | None = None, jitter: float = 0.0, smooth_window: int = 0) -> Sampler:
    from .detector_jitter import measured_jitter

    shake = measured_jitter(jitter)
    if evaluation:  # fixed, unaugmented skeletons: each clip as recorded
        cfg = SamplerConfig(own_skeleton_probability=1.0, bone_scale=(1.0, 1.0), mirror_probability=0.0, camera=cameras,
                            jitter=shake, smooth_window=smooth_window)
    else:
        cfg = SamplerConfig(camera=cameras, hold_probability=hold_probability,
                            upper_body_swap_probability=upper_body_swap, tempo=tempo, jitter=shake,
                            smooth_window=smooth_window)
    return Sampler(library, cfg, seed=seed)


def fit_feature_statistics(net: ViewNet, sampler: Sampler, batches: int = 8, batch_size: int = 32) -> None:
    """Set `net.norm`'s mean/std from sampled training inputs (present joints only)."""
    feats = []
    for _ in range(batches):
        uv, conf, _ = rectified(sampler.sample(batch_size))
        f = make_features(uv, conf, net.config.features)
        m = feature_missing_mask(conf, net.config.features)
        feats.append(f.masked_fill(m, float("nan")).transpose(1, 2).reshape(-1, f.shape[1]))
    x = torch.cat(feats).numpy()
    net.norm.mean.copy_(torch.tensor(np.nanmean(x, axis=0), dtype=torch.float32)[:, None])
    net.norm.std.copy_(torch.tensor(np.nanstd(x, axis=0) + 1e-3, dtype=torch.float32)[:, None])


@torch.no_grad()
def score_gravity(net: GravityNet, library: MotionLibrary, cameras: C.CameraRanges = C.WIDE_CAMERAS,
          seed: int = 2020, clean: bool = False, flip: bool = True, jitter: float = 0.0,
          smooth_window: int = 0) -> dict:
    """Gravity error over every clip of `library`, each seen once by a seeded random camera:
    median and mean angle (degrees) between estimated and true up, and pitch and roll errors.
    jitter, smooth_window: the 2D shaken and smoothed as `SamplerConfig` does (0: neither)."""
    from .gravity import estimate_gravity

    sampler = _sampler(library, cameras, seed, evaluation=True, jitter=jitter, smooth_window=smooth_window)
    angles, pitch_err, roll_err = [], [], []
    for clip in library.clips:
        batch = sampler.sample_clip(clip, clean=clean)
        est = estimate_gravity(net, batch.uv[0].numpy(), batch.confidence[0].numpy(), flip=flip)
        true = batch.up[0].numpy().astype(np.float64)
        p, r = C.pitch_roll_deg(true)
        angles.append(float(angle_deg(est.up, true)))
        pitch_err.append(abs(est.pitch_deg - float(p)))
        roll_err.append(abs(est.roll_deg - float(r)))
    return {
        "clips": len(angles),
        "angle_median_deg": float(np.median(angles)), "angle_mean_deg": float(np.mean(angles)),
        "pitch_median_deg": float(np.median(pitch_err)), "pitch_mean_deg": float(np.mean(pitch_err)),
        "roll_median_deg": float(np.median(roll_err)), "roll_mean_deg": float(np.mean(roll_err)),
    }


@torch.no_grad()
def score_contacts(net: ContactNet, library: MotionLibrary, cameras: C.CameraRanges = C.WIDE_CAMERAS,
                   seed: int = 2020, clean: bool = False, jitter: float = 0.0, smooth_window: int = 0) -> dict:
    """Contact F1 per foot (p > 0.5, `world_eval.f1`) over every clip of `library`, each seen once
    by a seeded random camera (the cameras `world_eval.evaluate_world` uses with this seed),
    and the share of frames in contact, labelled and predicted."""
    from .world_eval import f1

    sampler = _sampler(library, cameras, seed, evaluation=True, jitter=jitter, smooth_window=smooth_window)
    said, truth = [], []
    for clip in library.clips:
        batch = sampler.sample_clip(clip, clean=clean)
        said.append(estimate_contacts(net, batch.uv[0].numpy(), batch.confidence[0].numpy()) > 0.5)
        truth.append(batch.contacts[0].numpy() > 0.5)
    p, t = np.concatenate(said), np.concatenate(truth)
    return {"clips": len(said), "frames": int(len(p)), "f1_right": f1(p[:, 0], t[:, 0]), "f1_left": f1(p[:, 1], t[:, 1]),
            "contact_share_true": float(t.mean()), "contact_share_said": float(p.mean())}


def _gravity_loss(net: GravityNet, uv: torch.Tensor, conf: torch.Tensor, up: torch.Tensor,
                  batch: Batch) -> tuple[torch.Tensor, float]:
    per_frame, weight = net(uv, conf)
    pooled = pool(per_frame, weight)
    # The clip's pooled estimate is what inference uses; the per-frame term keeps every
    # frame's prediction meaningful so that the pooling weights have something to choose.
    loss = (1.0 - (pooled * up).sum(-1)).mean() + 0.25 * (1.0 - (per_frame * up[:, None]).sum(-1)).mean()
    return loss, float(angle_deg(pooled.detach().numpy(), up.numpy()).mean())


def _contact_loss(net: ContactNet, uv: torch.Tensor, conf: torch.Tensor, up: torch.Tensor,
                  batch: Batch) -> tuple[torch.Tensor, float]:
    logits = net(uv, conf)
    loss = nn.functional.binary_cross_entropy_with_logits(logits, batch.contacts)
    agree = ((logits.detach() > 0) == (batch.contacts > 0.5)).float().mean()
    return loss, float(agree)


@dataclass(frozen=True)
class ViewTask:
    """What one view network learns: its class, loss `(net, uv, conf, up, batch) -> (loss, batch
    metric)` (uv, conf and up rectified, `rectified`), validation score, and weights file."""

    name: str
    net: Callable[[ViewNetConfig], ViewNet]
    loss: Callable[..., tuple[torch.Tensor, float]]
    metric: str  # what the batch metric is, for the log
    score: Callable[[ViewNet, MotionLibrary], dict]
    save: Callable[[ViewNet, Path, dict], None]
    load: Callable[[Path], ViewNet]
    weights_name: str
    # Share of still windows (one frame held, `SamplerConfig.hold_probability`). 0 for the
    # contact network: a held frame keeps its label, and a foot caught moving near the floor
    # would be labelled off the floor while it stands still there.
    hold_probability: float = 0.0


TASKS = {
    "gravity": ViewTask("gravity", GravityNet, _gravity_loss, "batch angle (deg)", score_gravity, save_gravity,
                        load_gravity, "gravity.pt",
                        hold_probability=0.25),
    "contacts": ViewTask("contacts", ContactNet, _contact_loss, "batch agreement", score_contacts, save_contacts,
                         load_contacts, "contacts.pt"),
}


def train(library: MotionLibrary, out: Path, config: ViewTrainConfig = ViewTrainConfig(),
          net_config: ViewNetConfig = ViewNetConfig(), resume: bool = False,
          val_library: MotionLibrary | None = None, log=print, init_from: Path | None = None,
          task: ViewTask = TASKS["gravity"]) -> ViewNet:
    """Train (or `resume`) the view network of `task`; checkpoints in `out`. Returns the trained
    net. init_from: start from these weights of the task (fine-tune; fresh optimiser and schedule);
    weights of an older feature version are grown to `net_config.features` first
    (`view_net.with_appended_inputs`)."""
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(config.seed)
    hold = task.hold_probability if config.hold_probability is None else config.hold_probability
    sampler = _sampler(library, config.cameras, config.seed, hold_probability=hold,
                       upper_body_swap=config.upper_body_swap, tempo=config.tempo, jitter=config.jitter,
                       smooth_window=config.smooth_window)
    net = task.net(net_config)
    opt = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=1e-4)
    step, elapsed = 0, 0.0
    last = out / "last.pt"
    if resume and last.exists():
        state = torch.load(last, map_location="cpu", weights_only=False)
        if state.get("task", "gravity") != task.name:
            raise ValueError(f"{last} is a checkpoint of the {state.get('task', 'gravity')} network, not {task.name}")
        net.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        sampler.load_state_dict(state["sampler"])
        step, elapsed = int(state["step"]), float(state["elapsed"])
        log(f"resumed at step {step} ({elapsed / 60:.1f} min)")
    elif init_from is not None:
        start = task.load(init_from)
        state = start.state_dict()
        if start.config.features != net_config.features:  # new features appended, their weights zero
            state = with_appended_inputs(state, start.config.features, net_config.features)
        net.load_state_dict(state)
        log(f"starting from {init_from}")
    else:
        fit_feature_statistics(net, sampler)

    def save_checkpoint() -> None:
        torch.save({"task": task.name, "model": net.state_dict(), "optimizer": opt.state_dict(),
                    "sampler": sampler.state_dict(), "step": step, "elapsed": elapsed,
                    "config": net_config.to_dict()}, out / "last.tmp")
        (out / "last.tmp").replace(last)

    budget = None if config.minutes is None else 60.0 * config.minutes
    net.train()
    t0 = time.monotonic() - elapsed
    history = []
    while step < config.steps and (budget is None or elapsed < budget):
        progress = step / config.steps if budget is None else max(step / config.steps, elapsed / budget)
        for group in opt.param_groups:
            group["lr"] = config.lr * 0.5 * (1.0 + math.cos(math.pi * min(progress, 1.0)))
        batch = sampler.sample(config.batch_size)
        uv, conf, up = rectified(batch)
        loss, metric = task.loss(net, uv, conf, up, batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        elapsed = time.monotonic() - t0
        if step % 50 == 0:
            history.append({"step": step, "minutes": elapsed / 60, "loss": float(loss.detach()), "metric": metric})
            log(f"step {step} {elapsed / 60:.1f} min loss {float(loss.detach()):.4f} {task.metric} {metric:.3f}")
        if step % config.checkpoint_every == 0:
            save_checkpoint()
    save_checkpoint()
    net.eval()
    metadata = {"task": task.name, "steps": step, "minutes": elapsed / 60, "cameras": repr(config.cameras),
                "hold_probability": hold, "upper_body_swap": config.upper_body_swap,
                "tempo": list(config.tempo) if config.tempo else None, "init_from": str(init_from) if init_from else None,
                "jitter": config.jitter, "smooth_window": config.smooth_window,
                "training_clips": len(library.clips), "training_frames": library.num_frames}
    if val_library is not None:
        metadata["validation"] = task.score(net, val_library, smooth_window=config.smooth_window)
        log(json.dumps(metadata["validation"]))
    task.save(net, out / task.weights_name, metadata)
    (out / "history.json").write_text(json.dumps(history))
    return net


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", choices=sorted(TASKS), default="gravity", help="which view network to train")
    ap.add_argument("--data", nargs="+", required=True)
    ap.add_argument("--val", nargs="*", default=[])
    ap.add_argument("--out", required=True)
    ap.add_argument("--cache", default=None)
    ap.add_argument("--steps", type=int, default=ViewTrainConfig.steps)
    ap.add_argument("--minutes", type=float, default=None)
    ap.add_argument("--batch-size", type=int, default=ViewTrainConfig.batch_size)
    ap.add_argument("--lr", type=float, default=ViewTrainConfig.lr)
    ap.add_argument("--channels", type=int, default=ViewNetConfig.channels)
    ap.add_argument("--dilations", default=",".join(str(d) for d in ViewNetConfig.dilations),
                    help="dilations of the k=3 blocks, e.g. 1,2,4,8 (receptive field 1 + 2 x their sum)")
    ap.add_argument("--features", type=int, default=ViewNetConfig.features, choices=(2, 4),
                    help="preprocessing version (model.preprocess): 2, or 4 to also see the root's place in the "
                         "image and the body's size per frame")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--init-from", default=None, help="start from these weights of the task")
    ap.add_argument("--hold-probability", type=float, default=None,
                    help="share of still windows (default: the task's, 0.25 for gravity, 0 for contacts)")
    ap.add_argument("--upper-body-swap", type=float, default=0.0, metavar="P",
                    help="share of windows whose spine, head and arms come from a second window (default 0)")
    ap.add_argument("--tempo", default=None, metavar="SLOWEST,FASTEST",
                    help="play the windows at speeds drawn log-uniform in this range, e.g. 0.8,1.25 (default: as recorded)")
    ap.add_argument("--jitter", type=float, default=0.0, metavar="X",
                    help="shake the noisy windows' 2D as a real detector does, X times the measured level "
                         "(model/detector_jitter.json; default 0: the paper's noise only)")
    ap.add_argument("--smooth-keypoints", type=int, default=0, metavar="N",
                    help="smooth every window's 2D over N frames as inference smooths it (7), and the validation "
                         "score's too (default 0: as drawn)")
    a = ap.parse_args(argv)
    if a.jitter < 0:
        ap.error(f"--jitter must be 0 or more, got {a.jitter:g}")
    if a.smooth_keypoints > 1 and a.smooth_keypoints % 2 == 0:
        ap.error(f"--smooth-keypoints must be 0 or an odd number of frames, got {a.smooth_keypoints}")
    if not 0.0 <= a.upper_body_swap <= 1.0:
        ap.error(f"--upper-body-swap must lie in [0, 1], got {a.upper_body_swap:g}")
    tempo = None
    if a.tempo:
        try:
            tempo = tuple(float(x) for x in a.tempo.split(","))
        except ValueError:
            tempo = ()
        if len(tempo) != 2 or not 0.0 < tempo[0] <= tempo[1]:
            ap.error(f"--tempo must be two speeds SLOWEST,FASTEST with 0 < SLOWEST <= FASTEST, got {a.tempo!r}")
    torch.set_num_threads(a.threads)
    cache = Path(a.cache) if a.cache else None
    lib = build_library([Path(p) for p in a.data], cache_dir=cache)
    val = build_library([Path(p) for p in a.val], cache_dir=cache) if a.val else None
    task = TASKS[a.task]
    cfg = ViewTrainConfig(steps=a.steps, batch_size=a.batch_size, lr=a.lr, minutes=a.minutes, seed=a.seed,
                          hold_probability=a.hold_probability, upper_body_swap=a.upper_body_swap, tempo=tempo,
                          jitter=a.jitter, smooth_window=a.smooth_keypoints)
    train(lib, Path(a.out), cfg, ViewNetConfig(channels=a.channels, dilations=tuple(int(d) for d in a.dilations.split(",")),
                                               features=a.features),
          resume=a.resume, val_library=val,
          log=lambda s: print(s, flush=True), init_from=Path(a.init_from) if a.init_from else None,
          task=task)


if __name__ == "__main__":
    main()
