"""Sensors of the cell. The light barrier: a ray from emitter to receiver that only the hand breaks."""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["LightBarrier"]


class LightBarrier:
    """Infrared light barrier across the hand-over position, read with `mujoco.mj_ray`.

    The ray sees only geoms in `group` (the cell puts exactly one geom there: the hand's
    `hand/sensor` box), so the robot's gripper and a cube held in it never interrupt it; this
    models a barrier that is mounted/tuned so that only the human's hand reaches into the beam.

    Ids, the group mask and the output buffers are set up once here; `blocked` allocates no
    arrays, so it is cheap enough to call every physics step.

    Args:
        model: the compiled cell.
        emitter: name of the site the beam starts at.
        receiver: name of the site the beam ends at.
        group: geom group the beam sees (0..5).

    Raises:
        KeyError: a site does not exist (the message lists the available sites).
        ValueError: group is not 0..5, or emitter and receiver coincide.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        emitter: str = "barrier_emitter",
        receiver: str = "barrier_receiver",
        group: int = 5,
    ) -> None:
        if not 0 <= group < mujoco.mjNGROUP:
            raise ValueError(f"group must be 0..{mujoco.mjNGROUP - 1} (got {group})")
        ids = []
        for name in (emitter, receiver):
            i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
            if i < 0:
                names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, k) for k in range(model.nsite)]
                raise KeyError(f"site {name!r} does not exist in the model; available site names: {names}")
            ids.append(int(i))
        self._model = model
        self._emitter, self._receiver = ids
        self._groups = np.zeros(mujoco.mjNGROUP, dtype=np.uint8)
        self._groups[group] = 1
        self._vec = np.zeros(3)
        self._geomid = np.full(1, -1, dtype=np.int32)
        self.group = group

    def distance(self, data: mujoco.MjData) -> float:
        """Fraction of the emitter→receiver distance at which the beam hits a sensed geom (-1: none).

        Uses the geom and site poses in `data` (valid after mj_kinematics/mj_forward/mj_step).
        """
        start = data.site_xpos[self._emitter]
        np.subtract(data.site_xpos[self._receiver], start, out=self._vec)
        return float(
            mujoco.mj_ray(self._model, data, start, self._vec, self._groups, 1, -1, self._geomid)
        )

    def blocked(self, data: mujoco.MjData) -> bool:
        """True if something the barrier senses (the hand) is between emitter and receiver."""
        x = self.distance(data)
        return 0.0 <= x <= 1.0

    @property
    def last_geom(self) -> int:
        """Id of the geom the last reading hit (-1 if none)."""
        return int(self._geomid[0])
