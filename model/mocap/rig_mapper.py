"""Map any humanoid mocap rig onto the project's 17-joint skeleton (model/skeleton.py), by its
structure first and its joint names second, and tell the file's units, up axis and scale.

    mapped = map_rig(clip)                 # MappedClip: (T, 17, 3) metres, Y-up, human-sized
    mapped.mapping.describe()              # which rig joint gives each project joint, and why

Why structure first: names mislead across conventions. In CMU's BVH conversion `LeftShoulder`
is the humerus head, in Mixamo it is the clavicle; in BVH a joint is named after the bone that
starts at it, in Acclaim after the bone that ends at it ("lfemur" is the knee). The skeleton's
shape does not lie, so the mapper reads it from the posed joint positions (not the rest pose:
iClone stores offsets in rotated bone frames, its rest pose is not human-shaped):

1. Collapse joints that sit on their parent (zero-length helpers such as CMU's `LHipJoint` or
   CC_Base's `FacialBone`, zero-length End Sites) into one node: `_Graph`.
2. Limb chains: from a node, follow the child with the largest subtree (a twist bone or a decoy
   leaf loses to the real limb; ties go to the child reaching farthest). A limb is two consecutive long
   bones: the pair of consecutive segments whose shorter one is longest (thigh + shank;
   upper arm + forearm). Two sibling subtrees whose limbs agree to 20 % are a mirror pair.
3. Legs = the mirror pair with the longest limbs; arms = the longest other pair, outside the legs,
   whose limbs are 30-110 % of the legs'. Names vote here only, by token synonyms (`limb_kind`:
   thigh / upleg / upperleg / femur / hip ... against clavicle / collar / shldr / humerus ...):
   a pair named arms is preferred as the arms (up to 250 % of the legs), and a longest pair named
   arms gives way to a pair named legs, so long-armed characters map; opaque names cannot do that. Hip, knee, ankle: the long pair's joints (the first
   joint after the ankle is the toe). Shoulder, elbow, wrist: the consecutive pair closest to human
   proportions (upper arm 0.32, forearm 0.245 of thigh + shank, the shared CMU/HDM05 subjects),
   scaled by the arm's own size, which tells a clavicle from a humerus whatever the names say
   (a ratio of the two alone does not: HDM05's clavicles are 0.83 of its humeri).
4. Head: the chain from the arms' branching node that is not an arm. Its first node with eyes
   (a mirror pair) or three or more children is the skull: project `neck` (base of the skull).
   Project `head` is a child leaf on the neck's axis (a head-top joint), else the estimate from
   the eyes (`head_top_from_eyes`, as for DAZ and CC_Base), else the neck direction extended by
   `HEAD_LENGTH` x leg. A chain without a skull ends in a tip whose height above the shoulders
   (median, in leg lengths) says what it is: >= 0.20 a head top (neck = the node below it),
   0.09-0.20 a skull base (head extrapolated), lower a neck base or nothing (both estimated
   `NECK_HEIGHT` and `NECK_HEIGHT + HEAD_LENGTH` above the shoulders, along the chest-to-neck-base
   direction when there is a neck base (both turn with the chest), else along the torso). Measured on
   the shared clips: skull base 0.13-0.17, head 0.24-0.28, head bone 0.11-0.14 leg lengths.
   Leaves longer than `DECOY_LENGTH` x leg are no body part (HumanIK decoys) and are ignored.
5. Sides: by geometry when the feet have toes (left = up x forward, forward = ankle to toe),
   else by the names' side markers (Left/L/l/_l/.L, a leading l/r before a body word); when they
   disagree, geometry wins and the mapping says so.
6. Up axis: the axis along which the neck sits above the ankles (median over frames), turned to +Y
   by a proper rotation (the reader's name-based guess is revised when wrong).
7. Units and scale: a unit changes a rig's size by a factor of 2.2 or more (inch vs CMU unit) or
   10 (mm, cm, m); the stature of the 17 joints (model.skeleton.stature) picks the unit that
   brings it nearest to 1.7 m, as the BVH reader does, but measured on bones, which decoys and
   raised arms cannot inflate. A stature still outside `HUMAN_STATURE_M` under the best unit is
   no person but a scaled character: it is scaled to 1.70 m and the mapping reports the factor
   (a 2x Mixamo character in cm is "x2.06 of 1.70 m", not a 3.5 m person). A scaled character
   that looks human under another unit (2x in inches reads as 1.34 m in cm) cannot be told by
   geometry: set `units` in a joint map (--joint-map).
A joint map (`JointMap`, TOML or JSON) names rig joints for any project joint and wins over all
of the above; it alone suffices when it names all twelve limb joints.
"""

from __future__ import annotations

import json
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from model import skeleton as S
from model.errors import InputError
from model.mocap.clip import UNIT_FACTORS, RawClip, axis_label, sample_frames, to_y_up, unit_factor

J = S.JOINT_INDEX
LIMB_JOINTS = ("left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle",
               "left_shoulder", "left_elbow", "left_wrist", "right_shoulder", "right_elbow", "right_wrist")
