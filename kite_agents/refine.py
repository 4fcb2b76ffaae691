"""Test-time refinement: move a decoder's output so the target robot realises the intent.

The decoder's MLP regresses a configuration; where several configurations realise the
same contacts (which finger, which wrist turn) its output lies between them. The
refinement starts from the decoder's output and solves, with damped least squares on the
robot's batched FK (:func:`kite_envs.experts.ik.dls_ik`), for the configuration that puts
one template point on each asked patch centroid with its surface facing the patch normal,
staying near the decoder's output. It uses only what the method grants a decoder: the
robot's kinematic model, the joint state and the intent (the patches are read out of z by
:class:`kite_agents.encoder.IntentReadout`).

Which template point serves which patch is chosen at the start (:func:`assign`), on
distinct links; a press goes to a distal link (fingertip, jaw, stick) while one is free.
For a poke (a patch without an opposing partner: a press), template
points of the unassigned links near it (within :data:`CLEAR_RADIUS` across its normal)
are kept :data:`CLEARANCE` out along the normal, so the intended link alone makes the
contact (a fingertip presses a key, not the fingers beside it).
A press alone that the last step's links do not cover is tried on each distal link with
a short solve, the least residual and change winning (the link leading at the start pose
may be one whose press brings the rest of the robot down onto the object).

A *hold-and-press* (a pinch and a press in one set: a bottle held by its neck while its
pump head is pressed) is one grasp the hand's geometry must fit: a new one is searched
over pinch pairs and turned, curled and rolled starts (:func:`realise`); the pinch may be
made a little farther from the press than asked (:data:`HOLD_SHIFT` +-
:data:`SLIDE_TOLERANCE`) and weighs as much as the press (:data:`HOLD_WEIGHT`); the holding
links stay on the hold's side (:data:`HOLD_REACH`) and their fingers are free of the
press's clearance, which shrinks to :data:`HOLD_PRESS_CLEAR_RADIUS`.

Between presses (sets of presses only), the deployed decoder routes the asked press
(:meth:`kite_agents.models.IntentDecoder.route`, with :func:`lifted`, :func:`hover_waypoint`
and the ``LIFT_*``, ``HOVER_*`` and :data:`PRESS_DEEPER` constants): the last press is let up
before the link moves on, a press asked from afar is approached from above, and a press
the link is over is asked a little deeper.
"""

from __future__ import annotations

import weakref
from typing import Callable

import numpy as np

from kite_envs.embodiments.analysis import open_pose
from kite_envs.embodiments.base import Embodiment
from kite_envs.experts.ik import axis_angle, dls_ik, place, wrist_angles, wrist_rotation
from kite_envs.experts.postures import hand_postures

NORMAL_WEIGHT = 0.05  # m per unit of normal mismatch (|n_robot + n_object|)
OPPOSE_WEIGHT = 0.05  # m per unit of (1 - cos) / 2 between a squeezing point's closing direction and the push
CLEAR_RADIUS = 0.15  # m: template points of unassigned links this close (across the normal) to a poke ...
HOLD_PRESS_CLEAR_RADIUS = 0.025  # m: ... the same radius when the set also holds (a press beside a hold)
CLEARANCE = 0.012  # m: ... must stay this far out along its normal: touch there with the chosen link only
CLEAR_FADE = 0.01  # m: the clearance fades out over the last centimetre of the radius
SQUEEZE_CLEARANCE = 0.005  # m: other links stay this far outside the cylinder joining a pinch's two contacts
CLOSING_STEP = 0.05
HOLD_SHIFT = 0.006  # m: a hold-and-press's pinch is made this much farther from the press along the surface ...
SLIDE_TOLERANCE = 0.018  # m: ... give or take this (the hand's geometry fixes where it can press from a hold) ...
SLIDE_WEIGHT = 0.2  # ... at this fraction of the position weight
HOLD_REACH = 0.024  # m: the holding links reach at most this far past the asked hold toward the press
HOLD_WEIGHT = 1.0  # a hold-and-press's pinch positions weigh this many times the press's (was 3)
PRESS_FOOTPRINT = 0.025  # m: a press is made by its link's lowest point this close across the push to the asked point
ROBOT_LEAD_WEIGHT = 1.0  # m per m a poke's link trails the robot's leading point along the push
PROXIMAL_PENALTY = 0.03  # m added to the cost of points on non-distal links: contacts go to fingertips and pads first
PAIR_SEARCH_ITERS = 8
PINCH_APPROACH_SHARE = 0.5  # a pinch's two links close toward each other at least this share of the most any pair does
PAIR_CURL_SHARES = (0.0, 0.5, 0.8)  # shares of the way to the grasp posture the turned starts take
CLOSES_INTO = 0.3  # cos: a pinch's links must close this directly into the object
PAIR_ROLL_SHARE = 0.5  # the curl share whose turned start is also tried rolled by PAIR_ROLLS
PAIR_ROLLS = (np.pi / 2, -np.pi / 2)  # rad about the pinch axis
PAIR_RESIDUAL_SLACK = 0.003  # m: pinch pairs this close to the best residual compete on change ...
PAIR_GOOD_ENOUGH = 0.008  # m: ... as do all that realise the grasp this well
STICK_RADIUS = 0.03  # m: a patch this close to one of the last step's keeps that patch's link
CLEAR_WEIGHT = 3.0  # the clearance residual's weight relative to the contact positions  # share of the way to the grasp posture used to find closing directions
PRIOR_WEIGHT = 0.02  # residual units (m) per unit (rad or m) of change from the start, hand joints
WRIST_TURN_WEIGHT = 0.1  # the same for the wrist's three rotations: turn the hand only when fingers cannot reach
WRIST_SHIFT_WEIGHT = 0.0  # wrist translation is free

