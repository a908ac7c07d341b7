"""World-frame accuracy on held-out mocap seen by the widened cameras (`model.world_eval`):
today's path against its parts, in one run, so the gain of each part shows.

Variants (all with the shipped MotioNet weights and the 2D fit):
- before: the network on the keypoints as the camera saw them, no gravity estimate (world up
  from the foot contacts, else the camera's up axis) -- the behaviour before issue 18;
- virtual: MotioNet in a virtual camera that looks at the performer, no gravity;
- virtual+gravity, gravity: with the gravity estimate, the network's contacts only;
- gravity+contacts: what `motionet video` does now (no virtual camera for MotioNet, contacts
  also where a foot stays still on the floor, `postprocess.contacts`);
- oracle gravity: the true world up (not available to users): the pose's own share of the error;
- given: the true camera pitch and roll handed over as a user who knows them would
  (`--camera-pitch`, `--camera-roll`): like the oracle, but the network is chosen by the true
  pitch and the gravity network does not run;
- edges, edges+focal: gravity+contacts with a random man-made scene's straight edges seen by the
  true camera (`world_eval.clip_world_metrics(scene=...)`): the roll from them and the pitch
  bounded by them, as `motionet video` does; "+focal": the true focal length given too
  (`--focal`), so the edges set the pitch; "edges+known": the assumed focal length taken as known
  (as a focal length recorded in the file is, `--focal-scale` its error), so the edges set the
  pitch with it; "edges+scenefocal": the focal length from the scene's
  horizontal edges where they give one (`--focal-from-scene`); "edges@V:C": V posts and C clutter
  edges a frame instead of 12 and 20;
- any variant ending in "-planted": without `postprocess.planted` (contacts carried while the
  image shows the foot unmoved, the body slid along its camera ray onto the floor);
- any variant with "+view" in its name: also `contacts.still_in_view` (a foot still in the
  image and level with the other one is planted, whatever the depth says);
- any variant with "+nomirror" in its name: the 2D fit's depth reading kept, with no second fit
  from the upright depth mirror (`model.depth_mirror` off); "+mirror@N": only runs of at least N
  frames turned (`MirrorSettings.min_frames`, 10 by default);
- any variant with "+level" in its name: MotioNet in a virtual camera turned about its optical
  axis to take the gravity estimate's roll beyond 8 degrees out (`Predictor.level_roll`;
  "+level0": all of it);
- any variant with "+rule@SPEED:ABOVE_MM": the motion rule (`contacts.still_and_down`) with
  those limits (m/s, mm above the standing ankle height);
- foot IK as `motionet video` runs it (`postprocess.feet.FLOOR_IK_OPTIONS`: the body lifted or
  lowered onto the planted feet first), unless the name asks otherwise: "+legs": only the legs
  bend (the IK before section 20a); "+root": the root also moves across the floor; "+rooty": only
  its height; "+root~S" / "+rooty~S": the root's shift smoothed over S seconds instead of
  `foot_ik.ROOT_SMOOTH_S`; "+root4" / "+rooty4": the shift ramping over the legs' 4-frame blend
  instead of `foot_ik.ROOT_BLEND_S`; "+raised": pins keep their own height up to 0.10 m above
  the floor (`foot_ik(keep_raised_m=0.1)`);
- any variant with "+floorlevels" in its name: the feet held at another level where they stand
  there steadily (`postprocess.floor_levels`, `--floor-levels`) instead of one floor per clip;
- any variant with "+smoothN" in its name: the model inputs smoothed in time over N frames before
  any network or the 2D fit reads them (`Predictor.keypoint_window`, `model.keypoint_smoothing`;
  "+smooth1": not at all), "+smoothN@P": only where they shake more than P per mille of body
  height a frame (`Predictor.smooth_above`, 0: always);
- any variant with "net-contacts" in its name: the contact network (`model.contact_net`,
  `--contacts`) in place of E_Q's contact head, e.g. gravity+net-contacts+contacts.

    python bench/bench_world.py --val ../shared/data/mocap/val --cache cache/mocap \\
        [--gravity weights/gravity_default.pt] [--contacts RUN/contacts.pt] [--high-view W|none] [--subjects S ...]
        [--contact-thresholds 0.5,0.3] [--every N] [--max-clips N] [--noisy [--jitter X]] [--per-clip] \
        [--focal-scale R[,R2]] [--off-centre U,V] --json bench/results/world.json

`--jitter X` shakes the noisy 2D from frame to frame as a real detector does
(`model.detector_jitter`, fitted by `bench/fit_detector_jitter.py`), X times the measured level:
the paper's noise alone is 2-3 times quieter than the real keypoints (bench/RESULTS.md 42).

Runs that differ only in `--seed` are summarised over the draws by `bench/world_draws.py` (one draw of
57 cameras can hinge on one clip, bench/RESULTS.md 34).

`--focal-scale` fixes the lens class (bench/RESULTS.md 28 and 30: 1.587 a phone's main camera,
1.389 one with a stabilisation crop, 1.613 a webcam, 0.794 a phone's 2x camera, each read with
the default diagonal); `--off-centre` where the subject may sit (RESULTS 29).
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from dataclasses import replace
from pathlib import Path

import common  # noqa: E402  (puts the repository on sys.path)
from common import _cpu_model as cpu_name  # noqa: E402
from model import camera as C  # noqa: E402
from model.contact_net import load_contacts  # noqa: E402
from model.detector_jitter import measured_jitter  # noqa: E402
from model.gravity import load_gravity  # noqa: E402
from model.inference import load_predictor  # noqa: E402
from model.keypoint_definition import TorsoOffsets  # noqa: E402
from model.library import MotionLibrary, build_library  # noqa: E402
from model.postprocess import contacts as PC  # noqa: E402
from model.world_eval import evaluate_world  # noqa: E402


def ik_options(variant: str) -> dict:
    """`foot_ik` keyword arguments that a variant's name asks for (see the module docstring)."""
    if "+raised" in variant:
        return {"keep_raised_m": 0.1, **ik_options(variant.replace("+raised", ""))}
    if "+legs" in variant:
        return {"root_first": False}
    if "+root" not in variant:
        return {}
    options = {"root_first": True, "root_vertical_only": "+rooty" in variant}
    if "+root4" in variant or "+rooty4" in variant:
        options["root_blend_s"] = None
    if "+root" in variant and "~" in variant.split("+root", 1)[1].split("+")[0]:
        options["root_smooth_s"] = float(variant.split("+root", 1)[1].split("+")[0].split("~")[1])
    return options


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--val", default="../shared/data/mocap/val")
    ap.add_argument("--cache", default="cache/mocap")
    ap.add_argument("--weights", default=None)
    ap.add_argument("--gravity", default="weights/gravity_default.pt")
    ap.add_argument("--contacts", default="weights/contacts_default.pt", help="contact network weights")
    ap.add_argument("--high-view", default=None, metavar="WEIGHTS|none",
                    help="the network for clips filmed from above (model.view_experts); default: the shipped "
                         "one beside the shipped weights, none with --weights")
    ap.add_argument("--max-clips", type=int, default=0)
    ap.add_argument("--subjects", nargs="*", default=None, help="only these subjects' clips (e.g. of the training split)")
    ap.add_argument("--contact-thresholds", default="",
                    help="comma-separated contact thresholds (`Predictor.contact_threshold`), each variant run at each; "
                         "default: the weights' own")
    ap.add_argument("--every", type=int, default=1, help="take every N-th clip (a spread subset)")
    ap.add_argument("--noisy", action="store_true", help="simulated detector noise instead of clean 2D")
    ap.add_argument("--jitter", type=float, default=0.0, metavar="X",
                    help="with --noisy, also a real detector's frame-to-frame jitter (model/detector_jitter.json) "
                         "X times as strong (1: as measured)")
    ap.add_argument("--variants", default="before,gravity,gravity+contacts,oracle")
    ap.add_argument("--per-clip", action="store_true", help="also each clip's numbers in the JSON")
    ap.add_argument("--fit", default="", metavar="FIELD=VALUE,...",
                    help="the 2D fit's settings changed from RefineConfig() (bench/fit_settings.py)")
    ap.add_argument("--focal-scale", default=None, metavar="R[,R2]",
                    help="the assumed focal length over the true one, fixed at R or drawn in R..R2, instead of the "
                         "widened cameras' 0.8..1.25 (1.587: a phone's main camera read with the default diagonal)")
    ap.add_argument("--off-centre", default=None, metavar="U,V",
                    help="where the subject may sit, in focal lengths, instead of 0.35,0.18 (0.18,0.35: a portrait frame)")
    ap.add_argument("--torso-offsets", default=None, metavar="S,H",
                    help="the 2D shoulders and hips moved S and H torso lengths toward the head, as a detector "
                         "that marks them away from the mocap's joint centres would (model.keypoint_definition)")
    ap.add_argument("--seed", type=int, default=2020,
                    help="the cameras' seed (`world_eval.evaluate_world`); another seed draws views not seen before")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    cameras = C.WIDE_CAMERAS
    if a.focal_scale:
        lo, hi = (float(x) for x in (a.focal_scale.split(",") * 2)[:2])
        cameras = replace(cameras, focal_scale=(lo, hi))
    if a.off_centre:
        u, v = (float(x) for x in a.off_centre.split(","))
        cameras = replace(cameras, off_centre=(u, v))
    lib = build_library([Path(a.val)], cache_dir=Path(a.cache) if a.cache else None)
    clips = [c for c in lib.clips if a.subjects is None or c.subject in a.subjects][:: a.every]
    if a.max_clips:
        clips = clips[: a.max_clips]
    lib = MotionLibrary(clips=tuple(clips))
    results = {"cpu": cpu_name(), "clips": len(lib.clips), "frames": lib.num_frames, "clean": not a.noisy, "seed": a.seed, "fit": a.fit,
               "gravity_weights": a.gravity, "contact_weights": a.contacts, "high_view_weights": a.high_view,
               "torso_offsets": a.torso_offsets, "focal_scale": list(cameras.focal_scale), "off_centre": list(cameras.off_centre), "variants": {}}
    jitter = measured_jitter(a.jitter)
    if jitter is not None and not a.noisy:
        ap.error("--jitter adds to the simulated detector noise: give --noisy too")
    results["jitter"] = a.jitter
    thresholds = [float(t) for t in a.contact_thresholds.split(",")] if a.contact_thresholds else [None]
    runs = [(v, t) for v in a.variants.split(",") for t in thresholds]
    for variant, threshold in runs:
        name = variant if threshold is None else f"{variant}@{threshold:g}"
        pred = load_predictor(Path(a.weights) if a.weights else None, gravity_weights=None,
                              high_view_weights=a.high_view)
        if threshold is not None:
            pred.contact_threshold = threshold
        pred.refine = common.refine_config(a.fit)
        # The oracle aligns with the true up, but its network is still chosen by the estimate
        # (`model.view_experts`), as a user's would be: so it isolates the pose's own error.
        pred.gravity = (load_gravity(Path(a.gravity)) if "gravity" in variant or variant.startswith("edges")
                        or variant in ("oracle", "given") else None)
        pred.contact_net = load_contacts(Path(a.contacts)) if "net-contacts" in variant else None
        pred.rectify = variant.startswith("virtual")
        pred.level_roll = "+level" in variant
        if "+nomirror" in variant:  # the fit's depth reading left as it is (model.depth_mirror off)
            pred.depth_mirror = None
        elif "+mirror@" in variant:  # +mirror@N: runs of at least N frames turned
            from model.depth_mirror import MirrorSettings

            pred.depth_mirror = replace(MirrorSettings(), min_frames=int(variant.split("+mirror@")[1].split("+")[0]))
        view_rule = PC.still_in_view
        if "+view" in variant and "@" in variant:  # +view@SPEED:SECONDS: other still_in_view limits
            speed, seconds = (float(x) for x in variant.split("@")[1].split(":"))
            PC.still_in_view = functools.partial(view_rule, speed_tol=speed, min_seconds=seconds)
        rule = PC.still_and_down
        if "+rule@" in variant:  # +rule@SPEED:ABOVE_MM: other still_and_down limits
            speed, above = (float(x) for x in variant.split("+rule@")[1].split("+")[0].split(":"))
            PC.still_and_down = functools.partial(rule, speed_tol=speed, above_tol=above / 1000.0)
        if "+smooth" in variant:  # +smoothN[@P]: over N frames, where they shake more than P per mille
            window, _, above = variant.split("+smooth")[1].split("+")[0].partition("@")
            pred.keypoint_window = int(window)
            if above:
                pred.smooth_above = float(above) / 1000.0
        if "+level0" in variant:
            pred.level_roll_keep_deg = 0.0  # every degree of the estimate's roll taken out
        t0 = time.perf_counter()
        clips = [] if a.per_clip else None
        m = evaluate_world(lib, pred, clean=not a.noisy, seed=a.seed, cameras=cameras, oracle_gravity=variant == "oracle",
                           motion_contacts="+contacts" in variant or variant in ("oracle", "given")
                           or variant.startswith("edges"),
                           keep_planted=not variant.endswith("-planted"), view_contacts="+view" in variant,
                           ik_options=ik_options(variant),
                           per_clip=clips, given_tilt=variant == "given",
                           scene=variant.removesuffix("-planted") if variant.startswith("edges") else "",
                           torso_offsets=TorsoOffsets.parse(a.torso_offsets) if a.torso_offsets else None,
                           floor_levels="+floorlevels" in variant, jitter=jitter)
        PC.still_in_view, PC.still_and_down = view_rule, rule  # this variant's limits end with it
        results["variants"][name] = {**m.to_dict(), "seconds": round(time.perf_counter() - t0, 1)}
        print(name, json.dumps(results["variants"][name]), flush=True)
        if clips is not None:
            results["variants"][name]["per_clip"] = clips
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