MAPPABLE = LIMB_JOINTS + ("neck", "head", "left_toe", "right_toe")
DERIVED = {"root": ("left_hip", "right_hip"), "thorax": ("left_shoulder", "right_shoulder")}

# Proportions in units of the leg (thigh + shank), medians over the shared CMU/HDM05 subjects.
UPPER_ARM = 0.32
FOREARM = 0.245
NECK_HEIGHT = 0.15  # skull base above the shoulder midpoint, along the torso
HEAD_LENGTH = 0.12  # skull base to the project's head joint
HEAD_TOP_MIN, SKULL_BASE_MIN = 0.20, 0.09  # tip heights above the shoulders (see the docstring)
NECK_BASE_MIN = 0.02  # a lower tip is no neck joint either
DECOY_LENGTH = 0.45  # a leaf bone longer than this (x leg) is no body part
TIP_STUB = 0.03  # a last head-chain segment shorter than this (x leg) is an end marker, no bone
HEAD_AXIS_DEG = 30.0  # a head-top leaf lies within this angle of the neck's axis
MIRROR_TOLERANCE = 0.2
HUMAN_STATURE_M = (1.2, 2.3)
TYPICAL_STATURE_M = 1.7
EYE_TILT_DEG = 45.0  # see head_top_from_eyes

# ------------------------------------------------------------------------------ names ----

_SIDE_WORDS = {"left": "L", "l": "L", "right": "R", "r": "R"}
# Body words a glued side letter may precede ("lhip", "rShldr", "lbuttock"): only with one of
# these after it is a leading l/r a side marker (not the "l" of "lowerback").
_BODY_WORDS = ("hip", "knee", "foot", "ankle", "toe", "thigh", "shin", "calf", "leg", "upleg", "femur",
               "tibia", "buttock", "collar", "clavicle", "shoulder", "shldr", "arm", "humerus", "elbow",
               "forearm", "radius", "wrist", "hand", "finger", "thumb", "index", "mid", "ring", "pinky",
               "eye", "ear", "breast", "pectoral", "heel", "ball")


def base_name(name: str) -> str:
    """A joint name without its namespace ("mixamorig7:LeftArm" -> "LeftArm", "a|b" -> "b")."""
    return name.replace("|", ":").rsplit(":", 1)[-1]


