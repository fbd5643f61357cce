"""Render the README picture of the cell: the robot presenting a cube at the hand-over position.

    MUJOCO_GL=egl PYTHONPATH=. python scripts/cell_picture.py docs/cell.png [--size 960x720]

Three cubes already stand in the tower, the robot holds the next one at `handover` in the pose of
the episode's deliveries (`episode.plan.plan_cell`: tool along +y, pads on the cube's ±x faces), the
human's hand comes down for it and is about to break the light barrier's beam (the thin red line
between the two yellow housings); the others wait on the slide.
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np

from jahir_sim.cell import GRIPPER_CLOSED, CellConfig, build_cell
from jahir_sim.cell.render import render_image, save_png
from jahir_sim.episode.plan import GRIP_DEPTH, MotionSettings, plan_cell


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out")
    parser.add_argument("--size", default="960x720")
    parser.add_argument("--camera", default="overview")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    cell = build_cell(CellConfig(tower_cubes=3))
    m, h = cell.model, cell.handles
    data = cell.make_data()
    plan = plan_cell(cell.config, MotionSettings())
    q = plan.joints["handover"]
    data.qpos[h.arm_qpos_adr] = q
    h.set_arm(data, q)
    data.qpos[h.finger_qpos_adr] = cell.config.cube_size / 2
    h.set_gripper(data, GRIPPER_CLOSED)
    mujoco.mj_forward(m, data)
    tcp = h.site["gripper/tcp"]
    adr = h.cube_qpos_adr[3]
    data.qpos[adr : adr + 3] = data.site_xpos[tcp] + GRIP_DEPTH * data.site_xmat[tcp].reshape(3, 3)[:, 2]
    mujoco.mju_mat2Quat(data.qpos[adr + 3 : adr + 7], data.site_xmat[tcp])
    # the hand on its final reach, palm down, 1 cm above where its fingers break the beam
    ho = data.site_xpos[h.site["handover"]].copy()
    data.mocap_pos[h.hand_mocap_id] = ho + np.array([0.0, 0.0, 0.035]) - m.site_pos[h.site["hand/grasp"]]
    data.mocap_quat[h.hand_mocap_id] = [1.0, 0.0, 0.0, 0.0]
    mujoco.mj_forward(m, data)
    for _ in range(50):
        mujoco.mj_step(m, data)
    save_png(render_image(m, data, args.camera, width, height), args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
