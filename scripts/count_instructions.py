"""Instructions per env step, counted by valgrind (callgrind): a machine-independent cost.

This project's machine is a shared VM whose speed drifts by 30 % or more within an hour, so
small before/after differences drown in timing noise. Instruction counts do not drift.
valgrind counts only inside the loop of control steps (the loop runs in ``functools.reduce``,
and ``--toggle-collect`` follows that function), with a fixed ``PYTHONHASHSEED``: start-up and
imports, whose count varies from run to run, stay out. For each env id this counts, over the
same 100 control steps of fixed joint targets (no expert: its planning would be counted too),

- a full ``env.step`` (point clouds on), and
- bare ``mj_step(model, data, nstep=substeps)`` with the same targets on the same model,

each per step, and their ratio (the instruction-count analogue of ``kite-bench envs``' env /
raw ratio; instructions are not time - Python runs fewer instructions per cycle than MuJoCo -
but they move with it). ``env.step`` is split into what runs inside ``mj_step``, inside
``mj_multiRay`` (the sensor's ray casting) and the rest.

    python scripts/count_instructions.py KITE/CubePick-Gripper-v0 KITE/KeyboardPress-Gripper-v0
    python scripts/count_instructions.py --code <checkout of an older commit> KITE/CubePick-Gripper-v0

Needs ``valgrind`` and its ``callgrind_annotate`` on PATH (Debian: ``apt-get install valgrind``); about a
minute per env id.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile

_DRIVER = r"""
import functools
import sys
import numpy as np, gymnasium as gym, mujoco, kite_envs
env_id, mode, steps = sys.argv[1], sys.argv[2], int(sys.argv[3])
env = gym.make(env_id)
u = env.unwrapped
env.reset(seed=0)
rng = np.random.default_rng(0)
low, high = u.action_space.low, u.action_space.high
targets = [np.clip(u.home + rng.uniform(-0.03, 0.03, size=low.shape) * (high - low), low, high) for _ in range(100)]
for k in range(3):  # warm up: first calls allocate
    env.step(targets[k])
n = len(low)


def control_step(_, k):
    if mode == "env":
        env.step(targets[k])
    else:
        u.data.ctrl[:n] = targets[k]
        mujoco.mj_step(u.model, u.data, nstep=u.substeps)


# valgrind counts only inside functools.reduce (--toggle-collect): start-up and imports, whose
# count varies from run to run, stay out of the figure
functools.reduce(control_step, range(steps), None)
"""


_FUNCTIONS = ("mj_step", "mj_multiRay")  # called only by the loop: their inclusive counts split it


def _count(env_id: str, mode: str, steps: int, code: str | None = None,
           keep_in: str | None = None) -> dict[str, int]:
    """Instructions inside the loop of ``steps`` control steps: ``total`` and the inclusive
    counts of ``_FUNCTIONS``; the callgrind profile is copied into folder ``keep_in`` if given."""
    environment = {**os.environ, "PYTHONHASHSEED": "0"}  # the same dict layouts every run
    if code is not None:
        environment["PYTHONPATH"] = os.path.abspath(code)
    # run from an empty folder: `python -c` puts the working directory first on sys.path, so
    # from a checkout it would import that checkout's kite_envs whatever PYTHONPATH says
    with tempfile.TemporaryDirectory() as folder:
        profile = os.path.join(folder, "callgrind.out")
        out = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={profile}",
                              "--toggle-collect=functools_reduce", sys.executable, "-c", _DRIVER, env_id, mode,
                              str(steps)], capture_output=True, text=True, check=True, env=environment, cwd=folder)
        annotated = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", profile],
                                   capture_output=True, text=True, check=True).stdout
        if keep_in is not None:
            os.makedirs(keep_in, exist_ok=True)
            shutil.copy(profile, os.path.join(keep_in, f"callgrind.{env_id.replace('/', '_')}.{mode}.out"))
    match = re.search(r"Collected\s*:\s*(\d+)", out.stderr)
    if match is None:
        raise RuntimeError(f"no instruction count in valgrind's output:\n{out.stderr[-2000:]}")
    counts = {"total": int(match.group(1))}
    for name in _FUNCTIONS:
        found = re.search(rf"^\s*([\d,]+) \([^)]*\)\s+\S*:{name} \[", annotated, flags=re.M)
        counts[name] = int(found.group(1).replace(",", "")) if found else 0
    return counts


def imported_from(code: str | None) -> str:
    """Where the counted runs import ``kite_envs`` from."""
    environment = {**os.environ, **({"PYTHONPATH": os.path.abspath(code)} if code else {})}
    with tempfile.TemporaryDirectory() as empty:
        return subprocess.run([sys.executable, "-c", "import kite_envs; print(kite_envs.__file__)"], env=environment,
                              cwd=empty, capture_output=True, text=True, check=True).stdout.strip()


def per_step(env_id: str, mode: str, steps: int = 100, code: str | None = None,
             keep_in: str | None = None) -> dict[str, float]:
    """Instructions per control step for ``mode`` 'env' (env.step) or 'raw' (bare mj_step x
    substeps): ``total``, and of it inside ``mj_step`` and ``mj_multiRay``."""
    return {k: v / steps for k, v in _count(env_id, mode, steps, code, keep_in).items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("env_ids", nargs="+")
    parser.add_argument("--code", metavar="DIR",
                        help="a checkout whose kite_envs to count (default: the installed one)")
    parser.add_argument("--profiles", metavar="DIR",
                        help="keep the callgrind profiles there (read them with callgrind_annotate)")
    args = parser.parse_args(argv)
    missing = [tool for tool in ("valgrind", "callgrind_annotate") if shutil.which(tool) is None]
    if missing:
        print(f"{' and '.join(missing)} not found on PATH; install valgrind (Debian: apt-get install valgrind)",
              file=sys.stderr)
        return 2
    print(f"kite_envs from {imported_from(args.code)}")
    print(f"{'env id':<36}{'env.step':>12}{'mj_step':>12}{'multiRay':>10}{'rest':>10}{'raw physics':>13}"
          f"{'raw / env':>11}   (instructions per control step)")
    for env_id in args.env_ids:
        env = per_step(env_id, "env", code=args.code, keep_in=args.profiles)
        raw = per_step(env_id, "raw", code=args.code, keep_in=args.profiles)
        rest = env["total"] - env["mj_step"] - env["mj_multiRay"]
        print(f"{env_id:<36}{env['total']:>12,.0f}{env['mj_step']:>12,.0f}{env['mj_multiRay']:>10,.0f}{rest:>10,.0f}"
              f"{raw['total']:>13,.0f}{raw['total'] / env['total']:>11.2f}", flush=True)
    print("(env.step split: inside mj_step, inside mj_multiRay, the rest: Python, NumPy, mj_fwdPosition, contacts)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
