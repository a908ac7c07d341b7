"""The baseline MotioNet has to beat (issue 20): a plain VideoPose3D-style position lifter,
trained on the same data for the same time and scored by the same `motionet evaluate` code.

    python bench/position_lifter.py train --out runs/lifter --minutes 60 [--threads 1] [--resume]
    python bench/position_lifter.py evaluate runs/lifter/lifter.pt [--motionet WEIGHTS ...]
                                    [--val DIR] [--json bench/results/position_lifter.json]

What is shared with MotioNet, so that only the model differs:
- the training samples: `model.sampler.Sampler` with the default `SamplerConfig` that
  `motionet train` uses (the shared mocap re-posed on random real skeletons with per-bone
  scaling, mirrored, seen by the same random cameras, with the same simulated detector noise);
- the input: `model.preprocess.make_features` (feature version 2) and the same per-feature
  standardisation (`model.network.FeatureNorm`, statistics from `compute_feature_stats`);
- the position loss: `model.losses.position_loss` with MotioNet's end-effector weight, on the
  same root-relative camera-frame targets in skeleton units;
- the optimiser and schedule: Adam, cosine from 1e-3 to 5e-5 over `--minutes` of training wall
  time (MotioNet's `--minutes` schedule);
- test-time flip averaging, as `model.inference.Predictor` does;
- the scoring: `model.evaluate.evaluate` (the stature rescale, MPJPE, P-MPJPE, the subsets).

The lifter is the one the issue measured outside the project: dilated temporal convolutions
with 256 channels, a receptive field of 27 frames and about 0.58 M parameters (VideoPose3D,
Pavllo et al., CVPR 2019, uses 1024 channels; the issue's lifter had 565 k parameters). It
outputs joint positions only, so it has no skeleton, rotations, depth or contacts: those
metrics are NaN in its report, and it has no 2D fit.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402

from model import skeleton as S  # noqa: E402
from model.library import SHARED_MOCAP  # noqa: E402
from model.network import FeatureNorm, conv_block  # noqa: E402
from model.preprocess import NUM_FEATURES, feature_missing_mask, make_features, with_mirror_image  # noqa: E402



@dataclass(frozen=True)
class LifterConfig:
    channels: int = 256
    dilations: tuple[int, ...] = (3, 9)  # residual blocks after a k=3 input layer: RF 1 + 2 + 6 + 18 = 27
    dropout: float = 0.25  # VideoPose3D's
    features: int = 2  # preprocessing version, as MotioNet's default


class PositionLifter(nn.Module):
    """2D keypoints `(B, T, 17, 2)` + confidences `(B, T, 17)` -> root-relative joint positions
    `(B, T, 17, 3)` in skeleton units (camera frame; the root row is zero)."""

    def __init__(self, cfg: LifterConfig = LifterConfig()):
        super().__init__()
        self.config = cfg
        c = cfg.channels
        self.norm = FeatureNorm(NUM_FEATURES[cfg.features])
        self.expand = conv_block(NUM_FEATURES[cfg.features], c, 3, cfg.dropout)
        self.blocks = nn.ModuleList(
            nn.Sequential(conv_block(c, c, 3, cfg.dropout, d), conv_block(c, c, 1, cfg.dropout)) for d in cfg.dilations
        )
        self.head = nn.Conv1d(c, (S.NUM_JOINTS - 1) * 3, 1)

    def forward(self, uv: torch.Tensor, confidence: torch.Tensor) -> torch.Tensor:
        v = self.config.features
        h = self.expand(self.norm(make_features(uv, confidence, v), feature_missing_mask(confidence, v)))
        for block in self.blocks:
            h = h + block(h)
        out = self.head(h).transpose(1, 2)  # (B, T, 48)
        B, T = out.shape[:2]
        joints = out.reshape(B, T, S.NUM_JOINTS - 1, 3)
        return torch.cat([torch.zeros(B, T, 1, 3, dtype=joints.dtype), joints], dim=2)


def receptive_field(cfg: LifterConfig) -> int:
    return 3 + 2 * sum(cfg.dilations)


class LifterPredictor:
    """`model.evaluate.PositionPredictor` for a trained lifter, with test-time flip averaging."""

    refine = None

    def __init__(self, net: PositionLifter, source: str):
        self.net = net.eval()
        self.source = source

    @torch.no_grad()
    def predict_positions(self, uv: np.ndarray, confidence: np.ndarray) -> np.ndarray:
        both_uv, both_conf = with_mirror_image(uv, confidence)
        out = self.net(torch.tensor(both_uv, dtype=torch.float32),
                       torch.tensor(both_conf, dtype=torch.float32)).numpy().astype(np.float64)
        back = out[1][:, list(S.MIRROR)] * np.array([-1.0, 1.0, 1.0])
        return 0.5 * (out[0] + back)


def load_lifter(path: Path) -> PositionLifter:
    obj = torch.load(path, map_location="cpu", weights_only=True)
    cfg = obj["config"]
    net = PositionLifter(LifterConfig(**{**cfg, "dilations": tuple(cfg["dilations"])}))
    net.load_state_dict(obj["model"])
    return net


def train(args: argparse.Namespace) -> int:
    from model import losses as L
    from model.atomic import atomic_path
    from model.library import build_library
    from model.sampler import Sampler, SamplerConfig
    from model.train import compute_feature_stats

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    library = build_library([Path(d) for d in args.data], cache_dir=Path(args.cache) if args.cache else None)
    sampler = Sampler(library, SamplerConfig(), seed=args.seed * 1000)  # motionet train's default samples
    net = PositionLifter(LifterConfig(channels=args.channels))
    optim = torch.optim.Adam(net.parameters(), lr=args.lr)
    ckpt = out / "lifter.pt"
    step, elapsed, history = 0, 0.0, []
    if args.resume and ckpt.is_file():
        obj = torch.load(ckpt, map_location="cpu", weights_only=False)
        net.load_state_dict(obj["model"])
        optim.load_state_dict(obj["optimizer"])
        sampler.load_state_dict(obj["sampler"])
        step, elapsed, history = obj["step"], obj["elapsed_seconds"], obj["history"]
        print(f"resumed at step {step}, {elapsed / 60:.1f} min done", flush=True)
    else:
        compute_feature_stats(net, sampler)
    print(f"lifter: {sum(p.numel() for p in net.parameters()):,} parameters, receptive field "
          f"{receptive_field(net.config)} frames; {len(library.clips)} clips, {library.num_frames:,} frames; "
          f"cosine over {args.minutes:g} min", flush=True)
    budget = 60.0 * args.minutes

    def save() -> None:
        with atomic_path(ckpt) as tmp:
            torch.save({"model": net.state_dict(), "optimizer": optim.state_dict(), "sampler": sampler.state_dict(),
                        "config": {**asdict(net.config), "dilations": list(net.config.dilations)},
                        "step": step, "elapsed_seconds": elapsed, "history": history,
                        "command": common.command_line(),
                        "machine": json.loads(json.dumps(common.machine_info(), default=str))}, tmp)

    net.train()
    window_loss, window_start = [], time.perf_counter()
    while elapsed < budget:
        t0 = time.perf_counter()
        lr = args.lr_final + 0.5 * (args.lr - args.lr_final) * (1.0 + math.cos(math.pi * min(elapsed / budget, 1.0)))
        for group in optim.param_groups:
            group["lr"] = lr
        batch = sampler.sample(args.batch_size)
        loss = L.position_loss(net(batch.uv, batch.confidence), batch.positions, L.LossWeights().end_effector)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        elapsed += time.perf_counter() - t0
        step += 1
        window_loss.append(float(loss.detach()))
        if step % 100 == 0:
            history.append({"step": step, "elapsed_seconds": elapsed, "loss": float(np.mean(window_loss)), "lr": lr})
            print(f"step {step:6d} {elapsed / 60:6.1f} min  loss {np.mean(window_loss):.4f}  lr {lr:.2e}  "
                  f"{100 / (time.perf_counter() - window_start):.1f} steps/s", flush=True)
            window_loss, window_start = [], time.perf_counter()
        if step % args.checkpoint_every == 0:
            save()
    save()
    print(f"done: {step} steps in {elapsed / 60:.1f} min of training -> {ckpt}", flush=True)
    return 0


def evaluate(args: argparse.Namespace) -> int:
    from model.evaluate import evaluate as run_evaluation
    from model.inference import load_predictor
    from model.library import build_library

    torch.set_num_threads(args.threads)
    library = build_library([Path(d) for d in args.val], cache_dir=Path(args.cache) if args.cache else None)
    reports = {}
    for path in args.lifter:
        reports[f"lifter {path}"] = run_evaluation(library, LifterPredictor(load_lifter(Path(path)), str(path)))
    for path in args.motionet:
        weights = None if path == "shipped" else Path(path)
        for refine in (False, True):
            name = f"motionet {path}{' + 2D fit' if refine else ''}"
            reports[name] = run_evaluation(library, load_predictor(weights, refine=refine))
    rows = []
    for name, r in reports.items():
        short, bent = r.subsets_noisy["short_clips"], r.subsets_noisy["non_upright"]
        rows.append([name, f"{r.clean.mpjpe_mm:.1f} / {r.noisy.mpjpe_mm:.1f}", f"{r.clean.pmpjpe_mm:.1f} / {r.noisy.pmpjpe_mm:.1f}",
                     f"{short.pmpjpe_mm:.1f} ({short.clips} clips)" if short.pmpjpe_mm is not None else "-",
                     f"{bent.pmpjpe_mm:.1f} ({bent.frames} fr)" if bent.pmpjpe_mm is not None else "-"])
    table = common.print_table(["predictor", "MPJPE clean / noisy", "P-MPJPE clean / noisy",
                                "P-MPJPE short clips, noisy", "P-MPJPE non-upright, noisy"], rows,
                               title=f"{len(library.clips)} clips, {library.num_frames} frames ({', '.join(args.val)})")
    common.write_json(Path(args.json) if args.json else None, {
        "bench": "position_lifter", "command": common.command_line(), "machine": common.machine_info(),
        "reports": {k: v.to_dict() for k, v in reports.items()}, "tables": [table]})
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train the lifter")
    t.add_argument("--out", required=True)
    t.add_argument("--data", nargs="+", default=[str(SHARED_MOCAP / "train")])
    t.add_argument("--cache", default=str(common.REPO / "cache" / "mocap"))
    t.add_argument("--minutes", type=float, default=60.0, help="training wall time the cosine anneals over")
    t.add_argument("--channels", type=int, default=LifterConfig.channels)
    t.add_argument("--batch-size", type=int, default=16)
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--lr-final", type=float, default=5e-5)
    t.add_argument("--threads", type=int, default=1)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--checkpoint-every", type=int, default=200)
    t.add_argument("--resume", action="store_true")
    e = sub.add_parser("evaluate", help="score lifters and MotioNet weights with model.evaluate")
    e.add_argument("lifter", nargs="*", help="lifter checkpoints (lifter.pt)")
    e.add_argument("--motionet", nargs="*", default=[], help="MotioNet weights or checkpoints ('shipped' for the default)")
    e.add_argument("--val", nargs="+", default=[str(SHARED_MOCAP / "val")])
    e.add_argument("--cache", default=str(common.REPO / "cache" / "mocap"))
    e.add_argument("--threads", type=int, default=1)
    e.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    return train(args) if args.command == "train" else evaluate(args)


if __name__ == "__main__":
    sys.exit(main())
