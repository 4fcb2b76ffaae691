"""Behaviour cloning in one robot's joint space: the network, its training and its agent.

Used by two baselines: ``joint_bc`` (trained on the source's demonstrations, in the
source's joints) and ``retarget`` (trained on source demonstrations retargeted to the
target, in the target's joints). Both read what a non-privileged agent may read: the
object point cloud with its part flags and the robot's own joint positions ``qpos``.

Network: the point-cloud encoder shared with KITE's policy (:mod:`kite_agents.pointnet`)
gives a cloud feature and the cloud's centroid c; the joint positions enter with the
wrist's x, y taken relative to c (so the policy is translation-equivariant on the
table, like KITE's), with the centroid of each flagged part (the next key, the pump
head) relative to c beside the cloud feature (:func:`part_offsets`), standardised by the training set's mean and std; an MLP proposes
several chunks of the next 8 standardised joint targets, and a score for each, whose
wrist x, y are again relative to c (:class:`BCPolicy`). Loss: winner-takes-all squared
error plus the scores' cross-entropy.
Options (``kite-baselines train --help``; stored in each checkpoint): the cloud's layout
direction as a further input, and the wrist's x, y relative to the flagged part instead of
c (:class:`BCPolicy`); KeyboardPress's recipe uses both (docs/baselines.md).
Augmentation: occlusion of the cloud (as for KITE's policy); Gaussian noise on the
standardised joint input (``QPOS_NOISE`` by default), which keeps a cloned policy on track when its
own state drifts from the demonstrations'; and the joint input blanked in a share of
the samples (``QPOS_DROPOUT``): without it the network learns to continue the joint
state's trend and never to read from the cloud what the trend should be (measured: the
wrist's turn to the cube's yaw at the first frame stayed at 0 even on training episodes).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from kite_agents import checkpoints
from kite_agents.encoder import mlp
from kite_agents.pointnet import CLOUD_SCALE, PointCloudEncoder, occlude, pick_points, subsample

SHIPPED_DIR = Path(__file__).with_name("checkpoints")
TRAIN_POINTS = 256  # cloud points per frame seen in a training step and at run time
QPOS_NOISE = 0.1  # std of the noise on the standardised joint input during training
HORIZON = 8  # joint targets per predicted chunk
SCORE_WEIGHT = 0.01  # weight of the proposal scores' cross-entropy
QPOS_DROPOUT = 0.3  # share of training samples whose joint input is blanked (set to the mean)
# Targets of the best chunk executed before re-planning, per task: the best of 1, 2, 3, 4, 6, 8
# on validation seeds 2,000,000-2,000,099 (neither training nor evaluation seeds; the smaller on a
# tie), averaged over the task's cells measured there (docs/baselines.md, "Executing chunks").
EXECUTE_STEPS = {"CubePick": 8, "KeyboardPress": 2, "BottlePump": 2}
DEFAULT_EXECUTE_STEPS = 2  # a task not in EXECUTE_STEPS (best or tied best on two of the three)
BC_VERSION = "7"  # 5: part centroids as inputs; 6: options for the layout direction and the part anchor;
# 7: the runner executes part of each chunk before re-planning (EXECUTE_STEPS; the checkpoints are unchanged)


@dataclass
class Frames:
    """(observation, action) pairs of one robot's episodes."""

    points: np.ndarray  # (S, N, 3) float32, world frame, m
    features: np.ndarray  # (S, N, F) part flags
    qpos: np.ndarray  # (S, n) joint positions (m / rad)
    actions: np.ndarray  # (S, n) joint targets (m / rad)
    episode: np.ndarray  # (S,) episode index

    @staticmethod
    def concat(parts: Iterable["Frames"]) -> "Frames":
        parts = list(parts)
        return Frames(*(np.concatenate([getattr(p, k) for p in parts]) for k in
                        ("points", "features", "qpos", "actions", "episode")))


