"""Render a picture of each built-in embodiment (and the example URDF hand) to docs/images/.

    MUJOCO_GL=egl python scripts/render_embodiments.py [--out docs/images] [--size 480]

Each robot hangs from its floating wrist 25 cm above a floor, fingers part-way flexed,
with its contact template drawn as small dots (red on distal links). Needs the
``render`` extra (imageio).
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import imageio.v3 as iio  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from kite_envs import embodiments  # noqa: E402
from kite_envs.embodiments.base import Embodiment  # noqa: E402
from kite_envs.embodiments.examples import three_finger_urdf  # noqa: E402

WRIST_HEIGHT = 0.25  # m


def pose(robot: Embodiment) -> np.ndarray:
    """A display pose: wrist above the origin, hand joints 35 % into their range."""
    lo, hi = robot.joint_limits.T
    q = lo + 0.35 * (hi - lo)
    q[:6] = [0, 0, WRIST_HEIGHT, 0, 0, 0]
    return robot.clip(q)


def render(robot: Embodiment, size: int) -> np.ndarray:
    spec = robot.spec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.01], rgba=[0.93, 0.93, 0.9, 1])
    spec.worldbody.add_light(pos=[0.3, -0.4, 1.0], dir=[-0.3, 0.4, -1.0], diffuse=[0.8, 0.8, 0.8])
    spec.worldbody.add_light(pos=[-0.4, 0.2, 0.8], dir=[0.4, -0.2, -0.8], diffuse=[0.4, 0.4, 0.4])
    spec.visual.global_.offwidth = size
    spec.visual.global_.offheight = size
    model = spec.compile()
    data = mujoco.MjData(model)
    q = pose(robot)
    data.qpos[:] = robot.full_qpos(q)
    mujoco.mj_forward(model, data)
    points, _ = robot.fk(q[None])
    center = points[0].mean(axis=0)
    extent = float(np.ptp(points[0], axis=0).max())
    camera = mujoco.MjvCamera()
    camera.lookat[:] = center
    camera.distance = 2.2 * extent + 0.08
    camera.azimuth, camera.elevation = 135.0, -20.0
    renderer = mujoco.Renderer(model, size, size)
    renderer.update_scene(data, camera)
    for p, distal in zip(points[0], robot.template.distal):
        scene = renderer.scene
        if scene.ngeom >= scene.maxgeom:
            break
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, [0.0015, 0, 0], p,
                            np.eye(3).ravel(), [0.85, 0.1, 0.1, 1] if distal else [0.1, 0.3, 0.85, 1])
        scene.ngeom += 1
    image = renderer.render()
    renderer.close()
    return image


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="docs/images")
    parser.add_argument("--size", type=int, default=480)
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robots = [embodiments.load(n) for n in embodiments.names()]
    with tempfile.TemporaryDirectory() as folder:
        robots.append(embodiments.load(three_finger_urdf(Path(folder))))
    tiles = []
    for robot in robots:
        image = render(robot, args.size)
        path = out / f"embodiment_{robot.name}.png"
        iio.imwrite(path, image)
        tiles.append(image)
        print(f"wrote {path}")
    strip = np.concatenate(tiles, axis=1)
    iio.imwrite(out / "embodiments.png", strip[:, :, :3])
    print(f"wrote {out / 'embodiments.png'}")


if __name__ == "__main__":
    main()
