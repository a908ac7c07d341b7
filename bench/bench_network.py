"""MotioNet forward-pass throughput: torch eager against onnxruntime, same windows, same numbers.

    python bench/bench_network.py [--weights FILE] [--threads 2] [--lengths 300 3000 30000]
                                  [--runs 5] [--json bench/results/network.json]

What is timed: `model.inference.Predictor.predict_normalised` (feature making, E_S body over
overlapping windows, max-pool, bone head, E_Q per window: the whole network stage of
`motionet video` except the frame-rate resampling), on synthetic keypoints of T model frames
(speed does not depend on the values). Since inference averages each clip with its mirror
image (one batch of two), that is two forward passes per frame; "no flip" is the single pass.
Frames/s = T / median seconds. Also:
- the one-off costs of the onnx backend: export + check (cold cache) and session creation
  (warm cache), and the clip length from which onnxruntime's faster passes repay the sessions;
- E_Q/E_S window length sweep on the longest clip (WINDOW in model/inference.py);
- torch with the equal-length windows stacked into batches (is batching windows a gain?).
The test-time fit to the 2D keypoints that follows the network in `motionet video` (`model.refine`)
is switched off here (it is not the network) and timed by bench_refine.py.
Weights: --weights, else weights/motionet_default.pt, else runs/default/last.pt, else a
random-init network of the default size (256 channels, 2 stages): the speed is the same.
Target (issue "Performance"): >= 20,000 frames/s.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

TARGET_FPS = 20_000


def synthetic_input(T: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """uv `(T, 17, 2)` normalised image coordinates of a person drifting across the frame, and
    confidences `(T, 17)` in (0.3, 1] with a few missing joints (as detectors give)."""
    from model import skeleton as S

    rng = np.random.default_rng(seed)
    base = S.tpose_positions(np.full(10, 0.2))[:, :2] * np.array([0.25, -0.25])
    t = np.arange(T) / 30.0
    uv = base[None] + 0.01 * rng.standard_normal((T, 17, 2)) + 0.1 * np.sin(0.3 * t)[:, None, None]
    conf = rng.uniform(0.3, 1.0, (T, 17))
    conf[rng.random((T, 17)) < 0.02] = 0.0
    return uv, conf


def load(weights: Path | None, backend: str):
    """(predictor, label): the weights file, or a random-init network of the default
    TrainConfig size (256 channels, 2 stages) when weights is None."""
    import torch

    from model import inference as I
    from model.network import MotioNet, NetworkConfig

    if weights is not None:
        pred = I.load_predictor(weights, backend=backend, refine=False)  # the network alone
        cfg = pred.net.config
        return pred, f"{weights.name} ({cfg.channels} ch x {cfg.stages} stages)"
    torch.manual_seed(0)
    return I.Predictor(MotioNet(NetworkConfig(channels=256, stages=2)), source="random-init", backend=backend,
                       refine=None), "random init (256 ch x 2 stages)"


def throughput(pt, po, lengths: list[int], runs: int, label: str) -> tuple[list[list], list[dict]]:
    """Table rows and JSON records of torch vs onnx predict_normalised at each length."""
    rows, results = [], []
    for T in lengths:
        uv, conf = synthetic_input(T)
        n = runs if T <= 10_000 else max(3, runs // 2)
        t_torch = common.time_runs(lambda: pt.predict_normalised(uv, conf), runs=n)
        t_onnx = common.time_runs(lambda: po.predict_normalised(uv, conf), runs=n)
        pt.flip_average = False  # the single forward pass, without the mirrored clip
        t_single = common.time_runs(lambda: pt.predict_normalised(uv, conf), runs=n)
        pt.flip_average = True
        a, b = pt.predict_normalised(uv, conf), po.predict_normalised(uv, conf)
        diff = max(float(np.max(np.abs(x - y))) for x, y in zip(a, b))
        f_t, f_o = T / t_torch.median, T / t_onnx.median
        f_single = T / t_single.median
        rows.append([label, T, f_t, f_o, f_o / f_t, diff, "yes" if max(f_t, f_o) >= TARGET_FPS else "NO", f_single])
        results.append({"network": label, "frames": T, "torch": t_torch.to_dict(), "onnx": t_onnx.to_dict(),
                        "torch_single_pass": t_single.to_dict(), "torch_single_pass_fps": f_single,
                        "torch_fps": f_t, "onnx_fps": f_o, "onnx_over_torch": f_o / f_t, "max_abs_diff": diff})
    return rows, results


def batched_windows(pred, uv: np.ndarray, conf: np.ndarray, batch: int):
    """`predict_normalised` with the equal-length interior windows stacked `batch` at a time
    (the first and last windows, shorter or clipped, run alone). Same result, to compare speed."""
    import torch

    from model import inference as I

    net, W = pred.net, I.WINDOW
    m = I.receptive_field(net.config) + 8  # the margin `Predictor._predict_batch` uses
    with torch.no_grad():
        x = net.encode(torch.tensor(uv, dtype=torch.float32)[None], torch.tensor(conf, dtype=torch.float32)[None])
        T = x.shape[2]
        spans = [(s, min(T, s + W), max(0, s - m), min(T, s + W + m)) for s in range(0, T, W)]
        full = [sp for sp in spans if sp[3] - sp[2] == W + 2 * m]
        single = [sp for sp in spans if sp not in full]
        groups = [full[i:i + batch] for i in range(0, len(full), batch)] + [[sp] for sp in single]

        def run(f):
            outs = {}
            for g in groups:
                xb = torch.cat([x[:, :, lo:hi] for _, _, lo, hi in g])
                res = f(xb)
                for k, (s, e, lo, hi) in enumerate(g):
                    outs[s] = (res, k, s - lo, e - lo)
            return outs

        body = run(net.skeleton.body)
        pooled = torch.stack([r[k:k + 1, :, a:b].amax(dim=2) for r, k, a, b in body.values()]).amax(dim=0)
        bones = net.skeleton.bones_from_pooled(pooled)
        quats = []
        for g in groups:
            xb = torch.cat([x[:, :, lo:hi] for _, _, lo, hi in g])
            q, d, c = net.rotation(xb, bones.expand(len(g), -1))
            for k, (s, e, lo, hi) in enumerate(g):
                quats.append((s, q[k, s - lo:e - lo]))
        return bones[0].numpy(), torch.cat([q for _, q in sorted(quats, key=lambda p: p[0])]).numpy()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", type=Path, default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--lengths", type=int, nargs="+", default=[300, 3000, 30000])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--windows", type=int, nargs="*", default=[512, 1024, 2048, 4096])
    ap.add_argument("--batch", type=int, default=4, help="windows per batch in the batched variant")
    ap.add_argument("--no-default-size", action="store_true",
                    help="skip the random-init 256 ch x 2 stages network (the TrainConfig default)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(args.threads)
    from model import inference as I
    from model import onnx_backend as OB

    weights = args.weights if args.weights is not None else common.default_weights()
    machine = common.machine_info()
    pt, source = load(weights, "torch")
    po, _ = load(weights, "onnx")
    print(f"network: {source}; threads {args.threads}; window {I.WINDOW}", flush=True)

    # One-off costs of the onnx backend.
    ort_import = subprocess.run([sys.executable, "-c", "import time; t = time.perf_counter(); import onnxruntime; "
                                 "print(time.perf_counter() - t)"], capture_output=True, text=True)
    import_s = float(ort_import.stdout.strip() or "nan")
    with tempfile.TemporaryDirectory() as cache:
        t0 = time.perf_counter()
        OB.load_backend(pt.net, cache_dir=Path(cache), threads=args.threads)
        cold_s = time.perf_counter() - t0
        warm = common.time_runs(lambda: OB.load_backend(pt.net, cache_dir=Path(cache), threads=args.threads),
                                runs=3, warmup=0)
    diffs = OB.max_differences(pt.net, OB.load_backend(pt.net, threads=args.threads), (1, 7, 300, 3000))

    rows, results = throughput(pt, po, args.lengths, args.runs, source)
    if weights is not None and not args.no_default_size:
        pt2, label2 = load(None, "torch")
        po2, _ = load(None, "onnx")
        more_rows, more = throughput(pt2, po2, args.lengths, args.runs, label2)
        rows, all_results = rows + more_rows, results + more
    else:
        all_results = results
    table = common.print_table(["network", "frames T", "torch fr/s", "onnxruntime fr/s", "onnx / torch",
                                "max |diff|", f">= {TARGET_FPS:,} fr/s", "torch fr/s, no flip"], rows,
                               title=f"Network forward, predict_normalised, {args.threads} threads")

    # Break-even clip length for "auto": the sessions' creation against the per-frame gain.
    longest = results[-1]
    gain_per_frame = 1 / longest["torch_fps"] - 1 / longest["onnx_fps"]
    setup_s = import_s + warm.median
    breakeven = setup_s / gain_per_frame if gain_per_frame > 0 else float("inf")
    setup_rows = [["import onnxruntime (fresh process)", import_s],
                  ["export + check + sessions (cold cache)", cold_s],
                  ["sessions from the cache (warm)", warm.median],
                  ["max |onnx - torch|, T = 1, 7, 300, 3000", max(diffs.values())],
                  ["break-even clip, warm cache (model frames)", breakeven],
                  ["break-even clip, cold cache (model frames)", (import_s + cold_s) / gain_per_frame if gain_per_frame > 0 else float("inf")]]
    setup_table = common.print_table(["onnx backend one-off cost", "value (s or frames)"], setup_rows)

    # Window sweep on the longest clip.
    T = args.lengths[-1]
    uv, conf = synthetic_input(T)
    sweep_rows, sweep = [], []
    default_window = I.WINDOW
    for W in args.windows:
        I.WINDOW = W
        r = max(3, args.runs // 2)
        tt = common.time_runs(lambda: pt.predict_normalised(uv, conf), runs=r)
        to = common.time_runs(lambda: po.predict_normalised(uv, conf), runs=r)
        sweep_rows.append([W, T / tt.median, T / to.median])
        sweep.append({"window": W, "torch_fps": T / tt.median, "onnx_fps": T / to.median})
    I.WINDOW = default_window
    sweep_table = common.print_table(["WINDOW", "torch fr/s", "onnxruntime fr/s"], sweep_rows,
                                     title=f"Window length, {source}, T = {T}")

    # Batching equal windows (torch).
    ref_bones, ref_q = pt.predict_normalised(uv, conf)[:2]
    got_bones, got_q = batched_windows(pt, uv, conf, args.batch)
    batch_diff = max(float(np.max(np.abs(ref_bones - got_bones))), float(np.max(np.abs(ref_q - got_q))))
    tb = common.time_runs(lambda: batched_windows(pt, uv, conf, args.batch), runs=max(3, args.runs // 2))
    tw = common.time_runs(lambda: pt.predict_normalised(uv, conf), runs=max(3, args.runs // 2))
    batch_table = common.print_table(
        ["torch, T = %d" % T, "fr/s", "max |diff|"],
        [["one window at a time", T / tw.median, 0.0], [f"{args.batch} windows per batch", T / tb.median, batch_diff]])

    # Quaternion continuity before resampling (Predictor.predict): a plain per-frame loop (the
    # rule as first written) against the vectorised quaternion.np_qcontinuous now in use.
    from model.quaternion import np_qcontinuous

    def sequential(q: np.ndarray) -> np.ndarray:
        q = np.array(q, copy=True)
        for t in range(1, q.shape[0]):
            q[t] = np.where(np.sum(q[t] * q[t - 1], axis=-1, keepdims=True) < 0, -q[t], q[t])
        return q

    rng = np.random.default_rng(0)
    q = rng.normal(size=(18_000, 17, 4))
    t_loop = common.time_runs(lambda: sequential(q), runs=3)
    t_vec = common.time_runs(lambda: np_qcontinuous(q, axis=0), runs=3)
    same = bool(np.array_equal(sequential(q), np_qcontinuous(q, axis=0)))
    cont_table = common.print_table(
        ["quaternion continuity, 18,000 x 17 (10 min at 30 fps)", "seconds (median)", "identical"],
        [["per-frame loop (before)", t_loop.median, ""],
         ["np_qcontinuous, vectorised (after)", t_vec.median, same]])

    common.write_json(args.json, {
        "bench": "network", "command": common.command_line(), "machine": machine, "network": source,
        "threads": args.threads, "window": default_window, "results": all_results,
        "onnx_setup": {"import_s": import_s, "cold_s": cold_s, "warm": warm.to_dict(),
                       "max_abs_diff_by_T": diffs, "breakeven_frames_warm": breakeven},
        "window_sweep": sweep,
        "batched": {"batch": args.batch, "fps": T / tb.median, "unbatched_fps": T / tw.median, "max_abs_diff": batch_diff},
        "continuity": {"loop": t_loop.to_dict(), "vectorised": t_vec.to_dict(), "identical": same},
        "tables": [table, setup_table, sweep_table, batch_table, cont_table],
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
