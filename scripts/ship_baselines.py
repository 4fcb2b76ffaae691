"""Copy trained baseline checkpoints into the package (``baselines/checkpoints/``), stored
in float16 (half the size; the policies load them back into float32).

    python scripts/ship_baselines.py ~/.local/share/kite/checkpoints

Every ``joint_bc-*``, ``retarget-*`` and ``physics_retarget-*`` checkpoint of the folder
is read through the digest-checked loader, written again with its metadata, and listed
in the shipped manifest.
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

from kite_agents import checkpoints
from kite_baselines import bc

PREFIXES = ("joint_bc-", "retarget-", "physics_retarget-")


def main(source: str) -> int:
    folder = Path(source).expanduser()
    names = sorted(p.name for p in folder.glob("*.safetensors") if p.name.startswith(PREFIXES))
    if not names:
        print(f"no baseline checkpoints in {folder}", file=sys.stderr)
        return 1
    for name in names:
        groups, meta, _ = checkpoints.load(folder / name)
        policy = bc.policy_for(meta)
        policy.load_state_dict(groups["policy"])
        path = checkpoints.save(bc.SHIPPED_DIR, name, {"policy": policy}, meta, dtype=torch.float16)
        print(f"{path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else str(checkpoints.user_dir())))