def name_tokens(name: str) -> list[str]:
    """Lower-case words of a joint name: namespace dropped, split at non-letters and camelCase
    ("Character1_LeftUpLeg" -> ["character", "left", "up", "leg"], "thigh.L" -> ["thigh", "l"])."""
    words = re.findall(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+", base_name(name))
    return [w.lower() for w in words]


def side_of(name: str) -> str | None:
    """"L", "R" or None: the side marker of a joint name (a Left/Right/L/R word, or a glued
    leading l/r before a body word as in "lhip", "rShldr")."""
    tokens = name_tokens(name)
    sides = {_SIDE_WORDS[t] for t in tokens if t in _SIDE_WORDS}
    if len(sides) == 1:
        return sides.pop()
    if not sides and tokens and tokens[0][0] in "lr" and tokens[0][1:].startswith(_BODY_WORDS):
        return "L" if tokens[0][0] == "l" else "R"
    return None


# Token synonyms of leg and arm parts across conventions (thigh / upleg / upperleg / femur / hip,
# shin / calf / tibia / lowerleg, clavicle / collar / shoulder / shldr, ...). Which joint of a limb
# a name means differs between conventions (module docstring), so they vote only on whether a
# chain is a leg or an arm.
_LEG_WORDS = frozenset({"thigh", "upleg", "upperleg", "femur", "hip", "leg", "knee", "shin", "calf", "tibia",
                        "foot", "ankle", "toe", "toes", "ball", "buttock", "lowerleg", "heel"})
_ARM_WORDS = frozenset({"shoulder", "shldr", "clavicle", "collar", "arm", "upperarm", "humerus", "elbow",
                        "forearm", "lowerarm", "radius", "wrist", "hand", "finger", "thumb"})


def limb_kind(names: list[str]) -> str | None:
    """"leg", "arm" or None: what the majority of body words in `names` say (a glued side letter
    as in "lfemur" is dropped)."""
    legs = arms = 0
    for name in names:
        for t in name_tokens(name):
            word = t[1:] if t[:1] in ("l", "r") and t[1:] in _LEG_WORDS | _ARM_WORDS else t
            legs += word in _LEG_WORDS
            arms += word in _ARM_WORDS
    return "leg" if legs > arms else "arm" if arms > legs else None


def _is_eye(name: str) -> bool:
    return any(t in ("eye", "eyeball") for t in name_tokens(name)) or bool(
        re.fullmatch(r"[lr]?eye(ball)?", base_name(name).lower().replace("_", "").replace(".", "")))


# -------------------------------------------------------------------------- joint maps ----


@dataclass(frozen=True)
class JointMap:
    """A user's override: project joint -> rig joint name (any of `MAPPABLE`), and optionally
    the file's unit. path: the file it came from (for messages)."""

    joints: dict[str, str] = field(default_factory=dict)
    units: str | None = None
    path: Path | None = None


def read_joint_map(path: str | Path) -> JointMap:
    """Read a joint map: TOML (`[joints]` table or top-level keys) or JSON (an object, with an
    optional "joints" object), e.g. `left_knee = "LeftShin"`, `units = "inch"`. Raises
    InputError naming the file for anything unreadable or unknown."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read joint map: {exc.strerror or exc}", path) from None
    except UnicodeDecodeError:
        raise InputError("joint map is not UTF-8 text", path) from None
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        kind = "JSON" if path.suffix.lower() == ".json" else "TOML"
        raise InputError(f"joint map is not valid {kind}: {exc}", path) from None
    if not isinstance(data, dict):
        raise InputError("joint map must be a table of project joint = rig joint name", path)
    units = data.pop("units", None)
    joints = data.pop("joints", None)
    if joints is None:
        joints = data
    elif data:
        raise InputError(f"joint map has keys outside [joints]: {', '.join(sorted(data))}", path)
    if not isinstance(joints, dict):
        raise InputError("joint map 'joints' must be a table", path)
    unknown = sorted(k for k in joints if k not in MAPPABLE)
    if unknown:
        raise InputError(f"joint map names unknown project joints {', '.join(unknown)} "
                         f"(known: {', '.join(MAPPABLE)})", path)
    bad = sorted(k for k, v in joints.items() if not isinstance(v, str) or not v)
    if bad:
        raise InputError(f"joint map values must be rig joint names (text): {', '.join(bad)}", path)
    if units is not None:
        try:
            unit_factor(str(units))
        except ValueError:
            raise InputError(f"joint map units {units!r} unknown (use m, cm, mm, inch, cmu or a number)", path) from None
        units = str(units)
    return JointMap(joints=dict(joints), units=units, path=path)


# ------------------------------------------------------------------------------ results ----


@dataclass(frozen=True)
class JointSource:
    """Where one project joint comes from. rig: the rig joint's name (None when derived or
    estimated); how: "joint", "map" (from the joint map), "derived" or "estimated: <rule>"."""

    joint: str
    rig: str | None
    how: str

    @property
    def estimated(self) -> bool:
        return self.how.startswith("estimated")


@dataclass(frozen=True)
class RigMapping:
    """What the mapper found on one rig.

    sources: 17 `JointSource` in model.skeleton order; toes: (right, left) rig joint names or
    None; up_axis: the file axis that is up ("+Y", "+Z", ...); unit: the file's unit name or
    factor as text, and metres_per_unit; stature_m: stature in metres under that unit; scale:
    the character's size relative to a 1.70 m human when outside `HUMAN_STATURE_M` (1.0 for a
    person); sides: "geometry" or "names" (how left was told from right); notes: anything a user
    should know (estimates, disagreements)."""

    sources: tuple[JointSource, ...]
    toes: tuple[str | None, str | None]
    up_axis: str
    unit: str
    metres_per_unit: float
    unit_inferred: bool
    stature_m: float
    scale: float
    sides: str
    notes: tuple[str, ...]

    def source(self, joint: str) -> JointSource:
        return self.sources[J[joint]]

    @property
    def estimated(self) -> tuple[str, ...]:
        return tuple(s.joint for s in self.sources if s.estimated)


@dataclass(frozen=True)
class MappedClip:
    """A clip on the 17 joints. positions: (T, 17, 3) metres, right-handed Y-up, human-sized
    (a scaled character divided by `mapping.scale`); toes: (T, 2, 3) metres (right, left) or None
    when the rig has no toe joints; rig_positions: (T, J, 3) the rig's joints in the same frame
    and scale (for the check image); fps; path."""

    mapping: RigMapping
    positions: np.ndarray
    toes: np.ndarray | None
    rig_positions: np.ndarray
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    fps: float
    path: Path

    @property
    def num_frames(self) -> int:
        return int(self.positions.shape[0])


# ------------------------------------------------------------------------------ structure ----


class _Graph:
    """The rig as a tree of nodes: joints within `eps` of their parent collapse into it.
    lengths: (J,) median bone length over sampled frames, metres as read."""

    def __init__(self, clip: RawClip):
        self.clip = clip
        self.parents = clip.parents
        self.frames = clip.positions[sample_frames(clip.num_frames, 64)]  # (K, J, 3)
        count = len(self.parents)
        par = np.array([max(p, 0) for p in self.parents])
        self.lengths = np.median(np.linalg.norm(self.frames - self.frames[:, par], axis=-1), axis=0)
        extent = np.median(np.linalg.norm(self.frames.max(axis=1) - self.frames.min(axis=1), axis=-1))
        eps = 1e-3 * max(float(extent), 1e-12)
        self.rep = list(range(count))
        for j in range(1, count):
            p = self.parents[j]
            if p >= 0 and self.lengths[j] < eps:
                self.rep[j] = self.rep[p]
        self.kids: dict[int, list[int]] = {j: [] for j in range(count) if self.rep[j] == j}
        for j in range(count):
            p = self.parents[j]
            if self.rep[j] == j and p >= 0:
                self.kids[self.rep[p]].append(j)
        self.set_decoy_length(np.inf)

    def set_decoy_length(self, length: float) -> None:
        """Leaves longer than `length` (metres as read) are decoys: gone from sizes and chains."""
        self.decoy_length = length
        self.size = {j: 1 for j in self.kids}
        for j in sorted(self.kids, reverse=True):  # parents precede children
            p = self.parents[j]
            if p >= 0 and not self._decoy(j):
                self.size[self.rep[p]] += self.size[j]

    def _decoy(self, j: int) -> bool:
        return not self.kids[j] and self.lengths[j] > self.decoy_length

    def live_kids(self, node: int) -> list[int]:
        """Children of `node`, without leaves too long to be a body part."""
        return [k for k in self.kids[node] if not self._decoy(k)]

    def chain(self, start: int, limit: int = 12) -> list[int]:
        """The main chain from `start` (inclusive): always the child with the largest subtree,
        ties to the one reaching farthest (a hand beats a twist leaf half-way down the forearm)."""
        out = [start]
        while len(out) < limit:
            kids = self.live_kids(out[-1])
            if not kids:
                break
            out.append(max(kids, key=lambda k: (self.size[k], self.reach(out[-1], k))))
        return out

    def reach(self, node: int, child: int) -> float:
        """How far below `node` the subtree of `child` reaches (median distance, metres as read)."""
        members = list(self.subtree(child))
        d = np.linalg.norm(self.frames[:, members] - self.frames[:, [node]], axis=-1)  # (K, M)
        return float(np.median(d, axis=0).max())

    def subtree(self, node: int) -> set[int]:
        found, stack = set(), [node]
        while stack:
            n = stack.pop()
            found.add(n)
            stack.extend(self.live_kids(n))
        return found

    def distance(self, a: int, b: int) -> float:
        """Median distance between joints a and b over the sampled frames."""
        return float(np.median(np.linalg.norm(self.frames[:, a] - self.frames[:, b], axis=-1)))


def _best_pair(lengths: list[float]) -> tuple[int, float]:
    """Index k >= 2 of the consecutive segment pair (k, k+1) whose shorter one is longest, and that
    length; segment k runs from chain node k-1 to node k. (0, 0.0) when the chain is too short."""
    best = (0, 0.0)
    for k in range(2, len(lengths) - 1):
        value = min(lengths[k], lengths[k + 1])
        if value > best[1]:
            best = (k, value)
    return best


@dataclass(frozen=True)
class _Limb:
    branch: int  # the node the limb's chain leaves from
    chain: tuple[int, ...]  # nodes from branch outwards
    top: int  # hip / shoulder joint
    middle: int  # knee / elbow
    end: int  # ankle / wrist
    after: int | None  # toe / hand joint after the end, if any

    @property
    def start(self) -> int:
        return self.chain[1]


def _chain_lengths(graph: _Graph, chain: list[int]) -> list[float]:
    return [0.0] + [graph.distance(chain[i - 1], chain[i]) for i in range(1, len(chain))]


def _mirror_pairs(graph: _Graph) -> list[tuple[float, list[int], list[int]]]:
    """Sibling subtrees whose limbs agree: (limb length, chain a, chain b), chains from the parent."""
    pairs = []
    for node, kids in graph.kids.items():
        if len(kids) < 2:
            continue
        chains = {k: [node] + graph.chain(k) for k in kids}
        values = {k: _best_pair(_chain_lengths(graph, chains[k]))[1] for k in kids}
        for i, a in enumerate(kids):
            for b in kids[i + 1:]:
                va, vb = values[a], values[b]
                if va > 0 and vb > 0 and abs(va - vb) <= MIRROR_TOLERANCE * max(va, vb):
                    pairs.append((min(va, vb), chains[a], chains[b]))
    return sorted(pairs, key=lambda p: -p[0])


def _leg(graph: _Graph, chain: list[int]) -> _Limb:
    k, _ = _best_pair(_chain_lengths(graph, chain))
    after = chain[k + 2] if k + 2 < len(chain) else None
    return _Limb(chain[0], tuple(chain), chain[k - 1], chain[k], chain[k + 1], after)


def _arm(graph: _Graph, chain: list[int], leg: float) -> _Limb:
    """Shoulder, elbow, wrist on an arm chain: the consecutive pair nearest human proportions
    (`UPPER_ARM`, `FOREARM` x leg) scaled by the arm's own size (its longest consecutive pair
    against a human's), so a clavicle is told from a humerus on long arms as on human ones."""
    lengths = _chain_lengths(graph, chain)
    pairs = [k for k in range(2, len(lengths) - 1) if lengths[k] > 0 and lengths[k + 1] > 0]
    size = max((lengths[k] + lengths[k + 1] for k in pairs), default=0.0) / ((UPPER_ARM + FOREARM) * leg)
    best, best_k = np.inf, 2
    for k in pairs:
        err = (np.log(lengths[k] / (UPPER_ARM * leg * size)) ** 2
               + np.log(lengths[k + 1] / (FOREARM * leg * size)) ** 2)
        if err < best:
            best, best_k = err, k
    after = chain[best_k + 2] if best_k + 2 < len(chain) else None
    return _Limb(chain[0], tuple(chain), chain[best_k - 1], chain[best_k], chain[best_k + 1], after)


