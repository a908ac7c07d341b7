"""Refit E_Q's two contact outputs to the training labels, with every other weight frozen.

    python -m model.contact_refit weights/motionet_default.pt --out W.pt [--cameras default]
        [--data ../shared/data/mocap/train] [--cache cache/mocap] [--batches 300] [--seed 0]
        [--contact-threshold 0.7]

Why: the contact labels changed (issue #18's label review: a foot standing on its ball with the
heel raised now counts as planted, `model.mocap.features.foot_contacts`), and a network trained
on the old labels misses those stances. E_Q's contact logits are two rows of its last k=1
convolution, a linear read-out of features that the rotations and depth share. Refitting only
those two rows (2 x (channels + 1) numbers) is a logistic regression on frozen features: it
takes a minute instead of hours of training, and it leaves every other output of the network
bit-identical, so the pose, the skeleton and the depth (and every pose number of `evaluate`)
stay exactly what they were.

The samples are drawn the way the network's own training drew them (its stored training
configuration: cameras, detector noise, mirrored and short clips), with the network in eval
mode, as at inference. The fit starts from the current rows and minimises the mean binary
cross-entropy over every sampled frame with L-BFGS (torch.optim.LBFGS: a convex problem of a
few hundred unknowns, where a quasi-Newton method converges in tens of iterations; scikit-learn
would add a dependency for one call). A small L2 pull towards the current rows keeps the
solution unique where features are collinear.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import torch

from . import checkpoint as CK
from . import skeleton as S
from .errors import InputError
from .network import MotioNet
from .world_eval import f1

CONTACT_ROWS = slice(S.NUM_ROTATED * 4 + 1, S.NUM_ROTATED * 4 + 3)  # (right, left) logits of E_Q's head
L2_TO_START = 1e-4


@dataclass(frozen=True)
class RefitReport:
    """How the refit changed the contact read-out. Losses are mean BCE per (frame, foot) on the
    fitting samples (`fit_*`) and on as many fresh samples (`held_*`); shares are of
    (frame, foot) labelled / predicted (p > 0.5) in contact on the fresh samples."""

    frames: int
    fit_loss_before: float
    fit_loss_after: float
    held_loss_before: float
    held_loss_after: float
    held_f1_before: float
    held_f1_after: float
    label_share: float
    predicted_share_before: float
    predicted_share_after: float


def head_features(net: MotioNet, uv: torch.Tensor, confidence: torch.Tensor,
                  up: torch.Tensor | None = None) -> torch.Tensor:
    """E_Q's last hidden features `(B, T, C)`: the input of its k=1 head, whose contact rows
    give the contact logits (`RotationEncoder.forward`). up: the camera's up `(B, 3)`, for a
    network that reads it."""
    seen: list[torch.Tensor] = []
    hook = net.rotation.head.register_forward_hook(lambda _m, args, _out: seen.append(args[0]))
    try:
        net(uv, confidence, up)
    finally:
        hook.remove()
    return seen[0].transpose(1, 2).float()


def sample_features(net: MotioNet, sampler, batches: int, batch_size: int = 16) -> tuple[torch.Tensor, torch.Tensor]:
    """`(N, C)` head features and `(N, 2)` 0/1 labels of every frame of `batches` training
    batches of `sampler` (a `model.sampler.Sampler`), the network in eval mode."""
    net.eval()
    feats, labels = [], []
    with torch.no_grad():
        for _ in range(batches):
            batch = sampler.sample(batch_size)
            h = head_features(net, batch.uv, batch.confidence, batch.up)
            feats.append(h.reshape(-1, h.shape[-1]))
            labels.append(batch.contacts.reshape(-1, 2).float())
    return torch.cat(feats), torch.cat(labels)


def _bce(w: torch.Tensor, b: torch.Tensor, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return torch.nn.functional.binary_cross_entropy_with_logits(x @ w.T + b, y)


def _f1(w: torch.Tensor, b: torch.Tensor, x: torch.Tensor, y: torch.Tensor) -> tuple[float, float]:
    """F1 of the read-out (p > 0.5) against the labels, both feet pooled, and its share said in contact."""
    said = ((x @ w.T + b) > 0).numpy()
    return f1(said, (y > 0.5).numpy()), float(said.mean())


def fit_contact_rows(w0: torch.Tensor, b0: torch.Tensor, x: torch.Tensor, y: torch.Tensor,
                     iterations: int = 200) -> tuple[torch.Tensor, torch.Tensor]:
    """Logistic regression `(2, C)` weights and `(2,)` biases on features `x (N, C)` and labels
    `y (N, 2)`, from (w0, b0), with an L2 pull of `L2_TO_START` towards them."""
    w = w0.detach().clone().requires_grad_(True)
    b = b0.detach().clone().requires_grad_(True)
    opt = torch.optim.LBFGS([w, b], lr=1.0, max_iter=iterations, tolerance_grad=1e-9, tolerance_change=1e-12,
                            history_size=20, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss = _bce(w, b, x, y) + L2_TO_START * ((w - w0) ** 2).sum()
        loss.backward()
        return loss

    opt.step(closure)
    return w.detach(), b.detach()


def refit_contacts(obj: dict, sampler, batches: int = 300, batch_size: int = 16) -> tuple[dict, RefitReport]:
    """A weights dict (`checkpoint.load_dict`) whose E_Q contact rows are refitted on
    `batches` training batches of `sampler`, checked on as many fresh ones. Every other tensor
    of `obj["model"]` is returned unchanged (the same objects)."""
    net = CK.network_from_dict(obj)
    x, y = sample_features(net, sampler, batches, batch_size)
    x_held, y_held = sample_features(net, sampler, batches, batch_size)
    head = net.rotation.head
    w0 = head.weight.detach()[CONTACT_ROWS, :, 0].clone()
    b0 = head.bias.detach()[CONTACT_ROWS].clone()
    w, b = fit_contact_rows(w0, b0, x, y)
    state = dict(obj["model"])
    weight = state["rotation.head.weight"].clone()
    bias = state["rotation.head.bias"].clone()
    weight[CONTACT_ROWS, :, 0] = w.to(weight.dtype)
    bias[CONTACT_ROWS] = b.to(bias.dtype)
    state["rotation.head.weight"], state["rotation.head.bias"] = weight, bias
    # Score what is actually stored (fp16 weights round the fitted rows).
    w_st, b_st = weight[CONTACT_ROWS, :, 0].float(), bias[CONTACT_ROWS].float()
    with torch.no_grad():
        f1_before, share_before = _f1(w0, b0, x_held, y_held)
        f1_after, share_after = _f1(w_st, b_st, x_held, y_held)
        report = RefitReport(
            frames=int(x.shape[0]),
            fit_loss_before=float(_bce(w0, b0, x, y)), fit_loss_after=float(_bce(w_st, b_st, x, y)),
            held_loss_before=float(_bce(w0, b0, x_held, y_held)),
            held_loss_after=float(_bce(w_st, b_st, x_held, y_held)),
            held_f1_before=f1_before, held_f1_after=f1_after, label_share=float(y_held.mean()),
            predicted_share_before=share_before, predicted_share_after=share_after)
    return {**obj, "model": state}, report


def main(argv: Sequence[str] | None = None) -> None:
    from .library import CACHE_VERSION, SHARED_MOCAP, build_library
    from .sampler import Sampler
    from .train import TrainConfig, Trainer

    ap = argparse.ArgumentParser(description="Refit a MotioNet's contact outputs to the training labels, all else frozen.")
    ap.add_argument("weights", type=Path, help="a motionet weights file")
    ap.add_argument("--out", type=Path, required=True, help="weights file to write")
    ap.add_argument("--data", type=Path, action="append", default=None, help="training mocap (repeatable)")
    ap.add_argument("--cache", type=Path, default=None, help="cache of parsed clips")
    ap.add_argument("--cameras", default=None, help="training cameras (default: those the network was trained with)")
    ap.add_argument("--batches", type=int, default=300, help="batches of 16 training windows to fit on")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--contact-threshold", type=float, default=None,
                    help="the contact probability the refitted network's users should count as planted, stored in the "
                         "file's metadata (`Predictor.contact_threshold`); default: none stored (0.5)")
    a = ap.parse_args(argv)
    if a.contact_threshold is not None and not 0.0 < a.contact_threshold < 1.0:
        raise SystemExit(f"motionet: --contact-threshold must lie strictly between 0 and 1, got {a.contact_threshold}")
    try:
        obj = CK.load_dict(a.weights)
        stored = dict(obj.get("train_config") or {})
        cameras = a.cameras or stored.get("cameras", "default")
        config = TrainConfig(data=(), out="", cameras=cameras, upper_body_swap=float(stored.get("upper_body_swap", 0.0)))
        library = build_library(a.data or [SHARED_MOCAP / "train"], cache_dir=a.cache)
        torch.manual_seed(a.seed)
        sampler = Sampler(library, Trainer.sampler_config(config), seed=a.seed)
        out, report = refit_contacts(obj, sampler, a.batches)
    except InputError as exc:
        raise SystemExit(f"motionet: {exc}") from None
    meta = dict(out.get("metadata") or {})
    meta["contacts_refitted"] = {
        "how": "python -m model.contact_refit: E_Q's contact rows only, every other weight unchanged",
        "labels": f"model.mocap.features.foot_contacts with the toes, held (cache version {CACHE_VERSION})",
        "cameras": cameras, "batches": a.batches, "seed": a.seed, **{k: round(v, 5) if isinstance(v, float) else v
                                                                    for k, v in vars(report).items()}}
    if a.contact_threshold is not None:
        meta["contact_threshold"] = a.contact_threshold
    CK.save_atomic({**out, "metadata": meta}, a.out)
    print(f"wrote {a.out}: contact rows refitted on {report.frames} frames ({cameras} cameras)")
    print("  held-out BCE %.4f -> %.4f, F1 %.3f -> %.3f, predicted in contact %.3f -> %.3f (labels %.3f)" % (
        report.held_loss_before, report.held_loss_after, report.held_f1_before, report.held_f1_after,
        report.predicted_share_before, report.predicted_share_after, report.label_share))


if __name__ == "__main__":
    main()
