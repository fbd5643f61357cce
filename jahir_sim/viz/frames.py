"""What an observer keeps of a physics episode for playback: body poses and joint states sampled at a
fixed recording rate of simulated time, the light barrier's state, and the hand-over events.

The runner owns one `FrameRecorder` and calls `record(time, data, barrier_blocked=...)` every
`recorder.decimation(model.opt.timestep)` physics steps and `event(time, kind, text)` when something
happens. Both only copy numbers into preallocated buffers (ids are resolved once, at construction);
nothing is sent anywhere inside the physics loop. After the episode `recorder.frames()` returns an
`EpisodeFrames`, the columnar record that `jahir_sim.viz.rerun_recorder.write_rrd` turns into a
`.rrd` file in one pass.

This module imports numpy only. `FrameRecorder` reads a `mujoco.MjModel`/`MjData` handed to it,
but never imports MuJoCo itself.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DEFAULT_RATE",
    "EVENT_KINDS",
    "EpisodeFrames",
    "Event",
    "FrameRecorder",
    "events_from_steps",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int32]

DEFAULT_RATE = 30.0
"""Frames per second of simulated time: smooth playback, ~1/17 of a 2 ms physics step's rate."""

EVENT_KINDS: tuple[str, ...] = ("pick", "delivery_start", "arrival", "barrier", "disturbance", "decision", "tracker")
"""pick: the human takes a cube from the gripper; delivery_start / arrival: the robot's delivery
motion of the next cube starts / reaches the hand-over position; barrier: the light barrier reports
the hand back (a step is done); disturbance: the subject is disturbed (e.g. a dropped bolt)."""

# MuJoCo's mjtJoint values: only 1-dof joints (hinge, slide) have a scalar position to plot.
_MJ_JNT_SLIDE = 2
_MJ_JNT_HINGE = 3


class Event(NamedTuple):
    """One thing that happened, at `time` seconds of simulated time; `kind` is one of EVENT_KINDS."""

    time: float
    kind: str
    text: str


def _check_kind(kind: str) -> None:
    if kind not in EVENT_KINDS:
        raise ValueError(f"event kind {kind!r} is not known; use one of {', '.join(EVENT_KINDS)}")


@dataclass(frozen=True)
class EpisodeFrames:
    """A buffered, columnar record of one episode at a fixed recording rate.

    Attributes:
        time: (T,) seconds of simulated time of each frame, non-decreasing.
        body_names: the nb bodies to animate (MuJoCo body names).
        xpos: (T, nb, 3) world positions of the body frames (MuJoCo `data.xpos`), metres.
        xquat: (T, nb, 4) world orientations, unit quaternions in MuJoCo's (w, x, y, z) order.
        joint_names: the nj 1-dof joints to plot (the arm's).
        qpos: (T, nj) joint positions (rad for hinges, m for slides).
        qvel: (T, nj) joint velocities (rad/s, m/s).
        joint_lower, joint_upper: (nj,) position limits (-inf/inf where a joint is unlimited).
        joint_vel_limit: (nj,) velocity limits, symmetric ± (inf where none is known).
        barrier_blocked: (T,) whether the light barrier's beam is interrupted in each frame.
        events: the episode's events in the order they were recorded.
        rate: the recording rate in frames per second of simulated time (metadata).
        material_geoms: geoms whose material changes during the episode (e.g. a cube's hole that
            shows a bolt once the human has put one in); empty if none is watched.
        geom_matid: (T, len(material_geoms)) each watched geom's material id per frame (MuJoCo
            `model.geom_matid`; -1 = none), or None when no geom is watched.
    """

    time: FloatArray
    body_names: list[str]
    xpos: FloatArray
    xquat: FloatArray
    joint_names: list[str]
    qpos: FloatArray
    qvel: FloatArray
    joint_lower: FloatArray
    joint_upper: FloatArray
    joint_vel_limit: FloatArray
    barrier_blocked: BoolArray
    events: list[Event] = field(default_factory=list)
    rate: float = DEFAULT_RATE
    material_geoms: list[str] = field(default_factory=list)
    geom_matid: IntArray | None = None

    def __post_init__(self) -> None:
        t = self.time.shape[0] if self.time.ndim == 1 else -1
        nb, nj = len(self.body_names), len(self.joint_names)
        expected = {
            "time": (t,), "xpos": (t, nb, 3), "xquat": (t, nb, 4), "qpos": (t, nj), "qvel": (t, nj),
            "joint_lower": (nj,), "joint_upper": (nj,), "joint_vel_limit": (nj,), "barrier_blocked": (t,),
        }
        if self.material_geoms or self.geom_matid is not None:
            expected["geom_matid"] = (t, len(self.material_geoms))
        for name, shape in expected.items():
            got = getattr(self, name).shape
            if got != shape:
                raise ValueError(f"EpisodeFrames.{name} must have shape {shape} (got {got})")
        if t > 1 and np.any(np.diff(self.time) < 0):
            raise ValueError("EpisodeFrames.time must be non-decreasing")
        for ev in self.events:
            _check_kind(ev.kind)

    def __len__(self) -> int:
        return int(self.time.shape[0])


