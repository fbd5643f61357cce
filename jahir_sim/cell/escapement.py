"""The chute's escapement and its retractable end stop, driven as a part feeder's controller would.

The mechanism is in the model (`cell.builder._escapement`: the stop's and the pin's colliding geoms,
switched, and their kinematic copies; the jaws `escapement_clamp_left|right`); `Escapement` moves
them, tick by tick, from the runner's control loop (`episode.physics`): `start` a cycle when a cube
has left the pick nest, `drop_stop` when the gripper holds the cube in it, `write` before every
control tick's physics steps. See docs/cell-and-motion.md, "The cell".
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from jahir_sim.cell.builder import ESCAPEMENT_CLAMP_TRAVEL, ESCAPEMENT_PIN_DROP, STOP_DROP

__all__ = ["Escapement"]


class Escapement:
    """Drives the chute's escapement (`cell.builder._escapement`), one cycle per cube taken from the
    nest: the end stop is up (it drops while the gripper lifts a cube, `drop_stop`), the clamp's two
    jaws close on the queue's second cube, the pin drops and the first slides down into the nest, the
    pin rises behind it, the jaws open and the queue slides down against the pin. The mocap bodies'
    positions are tabled per control tick (CYCLE, seconds from the start) and written before each
    tick's physics steps while a cycle runs. Cubes at rest sleep (`CellConfig.sleep`) and a contact
    that ends wakes nothing (a cube whose support goes may also fall asleep in its first 2 ms of
    sliding, still below MuJoCo's sleep tolerance), so the cubes on the chute are woken (`_wake`, as a
    touch would) at every tick while they are to slide: the pin down, the jaws opening and open."""

    #: (clamp closing from, to), pin down, pin up, (clamp opening from, to): s from the cycle's start
    CLAMP_CLOSE = (0.0, 0.1)
    PIN_DOWN = 0.15
    PIN_UP = 0.65
    CLAMP_OPEN = (0.7, 0.8)
    CYCLE = 0.85

    def __init__(self, m: mujoco.MjModel, data: mujoco.MjData, dt: float) -> None:
        self.m, self.data = m, data
        stop, pin, left, right = (int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b)]) for b in
                                  ("chute_stop", "escapement_pin", "escapement_clamp_left", "escapement_clamp_right"))
        self.ids = [stop, pin, left, right]
        frame = data.site_xmat[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "slide_pick")].reshape(3, 3)
        normal, across = frame[:, 2], frame[:, 1]
        stop_up, pin_up, left_open, right_open = (data.mocap_pos[i].copy() for i in self.ids)
        self.stop, self.stop_down = stop, stop_up - STOP_DROP * normal
        # the colliding stop and pin (static geoms of the chute), switched off while they are down
        self.stop_geom, self.pin_geom = (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g)
                                         for g in ("chute_stop", "escapement_pin"))
        self.bits = (int(m.geom_contype[self.stop_geom]), int(m.geom_conaffinity[self.stop_geom]))
        t = (np.arange(math.ceil(self.CYCLE / dt - 1e-9)) + 1) * dt  # each tick's end
        down = (t >= self.PIN_DOWN - 1e-9) & (t < self.PIN_UP - 1e-9)
        (c0, c1), (o0, o1) = self.CLAMP_CLOSE, self.CLAMP_OPEN
        x = np.clip((t - c0) / (c1 - c0), 0, 1) - np.clip((t - o0) / (o1 - o0), 0, 1)
        closed = x * x * (3.0 - 2.0 * x)  # smoothstep
        travel = ESCAPEMENT_CLAMP_TRAVEL * closed[:, None] * across[None, :]  # the jaws close from either side
        self.rows = np.stack([np.repeat(stop_up[None, :], len(t), axis=0),
                              pin_up[None, :] - ESCAPEMENT_PIN_DROP * down[:, None] * normal[None, :],
                              left_open[None, :] - travel, right_open[None, :] + travel], axis=1)
        self.wake = down | (t > o0 + 1e-9)  # while the cubes are to slide
        self.pin_down = down
        # per row, as Python values for the loop: wake the cubes; the pin moves (its collision switches)
        self._wake_rows = self.wake.tolist()
        self._pin_moves = [True, *(down[1:] != down[:-1]).tolist()]
        self._pin_up = (~down).tolist()
        self._mocap_pos = data.mocap_pos  # a view, bound once
        self.tick0, self.end = 0, 0
        self.cubes: list[tuple[int, int]] = []

    def start(self, tick: int, cubes: list[tuple[int, int]]) -> None:
        """A cycle from the tick after `tick`, with these cubes ((tree, qpos address) each) on the chute."""
        self.tick0, self.end, self.cubes = tick, tick + self.rows.shape[0], cubes

    def drop_stop(self) -> None:
        """The gripper holds the cube in the nest: the end stop drops out of the lift's way (a cycle
        puts it back up first)."""
        self.data.mocap_pos[self.stop] = self.stop_down
        self._collides(self.stop_geom, False)

    def _collides(self, geom: int, on: bool) -> None:
        self.m.geom_contype[geom], self.m.geom_conaffinity[geom] = self.bits if on else (0, 0)

    def write(self, tick: int) -> None:
        """The mechanism's pose for the tick ending at (tick + 1)·dt (nothing when no cycle runs)."""
        if tick < self.end:
            i = tick - self.tick0
            self._mocap_pos[self.ids] = self.rows[i]
            if i == 0:
                self._collides(self.stop_geom, True)
            if self._pin_moves[i]:
                self._collides(self.pin_geom, self._pin_up[i])
            if self._wake_rows[i]:
                _wake(self.data, self.cubes)


def _wake(data: mujoco.MjData, cubes: list[tuple[int, int]]) -> None:
    """Wake the sleeping ones of these cubes ((tree, qpos address) each): MuJoCo wakes a sleeping
    tree (and its island) whose qpos was changed; a 1 nm shift along its height does that."""
    asleep = data.tree_asleep
    for tree, adr in cubes:
        if asleep[tree] >= 0:
            data.qpos[adr + 2] += 1e-9
