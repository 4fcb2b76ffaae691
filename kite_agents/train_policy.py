"""Training pi by imitation in z-space on source demonstrations (Minari, ``kite-demos``).

Each frame of each source episode gives one sample: input the frame's point cloud and
part flags and the previous frame's label intent; target the frame's label intent
``E(label_t)`` (:mod:`kite_agents.labels`), E frozen. Loss: MSE in z-space, plus
``PATCH_WEIGHT`` times the set loss of the policy's internal patches against the label
patches (it anchors the patches E sees to the scale E was trained on). Inputs are
augmented with occlusion (:func:`kite_agents.pointnet.occlude`) and noise on z_{t-1}
(the policy's own previous output at run time is not the label).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from kite_agents.encoder import ContactEncoder, patch_error_mm, set_loss
from kite_agents.labels import episode_labels, frame_patches
from kite_agents.pointnet import occlude, subsample
from kite_agents.policy import IntentPolicy

PATCH_WEIGHT = 0.1
TRAIN_POINTS = 256  # points per cloud seen in a training step (a random subset)
PREVIOUS_NOISE = 0.01  # m: std of the noise on the previous label's patch centroids, across their normals (0.1 on normals)


@dataclass
class Frames:
    points: np.ndarray  # (S, N, 3)
    features: np.ndarray  # (S, N, F)
    labels: np.ndarray  # (S, K, 8)
    previous: np.ndarray  # (S, K, 8) the previous frame's label (empty at t = 0)
    episode: np.ndarray  # (S,)

    @staticmethod
    def concat(parts: list["Frames"]) -> "Frames":
        """The frames of several datasets, episode indices kept apart (numbered on)."""
        out, offset = [], 0
        for part in parts:
            out.append(Frames(part.points, part.features, part.labels, part.previous, part.episode + offset))
            offset += int(part.episode.max()) + 1 if len(part.episode) else 0
        return Frames(*(np.concatenate([getattr(f, k) for f in out]) for k in
                        ("points", "features", "labels", "previous", "episode")))


def demo_frames(dataset: Any, max_episodes: int | None = None, let_up: str = "presses") -> Frames:
    """Every frame of a ``kite-demos`` Minari dataset with its intent label (``let_up``:
    :func:`kite_agents.labels.pushed`'s)."""
    pts, feats, labels, prev, episode = [], [], [], [], []
    for i, ep in enumerate(dataset.iterate_episodes()):
        if max_episodes is not None and i >= max_episodes:
            break
        info = ep.infos
        lab = episode_labels(frame_patches(info["contact_points"], info["contact_normals"], info["contact_count"]),
                             let_up)
        pts.append(ep.observations["point_cloud"])
        feats.append(ep.observations["point_features"])
        labels.append(lab)
        prev.append(np.concatenate([np.zeros_like(lab[:1]), lab[:-1]]))
        episode.append(np.full(len(lab), i))
    return Frames(np.concatenate(pts).astype(np.float32), np.concatenate(feats).astype(np.float32),
                  np.concatenate(labels), np.concatenate(prev), np.concatenate(episode))


@dataclass
class PolicyTraining:
    policy: IntentPolicy
    history: list[dict[str, float]] = field(default_factory=list)
    seconds: float = 0.0
    episodes: int = 0
    frames: int = 0
    validation: dict[str, float] = field(default_factory=dict)


def held_out_episodes(episodes: np.ndarray, seed: int) -> np.ndarray:
    """The episode ids (a tenth of ``episodes``, drawn with ``seed``) that policy training
    holds out for its validation figures."""
    return np.random.default_rng(seed).choice(episodes, size=len(episodes) // 10, replace=False)


def train(frames: Frames, encoder: ContactEncoder, *, steps: int = 3000, batch: int = 128, lr: float = 1e-3,
          seed: int = 0, occlusion: float = 0.5, progress: bool = True, log_every: int = 50,
          initial: IntentPolicy | None = None, anchored: bool = True,
          emphasis: np.ndarray | None = None, emphasis_share: float = 0.0,
          flagged_first: bool = False) -> PolicyTraining:
    """Fit pi on ``frames`` (10 % of the episodes held out for the validation figures;
    none with a single episode). ``initial``: fine-tune this policy (a copy) instead of
    starting from scratch. ``emphasis`` (S,) bool: frames drawn as ``emphasis_share`` of
    every batch, the rest from all training frames (the few-shot fine-tune: the target's
    few demonstrations beside the source's). ``anchored``: the head that points at cloud points
    (:class:`kite_agents.policy.IntentPolicy`); a fine-tune keeps ``initial``'s head."""
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    encoder.requires_grad_(False)
    episodes = np.unique(frames.episode)
    held = set(held_out_episodes(episodes, seed).tolist())
    is_val = np.isin(frames.episode, list(held))
    train_idx, val_idx = np.flatnonzero(~is_val), np.flatnonzero(is_val)
    emphasis_idx = np.zeros(0, dtype=np.int64) if emphasis is None else np.flatnonzero(np.asarray(emphasis) & ~is_val)
    n_emphasis = int(round(emphasis_share * batch)) if len(emphasis_idx) else 0
    points, features = torch.from_numpy(frames.points), torch.from_numpy(frames.features)
    labels, previous = torch.from_numpy(frames.labels), torch.from_numpy(frames.previous)
    with torch.no_grad():
        z_label = torch.cat([encoder(labels[i:i + 4096]) for i in range(0, len(labels), 4096)])
        z_prev = torch.cat([encoder(previous[i:i + 4096]) for i in range(0, len(previous), 4096)])

    def jittered(patches: torch.Tensor) -> torch.Tensor:
        present = patches[..., 7:8]
        noise = PREVIOUS_NOISE * torch.randn(patches[..., :3].shape, generator=generator)
        noise = noise - (noise * patches[..., 3:6]).sum(-1, keepdim=True) * patches[..., 3:6]  # across the normal only
        centre = patches[..., :3] + noise
        normal = torch.nn.functional.normalize(
            patches[..., 3:6] + 0.1 * torch.randn(patches[..., 3:6].shape, generator=generator), dim=-1)
        return torch.cat([centre, normal, patches[..., 6:]], dim=-1) * present
    z_std = z_label.std(dim=0).clamp(min=1e-3)
    policy = IntentPolicy(frames.features.shape[-1], anchored=initial.anchored if initial is not None else anchored,
                          flagged_first=initial.flagged_first if initial is not None else flagged_first)
    if initial is not None:
        policy.load_state_dict(initial.state_dict())
    optimiser = torch.optim.Adam(policy.parameters(), lr=lr)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, max_lr=lr, total_steps=steps,
                                                   pct_start=max(0.05, 2.0 / steps))  # >= 2 warm-up steps: short runs work
    result = PolicyTraining(policy, episodes=len(episodes), frames=len(labels))
    start = time.perf_counter()
    bar = tqdm(range(steps), desc="policy", disable=not progress)
    for step in bar:
        rng = np.random.default_rng(seed * 100_003 + step)
        if n_emphasis:
            idx = torch.from_numpy(np.concatenate([rng.choice(train_idx, size=batch - n_emphasis),
                                                   rng.choice(emphasis_idx, size=n_emphasis)]))
        else:
            idx = torch.from_numpy(rng.choice(train_idx, size=batch))
        sub = subsample(features[idx], TRAIN_POINTS, generator, policy.flagged_first)
        rows = idx[:, None]
        p, f = points[rows, sub], features[rows, sub]
        p, f = occlude(p, f, generator, probability=occlusion)
        with torch.no_grad():
            zp = encoder(jittered(previous[idx]))
        proposed = policy.patches(p, f, zp)
        z = encoder(proposed)
        loss_z = ((z - z_label[idx]) / z_std).pow(2).mean()
        loss = loss_z + PATCH_WEIGHT * set_loss(proposed, labels[idx])
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
        if step % log_every == 0 or step == steps - 1:
            row = {"step": step, "z_mse": float(loss_z.detach()), "loss": float(loss.detach())}
            result.history.append(row)
            bar.set_postfix(z=f"{row['z_mse']:.3f}")
    result.seconds = time.perf_counter() - start
    if not len(val_idx):
        return result
    with torch.no_grad():
        v = torch.from_numpy(val_idx[:2000])
        proposed = policy.patches(points[v], features[v], z_prev[v])
        z = encoder(proposed)
        result.validation = {"held_out_frames": len(v), "z_mse": float(((z - z_label[v]) / z_std).pow(2).mean()),
                             "patch_median_mm": float(patch_error_mm(proposed, labels[v]).median())}
    return result