def _names(model: Any, kind: str, count: int) -> list[str]:
    """All names of one kind of element, by id (via the model's named accessors, once)."""
    accessor = getattr(model, kind)
    return [accessor(i).name for i in range(count)]


class FrameRecorder:
    """Observer of a physics rollout: copies body poses and joint states into growing buffers.

    Args:
        model: the `mujoco.MjModel` the runner steps.
        body_names: the bodies to animate. Default: every body that can move (not welded to the
            world, or a mocap body).
        joint_names: the 1-dof (hinge/slide) joints whose positions and velocities are plotted.
            Default: all hinge and slide joints.
        vel_limit: velocity limit per joint in `joint_names` order (MuJoCo models have none; the
            runner passes the arm's, e.g. `jahir_sim.robot.kinematics.MAX_SPEED`). Default: inf.
        rate: recording rate, frames per second of simulated time.
        material_geoms: geoms whose material the runner changes (e.g. hole geoms that take the
            bolt material); their `model.geom_matid` is copied with every frame, so a playback shows
            the change when it happened. Default: none.
        capacity: initial number of frames the buffers hold; they double when full.

    Raises:
        ValueError: a name is not in the model (the message lists the available ones), a joint is
            not a hinge or slide, or rate/capacity/vel_limit are not valid.
    """

    def __init__(
        self,
        model: Any,
        body_names: Sequence[str] | None = None,
        joint_names: Sequence[str] | None = None,
        *,
        vel_limit: Sequence[float] | NDArray[np.float64] | None = None,
        rate: float = DEFAULT_RATE,
        material_geoms: Sequence[str] = (),
        capacity: int = 1024,
    ) -> None:
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"FrameRecorder rate must be a finite number of frames per second > 0 (got {rate})")
        if capacity < 1:
            raise ValueError(f"FrameRecorder capacity must be ≥ 1 frame (got {capacity})")
        self.rate = float(rate)
        all_bodies = _names(model, "body", int(model.nbody))
        all_joints = _names(model, "joint", int(model.njnt))
        if body_names is None:
            movable = (np.asarray(model.body_weldid) != 0) | (np.asarray(model.body_mocapid) >= 0)
            movable[0] = False
            body_names = [all_bodies[i] for i in np.flatnonzero(movable)]
        if joint_names is None:
            jtype = np.asarray(model.jnt_type)
            joint_names = [all_joints[i] for i in np.flatnonzero((jtype == _MJ_JNT_HINGE) | (jtype == _MJ_JNT_SLIDE))]
        self.body_names = list(body_names)
        self.joint_names = list(joint_names)
        self.material_geoms = list(material_geoms)
        all_geoms = _names(model, "geom", int(model.ngeom)) if self.material_geoms else []
        self._geom_ids = np.asarray([self._lookup(all_geoms, n, "geom") for n in self.material_geoms], dtype=np.intp)
        # The model's own array (a view): the runner writes materials into it during the episode.
        self._matid_src = np.asarray(model.geom_matid) if self.material_geoms else None
        body_ids = [self._lookup(all_bodies, n, "body") for n in self.body_names]
        joint_ids = [self._lookup(all_joints, n, "joint") for n in self.joint_names]
        for n, j in zip(self.joint_names, joint_ids, strict=True):
            if int(model.jnt_type[j]) not in (_MJ_JNT_HINGE, _MJ_JNT_SLIDE):
                raise ValueError(f"joint {n!r} is not a hinge or slide joint; only 1-dof joints can be plotted")
        # Resolved once; `record` only indexes with these.
        self._body_ids = np.asarray(body_ids, dtype=np.intp)
        jid = np.asarray(joint_ids, dtype=np.intp)
        self._qpos_adr = np.asarray(model.jnt_qposadr, dtype=np.intp)[jid]
        self._dof_adr = np.asarray(model.jnt_dofadr, dtype=np.intp)[jid]
        nj = len(jid)
        limited = np.asarray(model.jnt_limited, dtype=bool)[jid] if nj else np.zeros(0, bool)
        rng = np.asarray(model.jnt_range, dtype=np.float64).reshape(-1, 2)[jid] if nj else np.zeros((0, 2))
        self.joint_lower = np.where(limited, rng[:, 0], -np.inf)
        self.joint_upper = np.where(limited, rng[:, 1], np.inf)
        if vel_limit is None:
            self.joint_vel_limit = np.full(nj, np.inf)
        else:
            self.joint_vel_limit = np.asarray(vel_limit, dtype=np.float64).reshape(-1)
            if self.joint_vel_limit.shape != (nj,) or np.any(~(self.joint_vel_limit > 0)):
                raise ValueError(
                    f"FrameRecorder vel_limit must be {nj} values > 0, one per joint in {self.joint_names} "
                    f"(got {list(self.joint_vel_limit)})"
                )
        nb = len(self._body_ids)
        self._n = 0
        self._time = np.empty(capacity)
        self._xpos = np.empty((capacity, nb, 3))
        self._xquat = np.empty((capacity, nb, 4))
        self._qpos = np.empty((capacity, nj))
        self._qvel = np.empty((capacity, nj))
        self._blocked = np.empty(capacity, dtype=bool)
        self._matid = np.empty((capacity, len(self._geom_ids)), dtype=np.int32)
        self.events: list[Event] = []

    @staticmethod
    def _lookup(names: list[str], name: str, kind: str) -> int:
        try:
            return names.index(name)
        except ValueError:
            available = ", ".join(repr(n) for n in names if n) or "(none)"
            raise ValueError(
                f"{kind} {name!r} does not exist in the model. Available {kind} names: {available}"
            ) from None

    def decimation(self, timestep: float) -> int:
        """Physics steps between two frames for this rate: round(1 / (rate · timestep)), at least 1."""
        if not (math.isfinite(timestep) and timestep > 0):
            raise ValueError(f"timestep must be a finite number of seconds > 0 (got {timestep})")
        return max(1, round(1.0 / (self.rate * timestep)))

    @property
    def capacity(self) -> int:
        """Frames the buffers hold before they grow next."""
        return int(self._time.shape[0])

    def __len__(self) -> int:
        return self._n

    def _grow(self) -> None:
        cap = 2 * self.capacity
        for name in ("_time", "_xpos", "_xquat", "_qpos", "_qvel", "_blocked", "_matid"):
            old = getattr(self, name)
            new = np.empty((cap, *old.shape[1:]), dtype=old.dtype)
            new[: self._n] = old[: self._n]
            setattr(self, name, new)

    def record(self, time: float, data: Any, barrier_blocked: bool = False) -> None:
        """Copy the current state of `data` (a `mujoco.MjData` after mj_step) as the frame at `time`.

        `ndarray.take(ids, out=row)` writes straight into the buffer row: no temporaries per call
        (the method, not `np.take`, which costs twice as much in dispatch).
        """
        i = self._n
        if i == self._time.shape[0]:
            self._grow()
        self._time[i] = time
        data.xpos.take(self._body_ids, 0, self._xpos[i])
        data.xquat.take(self._body_ids, 0, self._xquat[i])
        data.qpos.take(self._qpos_adr, None, self._qpos[i])
        data.qvel.take(self._dof_adr, None, self._qvel[i])
        self._blocked[i] = barrier_blocked
        if self._matid_src is not None:
            self._matid_src.take(self._geom_ids, None, self._matid[i])
        self._n = i + 1

    def frames_end(self) -> float:
        """Sim time of the last frame recorded (-inf before the first)."""
        return float(self._time[self._n - 1]) if self._n else -math.inf

    def frames_with(self, time: float, data: Any, barrier_blocked: bool = False) -> EpisodeFrames:
        """The frames so far plus one more of the current state of `data` at `time` (e.g. the
        episode's last moment, between two frames), without keeping that frame in the buffers."""
        self.record(time, data, barrier_blocked)
        try:
            return self.frames()
        finally:
            self._n -= 1

    def event(self, time: float, kind: str, text: str = "") -> None:
        """Note an event (kind one of EVENT_KINDS) at `time` seconds of simulated time."""
        _check_kind(kind)
        self.events.append(Event(float(time), kind, text))

    def frames(self) -> EpisodeFrames:
        """The frames recorded so far, as an independent copy (recording may go on)."""
        n = self._n
        return EpisodeFrames(
            time=self._time[:n].copy(),
            body_names=list(self.body_names),
            xpos=self._xpos[:n].copy(),
            xquat=self._xquat[:n].copy(),
            joint_names=list(self.joint_names),
            qpos=self._qpos[:n].copy(),
            qvel=self._qvel[:n].copy(),
            joint_lower=self.joint_lower.copy(),
            joint_upper=self.joint_upper.copy(),
            joint_vel_limit=self.joint_vel_limit.copy(),
            barrier_blocked=self._blocked[:n].copy(),
            events=list(self.events),
            rate=self.rate,
            material_geoms=list(self.material_geoms),
            geom_matid=self._matid[:n].copy() if self.material_geoms else None,
        )


