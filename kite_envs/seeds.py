"""Seed ranges of the benchmark, disjoint by construction.

- Demonstrations and any training use seeds in ``[0, TRAIN_SEED_END)``.
- Choosing among checkpoints or settings uses the validation seeds, from
  ``VALIDATION_SEED_START`` up to the evaluation seeds (``kite-eval --validation``): a
  choice made on the evaluation seeds would fit the test.
- Canonical evaluation uses ``EVAL_SEEDS`` (100 episodes per cell), far from them.
- The scripted expert's private sandbox uses :data:`kite_envs.experts.PLANNING_SEED`.
"""

from __future__ import annotations

TRAIN_SEED_END = 1_000_000
VALIDATION_SEED_START = 2_000_000
EVAL_SEED_START = 10_000_000
VALIDATION_SEEDS = range(VALIDATION_SEED_START, EVAL_SEED_START)
EVAL_EPISODES = 100
EVAL_SEEDS = range(EVAL_SEED_START, EVAL_SEED_START + EVAL_EPISODES)
