"""The learning environment as a `gymnasium.Env`: a thin native wrapper of the dm_env one.

Spaces come from the dm_env specs: a `Dict` of float64 `Box`es (shape () or (3,)) and `Discrete(2)`.
`reset(seed=s)` makes the next episode the one `jahir-sim run --seed s` runs (without a seed: the
next of the environment's sequence, `jahir_sim.env.make`); `terminated` is the episode's end, never
`truncated`. `info` has the episode seed, the assembly step and the time (s). There is nothing to
render (no render modes); a `render_mode` other than None is refused.

Registered (on `import jahir_sim.env`) as `jahir_sim/HandoverTiming-v0`; `gymnasium.make` takes the
scenario and settings as keyword arguments, e.g. `gymnasium.make("jahir_sim/HandoverTiming-v0",
scenario="scenarios/nominal.toml", seed=42)`; `gymnasium.make("jahir_sim.env:jahir_sim/HandoverTiming-v0")`
imports the module itself. Not wrapped through Shimmy: `DmControlCompatibilityV0` expects a
dm_control environment with physics (for rendering), which the timing-mode environment has not.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from dm_env import specs
from gymnasium import spaces

from jahir_sim.scenario import Scenario

__all__ = ["PHYSICS_ID", "TIMING_ID", "GymnasiumEnv", "default_scenario", "physics_gymnasium", "register", "space_of"]

TIMING_ID = "jahir_sim/HandoverTiming-v0"
PHYSICS_ID = "jahir_sim/Handover-v0"


def default_scenario() -> Scenario:
    """The scenario of `gymnasium.make(TIMING_ID)` without one: every setting at its default."""
    from jahir_sim.scenario import scenario_from_dict

    return scenario_from_dict({}, source="default scenario", name="default")


def space_of(spec: Any) -> spaces.Space[Any]:
    """A Gymnasium space for a dm_env spec (DiscreteArray, BoundedArray, Array, or a dict of them)."""
    if isinstance(spec, dict):
        return spaces.Dict({name: space_of(s) for name, s in spec.items()})
    if isinstance(spec, specs.DiscreteArray):
        return spaces.Discrete(spec.num_values)
    if isinstance(spec, specs.BoundedArray):
        low = np.broadcast_to(spec.minimum, spec.shape).astype(spec.dtype)
        high = np.broadcast_to(spec.maximum, spec.shape).astype(spec.dtype)
        return spaces.Box(low, high, spec.shape, spec.dtype)
    if isinstance(spec, specs.Array):
        return spaces.Box(-np.inf, np.inf, spec.shape, spec.dtype)
    raise TypeError(f"no Gymnasium space for the spec {spec!r}")


class GymnasiumEnv(gymnasium.Env[dict[str, np.ndarray], int]):
    """A dm_env environment of `jahir_sim.env` as a Gymnasium one (module docstring)."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (gymnasium's class attribute)

    def __init__(self, env: Any, render_mode: str | None = None) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode: this environment has nothing to render (got {render_mode!r}); use None")
        self.env = env
        self.render_mode = render_mode
        self.observation_space = space_of(env.observation_spec())
        self.action_space = space_of(env.action_spec())
        self._keys = tuple(env.observation_spec())

    def _obs(self, observation: dict[str, Any]) -> dict[str, np.ndarray]:
        return {k: np.asarray(observation[k], dtype=np.float64) for k in self._keys}

    def _info(self) -> dict[str, Any]:
        return {"episode_seed": self.env.episode_seed, "step": self.env.step_index, "time": self.env.time}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self.env.next_seed = int(seed)
        ts = self.env.reset()
        return self._obs(ts.observation), self._info()

    def step(self, action: int) -> tuple[dict[str, np.ndarray], SupportsFloat, bool, bool, dict[str, Any]]:
        ts = self.env.step(action)
        return self._obs(ts.observation), float(ts.reward), bool(ts.last()), False, self._info()


def physics_gymnasium(env: Any, render_mode: str | None = None) -> gymnasium.Env[Any, Any]:
    """The physics-mode environment (a `dm_control.rl.control.Environment`) as a `gymnasium.Env`:
    Shimmy's `DmControlCompatibilityV0` (its `reset(seed=s)` reseeds `task.random`, which makes the
    next episode seed s, `jahir_sim.env.physics`); render modes "rgb_array", "depth_array" (dm_control's
    `physics.render`)."""
    from shimmy.dm_control_compatibility import DmControlCompatibilityV0

    return DmControlCompatibilityV0(env, render_mode=render_mode)


def register() -> None:
    """Register `TIMING_ID` and `PHYSICS_ID` with Gymnasium (idempotent)."""
    if TIMING_ID not in gymnasium.registry:
        gymnasium.register(id=TIMING_ID, entry_point="jahir_sim.env:make_gymnasium", kwargs={"mode": "timing"})
    if PHYSICS_ID not in gymnasium.registry:
        gymnasium.register(id=PHYSICS_ID, entry_point="jahir_sim.env:make_gymnasium", kwargs={"mode": "physics"})