# A press's path between presses (used by the deployed decoder, kite_agents.models.IntentDecoder.route)
LIFT_HEIGHT = 0.014  # m: a pressing link lifts this far out from its press point before it moves on
LIFT_JUMP = 0.012  # m: a press asked this far across its normal from the last step's is a move to another spot
LIFT_STEPS = 6  # control steps at most spent lifting
LIFT_DONE = 0.010  # m: ... and it counts as lifted once its leading point is this far out
HOVER_SLOPE = 0.5  # a press asked this far across from its link is approached this much higher (m per m) ...
HOVER_MAX = 0.02  # m: ... up to this
PRESS_DEEPER = 0.004  # m: a single press its link is over is asked this much farther in
HOVER_STEP = 0.02  # m per control step across, at most, on the way to a press asked from afar
OVER_CLEARANCE = 0.01  # m: a holding link on its way round to the far side of a hold passes this far above the press
OVER_DESCENT = 0.01  # m per control step: the raise comes down at most this fast


def squeezed(patches: np.ndarray) -> np.ndarray:
    """(K,) bool: present patches with an opposing partner (normals more than 120 deg apart): a squeeze."""
    present = patches[:, 7] > 0.5
    cos = patches[:, 3:6] @ patches[:, 3:6].T
    return present & ((cos < -0.5) & present[None]).any(axis=1)


def opposing_pairs(normals: np.ndarray) -> list[tuple[int, int]]:
    """Index pairs (i < j) of ``normals`` (P, 3) more than 120 deg apart: the pinches of a set
    (the rule :func:`squeezed` applies)."""
    return [(i, j) for i in range(len(normals)) for j in range(i + 1, len(normals))
            if float(normals[i] @ normals[j]) < -0.5]


def closing_directions(embodiment: Embodiment, q: np.ndarray) -> np.ndarray:
    """(T, 3) unit direction each template point moves when the hand joints close a little
    from ``q`` toward the hand's grasp-synergy posture (:mod:`kite_envs.experts.postures`)."""
    closed = hand_postures(embodiment).closed
    step = q.copy()
    step[6:] += CLOSING_STEP * (closed[6:] - q[6:])
    points, _ = embodiment.fk(np.stack([q, step]))
    motion = points[1] - points[0]
    return motion / np.maximum(np.linalg.norm(motion, axis=-1, keepdims=True), 1e-9)


def assignment_costs(points: np.ndarray, normals: np.ndarray, patches: np.ndarray, closing: np.ndarray | None,
                     distal: np.ndarray | None, body: np.ndarray | None = None) -> np.ndarray:
    """(K, T) cost of template point t serving patch k (m; see :func:`assign`)."""
    cost = (np.linalg.norm(points[None] - patches[:, None, :3], axis=-1)
            + NORMAL_WEIGHT * np.linalg.norm(normals[None] + patches[:, None, 3:6], axis=-1))
    if body is not None:
        # A poke is made by a link's leading point along the push: how far a point trails
        # its link's leading point is added, so a tilted fingertip does not touch first
        # with another part of itself.
        pokes = (patches[:, 7] > 0.5) & ~squeezed(patches)
        height = points @ patches[:, 3:6].T  # (T, K) along each patch's normal (out of the object)
        lead = np.empty_like(height)
        for b in np.unique(body):
            on = body == b
            lead[on] = height[on].min(axis=0)
        # ... and how far that link's leading point trails the whole robot's: a press goes
        # to the part of the robot that leads toward the surface (the Composite's stick,
        # not a jaw tilted down past it with the housing 2 mm over the keys).
        # (Not with a squeeze in the set: a hold's links sit below the press by construction.)
        robot_lead = 0.0 if squeezed(patches).any() else ROBOT_LEAD_WEIGHT
        cost = cost + pokes[:, None] * (height - lead + robot_lead * (lead - height.min(axis=0))).T
    if distal is not None:
        cost = cost + PROXIMAL_PENALTY * ~np.asarray(distal, dtype=bool)[None]
    if closing is not None:
        into = -(patches[:, None, 3:6] * closing[None]).sum(-1)  # cos(closing, inward normal)
        cost = cost + OPPOSE_WEIGHT * squeezed(patches)[:, None] * (1.0 - into) / 2.0
    return cost


