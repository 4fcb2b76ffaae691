"""KeyboardPress: type a sequence of target keys on a keyboard, in order, and no other key.

Scene: a keyboard fixed on the table, 3 staggered rows of 10 keys at the standard 19.05 mm
pitch (rows offset by 0, 1/4 and 3/4 of a key, as on a typewriter layout). Each key cap
(15 mm square top, 8 mm tall) rides on a vertical slide joint with 4 mm of travel and a
spring like a linear mechanical switch: 0.3 N preload at rest, 0.45 N at the 2 mm
actuation point, 0.6 N at the bottom (75 N/m).

Per episode: keyboard centre uniform within +-8 cm of the table centre, yaw uniform in
[-pi, pi), and ``num_keys`` (K, default 3, an env option) distinct target keys in a random
order. The observation's part flags (``point_features`` column ``next_key``) mark the
key to press next; after the last one nothing is flagged. ``info["target_keys"]`` lists
the whole sequence (privileged).

A key counts as pressed when it is down >= 50 % of its travel (2 mm, the actuation point)
and as released when it is back above 25 % (1 mm). Success: the K targets pressed in
order, each released before the next is pressed, and the last one released (a complete
stroke). Failure (the episode ends): any other key pressed - a wrong key, a target out of
order, a target pressed again, or the next target pressed while the previous is still
down. Dense reward in [0, 1]: (keys done + 0.3 * reach + 0.7 * press of the next key) / K,
where reach = exp(-d / 5 cm), d from the nearest robot link origin to the next key.
"""

from __future__ import annotations

import mujoco
import numpy as np

from kite_envs.contacts import ContactSet
from kite_envs.scene import OBJECT_CONAFFINITY, OBJECT_CONTYPE
from kite_envs.tasks.base import OBJ, PressGoal, Task, TaskStatus, reach, yaw_quat

ROWS, COLS = 3, 10
PITCH = 0.01905  # m, the standard key pitch (3/4 inch)
ROW_STAGGER = (0.0, 0.25, 0.75)  # key widths each row is shifted by
CAP_HALF = (0.0075, 0.0075, 0.004)  # m: 15 mm square top, 8 mm tall
TRAVEL = 0.004  # m
STIFFNESS, PRELOAD = 75.0, 0.3  # N/m, N at rest
BASE_HALF_Z = 0.008  # m
BASE_MARGIN = 0.008  # m of base around the outer keys
GAP = 0.003  # m between the base top and a cap at the bottom of its travel
PRESSED, RELEASED = 0.5, 0.25  # fractions of travel
POS_RANGE = 0.08  # m
DEFAULT_NUM_KEYS = 3


def key_offsets() -> np.ndarray:
    """(ROWS * COLS, 2) key centres in the keyboard frame, m (row 0 at +y, the far row)."""
    centres = []
    for row in range(ROWS):
        y = ((ROWS - 1) / 2 - row) * PITCH
        for col in range(COLS):
            x = (col - (COLS - 1) / 2 + ROW_STAGGER[row] - np.mean(ROW_STAGGER)) * PITCH
            centres.append((x, y))
    return np.array(centres)


def base_half_extents() -> tuple[float, float, float]:
    """Half extents (m) of the keyboard's base box."""
    offsets = key_offsets()
    half_xy = np.abs(offsets).max(axis=0) + CAP_HALF[0] + BASE_MARGIN
    return float(half_xy[0]), float(half_xy[1]), BASE_HALF_Z


