"""The light barrier sees only the human's hand."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from jahir_sim.cell import Cell, CellConfig, build_cell
from jahir_sim.sensors import LightBarrier


@pytest.fixture(scope="module")
def cell() -> Cell:
    return build_cell(CellConfig(barrier_yaw_deg=75.0))


def _hand_to(cell: Cell, data: mujoco.MjData, pos: np.ndarray) -> None:
    data.mocap_pos[cell.handles.hand_mocap_id] = pos
    mujoco.mj_kinematics(cell.model, data)


def test_clear_with_hand_at_rest_blocked_with_hand_at_handover(cell: Cell) -> None:
    data = cell.make_data()
    barrier = LightBarrier(cell.model)
    assert not barrier.blocked(data)
    _hand_to(cell, data, data.site_xpos[cell.handles.site["handover"]].copy())
    assert barrier.blocked(data)
    assert mujoco.mj_id2name(cell.model, mujoco.mjtObj.mjOBJ_GEOM, barrier.last_geom) == "hand/sensor"
    assert 0.0 < barrier.distance(data) < 1.0


def test_hand_beside_the_beam_does_not_block(cell: Cell) -> None:
    data = cell.make_data()
    barrier = LightBarrier(cell.model)
    ho = data.site_xpos[cell.handles.site["handover"]].copy()
    _hand_to(cell, data, ho + np.array([0.0, 0.0, 0.15]))  # 15 cm above the beam
    assert not barrier.blocked(data)
    e = data.site_xpos[cell.handles.site["barrier_emitter"]]
    r = data.site_xpos[cell.handles.site["barrier_receiver"]]
    _hand_to(cell, data, r + 0.5 * (r - e))  # on the beam's line but beyond the receiver
    assert not barrier.blocked(data)


def test_gripper_with_cube_at_handover_stays_clear(cell: Cell) -> None:
    """Put the TCP, with a cube clamped in it, exactly on the hand-over site (tool towards the human)."""
    m, h = cell.model, cell.handles
    data = cell.make_data()
    h.hold_at_handover(m, data, 0, cell.config.cube_size)
    mujoco.mj_forward(m, data)
    barrier = LightBarrier(m)
    for _ in range(100):
        mujoco.mj_step(m, data)
        assert not barrier.blocked(data)
    # the beam really goes through the cube and the gripper: an all-groups ray is interrupted
    e = data.site_xpos[h.site["barrier_emitter"]]
    r = data.site_xpos[h.site["barrier_receiver"]]
    geom = np.zeros(1, dtype=np.int32)
    groups = np.array([1, 1, 1, 1, 0, 0], dtype=np.uint8)
    x = mujoco.mj_ray(m, data, e, r - e, groups, 1, m.body("light_barrier").id, geom)  # skip the housings
    assert 0 < x < 1
    assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(geom[0])).startswith(("cube_0", "gripper/"))


def test_unknown_site_lists_available_names(cell: Cell) -> None:
    expected = r"site 'nope' does not exist in the model; available site names: \[.*'handover'"
    with pytest.raises(KeyError, match=expected):
        LightBarrier(cell.model, emitter="nope")