def assign(points: np.ndarray, normals: np.ndarray, body: np.ndarray, patches: np.ndarray,
           closing: np.ndarray | None = None, previous: tuple[np.ndarray, np.ndarray] | None = None,
           distal: np.ndarray | None = None) -> np.ndarray:
    """Template point index for each present patch (greedy by cost, one patch per link).

    Cost: distance + NORMAL_WEIGHT x normal mismatch; for a squeezed patch (an opposing
    pair) also OPPOSE_WEIGHT x (1 - cos) / 2 between the point's closing direction and the
    patch's inward normal, so a squeeze goes to links that close *into* the object (thumb
    against fingers, jaw against jaw), not to two side-by-side fingers.

    Args:
        points, normals: (T, 3) the robot's template in the world at some configuration.
        body: (T,) link id of each template point.
        patches: (K, 8) canonical patches (present ones are used).
        closing: (T, 3) :func:`closing_directions` at that configuration, or ``None``.
        previous: (centroids (P, 3), template indices (P,)) of the last step's patches: a
            patch within :data:`STICK_RADIUS` of one keeps its point (a contact that moves,
            as in a lift, stays with its link), if that link is still free.
        distal: (T,) bool, points on distal links; the others cost :data:`PROXIMAL_PENALTY` more.
    Returns: (K,) indices, -1 for absent patches.
    """
    present = patches[:, 7] > 0.5
    cost = assignment_costs(points, normals, patches, closing, distal, body)
    chosen = np.full(len(patches), -1)
    used: set[int] = set()
    if previous is not None and len(previous[0]):
        gap = np.linalg.norm(patches[:, None, :3] - previous[0][None], axis=-1)  # (K, P)
        for k in np.argsort(gap.min(axis=1)):
            j = int(gap[k].argmin())
            t = int(previous[1][j])
            if present[k] and gap[k, j] < STICK_RADIUS and int(body[t]) not in used:
                chosen[k] = t
                used.add(int(body[t]))
                gap[:, j] = np.inf
    order = np.argsort(np.where(present, cost.min(axis=1), np.inf))
    pokes = present & ~squeezed(patches)
    for k in order:
        if not present[k] or chosen[k] >= 0:
            continue
        ranked = np.argsort(cost[k])
        if pokes[k] and distal is not None:
            # A press is made by a distal link (fingertip, stick) while one is free: the
            # Composite's palm, nearest its pump head at one step, sat on the head for the
            # rest of the episode, its jaws 2-5 cm short of the neck.
            tip = np.asarray(distal, dtype=bool)[ranked]
            ranked = np.concatenate([ranked[tip], ranked[~tip]])
        for t in ranked:
            if int(body[t]) not in used:
                chosen[k] = t
                used.add(int(body[t]))
                break
    return chosen


def covers(previous: np.ndarray, wanted: np.ndarray) -> bool:
    """True when every wanted centroid (k, 3) lies within :data:`STICK_RADIUS` of its own
    one of the last step's centroids (P, 3), one to one. Both contacts of a new pinch lie
    near the single contact that preceded it (squeezed, they are 12 mm apart on a bottle's
    neck): that is a new pinch, not the old contact moving."""
    if len(wanted) > len(previous):
        return False
    gap = np.linalg.norm(wanted[:, None] - previous[None], axis=-1)
    for k in np.argsort(gap.min(axis=1)):
        j = int(gap[k].argmin())
        if gap[k, j] >= STICK_RADIUS:
            return False
        gap[:, j] = np.inf
    return True


_FINGER_CHAINS: "weakref.WeakKeyDictionary[Embodiment, dict[int, np.ndarray]]" = weakref.WeakKeyDictionary()
_PINCHING_PAIRS: "weakref.WeakKeyDictionary[Embodiment, set[tuple[int, int]]]" = weakref.WeakKeyDictionary()


def pinching_pairs(embodiment: Embodiment) -> set[tuple[int, int]]:
    """Ordered pairs of distal links (MuJoCo body ids) that can pinch: those whose centroids
    come together, between the open pose and the grasp-synergy posture, by at least
    :data:`PINCH_APPROACH_SHARE` of the most any pair does (thumb against finger, jaw
    against jaw; not two fingers side by side, which close in parallel). (Cached.)"""
    cached = _PINCHING_PAIRS.get(embodiment)
    if cached is not None:
        return cached
    q_open = open_pose(embodiment)
    q_closed = q_open.copy()
    q_closed[6:] = hand_postures(embodiment).closed[6:]
    points = embodiment.fk(embodiment.clip(np.stack([q_open, q_closed])))[0]
    body = np.asarray(embodiment.template.body_ids)
    links = np.unique(body[np.asarray(embodiment.template.distal, dtype=bool)])
    centres = np.stack([points[:, body == link].mean(axis=1) for link in links], axis=1)  # (2, L, 3)
    gap = np.linalg.norm(centres[:, :, None] - centres[:, None], axis=-1)  # (2, L, L)
    approach = gap[0] - gap[1]
    np.fill_diagonal(approach, -np.inf)
    bound = PINCH_APPROACH_SHARE * approach.max()
    pairs = {(int(links[i]), int(links[j])) for i, j in zip(*np.nonzero(approach >= bound)) if i != j}
    _PINCHING_PAIRS[embodiment] = pairs
    return pairs


