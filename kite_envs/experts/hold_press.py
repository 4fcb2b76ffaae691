"""Hold-and-press skill: hold an upright cylinder (a bottle's neck) with two distal links
while a third presses a point above it (the pump head), then lets it back up.

The solution is searched at the canonical pose - the held cylinder's axis through the
world origin, the object's heading along +x - and turned and moved to each episode's
object. For every assignment of distal links (one presser, two holders), damped-least-
squares IK over all joints puts

- each holder's pad (its template points facing the axis) on the cylinder, on opposite
  sides, within the section's height;
- the presser's pad (its points facing down, the ones nearest the axis) on the press point;
- every other template point outside the object's parts (``keep_out`` and the held
  section, grown by 3 mm) and above the table,

starting from the open hand with its approach axis or its finger axis horizontal, from
three sides, or pointing down, each with four rolls. The hand then presses as a whole: the
wrist goes down and the holders slide down the section (which is why they take its upper
part), as a rigid stick fixed to a gripper must and a hand may. The best candidates are
refined into three poses - pre (holders 2 cm off the cylinder and nothing under a part of
the object, so the hand can come straight down; presser 2.5 cm up), touch (presser 8 mm
above the press point) and squeeze (holders 4 mm inside, so the servos grip) - ranked by the
worst of the three, and verified in the sandbox (:func:`kite_envs.experts.plans.verified`);
only if none of them succeeds there is a wider round refined (:func:`hold_press_search`).

Per episode the solution is moved to the object and turned about the held axis. Not with
the object's heading, wherever the hold allows: the sandbox sweeps the verified hold's turn
relative to the heading (:func:`clear_turns`), and each episode keeps the canonical
orientation when that turn is clear, else the nearest clear one (:func:`steady_turn`), so
the demonstrations show one hold where they can instead of a hand circling the object
with a heading the cloud shows in a few points of its nozzle.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from itertools import permutations
from typing import Any, Callable, Iterator

import numpy as np

from kite_envs.embodiments.base import Embodiment
from kite_envs.experts.ik import align, axis_angle, dls_ik, inside_cylinder, place, rot_z, turn, with_wrist, wrist_angles
from kite_envs.experts.plans import Waypoint, succeeds
from kite_envs.embodiments.wrist import HAND_MOUNT_QUAT
from kite_envs.experts.postures import hand_postures
from kite_envs.kinematics import quat_to_mat
from kite_envs.tasks.base import HoldAndPress

SQUEEZE = 0.004  # m: holder targets this far inside the cylinder
PRE_GAP = 0.02  # m: holders this far off the cylinder before the hold
PRE_LIFT = 0.025  # m: the presser this far above the press point before the hold
TOUCH_LIFT = 0.008  # m: the presser this far above the press point while the hold is taken
KEEP_OUT_MARGIN = 0.003  # m
# m: ... and around a part's footprint on the way down, about half the template's point
# spacing on a link, so the surface between template points misses the part too
DESCENT_MARGIN = 0.008
APPROACH_LIFT = 0.08  # m: the hand comes down onto the pre pose from this high
TRANSIT_MARGIN = 0.05  # m: the wrist turns into the hold's orientation this far below its highest
PUSH_STEP = 0.002  # m per control step while pressing
RELEASE_STEP = 0.003  # m per control step while letting the part up
PER_ASSIGNMENT = 4  # starting orientations kept per assignment of links for refinement
SCREEN_ITERS = 12  # IK iterations of the first screening of every (assignment, start)
# The press aims beyond the pressed pose by this many times the squeeze-to-pressed motion, so
# the servos push the part home against what resists (its spring, the holders' friction on the
# neck) and the part's stop takes the rest: a little for the stiff wrist, much for a finger's
# soft servos, which must saturate at their force limit to press at all.
# A soft hand needs the deeper aim even when it presses with the wrist: the Shadow hand's
# finger servos (1 N*m/rad) give under the pump's spring, so its whole-hand press at 0.3
# stalled at 45 % of the travel and reached the stop at 2.0 (sandbox, mf on the head, ff and
# th on the neck); both slide aims are candidates, the shallower first.
SLIDE_OVERSHOOT, FINGER_OVERSHOOT = 0.3, 2.0
SLIDE_OVERSHOOTS = (SLIDE_OVERSHOOT, FINGER_OVERSHOOT)
PAD_MARGIN = 0.004  # m: holder pads' centres stay this far inside the held section's ends
PAD_DEPTH = 0.002  # m: a holder's pad = its facing points at most this farther from the axis than the nearest


@dataclass(frozen=True)
class HoldPress:
    """A hold-and-press at the canonical pose: pre, touch, squeeze and pressed
    configurations; the press aims ``overshoot`` times the squeeze-to-pressed motion beyond
    the pressed pose; ``links`` = (presser, holder, holder) distal clusters."""

    pre: np.ndarray
    touch: np.ndarray
    squeeze: np.ndarray
    pressed: np.ndarray
    overshoot: float
    links: tuple[int, ...]
    error: float


@dataclass(frozen=True)
class Shape:
    """The goal at the canonical pose (axis through the origin, heading +x), in metres:
    held section (radius, z from, z to), press point height, travel, keep-out cylinders
    as (x, y, z centre, radius, half height) rows."""

    radius: float
    z_range: tuple[float, float]
    press_z: float
    travel: float
    keep_out: tuple[tuple[float, ...], ...]

    def key(self) -> tuple[float, ...]:
        return (self.radius, *self.z_range, self.press_z, self.travel, *np.ravel(self.keep_out))


def _snap(value: float) -> float:
    """Round to 0.5 mm: the shape of a settled object is its nominal shape, so episodes
    share one cached solution."""
    return round(float(value) * 2000.0) / 2000.0


def canonical_shape(goal: HoldAndPress) -> Shape:
    """``goal`` moved so its held axis runs through the origin, turned so its heading is +x."""
    origin = goal.hold.centre
    back = rot_z(-goal.yaw)

    def local(point: np.ndarray) -> tuple[float, float, float]:
        x, y, z = back @ (np.asarray(point) - [origin[0], origin[1], 0.0])
        return _snap(x), _snap(y), _snap(z)

    keep = [(*local(k.centre), _snap(k.radius), _snap(k.half_height)) for k in goal.keep_out]
    keep.append((0.0, 0.0, _snap(origin[2]), _snap(goal.hold.radius), _snap(goal.hold.half_height)))
    # The holders take the section's upper part: the hand presses by sliding them down it.
    z_c, half = _snap(origin[2]), _snap(goal.hold.half_height)
    slide = TOUCH_LIFT + _snap(goal.press.travel) * (1.0 + SLIDE_OVERSHOOT)
    return Shape(_snap(goal.hold.radius), (round(z_c - half + PAD_MARGIN + slide, 6), round(z_c + half - PAD_MARGIN, 6)),
                 local(goal.press.point)[2], _snap(goal.press.travel), tuple(keep))


def _residual(embodiment: Embodiment, links: tuple[np.ndarray, np.ndarray, np.ndarray], shape: Shape, gap: float,
              press_dz: float, descent: bool = False) -> tuple[Callable, Callable]:
    """IK residual and selection for (presser, holder, holder) at one pose of the skill:
    holders ``gap`` off the cylinder (negative: inside), presser ``press_dz`` above the
    press point (negative: pressed that deep, the pressed part moving down with it).
    ``descent``: the hand comes straight down into this pose, so no template point may
    lie under a part of the object either."""
    presser, holder_a, holder_b = links
    others = np.setdiff1d(np.arange(len(embodiment.template)), np.concatenate(links))
    holders = np.concatenate([holder_a, holder_b])
    keep = np.array(shape.keep_out, dtype=np.float64)
    held = len(keep) - 1  # the held section is the last keep-out (see canonical_shape)
    # The part under the press point goes down with the press: its keep-out follows.
    pressed_part = (np.linalg.norm(keep[:, :2], axis=1) < keep[:, 3]) & (
        np.abs(keep[:, 2] + keep[:, 4] - shape.press_z) < 1e-3)
    keep[pressed_part, 2] += min(press_dz, 0.0)
    press_target = np.array([0.0, 0.0, shape.press_z + press_dz])

    def select(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, ...]:
        pads = []
        for c in (holder_a, holder_b):
            dist = np.linalg.norm(points[c, :2], axis=1)
            radial = points[c, :2] / np.maximum(dist, 1e-9)[:, None]
            facing = ((-radial * normals[c, :2]).sum(axis=1) > 0.7) & (np.abs(normals[c, 2]) < 0.5)
            if not facing.any():
                pads.append(c[[int(np.argmin(dist))]])
                continue
            # the pad is the facing surface nearest the axis (not a recessed face behind it)
            front = facing & (dist <= dist[facing].min() + PAD_DEPTH)
            pads.append(c[front])
        down = presser[normals[presser, 2] < -0.7]
        if not down.size:
            down = presser[[int(np.argmin(points[presser, 2]))]]
        nearest = down[np.argsort(np.linalg.norm(points[down, :2], axis=1))[:5]]
        return (nearest, *pads)

    def keep_out_depth(points: np.ndarray, rows: np.ndarray) -> np.ndarray:
        return np.concatenate([inside_cylinder(points, np.array([x, y]), radius, (z - half, z + half),
                                               KEEP_OUT_MARGIN) for x, y, z, radius, half in rows], axis=1)

    def residual(points: np.ndarray, normals: np.ndarray, chosen: tuple[np.ndarray, ...]) -> np.ndarray:
        press_pad, pad_a, pad_b = chosen
        parts = [(points[:, press_pad].mean(axis=1) - press_target) * 10.0]
        directions = []
        for pad in (pad_a, pad_b):
            centre = points[:, pad].mean(axis=1)  # (B, 3)
            dist = np.linalg.norm(centre[:, :2], axis=1)
            direction = centre[:, :2] / np.maximum(dist, 1e-9)[:, None]
            directions.append(direction)
            parts.append(((dist - (shape.radius + gap)) * 10.0)[:, None])
            below = np.maximum(shape.z_range[0] - centre[:, 2], 0.0)
            above = np.maximum(centre[:, 2] - shape.z_range[1], 0.0)
            parts.append(((below + above) * 10.0)[:, None])
            normal = normals[:, pad].mean(axis=1)
            parts.append(np.concatenate([normal[:, :2] + direction, normal[:, 2:]], axis=1) * 0.05)
        parts.append((directions[0] + directions[1]) * 0.5)  # on opposite sides
        presser_rest = np.setdiff1d(presser, press_pad)
        parts.append(keep_out_depth(points[:, others], keep) * 10.0)
        parts.append(keep_out_depth(points[:, holders], np.delete(keep, held, axis=0)) * 10.0)
        parts.append(keep_out_depth(points[:, presser_rest], keep) * 10.0)
        parts.append(np.maximum(KEEP_OUT_MARGIN - points[:, :, 2], 0.0) * 10.0)
        if descent:  # nothing under a part: its footprint would be swept on the way down
            for x, y, z, radius, half in keep[:held]:
                inside = radius + DESCENT_MARGIN - np.linalg.norm(points[..., :2] - [x, y], axis=-1)
                parts.append(np.where(points[..., 2] < z - half, np.maximum(inside, 0.0), 0.0) * 10.0)
        return np.concatenate(parts, axis=1)

    return residual, select


def _starts(embodiment: Embodiment) -> list[np.ndarray]:
    """Wrist angles with one of the hand's two natural axes - its approach axis (palm to the
    closed fingertips) and its finger axis (the mount's +z: a gripper's jaws, a rigid tool)
    - pointing at the held axis horizontally from -x, +y and -y (not from the object's
    heading), or straight down (a hand reaching around the pressed part from above), each
    with four rolls about it."""
    approach = hand_postures(embodiment).approach  # world frame at wrist zero
    fingers = quat_to_mat(np.array(HAND_MOUNT_QUAT)) @ np.array([0.0, 0.0, 1.0])
    starts = []
    for axis in (approach, fingers):
        for side in (np.array([1.0, 0, 0]), np.array([0, -1.0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, -1.0])):
            base = align(axis, side)
            for roll in (0.0, np.pi / 2, np.pi, -np.pi / 2):
                starts.append(wrist_angles(axis_angle(side, roll) @ base))
    return starts


def _pressed(embodiment: Embodiment, links: tuple[np.ndarray, ...], shape: Shape,
             squeeze: np.ndarray) -> list[tuple[np.ndarray, float, float]]:
    """Pressed poses from ``squeeze``, each with its overshoot and residual: the whole hand
    lowered by the press depth, the holders sliding down the section (all a stick fixed to
    the jaws can do), aimed at each of :data:`SLIDE_OVERSHOOTS`; and, when some hand
    joints move the presser but neither holder (a
    finger of its own), the presser alone flexed down onto the part, the rest kept."""
    slide = squeeze.copy()
    slide[2] -= TOUCH_LIFT + shape.travel
    poses = [(slide, overshoot, 0.0) for overshoot in SLIDE_OVERSHOOTS]
    free = embodiment.joint_mask(links[0]) & ~embodiment.joint_mask(np.concatenate(links[1:]))
    free[:6] = False
    if free.any():
        weight = np.where(free, 0.02, 100.0)
        flexed, error = dls_ik(embodiment, squeeze, *_residual(embodiment, links, shape, -SQUEEZE, -shape.travel),
                               iters=120, prior=squeeze, prior_weight=weight)
        poses.append((flexed, FINGER_OVERSHOOT, error))
    return poses


@lru_cache(maxsize=None)
def _screen(embodiment: Embodiment, shape: Shape) -> tuple[list, list]:
    """Every (assignment, start) after a brief IK solve, best first, and each assignment's
    best :data:`PER_ASSIGNMENT`: (residual, assignment, start, q) rows. Independent of how
    many are refined, so a wider round (:func:`hold_press_search`) reuses it."""
    postures = hand_postures(embodiment)
    clusters = postures.clusters
    hold_centre = np.array([0.0, 0.0, sum(shape.z_range) / 2])
    assignments = [(p, a, b) for p, a, b in permutations(range(len(clusters)), 3) if a < b]
    screened, per_assignment = [], []
    for assignment in assignments:
        links = tuple(clusters[i] for i in assignment)
        residual, select = _residual(embodiment, links, shape, 0.0, TOUCH_LIFT)
        tries = []
        for start, angles in enumerate(_starts(embodiment)):
            q0 = with_wrist(postures.open, angles)
            q0 = place(embodiment, q0, np.concatenate(links[1:]), hold_centre)
            q, err = dls_ik(embodiment, q0, residual, select, iters=SCREEN_ITERS)
            tries.append((err, assignment, start, q))
        tries.sort(key=lambda f: f[0])
        screened += tries
        per_assignment += tries[:PER_ASSIGNMENT]
    screened.sort(key=lambda f: f[0])
    return screened, per_assignment


@lru_cache(maxsize=None)
def hold_press_candidates(embodiment: Embodiment, shape: Shape, keep: int = 16) -> tuple[HoldPress, ...]:
    """Hold-and-press solutions for ``shape``, best first (see the module docstring)."""
    clusters = hand_postures(embodiment).clusters
    # Screen every (assignment, start) briefly; continue the best overall and each assignment's
    # best few (a slow starter may end best: a thumb's opposition converges later than a scissor grip).
    screened, per_assignment = _screen(embodiment, shape)
    chosen = {(a, k): (e, a, q) for e, a, k, q in screened[:3 * keep] + per_assignment}
    found = []
    for _, assignment, q in chosen.values():
        links = tuple(clusters[i] for i in assignment)
        q, err = dls_ik(embodiment, q, *_residual(embodiment, links, shape, 0.0, TOUCH_LIFT), iters=40)
        found.append((err, assignment, q))
    found.sort(key=lambda f: f[0])
    n = embodiment.num_joints
    candidates = []
    for _, assignment, q in found[:keep]:
        links = tuple(clusters[i] for i in assignment)
        touch, touch_error = dls_ik(embodiment, q, *_residual(embodiment, links, shape, 0.0, TOUCH_LIFT), iters=120)
        still = np.r_[np.full(6, 3.0), np.full(n - 6, 0.05)]  # keep the wrist, move the fingers
        pre, pre_error = dls_ik(embodiment, touch, *_residual(embodiment, links, shape, PRE_GAP, PRE_LIFT, descent=True),
                                iters=120, prior=touch, prior_weight=still)
        squeeze, squeeze_error = dls_ik(embodiment, touch, *_residual(embodiment, links, shape, -SQUEEZE, TOUCH_LIFT),
                                        iters=120, prior=touch, prior_weight=still)
        for pressed, overshoot, pressed_error in _pressed(embodiment, links, shape, squeeze):
            # ranked by the worst pose of the sequence: a hold whose approach is blocked is no hold
            error = max(touch_error, pre_error, squeeze_error, pressed_error)
            candidates.append(HoldPress(pre, touch, squeeze, pressed, overshoot, tuple(int(i) for i in assignment),
                                        error))
    return tuple(sorted(candidates, key=lambda c: c.error))


KEEP_FIRST, KEEP_WIDE = 16, 60  # starting points refined: first round, and the wider round if none of it succeeds


def hold_press_search(embodiment: Embodiment, shape: Shape) -> Iterator[HoldPress]:
    """Candidates for the sandbox, lazily: those of :data:`KEEP_FIRST` refined starts, then
    - only if the sandbox wants more - the further ones of :data:`KEEP_WIDE` starts (the
    wider screening keeps other starts of an assignment; the Shadow hand's one verified
    hold, middle finger on the head, is among them)."""
    first = hold_press_candidates(embodiment, shape, keep=KEEP_FIRST)
    yield from first
    for candidate in hold_press_candidates(embodiment, shape, keep=KEEP_WIDE):
        if not any(candidate.links == c.links and candidate.overshoot == c.overshoot
                   and np.array_equal(candidate.squeeze, c.squeeze) for c in first):
            yield candidate


TURN_STEP = np.radians(5.0)  # resolution of the sweep of a hold's turn about the held axis
TURN_MARGIN = np.radians(15.0)  # a clear sector is used this far inside its ends
TURN_SEEDS = 3  # sandbox episodes per swept turn


@dataclass(frozen=True)
class ClearTurns:
    """Turns of a verified hold about the held axis, relative to the object's heading
    (rad, counter-clockwise seen from above), that succeed in the planning sandbox: rows of
    (from, to) sectors, already :data:`TURN_MARGIN` inside the measured ends (``to`` may
    exceed pi where a sector wraps round)."""

    sectors: np.ndarray


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def clear_sectors(turns: np.ndarray, clear: np.ndarray, margin: float = TURN_MARGIN) -> np.ndarray:
    """The clear sectors of a circular sweep: ``turns`` (n,) evenly spaced over the circle
    (rad, ascending), ``clear`` (n,) whether each succeeded; each run of clear turns becomes
    (first + margin, last - margin), runs narrower than twice the margin are dropped. All
    clear: one sector (-pi, pi)."""
    clear = np.asarray(clear, dtype=bool)
    n = len(turns)
    if clear.all():
        return np.array([[-np.pi, np.pi]])
    step = 2 * np.pi / n
    start = int(np.argmin(clear))  # a blocked turn: every run starts after one
    sectors, run = [], []
    for k in range(1, n + 1):
        i = (start + k) % n
        if clear[i]:
            run.append(turns[start] + k * step)  # unwrapped, so a run may cross pi
            continue
        if run and run[-1] - run[0] >= 2 * margin - 1e-9:
            lo = _wrap(run[0] + margin)
            sectors.append((lo, lo + (run[-1] - run[0]) - 2 * margin))
        run = []
    return np.array(sectors, dtype=np.float64).reshape(-1, 2)


def steady_turn(heading: float, sectors: np.ndarray | None) -> float:
    """The hold's turn about the held axis (world yaw, rad) for an object heading
    ``heading``: the canonical solution's own orientation (world yaw 0) where that lies
    within a clear sector relative to the heading, else the nearest end of one; the
    heading itself without sectors (or with none clear). A hand that keeps its heading
    over episodes shows a learner one hold, not one per heading of a nozzle it sees in a
    few points."""
    if sectors is None or len(sectors) == 0:
        return heading
    wanted = _wrap(-heading)  # the relative turn that keeps the canonical orientation
    best = None
    for lo, hi in sectors:
        for r in (wanted - 2 * np.pi, wanted, wanted + 2 * np.pi):
            turn_ = min(max(r, lo), hi)
            cost = abs(_wrap(turn_ - wanted))
            if best is None or cost < best[0] - 1e-12:
                best = (cost, turn_)
    return heading + best[1]


def hold_press_plan(embodiment: Embodiment, goal: HoldAndPress, candidate: HoldPress,
                    yaw: float | None = None) -> list[Waypoint]:
    """Turn into the hold's orientation high up, come down onto the pre pose, hold, press
    step by step (aiming beyond the pressed pose, so the servos push the part home), let the
    part back up, keep holding. The canonical solution is turned about the held axis to
    world yaw ``yaw`` (rad; default the object's heading; the expert's is
    :func:`steady_turn`)."""
    centre = goal.hold.centre[:2]
    yaw = goal.yaw if yaw is None else yaw
    pre, touch, squeeze, pressed = (turn(q, yaw, centre) for q in
                                    (candidate.pre, candidate.touch, candidate.squeeze, candidate.pressed))
    hi = embodiment.joint_limits[2, 1]
    high, above = pre.copy(), pre.copy()
    high[2] = hi - TRANSIT_MARGIN  # turn into the hold's orientation high above everything
    above[2] = min(pre[2] + APPROACH_LIFT, hi)
    plan = [Waypoint(high, 0), Waypoint(above, 1), Waypoint(pre, 2), Waypoint(touch, 1), Waypoint(squeeze, 4)]
    deepest = embodiment.clip(pressed + candidate.overshoot * (pressed - squeeze))
    depth = TOUCH_LIFT + goal.press.travel * (1.0 + candidate.overshoot)  # sets the pace: 2 mm per step
    down = max(int(np.ceil(depth / PUSH_STEP)), 1)
    plan += [Waypoint(squeeze + (deepest - squeeze) * k / down, 0) for k in range(1, down + 1)]
    plan[-1].settle = 2
    up = max(int(np.ceil(depth / RELEASE_STEP)), 1)
    plan += [Waypoint(deepest + (squeeze - deepest) * k / up, 0) for k in range(1, up + 1)]
    plan[-1].settle = 1000
    return plan


def sandbox_hold_press_plan(sandbox: Any, candidate: HoldPress) -> list[Waypoint]:
    """The plan of ``candidate`` for the sandbox episode's own object (turned with its heading)."""
    goal = sandbox.task.expert_goals(sandbox.model, sandbox.data)[0]
    return hold_press_plan(sandbox.embodiment, goal, candidate)


def clear_turns(sandbox: Any, candidate: HoldPress, seeds: tuple[int, ...]) -> ClearTurns:
    """Sweep the verified hold's turn relative to the object's heading over the circle
    (:data:`TURN_STEP`), each turn on the sandbox episodes ``seeds``, and keep the sectors
    where all succeed (:func:`clear_sectors`). What limits them is the object's parts in
    the hand's way (a nozzle under a finger) and the wrist's reach round the object."""
    turns = np.arange(-np.pi, np.pi - 1e-9, TURN_STEP)
    clear = np.zeros(len(turns), dtype=bool)
    for i, relative in enumerate(turns):
        def plan() -> list[Waypoint]:
            goal = sandbox.task.expert_goals(sandbox.model, sandbox.data)[0]
            return hold_press_plan(sandbox.embodiment, goal, candidate, yaw=goal.yaw + float(relative))

        clear[i] = all(succeeds(sandbox, seed, plan) for seed in seeds)
    return ClearTurns(clear_sectors(turns, clear))