class NotHumanoid(InputError):
    """The rig has no two legs, two arms and a spine between them (the message says which)."""


def _limbs(graph: _Graph) -> tuple[tuple[_Limb, _Limb], tuple[_Limb, _Limb], float]:
    """(legs, arms, leg length) with sides not yet decided; NotHumanoid when absent."""
    path = graph.clip.path
    # Decoy leaves are known only once the legs' length is; a symmetric pair of decoys can pass
    # for legs at first, so search again without the leaves the found length rules out, until
    # the length no longer changes.
    for _ in range(4):
        pairs = _mirror_pairs(graph)
        if not pairs and np.isinf(graph.decoy_length):
            pairs = _pairs_without_longest_leaves(graph)
        if not pairs:
            raise NotHumanoid("not a humanoid rig: no pair of leg chains (two mirror chains of two long "
                              f"bones each) among its {len(graph.parents)} joints", path)
        value, a, b = _pick_legs(graph, pairs)
        legs = (_leg(graph, a), _leg(graph, b))
        leg = 0.5 * sum(graph.distance(limb.top, limb.middle) + graph.distance(limb.middle, limb.end) for limb in legs)
        if np.isclose(DECOY_LENGTH * leg, graph.decoy_length, rtol=1e-9):
            break
        graph.set_decoy_length(DECOY_LENGTH * leg)
    inside = graph.subtree(legs[0].start) | graph.subtree(legs[1].start)
    candidates = []
    for value2, c, d in pairs:
        if c[1] in inside or d[1] in inside or (graph.subtree(c[1]) | graph.subtree(d[1])) & inside:
            continue
        named_arm = _pair_kind(graph, c, d) == "arm"
        # names that say "arm" let a long-armed character through; a decoy pair never says it
        if 0.3 * value <= value2 <= (2.5 if named_arm else 1.1) * value:
            candidates.append((not named_arm, c, d))  # named arms first, then the longest
    if candidates:
        _, c, d = min(candidates, key=lambda item: item[0])
        return legs, (_arm(graph, c, leg), _arm(graph, d, leg)), leg
    raise NotHumanoid("not a humanoid rig: it has legs but no pair of arm chains (two mirror chains "
                      "of two long bones each, outside the legs, 30-110 % of the legs' length)", path)