def finger_chains(embodiment: Embodiment) -> dict[int, np.ndarray]:
    """For each template link (MuJoCo body id), the links of its finger: it and its
    ancestors up to, not including, the first one that also carries another finger (the
    palm). A jaw and a stick fixed to one gripper body share no chain beyond themselves.
    (Cached per embodiment, for as long as the embodiment lives.)"""
    cached = _FINGER_CHAINS.get(embodiment)
    if cached is not None:
        return cached
    parent = embodiment.model.body_parentid
    links = np.unique(embodiment.template.body_ids)
    ancestry = {}
    for link in links:
        path, b = [], int(link)
        while b > 0:
            path.append(b)
            b = int(parent[b])
        ancestry[int(link)] = path
    leaves = np.unique(embodiment.template.body_ids[embodiment.template.distal])
    fingers_through: dict[int, int] = {}
    for leaf in leaves:
        for b in ancestry[int(leaf)]:
            fingers_through[b] = fingers_through.get(b, 0) + 1
    shared = {b for b, count in fingers_through.items() if count > 1}
    chains = {link: np.array([b for b in path if b not in shared], dtype=np.int64) for link, path in ancestry.items()}
    _FINGER_CHAINS[embodiment] = chains
    return chains


def curled(embodiment: Embodiment, q: np.ndarray, share: float) -> np.ndarray:
    """``q`` with the hand joints ``share`` of the way to the grasp-synergy posture."""
    out = q.copy()
    out[6:] += share * (hand_postures(embodiment).closed[6:] - q[6:])
    return out


def rolled(embodiment: Embodiment, q: np.ndarray, wanted: np.ndarray, angle: float) -> np.ndarray:
    """``q`` with the whole hand turned by ``angle`` (rad) about the line through ``wanted``
    (2, 3) (a pinch's axis): the wrist's orientation and position turn together."""
    turn = axis_angle(wanted[1] - wanted[0], angle)
    centre = wanted.mean(axis=0)
    out = q.copy()
    out[3:6] = wrist_angles(turn @ wrist_rotation(q))
    out[:3] = centre + turn @ (q[:3] - centre)
    return embodiment.clip(out)


