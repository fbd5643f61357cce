"""Render the README picture of the cell: the robot presenting a cube at the hand-over position.

    MUJOCO_GL=egl PYTHONPATH=. python scripts/cell_picture.py docs/cell.png [--size 960x720]

Three cubes already stand in the tower, the robot holds the next one at `handover` (tool towards the
human), the human's hand reaches for it; the others wait on the slide.
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np

from jahir_sim.cell import CellConfig, build_cell
from jahir_sim.cell.render import render_image, save_png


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
    ho = h.hold_at_handover(m, data, 3, cell.config.cube_size)
    # the hand approaches from the human's side, palm down, 9 cm short of the cube
    data.mocap_pos[h.hand_mocap_id] = ho + np.array([-0.16, -0.02, 0.06])
    data.mocap_quat[h.hand_mocap_id] = [np.cos(-0.15), 0, np.sin(-0.15), 0]
    mujoco.mj_forward(m, data)
    for _ in range(50):
        mujoco.mj_step(m, data)
    save_png(render_image(m, data, args.camera, width, height), args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