def episode_frames(observations: dict[str, np.ndarray], actions: np.ndarray, episode: int) -> Frames:
    """Frames of one episode: observation t (of T + 1) paired with action t (of T)."""
    t = len(actions)
    return Frames(np.asarray(observations["point_cloud"][:t], np.float32),
                  np.asarray(observations["point_features"][:t], np.float32),
                  np.asarray(observations["qpos"][:t], np.float32), np.asarray(actions, np.float32),
                  np.full(t, episode))


def dataset_frames(dataset: Any, max_episodes: int | None = None) -> Frames:
    """Every frame of a ``kite-demos`` Minari dataset."""
    parts = []
    for i, ep in enumerate(dataset.iterate_episodes()):
        if max_episodes is not None and i >= max_episodes:
            break
        parts.append(episode_frames(ep.observations, ep.actions, i))
    return Frames.concat(parts)


def _relative(q: torch.Tensor, centre: torch.Tensor, sign: float) -> torch.Tensor:
    """``q`` (B, n) or (B, H, n) with its wrist x, y (last axis 0, 1) shifted by ``sign``
    times the cloud centre (B, 3)."""
    shift = centre[:, :2] if q.dim() == 2 else centre[:, None, :2]
    return torch.cat([q[..., :2] + sign * shift, q[..., 2:]], dim=-1)


def chunks(actions: np.ndarray, episode: np.ndarray, horizon: int) -> np.ndarray:
    """(S, horizon, n): each frame's action and the next ``horizon - 1`` of its episode
    (the episode's last action repeated past its end)."""
    index = np.arange(len(actions))[:, None] + np.arange(horizon)[None]
    last = np.zeros(len(actions), dtype=np.int64)
    ends = np.flatnonzero(np.r_[episode[1:] != episode[:-1], True])  # last frame of each episode
    starts = np.r_[0, ends[:-1] + 1]
    for start, end in zip(starts, ends):
        last[start:end + 1] = end
    return actions[np.minimum(index, last[:, None])]


def part_offsets(points: torch.Tensor, features: torch.Tensor, centre: torch.Tensor) -> torch.Tensor:
    """(B, 4 (F - 1)): for each part flag (``features[..., 1:]``: the next key, the pump
    head), the centroid of its points relative to the cloud's centre in ``CLOUD_SCALE``
    units, and whether any point carries it. A flagged key is a few points of hundreds;
    read off directly, its position need not survive the max-pooling of the cloud feature."""
    flags = features[..., 1:] * features[..., :1]  # (B, N, P)
    count = flags.sum(dim=1)  # (B, P)
    centroid = torch.einsum("bnp,bnk->bpk", flags, points) / count.clamp(min=1.0)[..., None]
    present = (count > 0).float()
    offset = (centroid - centre[:, None]) / CLOUD_SCALE * present[..., None]
    return torch.cat([offset, present[..., None]], dim=-1).flatten(1)


def layout_direction(points: torch.Tensor, features: torch.Tensor, centre: torch.Tensor) -> torch.Tensor:
    """(B, 2): the direction of the cloud's spread on the table, doubled so that it reads
    alike for a half turn: (cos 2a, sin 2a) times the anisotropy of the points' x, y
    second moments about ``centre`` (0 for a round or square spread, 1 for a line), with
    a the long axis's angle from world x. A keyboard's rows run along its long axis; read
    off directly, the direction need not be pieced together from max-pooled points."""
    valid = features[..., 0]  # (B, N): 1 on real points, 0 on padding
    d = (points[..., :2] - centre[:, None, :2]) * valid[..., None]
    count = valid.sum(dim=1).clamp(min=1.0)
    cxx, cyy = d[..., 0].pow(2).sum(1) / count, d[..., 1].pow(2).sum(1) / count
    cxy = (d[..., 0] * d[..., 1]).sum(1) / count
    spread = (cxx + cyy).clamp(min=1e-9)
    return torch.stack([(cxx - cyy) / spread, 2 * cxy / spread], dim=-1)