def facing(embodiment: Embodiment, q: np.ndarray, pair: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """``q`` turned about the vertical through its wrist and moved so that template points
    ``pair`` (2,) lie across the same horizontal direction as ``wanted`` (2, 3), their
    midpoint on the wanted midpoint: a start from which a pinch is a local solve."""
    points = embodiment.fk(q[None])[0][0][pair]
    have, want = points[1, :2] - points[0, :2], wanted[1, :2] - wanted[0, :2]
    turned = q.copy()
    delta = np.arctan2(want[1], want[0]) - np.arctan2(have[1], have[0])
    turned[5] += (delta + np.pi) % (2 * np.pi) - np.pi  # yaw composes last: a world-z turn, the short way
    return embodiment.clip(place(embodiment, turned, pair, wanted.mean(axis=0)))


def prior_weights(embodiment: Embodiment) -> np.ndarray:
    """(n,) the refinement's weights on change from its start: wrist shift, wrist turn, hand."""
    weights = np.full(embodiment.num_joints, PRIOR_WEIGHT)
    weights[:3] = WRIST_SHIFT_WEIGHT
    weights[3:6] = WRIST_TURN_WEIGHT
    return weights


def realise(embodiment: Embodiment, q_start: np.ndarray, patches: np.ndarray, *, iters: int = 16,
            prior_weight: np.ndarray | float | None = None,
            previous: tuple[np.ndarray, np.ndarray] | None = None,
            pair_search: bool = True) -> tuple[np.ndarray, float, np.ndarray]:
    """Configuration near ``q_start`` (n,) whose template touches ``patches`` (K, 8).

    Returns the configuration (within limits), its residual norm (m) and the template
    point chosen for each present patch (pass ``(centroids, points)`` of a step as
    ``previous`` to the next). A set with a pinch (two opposing patches) that ``previous``
    does not cover one to one (:func:`covers`) is given to the pair of distal links, and
    the start (as is, or turned to face the pinch), whose short IK solve realises the whole
    set best (``pair_search``); the solve then goes on from there. No present patch:
    ``q_start`` unchanged.
    """
    present = patches[:, 7] > 0.5
    if not present.any():
        return embodiment.clip(q_start), 0.0, np.zeros(0, dtype=np.int64)
    body = np.asarray(embodiment.template.body_ids)
    distal = np.asarray(embodiment.template.distal, dtype=bool)
    want_p = patches[present, :3].astype(np.float64)
    want_n = patches[present, 3:6].astype(np.float64)
    pokes = present & ~squeezed(patches)  # a squeeze's other links may wrap around the object
    pairs = opposing_pairs(want_n)  # indices among the present
    poke_p, poke_n = patches[pokes, :3].astype(np.float64), patches[pokes, 3:6].astype(np.float64)

    closing = closing_directions(embodiment, embodiment.clip(q_start)) if squeezed(patches).any() else None
    chosen_at_start: list[np.ndarray] = []

    poke_rows = np.flatnonzero(pokes[present])  # rows among the present patches that are pokes
    squeeze_rows = np.flatnonzero(~pokes[present])
    slide = pairs[0] if len(pairs) and len(poke_rows) else None
    # With a hold, only what is right about the press keeps clear of it: the hand that holds
    # a bottle's neck sits below its pump head by construction (the Composite's housing
    # beside the head, turned away by a 15 cm clearance demand).
    clear_radius = HOLD_PRESS_CLEAR_RADIUS if len(squeeze_rows) else CLEAR_RADIUS
    if slide is not None:  # unit tangent from the pinch toward the presses
        toward_press = want_p[poke_rows].mean(axis=0) - want_p[list(slide)].mean(axis=0)
        toward_press -= (toward_press @ want_n[slide[0]]) * want_n[slide[0]]
        slide_toward = toward_press / max(float(np.linalg.norm(toward_press)), 1e-9)
    chains = finger_chains(embodiment) if len(squeeze_rows) else {}

    def select(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        # Links are chosen once, at the start (with their closing directions there), and
        # kept while the solver moves them: re-choosing per iteration lets links swap.
        if not chosen_at_start:
            chosen_at_start.append(assign(points, normals, body, patches, closing, previous, distal)[present])
        chosen = chosen_at_start[0].copy()
        for r in poke_rows:
            # A press is made by its link's leading point along the push, wherever the link
            # turns: asking a point on the side of a fingertip left the tip itself 23 mm
            # lower, on the next row of keys (Allegro, KeyboardPress).
            # The lead is taken over the press's footprint (PRESS_FOOTPRINT across the push
            # from the asked point): a stick tilted 20 degrees leads with its far end, 7 cm
            # from the pump head under its middle, and what presses is its lowest part over
            # the head. (A link with no point there: its point nearest across.)
            on = np.flatnonzero(body == body[chosen[r]])
            height = points[on] @ want_n[r]
            offset = points[on] - want_p[r]
            across = np.linalg.norm(offset - (offset @ want_n[r])[:, None] * want_n[r], axis=1)
            over = across < PRESS_FOOTPRINT
            chosen[r] = on[int(np.argmin(np.where(over, height, np.inf)))] if over.any() else on[int(np.argmin(across))]
        return chosen

    link_flags = np.zeros(int(body.max()) + 1, dtype=bool)

    def on_links(links: np.ndarray) -> np.ndarray:
        # (T,) bool: template points on ``links`` (np.isin sorts; this runs per IK residual)
        link_flags[:] = False
        link_flags[links] = True
        return link_flags[body]

    def residual(points: np.ndarray, normals: np.ndarray, chosen: np.ndarray) -> np.ndarray:
        p = points[:, chosen] - want_p
        parts_extra: list[np.ndarray] = []
        if slide is not None:
            # The pinch of a hold-and-press may slide along the surface, its two contacts
            # together: the hand's own geometry fixes where a press can be made from a hold
            # (the Composite's stick sits a fixed distance from its jaws), and the source's
            # hold height need not be the target's. Into the surface it stays exact.
            # It is held a little farther from the press than the source held it: the
            # source's fingertips held the neck at its very top, under the pump head, where a
            # gripper's 3 cm pads closed on the head instead. It slides straight away from the
            # press only: toward it the pinch runs onto the pressed part, sideways off the
            # neck's centre line.
            i, j = slide
            inward = want_n[i][None, :]
            along = p[:, [i, j]] - (p[:, [i, j]] @ inward.T) * inward[None]  # (B, 2, 3) tangential
            common = along.mean(axis=1)  # (B, 3)
            # Held HOLD_SHIFT farther from the press than asked, give or take SLIDE_TOLERANCE.
            away = -(common @ slide_toward) - HOLD_SHIFT  # (B,) m beyond the shifted hold
            free = -np.clip(away, -SLIDE_TOLERANCE, SLIDE_TOLERANCE)[:, None] * slide_toward[None]
            p = p.copy()
            p[:, [i, j]] += (HOLD_SHIFT * slide_toward)[None, None]  # measured from the shifted hold
            p[:, [i, j]] -= ((1.0 - SLIDE_WEIGHT) * free)[:, None]
            # ... and it weighs as much as the press (HOLD_WEIGHT): weighed three times over,
            # the hold kept the Composite's stick, a fixed 41 mm above its jaws, 12-14 mm below
            # the released pump head, which stayed half down to the episode's end.
            p[:, [i, j]] *= HOLD_WEIGHT
            # No part of the holding links reaches more than HOLD_REACH past the asked hold
            # toward the press: the Composite's 35 mm pads, pinching the neck's top with the
            # fingers down, closed on the pump head above it.
            holders = on_links(body[chosen[[i, j]]])
            reach = (points[:, holders] - want_p[[i, j]].mean(axis=0)) @ slide_toward  # (B, H) m toward the press
            parts_extra.append(CLEAR_WEIGHT * np.maximum(0.0, reach - HOLD_REACH))
        n = NORMAL_WEIGHT * (normals[:, chosen] + want_n)
        # Clearance about each poke: the other links' points CLEARANCE out. (The touching
        # links' own points are left free: demanding them no lower than the chosen point
        # left the chosen one 25 mm off its key on the Allegro hand.)
        # A squeeze's fingers reach down past a press above the hold (the bottle's neck under
        # its pump head): their whole chains are left free too, not only their contact links.
        free_bodies = np.concatenate([body[chosen], *(chains[int(body[chosen[k]])] for k in squeeze_rows)])
        margin = np.where(on_links(free_bodies), -np.inf, CLEARANCE)
        offset = points[:, None] - poke_p[None, :, None]  # (B, P, T, 3)
        height = (offset * poke_n[None, :, None]).sum(-1)
        across = np.linalg.norm(offset - height[..., None] * poke_n[None, :, None], axis=-1)
        near = np.clip((clear_radius - across) / CLEAR_FADE, 0.0, 1.0)
        clear = CLEAR_WEIGHT * near * np.maximum(0.0, margin - height)
        parts = [p.reshape(len(points), -1), n.reshape(len(points), -1), clear.reshape(len(points), -1), *parts_extra]
        if len(pairs):
            # Between the two contacts of a pinch lies the object: other links stay out of
            # the cylinder joining them (radius half their distance, plus SQUEEZE_CLEARANCE).
            free = points[:, ~on_links(body[chosen])]  # (B, T', 3)
            for i, j in pairs:
                axis = want_p[j] - want_p[i]
                length2 = float(axis @ axis)
                rel = free - want_p[i]
                t = np.clip(rel @ axis / max(length2, 1e-9), 0.0, 1.0)
                radial = np.linalg.norm(rel - t[..., None] * axis, axis=-1)
                inside = (t > 0.0) & (t < 1.0)
                radius = 0.5 * np.sqrt(length2) + SQUEEZE_CLEARANCE
                parts.append((CLEAR_WEIGHT * inside * np.maximum(0.0, radius - radial)).reshape(len(points), -1))
        return np.concatenate(parts, axis=1)

    weights = prior_weights(embodiment) if prior_weight is None else prior_weight
    start = q_start.astype(np.float64)
    # Searched only for a new pinch: a press added to (or a readout flicker around) a pinch
    # already held keeps the pinch's links, since re-choosing them mid-grasp swings the hand.
    covered = bool(pairs) and previous is not None and covers(previous[0], want_p[list(pairs[0])])
    solve_from = start
    if pair_search and not covered and len(pairs) == 1 and present.sum() == 2:
        # A new pinch alone: every ordered pair of distal links that can pinch
        # (:func:`pinching_pairs`), each from the current pose with its points chosen there;
        # the least change wins (a thumb may oppose a finger only after the wrist turns,
        # which a nearest-point choice never considers). Among all pairs, two fingertips
        # side by side won from the start pose 24 cm up (the pinch is asked from the first
        # step), and spread apart they let the cube slip or tip.
        points, normals = embodiment.fk(embodiment.clip(start)[None])
        costs = assignment_costs(points[0], normals[0], patches, closing, distal, body)[present]
        best: tuple[float, np.ndarray] | None = None
        for a, b in sorted(pinching_pairs(embodiment)):
            fixed = np.array([np.flatnonzero(body == a)[costs[0, body == a].argmin()],
                              np.flatnonzero(body == b)[costs[1, body == b].argmin()]])
            q_try, res = dls_ik(embodiment, start, residual, lambda *_: fixed, iters=PAIR_SEARCH_ITERS,
                                prior=start, prior_weight=weights)
            total = res ** 2 + float((weights * (q_try - start)) @ (weights * (q_try - start)))
            if best is None or total < best[0]:
                best = (total, fixed)
        if best is not None:
            chosen_at_start.append(best[1])
    elif (pair_search and not pairs and len(poke_rows) == 1 and present.sum() == 1
          and not (previous is not None and len(previous[0]) and covers(previous[0], want_p))):
        # A new press alone: each distal link, from the current pose with its best point,
        # through a short solve; the least residual and change wins (the Composite's jaw led
        # at the start pose, but pressing with it held the housing on the keys).
        points, normals = embodiment.fk(embodiment.clip(start)[None])
        costs = assignment_costs(points[0], normals[0], patches, None, distal, body)[present]
        best_press: tuple[float, np.ndarray] | None = None
        for a in np.unique(body[distal]):
            fixed = np.array([np.flatnonzero(body == a)[costs[0, body == a].argmin()]])
            chosen_at_start.clear()
            chosen_at_start.append(fixed)
            q_try, res = dls_ik(embodiment, start, residual, select, iters=PAIR_SEARCH_ITERS,
                                prior=start, prior_weight=weights)
            total = res ** 2 + float((weights * (q_try - start)) @ (weights * (q_try - start)))
            if best_press is None or total < best_press[0]:
                best_press = (total, fixed)
        chosen_at_start.clear()
        if best_press is not None:
            chosen_at_start.append(best_press[1])
    elif pair_search and not covered and len(pairs):
        # A new hold-and-press (a pinch and presses): the hand's geometry must fit them all,
        # so every ordered pair of distal links for the pinch (the presses on the best free
        # links) is tried from the current pose and from that pose, fingers curled some way,
        # turned about the vertical so the pair faces across the pinch, and rolled about it:
        # the Allegro's thumb opposes a finger under a presser only after the wrist turns,
        # the Composite holds a neck with its jaws level and its stick above.
        links = np.unique(body[distal])
        pinch = pairs[0]
        others = [k for k in range(len(want_p)) if k not in pinch]
        ask = patches[present]

        def on_pair(pair: tuple[int, int]) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
            # Each contact by the point of its link that best matches it at the current pose
            # (turning or curling the hand brings other faces of a fingertip round).
            def pick(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
                cost = assignment_costs(points, normals, ask, None, distal, body)
                out = np.empty(len(ask), dtype=np.int64)
                used = set(pair)
                for k, link in zip(pinch, pair):
                    out[k] = np.flatnonzero(body == link)[cost[k, body == link].argmin()]
                for k in sorted(others, key=lambda k: cost[k].min()):
                    free = ~np.isin(body, list(used))
                    if (free & distal).any():  # a press by a free fingertip or stick, not the palm
                        free &= distal
                    out[k] = np.flatnonzero(free)[cost[k, free].argmin()]
                    used.add(int(body[out[k]]))
                return out
            return pick

        tries: list[tuple[float, float, np.ndarray, np.ndarray, bool]] = []  # (residual, total, points, q, closes)
        enough_links = len(others) <= len(links) - 2  # a free link for each press beside the pinch's two
        for a in links if enough_links else []:
            for b in links:
                if a == b:
                    continue
                pick = on_pair((int(a), int(b)))
                starts = [start]
                for share in PAIR_CURL_SHARES:
                    q_curled = curled(embodiment, start, share)
                    points, normals = embodiment.fk(embodiment.clip(q_curled)[None])
                    q_facing = facing(embodiment, q_curled, pick(points[0], normals[0])[list(pinch)],
                                      want_p[list(pinch)])
                    starts.append(q_facing)
                    if share == PAIR_ROLL_SHARE:
                        # ... and rolled about the pinch's axis: fingers level instead of down
                        # (the Composite holds a neck with its jaws level, the stick above).
                        starts += [rolled(embodiment, q_facing, want_p[list(pinch)], angle) for angle in PAIR_ROLLS]
                for q0 in starts:
                    # Anchored at its own start: a turned start held back toward the old
                    # pose would end between the two, realising neither.
                    q_try, res = dls_ik(embodiment, q0, residual, pick, iters=PAIR_SEARCH_ITERS,
                                        prior=q0, prior_weight=weights)
                    change = weights * (q_try - start)
                    points, normals = embodiment.fk(q_try[None])
                    fixed = pick(points[0], normals[0])
                    # A pinch is made by links that close into the object (jaw against jaw,
                    # thumb against finger), not by a stick fixed to the gripper's body.
                    closing_here = closing_directions(embodiment, q_try)[fixed[list(pinch)]]
                    into = -(closing_here * want_n[list(pinch)]).sum(axis=1)
                    tries.append((res, res ** 2 + float(change @ change), fixed, q_try, bool((into > CLOSES_INTO).all())))
        if any(t[4] for t in tries):
            tries = [t for t in tries if t[4]]
        if tries:
            # The least change among the choices that realise the grasp within PAIR_GOOD_ENOUGH
            # (or within PAIR_RESIDUAL_SLACK of the best, if none does): a finger left 19 mm
            # off the neck pushes the bottle over, and a hand turned for a millimetre less
            # approaches a cube from an odd side.
            bound = max(min(t[0] for t in tries) + PAIR_RESIDUAL_SLACK, PAIR_GOOD_ENOUGH)
            _res, _total, fixed, solve_from, _closes = min((t for t in tries if t[0] <= bound), key=lambda t: t[1])
            chosen_at_start.append(fixed)
    q, cost = dls_ik(embodiment, solve_from, residual, select, iters=iters, prior=solve_from, prior_weight=weights)
    points, normals = embodiment.fk(q[None])
    return q, cost, select(points[0], normals[0])


def pokes_only(patches: np.ndarray) -> bool:
    """True when ``patches`` (K, 8) has present patches and none of them squeezes: presses only."""
    present = patches[:, 7] > 0.5
    return bool(present.any()) and not bool(squeezed(patches).any())


def holds_and_presses(patches: np.ndarray) -> bool:
    """True when ``patches`` (K, 8) both squeeze (an opposing pair) and press (a patch
    without an opposing partner): a hold-and-press, as a bottle held while its pump is pressed."""
    present = patches[:, 7] > 0.5
    squeeze = squeezed(patches)
    return bool(squeeze.any()) and bool((present & ~squeeze).any())


def link_points(embodiment: Embodiment, q: np.ndarray, link: int) -> np.ndarray:
    """(P, 3) the template points of link ``link`` (MuJoCo body id) at configuration ``q`` (n,), world, m."""
    points = embodiment.fk(np.asarray(q, dtype=np.float64)[None])[0][0]
    return points[np.asarray(embodiment.template.body_ids) == link]


def lift_height(embodiment: Embodiment, q: np.ndarray, link: int, point: np.ndarray, normal: np.ndarray) -> float:
    """How far (m) link ``link``'s leading point over ``point`` (within :data:`PRESS_FOOTPRINT`
    across ``normal``) lies out from ``point`` along ``normal``, at configuration ``q`` (n,)."""
    on = link_points(embodiment, q, link)
    height = (on - point) @ normal
    over = across_distance(point, on, normal) < PRESS_FOOTPRINT
    return float(height[over].min() if over.any() else height.min())


def lifted(patches: np.ndarray, anchor: np.ndarray) -> np.ndarray:
    """A set shaped like ``patches`` (K, 8) holding only ``anchor`` (8,), moved
    :data:`LIFT_HEIGHT` out along its normal: the press being let up before the next."""
    out = np.zeros_like(patches)
    out[0] = anchor
    out[0, :3] += anchor[3:6] * LIFT_HEIGHT
    return out


def leading_point(embodiment: Embodiment, q: np.ndarray, link: int, normal: np.ndarray) -> np.ndarray:
    """(3,) link ``link``'s lowest template point along ``normal`` (its lead when pushing
    against it) at configuration ``q`` (n,), world frame, m."""
    on = link_points(embodiment, q, link)
    return on[int(np.argmin(on @ normal))]


def hover_waypoint(lead: np.ndarray, patch: np.ndarray) -> np.ndarray | None:
    """Where a press ``patch`` (8,) asked far across from its link's leading point ``lead``
    (3,) is approached through this step: above the press (out along its normal) and at
    most :data:`HOVER_STEP` on from the link across it, :data:`HOVER_MAX` up while the
    press is farther than that, then lower by :data:`HOVER_SLOPE` per metre to go.
    ``None`` when the link is within :data:`LIFT_JUMP` across of the press (press as asked)."""
    point, normal = patch[:3].astype(np.float64), patch[3:6].astype(np.float64)
    offset = point - lead
    across = offset - (offset @ normal) * normal
    distance = float(np.linalg.norm(across))
    if distance <= LIFT_JUMP:
        return None
    if distance > HOVER_STEP:  # on its way, high
        return point - across + across * (HOVER_STEP / distance) + normal * HOVER_MAX
    return point + normal * min(HOVER_MAX, HOVER_SLOPE * distance)


def over_the_hold(embodiment: Embodiment, q: np.ndarray, patches: np.ndarray, chosen: np.ndarray) -> float:
    """How far (m) to raise a hold-and-press ``patches`` (K, 8) this step so that its holding
    links, at configuration ``q`` (n,), pass over the object instead of through it; ``chosen``
    (the template point of each present patch, as :func:`realise` returned it last step).

    A holding link is on its way round when its centroid lies on the wrong side of the
    pinch: less than half the pinch's half-width out from the pinch's centre toward its
    own patch, horizontally (at the hold's far side, or across it). Then the set is raised until the
    link's lowest point is :data:`OVER_CLEARANCE` above the press (the object's top, as far
    as the intent tells); fully at the centre, fading out as the link reaches its side. Sent
    straight to a pinch across a bottle's neck from the hand's start, 24 cm up and to one
    side, the Composite's near jaw came down through the pump head and pushed the bottle
    over. 0 for anything else than a hold-and-press, or when the links are already on
    their sides."""
    present = patches[patches[:, 7] > 0.5]
    if not holds_and_presses(patches) or len(chosen) != len(present):
        return 0.0
    squeeze = squeezed(patches)[patches[:, 7] > 0.5]
    pair = opposing_pairs(present[:, 3:6])
    if not pair:
        return 0.0
    i, j = pair[0]
    centre = 0.5 * (present[i, :3] + present[j, :3])
    top = float(present[~squeeze, 2].max())
    points = embodiment.fk(np.asarray(q, dtype=np.float64)[None])[0][0]
    body = np.asarray(embodiment.template.body_ids)
    raise_by = 0.0
    for k in (i, j):
        # Sides across the pinch, horizontally: a policy's normals on a neck tilt up by as much
        # as 45 degrees, and a jaw right above the bottle then counted as out on its side.
        out = (present[k, :3] - centre) * np.array([1.0, 1.0, 0.0])
        half = float(np.linalg.norm(out))
        if half < 1e-6:
            continue
        on = points[body == body[chosen[k]]]
        side = float((on.mean(axis=0) - centre) @ (out / half))
        share = float(np.clip((half - side) / (0.5 * half), 0.0, 1.0))
        # The ask's height minus how far the link's lowest point hangs below its contact point.
        lowest = present[k, 2] - (points[chosen[k], 2] - on[:, 2].min())
        raise_by = max(raise_by, share * max(0.0, top + OVER_CLEARANCE - lowest))
    return raise_by


def across_distance(point: np.ndarray, others: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(P,) distances (m) from ``point`` (3,) to ``others`` (P, 3) across ``normal`` (3,)."""
    offset = others - point
    return np.linalg.norm(offset - (offset @ normal)[:, None] * normal, axis=1)


def realisation_error(embodiment: Embodiment, q: np.ndarray, patches: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per present patch: distance (mm) from its centroid to the robot's nearest template
    point at ``q`` (B, n), and the angle (deg) between the patch normal and that point's
    inward surface normal. ``patches`` (B, K, 8). Returns two flat arrays over present patches."""
    points, normals = embodiment.fk(np.asarray(q, dtype=np.float64))
    present = patches[..., 7] > 0.5
    dist = np.linalg.norm(points[:, None] - patches[:, :, None, :3], axis=-1)  # (B, K, T)
    nearest = dist.argmin(axis=-1)
    rows = np.arange(len(q))[:, None]
    chosen_n = normals[rows, nearest]  # (B, K, 3)
    cos = np.clip((-chosen_n * patches[..., 3:6]).sum(-1), -1.0, 1.0)
    return 1000.0 * dist.min(axis=-1)[present], np.degrees(np.arccos(cos))[present]
