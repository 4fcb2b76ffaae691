"""Where KITE's weights live, and how they are written and read safely.

Files are safetensors (tensors plus a string metadata table; nothing is unpickled). Each
folder has a ``manifest.json`` of sha256 digests; a file is loaded only if its digest is
in its folder's manifest, so a file that was changed after training is refused.

Folders, searched in this order:

1. the user's folder, ``$KITE_DATA_DIR/checkpoints`` (default
   ``~/.local/share/kite/checkpoints``): what ``kite-train`` writes;
2. the checkpoints shipped in the package, ``kite_agents/checkpoints/``.

Names: ``intent-encoder.safetensors`` (E and its readout R),
``decoder-<robot>-<fingerprint>.safetensors`` (the fingerprint hashes the robot's
compiled model, so a changed or different robot file of the same name is not confused
with it), ``policy-<task>-<source>.safetensors`` and, fine-tuned on N target
demonstrations, ``policy-<task>-<source>-finetuned-<target>-<N>.safetensors``.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from kite_envs.embodiments.base import Embodiment
from kite_envs.experts.plans import robot_fingerprint

SHIPPED_DIR = Path(__file__).with_name("checkpoints")
MANIFEST = "manifest.json"
ENCODER_FILE = "intent-encoder.safetensors"


class CheckpointError(ValueError):
    """A checkpoint file is missing from its manifest, altered, or malformed."""


def user_dir() -> Path:
    """``$KITE_DATA_DIR/checkpoints``, default ``~/.local/share/kite/checkpoints``."""
    base = os.environ.get("KITE_DATA_DIR") or os.path.join(os.path.expanduser("~"), ".local", "share", "kite")
    return Path(base) / "checkpoints"


def search_dirs(shipped: Path | None = None) -> list[Path]:
    """The user folder, then ``shipped`` (default KITE's; the baselines pass their own)."""
    return [user_dir(), Path(SHIPPED_DIR if shipped is None else shipped)]


def decoder_file(embodiment: Embodiment) -> str:
    return f"decoder-{embodiment.name}-{robot_fingerprint(embodiment)}.safetensors"


def policy_file(task: str, source: str, target: str | None = None, target_demos: int = 0) -> str:
    """pi of (task, source); with ``target_demos`` > 0, pi fine-tuned on that many
    demonstrations of ``target`` (the few-shot study)."""
    if target_demos:
        return f"policy-{task}-{source}-finetuned-{target}-{target_demos}.safetensors"
    return f"policy-{task}-{source}.safetensors"


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _manifest(folder: Path) -> dict[str, str]:
    path = folder / MANIFEST
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{path}: not valid JSON ({err})") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: expected an object of file name -> sha256")
    return data


def save(folder: Path, name: str, modules: dict[str, torch.nn.Module], metadata: dict[str, Any],
         dtype: torch.dtype | None = None) -> Path:
    """Write ``modules``' state dicts (keys prefixed ``<module>.``) and ``metadata`` (JSON
    values) to ``folder/name``, and record its digest in the folder's manifest. ``dtype``:
    store floating-point tensors in it (``torch.float16`` halves a file; loading into a
    module casts back)."""
    folder.mkdir(parents=True, exist_ok=True)

    def stored(value: torch.Tensor) -> torch.Tensor:
        value = value.detach().cpu()
        return (value.to(dtype) if dtype is not None and value.is_floating_point() else value).contiguous()

    tensors = {f"{prefix}.{key}": stored(value)
               for prefix, module in modules.items() for key, value in module.state_dict().items()}
    path = folder / name
    save_file(tensors, str(path), metadata={key: json.dumps(value) for key, value in metadata.items()})
    manifest = _manifest(folder)
    manifest[name] = sha256(path)
    (folder / MANIFEST).write_text(json.dumps(dict(sorted(manifest.items())), indent=1) + "\n")
    return path


def find(name: str, shipped: Path | None = None) -> Path | None:
    """The first folder's ``name`` that exists (see the module docstring), or ``None``."""
    for folder in search_dirs(shipped):
        if (folder / name).exists():
            return folder / name
    return None


def load(path: Path) -> tuple[dict[str, dict[str, torch.Tensor]], dict[str, Any], str]:
    """Read a checkpoint: (tensors grouped by module prefix, metadata, sha256).

    Raises:
        CheckpointError: the file is not in its folder's manifest, its digest differs
            from the manifest's (altered after training), or it is not a safetensors file.
    """
    path = Path(path)
    digest = sha256(path)
    expected = _manifest(path.parent).get(path.name)
    if expected is None:
        raise CheckpointError(f"{path}: not listed in {path.parent / MANIFEST}; only checkpoints written by "
                              "kite-train (or shipped with the package) are loaded")
    if digest != expected:
        raise CheckpointError(f"{path}: sha256 {digest[:16]}... differs from the manifest's {expected[:16]}...; "
                              "the file was altered after it was written, refusing to load it")
    groups: dict[str, dict[str, torch.Tensor]] = {}
    try:
        with safe_open(str(path), framework="pt") as handle:
            raw_meta = handle.metadata() or {}
            for key in handle.keys():
                prefix, _, rest = key.partition(".")
                groups.setdefault(prefix, {})[rest] = handle.get_tensor(key)
    except Exception as err:  # safetensors raises its own error types for malformed headers
        raise CheckpointError(f"{path}: not a readable safetensors file ({err})") from None
    metadata = {key: json.loads(value) for key, value in raw_meta.items()}
    return groups, metadata, digest


def combined_digest(digests: list[str]) -> str:
    """One sha256 for an agent that loads several files (order-independent)."""
    return hashlib.sha256("".join(sorted(digests)).encode()).hexdigest()