def part_anchor(points: torch.Tensor, features: torch.Tensor, centre: torch.Tensor) -> torch.Tensor:
    """(B, 3): the centroid of the first flagged part's points (the next key, the pump
    head) where any is seen, else ``centre``: the point a press is made relative to."""
    if features.shape[-1] < 2:
        return centre
    flag = features[..., 1] * features[..., 0]  # (B, N)
    count = flag.sum(dim=1, keepdim=True)
    centroid = torch.einsum("bn,bnk->bk", flag, points) / count.clamp(min=1.0)
    return torch.where(count > 0, centroid, centre)


class BCPolicy(nn.Module):
    """(points (B, N, 3), features (B, N, F), qpos (B, n)) -> joint targets (B, n).

    The head predicts a chunk of the next ``horizon`` joint targets (as ACT and
    Diffusion Policy do): the first frames of a demonstration move slowly towards a
    goal that the cloud alone decides (a wrist turn to the object's yaw), and a
    one-step target carries too little of that goal for the network to learn it from
    the cloud rather than from the joint state's trend. It proposes ``modes`` chunks and
    a score for each, trained winner-takes-all (the closest proposal's squared error,
    plus cross-entropy teaching the score which proposal is closest): demonstrations
    are multimodal where the expert's choice flips (a cube's yaw near 45 degrees is
    grasped by either pair of faces), and a single mean-squared head averages two grasps
    into neither. (A Gaussian mixture trained by likelihood did not learn the yaw at
    all: it widened its variance instead.) At run time :class:`BCRunner` executes the first
    targets of the best-scored proposal, then re-plans.

    ``layout=True`` adds the cloud's :func:`layout_direction` to the head's input (what
    the wrist turns to on KeyboardPress), and ``anchor="part"`` takes the wrist's x, y
    relative to the flagged part (:func:`part_anchor`) instead of the cloud's centre: a
    press is made where the next key is, and the centre wanders by millimetres as the
    hand hides one side of the object or another (checkpoints from before both load
    without them).
    """

    def __init__(self, num_features: int, num_joints: int, width: int = 256, cloud_width: int = 128,
                 modes: int = 5, horizon: int = 8, layout: bool = False, anchor: str = "cloud",
                 flagged_first: bool = False) -> None:
        super().__init__()
        self.cloud = PointCloudEncoder(num_features, cloud_width)
        parts = 4 * (num_features - 1)  # per part flag: its points' centroid offset (3) and presence (1)
        extra = parts + (2 if layout else 0)
        self.head = mlp([cloud_width + extra + num_joints, width, width, modes * (1 + horizon * num_joints)])
        for name in ("q_mean", "a_mean"):
            self.register_buffer(name, torch.zeros(num_joints))
        for name in ("q_std", "a_std"):
            self.register_buffer(name, torch.ones(num_joints))
        self.num_features, self.num_joints, self.modes, self.horizon = num_features, num_joints, modes, horizon
        if anchor not in ("cloud", "part"):
            raise ValueError(f"anchor must be 'cloud' or 'part', got {anchor!r}")
        self.layout, self.anchor, self.flagged_first = layout, anchor, bool(flagged_first)

    def fit_normalisation(self, points: torch.Tensor, features: torch.Tensor, qpos: torch.Tensor,
                          actions: torch.Tensor) -> None:
        """Set the standardisation from (a sample of) the training frames."""
        with torch.no_grad():
            _, centre = self.cloud(points, features)
            centre = self._anchor(points, features, centre)
            q, a = _relative(qpos, centre, -1.0), _relative(actions, centre, -1.0)
            self.q_mean.copy_(q.mean(0)), self.q_std.copy_(q.std(0).clamp(min=1e-3))
            self.a_mean.copy_(a.mean(0)), self.a_std.copy_(a.std(0).clamp(min=1e-3))

    def proposals(self, points: torch.Tensor, features: torch.Tensor, qpos: torch.Tensor,
                  noise: torch.Tensor | None = None, blank: torch.Tensor | None = None
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(scores (B, M), chunks (B, M, H, n) standardised, anchor (B, 3)). Training
        only: ``noise`` is added to the standardised joint input, and rows with ``blank``
        (B, 1) = 1 see the mean joint state instead."""
        feature, centre = self.cloud(points, features)
        anchor = self._anchor(points, features, centre)
        q = (_relative(qpos, anchor, -1.0) - self.q_mean) / self.q_std
        if noise is not None:
            q = q + noise
        if blank is not None:
            q = q * (1.0 - blank)
        inputs = [feature, part_offsets(points, features, centre)]
        if self.layout:
            inputs.append(layout_direction(points, features, centre))
        raw = self.head(torch.cat(inputs + [q], dim=-1))
        m = self.modes
        return raw[:, :m], raw[:, m:].reshape(-1, m, self.horizon, self.num_joints), anchor

    def _anchor(self, points: torch.Tensor, features: torch.Tensor, centre: torch.Tensor) -> torch.Tensor:
        return part_anchor(points, features, centre) if self.anchor == "part" else centre

    def loss(self, points: torch.Tensor, features: torch.Tensor, qpos: torch.Tensor, chunk: torch.Tensor,
             noise: torch.Tensor | None = None, blank: torch.Tensor | None = None) -> torch.Tensor:
        """Winner-takes-all loss of the target ``chunk`` (B, H, n) in standardised units."""
        scores, chunks_, centre = self.proposals(points, features, qpos, noise, blank)
        target = ((_relative(chunk, centre, -1.0) - self.a_mean) / self.a_std)[:, None]
        error = (chunks_ - target).pow(2).mean(dim=(-1, -2))  # (B, M)
        winner = error.argmin(dim=-1)
        return error.gather(1, winner[:, None]).mean() + SCORE_WEIGHT * nn.functional.cross_entropy(scores, winner)

    def chunk(self, points: torch.Tensor, features: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
        """The best-scored proposal's joint targets (B, H, n), in joint units."""
        scores, chunks_, centre = self.proposals(points, features, qpos)
        best = chunks_[torch.arange(len(chunks_)), scores.argmax(dim=-1)]
        return _relative(best * self.a_std + self.a_mean, centre, 1.0)

    def forward(self, points: torch.Tensor, features: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
        """The next joint target (B, n): the first of :meth:`chunk`."""
        return self.chunk(points, features, qpos)[:, 0]


@dataclass
class Training:
    policy: BCPolicy
    history: list[dict[str, float]] = field(default_factory=list)
    seconds: float = 0.0
    episodes: int = 0
    frames: int = 0
    validation: dict[str, float] = field(default_factory=dict)


def train(frames: Frames, *, steps: int = 2000, batch: int = 128, lr: float = 1e-3, seed: int = 0,
          occlusion: float = 0.5, layout: bool = False, anchor: str = "cloud", qpos_noise: float = QPOS_NOISE,
          qpos_dropout: float = QPOS_DROPOUT, flagged_first: bool = False, progress: bool = True,
          log_every: int = 50, desc: str = "bc") -> Training:
    """Fit a :class:`BCPolicy` on ``frames`` (10 % of the episodes held out for the
    validation figure: the median absolute joint-target error, mm for the wrist's
    translation and degrees for the rest). ``layout``, ``anchor``: see :class:`BCPolicy`;
    ``qpos_noise``, ``qpos_dropout``: the joint-input augmentation (module docstring);
    ``flagged_first``: :func:`kite_agents.pointnet.subsample`'s rule, kept in the policy for its runner."""
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng(seed)
    episodes = np.unique(frames.episode)
    held = rng.choice(episodes, size=max(1, len(episodes) // 10), replace=False) if len(episodes) > 1 else []
    is_val = np.isin(frames.episode, held)
    train_idx, val_idx = np.flatnonzero(~is_val), np.flatnonzero(is_val)
    points, features = torch.from_numpy(frames.points), torch.from_numpy(frames.features)
    qpos, actions = torch.from_numpy(frames.qpos), torch.from_numpy(frames.actions)
    policy = BCPolicy(features.shape[-1], qpos.shape[-1], horizon=HORIZON, layout=layout, anchor=anchor,
                      flagged_first=flagged_first)
    targets = torch.from_numpy(chunks(frames.actions, frames.episode, policy.horizon))
    sample = torch.from_numpy(rng.choice(train_idx, size=min(4096, len(train_idx)), replace=False))
    policy.fit_normalisation(points[sample], features[sample], qpos[sample], actions[sample])
    optimiser = torch.optim.Adam(policy.parameters(), lr=lr)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, max_lr=lr, total_steps=steps,
                                                   pct_start=max(0.05, 2.0 / steps))  # >= 2 warm-up steps: short runs work
    result = Training(policy, episodes=len(episodes), frames=len(frames.actions))
    start = time.perf_counter()
    bar = tqdm(range(steps), desc=desc, disable=not progress)
    for step in bar:
        idx = torch.from_numpy(rng.choice(train_idx, size=batch))
        sub = subsample(features[idx], TRAIN_POINTS, generator, flagged_first)
        p, f = occlude(points[idx[:, None], sub], features[idx[:, None], sub], generator, probability=occlusion)
        noise = qpos_noise * torch.randn(batch, qpos.shape[-1], generator=generator)
        blank = (torch.rand(batch, 1, generator=generator) < qpos_dropout).float()
        loss = policy.loss(p, f, qpos[idx], targets[idx], noise, blank)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
        if step % log_every == 0 or step == steps - 1:
            result.history.append({"step": step, "loss": float(loss.detach())})
            bar.set_postfix(loss=f"{float(loss.detach()):.4f}")
    result.seconds = time.perf_counter() - start
    if len(val_idx):
        with torch.no_grad():
            v = torch.from_numpy(val_idx[:2000])
            sub = subsample(features[v], TRAIN_POINTS, generator, flagged_first)
            error = (policy(points[v[:, None], sub], features[v[:, None], sub], qpos[v]) - actions[v]).abs()
        result.validation = {"held_out_frames": len(v),
                             "wrist_translation_median_mm": float(1000 * error[:, :3].median()),
                             "rotation_joints_median_deg": float(np.degrees(error[:, 3:].median()))}
    policy.eval()
    return result


def save(policy: BCPolicy, folder: Path, name: str, metadata: dict[str, Any]) -> Path:
    meta = {"bc_version": BC_VERSION, "num_features": policy.num_features, "num_joints": policy.num_joints,
            "modes": policy.modes, "horizon": policy.horizon, "layout": policy.layout,
            "anchor": policy.anchor, "flagged_first": policy.flagged_first,
            **metadata}
    return checkpoints.save(folder, name, {"policy": policy}, meta)


def load(name: str, train_command: str, agent: str, task: str, source: str | None) -> tuple[BCPolicy, dict, str]:
    """A BC checkpoint from the user folder or ``baselines/checkpoints`` (safetensors,
    digest-checked; nothing unpickled). A missing one raises
    :class:`~kite_agents.interface.MissingCheckpointError` naming ``train_command``."""
    from kite_agents.interface import MissingCheckpointError

    path = checkpoints.find(name, shipped=SHIPPED_DIR)
    if path is None:
        looked = ", ".join(str(d) for d in checkpoints.search_dirs(SHIPPED_DIR))
        raise MissingCheckpointError(agent, source, task, looked, train_command)
    groups, meta, digest = checkpoints.load(path)
    policy = policy_for(meta)
    policy.load_state_dict(groups["policy"])
    return policy.eval(), meta, digest


def policy_for(meta: dict[str, Any]) -> BCPolicy:
    """An untrained :class:`BCPolicy` shaped as a checkpoint's metadata says (checkpoints
    from before the layout, anchor and flagged-first options have none of them)."""
    return BCPolicy(int(meta["num_features"]), int(meta["num_joints"]), modes=int(meta["modes"]),
                    horizon=int(meta["horizon"]), layout=bool(meta.get("layout", False)),
                    anchor=str(meta.get("anchor", "cloud")), flagged_first=bool(meta.get("flagged_first", False)))


class BCRunner:
    """Runs a :class:`BCPolicy` on observations: a seeded subset of ``TRAIN_POINTS`` cloud
    points per query (the episode seed fixes it), float32 in, float64 joint targets out.

    Every ``execute_steps`` steps it queries the policy and then executes that many
    targets of the best-scored chunk, one per step, before querying again (as ACT and
    Diffusion Policy execute part of each predicted chunk). Re-planning every step
    (``execute_steps=1``) lets the choice of proposal and the chunk's start flicker with
    each new cloud and joint state: a fingertip hovers over a key, a gripper dithers over
    the cube. The agents take the task's :data:`EXECUTE_STEPS` (:func:`execute_steps_for`).
    """

    def __init__(self, policy: BCPolicy, execute_steps: int = DEFAULT_EXECUTE_STEPS) -> None:
        execute_steps = int(execute_steps)
        if not 1 <= execute_steps <= policy.horizon:
            raise ValueError(f"execute_steps must be 1..{policy.horizon} (the policy's chunk length), "
                             f"got {execute_steps}")
        self.policy, self.execute_steps = policy, execute_steps
        self.reset(0)

    def reset(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)
        self._plan: np.ndarray | None = None
        self._next = 0

    def __call__(self, observation: dict[str, np.ndarray], qpos: np.ndarray) -> np.ndarray:
        if self._plan is None or self._next >= self.execute_steps:
            self._plan, self._next = self._query(observation, qpos), 0
        target = self._plan[self._next]
        self._next += 1
        return target

    @torch.no_grad()
    def _query(self, observation: dict[str, np.ndarray], qpos: np.ndarray) -> np.ndarray:
        """The best-scored chunk (H, n) of joint targets for this observation."""
        points, features = observation["point_cloud"], observation["point_features"]
        pick = pick_points(features, TRAIN_POINTS, self._rng, self.policy.flagged_first)
        p = torch.as_tensor(points[pick], dtype=torch.float32)[None]
        f = torch.as_tensor(features[pick], dtype=torch.float32)[None]
        q = torch.as_tensor(qpos, dtype=torch.float32)[None]
        return self.policy.chunk(p, f, q)[0].double().numpy()


def execute_steps_for(task: str, execute_steps: int | None = None) -> int:
    """``execute_steps`` if given, else the task's :data:`EXECUTE_STEPS` (or the default)."""
    if execute_steps is not None:
        return int(execute_steps)
    return EXECUTE_STEPS.get(task, DEFAULT_EXECUTE_STEPS)


def target_checkpoint_name(baseline: str, task: str, source: str, target: Any) -> str:
    """``<baseline>-<task>-<source>-<target>-<fingerprint>.safetensors`` (the fingerprint of
    the target's compiled model, so a changed robot file is not confused with it)."""
    from kite_envs.experts.plans import robot_fingerprint

    return f"{baseline}-{task}-{source}-{target.name}-{robot_fingerprint(target)}.safetensors"


class TargetSpaceAgent:
    """A BC policy trained in the target's own joint space for one (task, source, target):
    the agent of ``retarget`` and ``physics_retarget``. Not privileged: it reads the cloud,
    its part flags and the target's ``qpos``. ``execute_steps``: see :class:`BCRunner`
    (default: the task's, :func:`execute_steps_for`)."""

    name = "target-space-bc"
    privileged = False

    def __init__(self, env: Any, *, source: str | None = None, execute_steps: int | None = None) -> None:
        import kite_envs
        from kite_agents.models import canonical_source

        base = env.unwrapped
        self.task = base.task.name
        self.source = canonical_source(self.task, source)
        target = base.embodiment
        policy, meta, self.checkpoint = load(
            target_checkpoint_name(self.name, self.task, self.source, target),
            f"kite-baselines train {self.name} --task {self.task} --source {self.source} --target {target.name}",
            self.name, self.task, self.source)
        self.version = f"{kite_envs.__version__}+bc{BC_VERSION}"  # the code; each checkpoint records its own
        self._run = BCRunner(policy, execute_steps_for(self.task, execute_steps))

    def reset(self, seed: int) -> None:
        self._run.reset(seed)

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        return self._run(observation, np.asarray(observation["qpos"], np.float64)).astype(np.float32)