def _finite(v: Any) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def events_from_steps(steps: Iterable[Mapping[str, Any]]) -> list[Event]:
    """The pick, delivery_start, arrival and barrier events implied by an episode JSON's steps.

    For a runner (or the timing-only mode) that does not note events itself. Disturbances are not
    in the step records, so they are not derived. Sorted by time (stable).
    """
    out: list[Event] = []
    for s in steps:
        k = s.get("step")
        if (t := _finite(s.get("t_pick"))) is not None:
            out.append(Event(t, "pick", f"step {k}: human takes cube {k} ({s.get('bolts')} bolts)"))
        if (t := _finite(s.get("t_finish"))) is not None:
            took = _fmt(s.get("measured_duration"))
            out.append(Event(t, "barrier", f"step {k}: light barrier, hand back after {took}"))
        if (t := _finite(s.get("t_robot_start"))) is not None:
            why = "barrier override" if s.get("barrier_triggered") else "scheduled"
            out.append(Event(t, "delivery_start", f"step {k}: delivery of the next cube starts ({why})"))
        if (t := _finite(s.get("t_robot_arrive"))) is not None:
            out.append(Event(t, "arrival", f"step {k}: next cube at the hand-over position"))
    out.sort(key=lambda e: e.time)
    return out


def _fmt(v: Any) -> str:
    f = _finite(v)
    return "?" if f is None else f"{f:.2f} s"