def _pair_kind(graph: _Graph, a: list[int], b: list[int]) -> str | None:
    names = graph.clip.joint_names
    return limb_kind([names[j] for j in a[1:] + b[1:]])


def _pairs_without_longest_leaves(graph: _Graph, most: int = 3) -> list[tuple[float, list[int], list[int]]]:
    """Mirror pairs once the longest leaf bones are taken for decoys, one more at a time (up to
    `most`), when none are found with every leaf: a decoy hung on each side (on a forearm's twist
    bone and on the other side's calf twist, say) outweighs the real limb in `_Graph.chain` and
    leaves no two chains that agree, so there is no leg length yet to tell decoys by. The
    decoy length is left where the first pair appears (`_limbs` then sets it from the legs);
    with no pair at all it is restored to infinity."""
    leaves = sorted({float(graph.lengths[j]) for j, kids in graph.kids.items()
                     if not kids and graph.parents[j] >= 0}, reverse=True)
    for length in leaves[:most]:
        graph.set_decoy_length(length * (1.0 - 1e-9))
        pairs = _mirror_pairs(graph)
        if pairs:
            return pairs
    graph.set_decoy_length(np.inf)
    return []


def _pick_legs(graph: _Graph, pairs: list) -> tuple[float, list[int], list[int]]:
    """The legs: the mirror pair with the longest limbs, unless its names say arms and another
    pair, at least half as long, is named legs (a long-armed character)."""
    first = pairs[0]
    if _pair_kind(graph, first[1], first[2]) == "arm":
        for pair in pairs[1:]:
            if pair[0] >= 0.5 * first[0] and _pair_kind(graph, pair[1], pair[2]) == "leg":
                return pair
    return first


