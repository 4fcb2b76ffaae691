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
distinct links. For a poke (a patch without an opposing partner: a press), template
points of the unassigned links near it (within :data:`CLEAR_RADIUS` across its normal)
are kept :data:`CLEARANCE` out along the normal, so the intended link alone makes the
contact (a fingertip presses a key, not the fingers beside it).
"""

from __future__ import annotations

import numpy as np

from kite_envs.embodiments.base import Embodiment
from kite_envs.experts.ik import dls_ik
from kite_envs.experts.postures import hand_postures

NORMAL_WEIGHT = 0.05  # m per unit of normal mismatch (|n_robot + n_object|)
OPPOSE_WEIGHT = 0.05  # m per unit of (1 - cos) / 2 between a squeezing point's closing direction and the push
CLEAR_RADIUS = 0.15  # m: template points of unassigned links this close (across the normal) to a poke ...
CLEARANCE = 0.012  # m: ... must stay this far out along its normal: touch there with the chosen link only
CLEAR_FADE = 0.01  # m: the clearance fades out over the last centimetre of the radius
SQUEEZE_CLEARANCE = 0.005  # m: other links stay this far outside the cylinder joining a pinch's two contacts
CLOSING_STEP = 0.05
ROBOT_LEAD_WEIGHT = 1.0  # m per m a poke's link trails the robot's leading point along the push
PROXIMAL_PENALTY = 0.03  # m added to the cost of points on non-distal links: contacts go to fingertips and pads first
PAIR_SEARCH_ITERS = 8
STICK_RADIUS = 0.03  # m: a patch this close to one of the last step's keeps that patch's link
CLEAR_WEIGHT = 3.0  # the clearance residual's weight relative to the contact positions  # share of the way to the grasp posture used to find closing directions
PRIOR_WEIGHT = 0.02  # residual units (m) per unit (rad or m) of change from the start, hand joints
WRIST_TURN_WEIGHT = 0.1  # the same for the wrist's three rotations: turn the hand only when fingers cannot reach
WRIST_SHIFT_WEIGHT = 0.0  # wrist translation is free


def squeezed(patches: np.ndarray) -> np.ndarray:
    """(K,) bool: present patches with an opposing partner (normals more than 120 deg apart): a squeeze."""
    present = patches[:, 7] > 0.5
    cos = patches[:, 3:6] @ patches[:, 3:6].T
    return present & ((cos < -0.5) & present[None]).any(axis=1)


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
        cost = cost + pokes[:, None] * (height - lead + ROBOT_LEAD_WEIGHT * (lead - height.min(axis=0))).T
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
    for k in order:
        if not present[k] or chosen[k] >= 0:
            continue
        ranked = np.argsort(cost[k])
        for t in ranked:
            if int(body[t]) not in used:
                chosen[k] = t
                used.add(int(body[t]))
                break
    return chosen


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
    ``previous`` to the next). A pinch (two opposing patches) that ``previous`` does not
    cover is given to the pair of distal links whose short IK solve realises it best
    (``pair_search``). No present patch: ``q_start`` unchanged.
    """
    present = patches[:, 7] > 0.5
    if not present.any():
        return embodiment.clip(q_start), 0.0, np.zeros(0, dtype=np.int64)
    body = np.asarray(embodiment.template.body_ids)
    distal = np.asarray(embodiment.template.distal, dtype=bool)
    want_p = patches[present, :3].astype(np.float64)
    want_n = patches[present, 3:6].astype(np.float64)
    pokes = present & ~squeezed(patches)  # a squeeze's other links may wrap around the object
    pairs = [(i, j) for i in range(len(want_p)) for j in range(i + 1, len(want_p))
             if float(want_n[i] @ want_n[j]) < -0.5]  # opposing pairs, indices among the present
    poke_p, poke_n = patches[pokes, :3].astype(np.float64), patches[pokes, 3:6].astype(np.float64)

    closing = closing_directions(embodiment, embodiment.clip(q_start)) if squeezed(patches).any() else None
    chosen_at_start: list[np.ndarray] = []

    poke_rows = np.flatnonzero(pokes[present])  # rows among the present patches that are pokes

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
            on = np.flatnonzero(body == body[chosen[r]])
            chosen[r] = on[int(np.argmin(points[on] @ want_n[r]))]
        return chosen

    def residual(points: np.ndarray, normals: np.ndarray, chosen: np.ndarray) -> np.ndarray:
        p = points[:, chosen] - want_p
        n = NORMAL_WEIGHT * (normals[:, chosen] + want_n)
        # Clearance about each poke: the other links' points CLEARANCE out. (The touching
        # links' own points are left free: demanding them no lower than the chosen point
        # left the chosen one 25 mm off its key on the Allegro hand.)
        margin = np.where(np.isin(body, body[chosen]), -np.inf, CLEARANCE)
        offset = points[:, None] - poke_p[None, :, None]  # (B, P, T, 3)
        height = (offset * poke_n[None, :, None]).sum(-1)
        across = np.linalg.norm(offset - height[..., None] * poke_n[None, :, None], axis=-1)
        near = np.clip((CLEAR_RADIUS - across) / CLEAR_FADE, 0.0, 1.0)
        clear = CLEAR_WEIGHT * near * np.maximum(0.0, margin - height)
        parts = [p.reshape(len(points), -1), n.reshape(len(points), -1), clear.reshape(len(points), -1)]
        if len(pairs):
            # Between the two contacts of a pinch lies the object: other links stay out of
            # the cylinder joining them (radius half their distance, plus SQUEEZE_CLEARANCE).
            free = points[:, ~np.isin(body, body[chosen])]  # (B, T', 3)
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
    covered = previous is not None and len(previous[0]) and bool(
        (np.linalg.norm(want_p[:, None] - previous[0][None], axis=-1).min(axis=1) < STICK_RADIUS).all())
    if pair_search and not covered and present.sum() == 2 and squeezed(patches)[present].all():
        # A new pinch: try every ordered pair of distal links (a thumb may oppose a finger
        # only after the wrist turns, which a nearest-point choice never considers).
        points, normals = embodiment.fk(embodiment.clip(start)[None])
        costs = assignment_costs(points[0], normals[0], patches, closing, distal, body)[present]
        links = np.unique(body[distal])
        best: tuple[float, np.ndarray] | None = None
        for a in links:
            for b in links:
                if a == b:
                    continue
                fixed = np.array([np.flatnonzero(body == a)[costs[0, body == a].argmin()],
                                  np.flatnonzero(body == b)[costs[1, body == b].argmin()]])
                q_try, res = dls_ik(embodiment, start, residual, lambda *_: fixed, iters=PAIR_SEARCH_ITERS,
                                    prior=start, prior_weight=weights)
                total = res ** 2 + float((weights * (q_try - start)) @ (weights * (q_try - start)))
                if best is None or total < best[0]:
                    best = (total, fixed)
        if best is not None:
            chosen_at_start.append(best[1])
    q, cost = dls_ik(embodiment, q_start, residual, select, iters=iters, prior=start, prior_weight=weights)
    points, normals = embodiment.fk(q[None])
    return q, cost, select(points[0], normals[0])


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
