"""No silent interpenetration: the robot collides with the static scenery in the model, its planned
motions keep clear of it, and the episode measures its contacts at every physics step."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from swept_motion import swept_poses

from jahir_sim.cell import Cell, CellConfig, build_cell
from jahir_sim.cell.builder import SCENERY_BODIES
from jahir_sim.cell.sensors import SceneryContacts
from jahir_sim.episode.plan import MotionSettings, plan_cell


@pytest.fixture(scope="module")
def cell() -> Cell:
    return build_cell(CellConfig())


def _name(m: mujoco.MjModel, g: int) -> str:
    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""


def _robot_and_scenery(cell: Cell) -> tuple[list[int], list[int]]:
    m = cell.model
    bodies = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in SCENERY_BODIES}
    base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "robot/base")
    robot = [g for g in range(m.ngeom) if _name(m, g).startswith(("robot/", "gripper/")) and m.geom_bodyid[g] != base]
    scenery = [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in bodies and _name(m, g) != "barrier_beam"
               and m.geom_contype[g] | m.geom_conaffinity[g]]
    return robot, scenery


def test_every_robot_geom_can_collide_with_the_scenery(cell: Cell) -> None:
    """Collision bits do not rule any arm/gripper–scenery pair out (only the base stands on the table)."""
    m = cell.model
    robot, scenery = _robot_and_scenery(cell)
    assert len(robot) > 20 and {"table_top", "chute_floor", "chute_rail_left", "barrier_emitter_post",
                                "barrier_receiver_housing", "tower_plate"} <= {_name(m, g) for g in scenery}
    for r in robot:
        for s in scenery:
            assert (m.geom_contype[r] & m.geom_conaffinity[s]) or (m.geom_contype[s] & m.geom_conaffinity[r]), \
                (_name(m, r), _name(m, s))


def test_a_robot_pushed_into_the_scenery_is_counted_at_every_physics_step(cell: Cell) -> None:
    """The set-point of j2 driven forwards puts the arm into the table: the contact sensors see it."""
    m, h = cell.model, cell.handles
    data = cell.make_data()
    contacts = SceneryContacts(m, data, 5)
    for _ in range(100):
        mujoco.mj_step(m, data, 5)
        contacts.update()
    assert contacts.steps == 0
    q = h.arm_q(data)
    q[1] += 1.2  # lean far forwards, down onto the table
    h.set_arm(data, q)
    for _ in range(100):
        mujoco.mj_step(m, data, 5)
        contacts.update()
    assert contacts.steps > 50 and contacts.penetration > 0.0


def test_the_planned_robot_motions_keep_clear_of_the_scenery(cell: Cell) -> None:
    """Every arm and gripper geom along all planned motions (2 ms, linear between the 10 ms rows): at
    least 3 mm from every scenery geom (measured: 5.5 mm, the jaws above the chute's rails at the pick)."""
    m = cell.model
    data = cell.make_data()
    plan = plan_cell(cell.config, MotionSettings())
    robot, scenery = _robot_and_scenery(cell)
    closest = np.inf
    for _ in swept_poses(cell, plan, data):
        for r in robot:
            for g in scenery:
                centres = np.linalg.norm(data.geom_xpos[r] - data.geom_xpos[g])
                gap = centres - m.geom_rbound[r] - m.geom_rbound[g]
                if gap < 0.01:
                    closest = min(closest, mujoco.mj_geomDistance(m, data, r, g, 0.01, None))
    assert 0.003 < closest < 0.01, closest