def _unit_vectors(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


@dataclass
class _HeadPlan:
    """How to place the project's neck and head: a joint index, or an estimate rule."""

    neck: int | None = None
    head: int | None = None
    eyes: tuple[int, int] | None = None  # (left, right) for the head-top-from-eyes estimate
    head_from: int | None = None  # extrapolate the head along (head_from -> neck)
    neck_base: tuple[int, int] | None = None  # (chest, neck base): the chest's up direction
    neck_rule: str = ""
    head_rule: str = ""


def _head_plan(graph: _Graph, arms: tuple[_Limb, _Limb], legs: tuple[_Limb, _Limb],
               positions: np.ndarray, leg: float) -> _HeadPlan:
    """Find the skull base and head on the head chain (module docstring, step 4). positions: the
    clip's (T, J, 3), used for heights above the shoulders."""
    names = graph.clip.joint_names
    chest = arms[0].branch
    # the chest's other children, less any leading back down to the legs (a rig rooted above them)
    kids = [k for k in graph.live_kids(chest) if k not in (arms[0].start, arms[1].start)
            and legs[0].branch not in graph.subtree(k)]
    chain = [chest] + (graph.chain(max(kids, key=lambda k: (graph.size[k], -graph.lengths[k])))
                       if kids else [])
    plan = _HeadPlan()
    for i in range(1, len(chain)):
        node = chain[i]
        children = graph.live_kids(node)
        eye_pair = _eye_pair([k for k in children if _is_eye(names[k])], names)
        if len(children) >= 3 or eye_pair is not None:
            plan.neck = node
            axis = _unit_vectors(positions[:, node] - positions[:, chain[i - 1]])
            for k in children:
                if graph.size[k] != 1:
                    continue
                offset = positions[:, k] - positions[:, node]
                cos = np.median((_unit_vectors(offset) * axis).sum(-1))
                if cos >= np.cos(np.radians(HEAD_AXIS_DEG)) and graph.distance(k, node) >= 0.06 * leg:
                    plan.head = k
                    return plan
            if eye_pair is not None:
                plan.eyes = eye_pair
                plan.head_rule = "estimated: from the eyes"
            else:
                plan.head_from = chain[i - 1]
                plan.head_rule = f"estimated: neck axis extended {HEAD_LENGTH:g} x leg"
            return plan
    # a stub at the tip (Mixamo's HeadTop_End carries a 1 cm End Site) is no bone
    while len(chain) > 2 and graph.distance(chain[-1], chain[-2]) < TIP_STUB * leg:
        chain.pop()
    thorax = 0.5 * (positions[:, arms[0].top] + positions[:, arms[1].top])
    root = 0.5 * (positions[:, legs[0].top] + positions[:, legs[1].top])
    up = _unit_vectors(thorax - root)
    tip = chain[-1]
    height = float(np.median(((positions[:, tip] - thorax) * up).sum(-1))) / leg if len(chain) > 1 else 0.0
    if height >= HEAD_TOP_MIN:
        plan.head = tip
        below = chain[-2]
        below_h = float(np.median(((positions[:, below] - thorax) * up).sum(-1))) / leg
        if len(chain) > 2 and below_h >= SKULL_BASE_MIN:
            plan.neck = below
        else:
            plan.neck_rule = f"estimated: {NECK_HEIGHT:g} x leg above the shoulders"
    elif height >= SKULL_BASE_MIN:
        plan.neck = tip
        plan.head_from = chain[-2]
        plan.head_rule = f"estimated: neck axis extended {HEAD_LENGTH:g} x leg"
    else:
        if height >= NECK_BASE_MIN:  # a neck base rigid on the chest: it shows where the chest points
            plan.neck_base = (chest, tip)
        plan.neck_rule = f"estimated: {NECK_HEIGHT:g} x leg above the shoulders"
        plan.head_rule = f"estimated: {NECK_HEIGHT + HEAD_LENGTH:g} x leg above the shoulders"
    return plan


def _eye_pair(eyes: list[int], names: tuple[str, ...]) -> tuple[int, int] | None:
    """(left, right) eye joints by their names' side markers; the first of each side."""
    left = [e for e in eyes if side_of(names[e]) == "L"]
    right = [e for e in eyes if side_of(names[e]) == "R"]
    return (min(left), min(right)) if left and right else None


def head_top_from_eyes(base: np.ndarray, left_eye: np.ndarray, right_eye: np.ndarray,
                       tilt_deg: float) -> np.ndarray:
    """Head top `(T, 3)` from skull base and eyes `(T, 3)`: |eye midpoint - base| along the
    base-to-eye-midpoint direction rotated back by `tilt_deg` about the right-to-left eye axis.
    tilt_deg = 45: the angle the eye midpoint makes with vertical above the skull base in the
    DAZ and CC_Base bind poses (DAZ rest offsets 45.0 deg, CC_Base 44.9 deg)."""
    lateral = _unit_vectors(left_eye - right_eye)
    to_eyes = 0.5 * (left_eye + right_eye) - base
    length = np.linalg.norm(to_eyes, axis=-1, keepdims=True)
    n = _unit_vectors(to_eyes - (to_eyes * lateral).sum(-1, keepdims=True) * lateral)
    t = np.radians(tilt_deg)
    # Rodrigues about `lateral` by -t (lateral is perpendicular to n): back = up for a forward tilt
    up = n * np.cos(t) - np.cross(lateral, n) * np.sin(t)
    return base + length * up


# ------------------------------------------------------------------------------ mapping ----


def _find(clip: RawClip, name: str, joint_map: JointMap) -> int:
    """Index of rig joint `name` (exact, else the one joint equal without namespace and case)."""
    if name in clip.joint_names:
        return clip.joint_names.index(name)
    key = base_name(name).lower()
    hits = [i for i, n in enumerate(clip.joint_names) if base_name(n).lower() == key]
    if len(hits) == 1:
        return hits[0]
    where = f" (joint map {joint_map.path})" if joint_map.path else ""
    what = "several joints match" if hits else "the rig has no joint"
    raise InputError(f"joint map names {name!r}{where}, but {what} of that name", clip.path)


def _sides_by_names(names: tuple[str, ...], limb: _Limb) -> str | None:
    votes = [side_of(names[j]) for j in limb.chain[1:]]
    left, right = votes.count("L"), votes.count("R")
    return "L" if left > right else "R" if right > left else None


def _order_sides(clip: RawClip, legs, arms, notes: list[str]) -> tuple[tuple, tuple, str]:
    """Legs and arms as (left, right) and how that was decided: by geometry where the feet have
    toes (the median over frames of which side of up x forward each hip is on), else by the
    names' side markers; arms follow the legs (the left arm is on the left hip's side)."""
    pos = clip.positions[sample_frames(clip.num_frames, 64)]
    names = clip.joint_names
    a, b = legs
    hips = pos[:, a.top] - pos[:, b.top]
    up = 0.5 * (pos[:, arms[0].top] + pos[:, arms[1].top]) - 0.5 * (pos[:, a.top] + pos[:, b.top])
    geometry = None
    if a.after is not None and b.after is not None:
        forward = 0.5 * (pos[:, a.after] - pos[:, a.end] + pos[:, b.after] - pos[:, b.end])
        lateral = np.cross(up, forward)
        score = float(np.median(np.sign((hips * lateral).sum(-1))))
        if score != 0:
            geometry = "a" if score > 0 else "b"
    by_name = _sides_by_names(names, a)
    named = None if by_name is None else ("a" if by_name == "L" else "b")
    if geometry is not None:
        how = "geometry"
        if named is not None and named != geometry:
            notes.append("the joint names' sides disagree with the geometry (toes forward, "
                         "left = up x forward): the geometry is used, the file may be mirrored")
        left_first = geometry == "a"
    elif named is not None:
        how, left_first = "names", named == "a"
    else:
        how, left_first = "arbitrary", True
        notes.append("left and right could not be told apart (no toes, no side names)")
    legs = (a, b) if left_first else (b, a)
    lateral = np.median(pos[:, legs[0].top] - pos[:, legs[1].top], axis=0)
    arm_a = float(np.median(((pos[:, arms[0].top] - pos[:, arms[1].top]) * lateral).sum(-1)))
    arms = arms if arm_a > 0 else (arms[1], arms[0])
    return legs, arms, how


def _best_unit(stature_file: float) -> str:
    return min(UNIT_FACTORS, key=lambda u: abs(np.log(stature_file * UNIT_FACTORS[u] / TYPICAL_STATURE_M)))


def map_rig(clip: RawClip, joint_map: JointMap | None = None) -> MappedClip:
    """Map `clip`'s rig onto the 17 joints (module docstring). Raises NotHumanoid (an InputError,
    one line naming what is missing) when the rig has no two legs and two arms and the joint map
    does not name all twelve limb joints; InputError for a joint map naming absent joints."""
    joint_map = joint_map or JointMap()
    names = clip.joint_names
    pos = clip.positions
    notes: list[str] = []
    chosen: dict[str, int] = {}
    how: dict[str, str] = {}
    override = {k: _find(clip, v, joint_map) for k, v in joint_map.joints.items()}
    plan = _HeadPlan()
    graph = _Graph(clip)
    sides = "joint map"
    try:
        legs, arms, leg = _limbs(graph)
        legs, arms, sides = _order_sides(clip, legs, arms, notes)
        for side, limb in zip(("left", "right"), legs):
            chosen.update({f"{side}_hip": limb.top, f"{side}_knee": limb.middle, f"{side}_ankle": limb.end})
            if limb.after is not None:
                chosen[f"{side}_toe"] = limb.after
        for side, limb in zip(("left", "right"), arms):
            chosen.update({f"{side}_shoulder": limb.top, f"{side}_elbow": limb.middle, f"{side}_wrist": limb.end})
        plan = _head_plan(graph, arms, legs, pos, leg)
    except NotHumanoid:
        if not all(k in override for k in LIMB_JOINTS):
            raise
        leg = 0.0
    for key, index in override.items():
        chosen[key] = index
        how[key] = "map"
    if not leg:
        leg = 0.5 * sum(float(np.median(np.linalg.norm(pos[:, chosen[f"{s}_hip"]] - pos[:, chosen[f"{s}_knee"]], axis=-1)
                                        + np.linalg.norm(pos[:, chosen[f"{s}_knee"]] - pos[:, chosen[f"{s}_ankle"]], axis=-1)))
                        for s in ("left", "right"))
    out = np.zeros((clip.num_frames, S.NUM_JOINTS, 3))
    for key in LIMB_JOINTS:
        out[:, J[key]] = pos[:, chosen[key]]
    thorax = 0.5 * (out[:, J["left_shoulder"]] + out[:, J["right_shoulder"]])
    root = 0.5 * (out[:, J["left_hip"]] + out[:, J["right_hip"]])
    torso = _unit_vectors(thorax - root)
    if plan.neck_base is not None:  # the chest's own up, which a chest rotation turns with it
        torso = _unit_vectors(pos[:, plan.neck_base[1]] - pos[:, plan.neck_base[0]])
    if "neck" not in override and plan.neck is not None:
        chosen["neck"] = plan.neck
    if "head" not in override and plan.head is not None:
        chosen["head"] = plan.head
    if "neck" in chosen:
        out[:, J["neck"]] = pos[:, chosen["neck"]]
    else:
        out[:, J["neck"]] = thorax + NECK_HEIGHT * leg * torso
        how["neck"] = plan.neck_rule or f"estimated: {NECK_HEIGHT:g} x leg above the shoulders"
    if "head" in chosen:
        out[:, J["head"]] = pos[:, chosen["head"]]
    elif plan.eyes is not None and "neck" not in override:
        out[:, J["head"]] = head_top_from_eyes(out[:, J["neck"]], pos[:, plan.eyes[0]], pos[:, plan.eyes[1]],
                                               EYE_TILT_DEG)
        how["head"] = plan.head_rule
    else:
        direction = (_unit_vectors(out[:, J["neck"]] - pos[:, plan.head_from])
                     if plan.head_from is not None and "neck" in chosen else torso)
        out[:, J["head"]] = out[:, J["neck"]] + HEAD_LENGTH * leg * direction
        how["head"] = plan.head_rule or f"estimated: neck axis extended {HEAD_LENGTH:g} x leg"
    out[:, J["root"]] = root
    out[:, J["thorax"]] = thorax
    out[:, J["spine"]] = 0.5 * (root + thorax)
    for key in ("neck", "head"):
        if how.get(key, "").startswith("estimated"):
            notes.append(f"{key} {how[key][len('estimated: '):]} (the rig has no such joint)")

    # up axis: the neck above the ankles
    frames = sample_frames(clip.num_frames, 64)
    up = np.median(out[frames, J["neck"]] - 0.5 * (out[frames, J["left_ankle"]] + out[frames, J["right_ankle"]]), axis=0)
    axis = int(np.argmax(np.abs(up)))
    turn = to_y_up(axis, 1 if up[axis] > 0 else -1)
    rig = pos @ turn.T
    out = out @ turn.T
    up_label = axis_label(turn @ clip.world_rotation)

    # units and scale
    stature = S.stature(S.bone_lengths_from_positions(out))
    factor = clip.metres_per_unit
    unit_name = next((u for u, f in UNIT_FACTORS.items() if np.isclose(f, factor)), f"{factor:g} m")
    inferred = clip.unit_inferred
    if joint_map.units is not None:
        factor_new = unit_factor(joint_map.units)
        unit_name, inferred = joint_map.units, False
    elif clip.unit_inferred:
        unit_name = _best_unit(stature / factor)
        factor_new = UNIT_FACTORS[unit_name]
    else:
        factor_new = factor
    stature *= factor_new / factor
    scale = 1.0
    if not HUMAN_STATURE_M[0] <= stature <= HUMAN_STATURE_M[1]:
        scale = stature / TYPICAL_STATURE_M
        notes.append(f"stature {stature:.2f} m in {unit_name} is no person's: a character scaled "
                     f"x{scale:.2f}, used at {TYPICAL_STATURE_M:.2f} m")
    k = factor_new / factor / scale
    out, rig = out * k, rig * k
    toes = None
    if "left_toe" in chosen and "right_toe" in chosen:
        toes = np.stack([rig[:, chosen["right_toe"]], rig[:, chosen["left_toe"]]], axis=1)
    sources = []
    for name in S.JOINT_NAMES:
        if name in DERIVED:
            sources.append(JointSource(name, None, "derived: midpoint of " + " and ".join(DERIVED[name])))
        elif name == "spine":
            sources.append(JointSource(name, None, "derived: midpoint of root and thorax"))
        elif name in chosen:
            sources.append(JointSource(name, names[chosen[name]], how.get(name, "joint")))
        else:
            sources.append(JointSource(name, None, how[name]))
    mapping = RigMapping(
        sources=tuple(sources),
        toes=(names[chosen["right_toe"]] if "right_toe" in chosen else None,
              names[chosen["left_toe"]] if "left_toe" in chosen else None),
        up_axis=up_label, unit=unit_name, metres_per_unit=factor_new, unit_inferred=inferred,
        stature_m=float(stature), scale=float(scale), sides=sides, notes=tuple(notes),
    )
    return MappedClip(mapping=mapping, positions=out, toes=toes, rig_positions=rig,
                      joint_names=names, parents=clip.parents, fps=clip.fps, path=clip.path)