class KeyboardPress(Task):
    name = "KeyboardPress"
    horizon = 160  # 8 s
    feature_names = ("next_key",)

    def __init__(self, num_keys: int = DEFAULT_NUM_KEYS) -> None:
        if not isinstance(num_keys, (int, np.integer)) or not 1 <= num_keys <= ROWS * COLS:
            raise ValueError(f"num_keys must be an int from 1 to {ROWS * COLS}, got {num_keys!r}")
        self.num_keys = int(num_keys)

    def build(self, scene: mujoco.MjSpec) -> None:
        base_half = base_half_extents()
        board = scene.worldbody.add_body(name=OBJ + "keyboard", pos=[0, 0, base_half[2]])
        board.add_geom(name=OBJ + "keyboard_base", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(base_half),
                       rgba=[0.2, 0.2, 0.22, 1], contype=OBJECT_CONTYPE, conaffinity=OBJECT_CONAFFINITY)
        rest_z = base_half[2] + GAP + TRAVEL + CAP_HALF[2]  # cap centre at rest, keyboard frame
        for k, (x, y) in enumerate(key_offsets()):
            key = board.add_body(name=f"{OBJ}key{k}", pos=[x, y, rest_z])
            key.add_joint(name=f"{OBJ}key{k}_joint", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1],
                          range=[-TRAVEL, 0.0], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                          stiffness=STIFFNESS, springref=PRELOAD / STIFFNESS, damping=0.05, armature=0.0005)
            key.add_geom(name=f"{OBJ}key{k}", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(CAP_HALF), mass=0.003,
                         rgba=[0.9, 0.9, 0.88, 1], friction=[0.6, 0.005, 0.0001],
                         contype=OBJECT_CONTYPE, conaffinity=OBJECT_CONAFFINITY)

    def bind(self, model: mujoco.MjModel) -> None:
        self._board = model.body(OBJ + "keyboard").id
        n = ROWS * COLS
        self._keys = np.array([model.body(f"{OBJ}key{k}").id for k in range(n)])
        self._key_geoms = np.array([model.geom(f"{OBJ}key{k}").id for k in range(n)])
        self._key_qadr = np.array([model.jnt_qposadr[model.joint(f"{OBJ}key{k}_joint").id] for k in range(n)])
        self.targets = np.arange(self.num_keys)
        self._yaw = 0.0
        self._next = 0
        self._down = False

    @property
    def next_key(self) -> int:
        """Index of the key to press next, or -1 once the sequence is done."""
        return int(self.targets[self._next]) if self._next < len(self.targets) else -1

    def feature_geoms(self, model: mujoco.MjModel) -> list[np.ndarray]:
        nxt = self.next_key
        return [self._key_geoms[[nxt]] if nxt >= 0 else np.zeros(0, dtype=np.int64)]

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        xy = rng.uniform(-POS_RANGE, POS_RANGE, size=2)
        yaw = rng.uniform(-np.pi, np.pi)
        self.targets = rng.choice(ROWS * COLS, size=self.num_keys, replace=False)
        # The keyboard is fixed to the table: placing it is part of building the episode's scene.
        model.body_pos[self._board] = [xy[0], xy[1], base_half_extents()[2]]
        model.body_quat[self._board] = yaw_quat(yaw)
        self._yaw = float(yaw)
        self._next = 0
        self._down = False
        self.feature_revision += 1

    def press_fractions(self, data: mujoco.MjData) -> np.ndarray:
        """How far each key is down, as a fraction of its travel (0 = rest, 1 = bottom)."""
        return np.clip(-data.qpos[self._key_qadr] / TRAVEL, 0.0, 1.0)

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData, contacts: ContactSet,
                 robot_bodies: np.ndarray) -> TaskStatus:
        press = self.press_fractions(data)
        wrong = ""
        current = self.next_key
        if self._down:  # the last target is down: wait for its release
            done_key = int(self.targets[self._next - 1])
            others = np.delete(np.arange(len(press)), done_key)
            if press[others].max() >= PRESSED:
                wrong = f"key {int(others[np.argmax(press[others])])} pressed while key {done_key} was still down"
            elif press[done_key] <= RELEASED:
                self._down = False
                current = self.next_key
        else:
            pressed = np.flatnonzero(press >= PRESSED)
            bad = [int(k) for k in pressed if k != current]
            if bad:
                wrong = f"key {bad[0]} pressed out of order (next target: key {current})"
            elif current >= 0 and press[current] >= PRESSED:
                self._next += 1
                self._down = True
                self.feature_revision += 1
        success = not wrong and not self._down and self._next == len(self.targets)
        done = self._next - (1 if self._down else 0)
        nxt = self.next_key
        partial = 0.0
        if nxt >= 0 and not self._down:
            key_pos = data.xpos[self._keys[nxt]]
            partial = 0.3 * reach(data, robot_bodies, key_pos) + 0.7 * min(1.0, press[nxt] / PRESSED)
        dense = 0.0 if wrong else min(1.0, (done + partial) / len(self.targets))
        state = {"target_keys": self.targets.copy(), "next_key": nxt, "keys_done": done, "key_press": press.copy(),
                 "keyboard_pos": data.xpos[self._board].copy(), "keyboard_quat": data.xquat[self._board].copy()}
        return TaskStatus(success=success, failure=bool(wrong), dense_reward=float(dense), state=state,
                          failure_reason=wrong)

    def expert_goals(self, model: mujoco.MjModel, data: mujoco.MjData) -> list[PressGoal]:
        # The rows' direction, folded to [-pi/2, pi/2): turned by half a turn the keyboard
        # looks the same to within its row stagger (under 2 mm), so a hand turned to the
        # full yaw would follow a cue no observer can see; the press needs only the rows.
        layout = (self._yaw + np.pi / 2) % np.pi - np.pi / 2
        goals = []
        for k in self.targets:
            top = data.xpos[self._keys[k]] + np.array([0, 0, CAP_HALF[2]])
            goals.append(PressGoal(point=top, radius=CAP_HALF[0], travel=TRAVEL + 0.001, yaw=layout, release=True))
        return goals

    def object_centre(self, data: mujoco.MjData) -> np.ndarray:
        return data.xpos[self._board].copy()

    def progress(self) -> int:
        """Target keys pressed so far (the last may still be down): a stage ends with its
        key's press, so a replay waiting at a stage's end waits pressing, not letting up."""
        return self._next
