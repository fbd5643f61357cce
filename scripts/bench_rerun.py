"""What recording an episode for Rerun costs.

Default: the real thing. Runs the nominal physics episode (`--scenario`) with and without the
Rerun observer (what `jahir-sim run … --rerun OUT.rrd` adds: the FrameRecorder in the loop and
write_rrd at the end), interleaved, best of --repeat wall times each, after one warm-up run (imports,
the cached motion plan), and prints the ratio (the issue's target: ≤ 1.10).

    .venv/bin/python scripts/bench_rerun.py [--scenario scenarios/nominal.toml]
        [--repeat 2] [--rrd out/episode.rrd]

`--synthetic`: the older isolated measurement, against stepping the same model for the same sim
time. Steps the model for the sim time with a precomputed motion (arm actuators on sinusoids, a mocap
hand; applying it costs ~nothing), without and with a FrameRecorder.record every `decimation`
steps (30 Hz of sim time), measures the time spent inside record(), and times write_rrd of the
frames plus a synthetic 30-step episode JSON. Prints (stepping + record + write_rrd) / stepping;
the issue's target is ≤ 1.10. CPU time of this process (all threads), best of --repeat interleaved
runs: the machine may be shared.

    .venv/bin/python scripts/bench_rerun.py --synthetic [--xml CELL.xml]
        [--seconds 150] [--rate 30] [--rrd out/bench.rrd]

The model: --xml if given, else the JAHIR cell (jahir_sim.cell.builder.build_cell) if this checkout
has it, else a small built-in arm. `--rrd` keeps the written recording (for a look or a screenshot).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from jahir_sim.viz.frames import FrameRecorder
from jahir_sim.viz.rerun_recorder import write_rrd

FALLBACK = """
<mujoco model="bench_arm">
  <compiler angle="radian"/>
  <option timestep="0.002"/>
  <worldbody>
    <light pos="0 0 3"/>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.35 0.35 0.38 1"/>
    <geom name="table" type="box" pos="0.6 0 0.4" size="0.4 0.6 0.02" rgba="0.7 0.6 0.45 1"/>
    <site name="handover" pos="0.6 0 0.8" size="0.02"/>
    <site name="barrier_emitter" pos="0.6 -0.3 0.78"/>
    <site name="barrier_receiver" pos="0.6 0.3 0.78"/>
    <body name="base" pos="0 0 0">
      <geom type="cylinder" size="0.12 0.15" pos="0 0 0.15" rgba="0.9 0.9 0.9 1"/>
      <body name="link1" pos="0 0 0.3">
        <joint name="j1" axis="0 0 1" range="-2.9 2.9" damping="5"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.3" size="0.07" rgba="0.95 0.95 0.95 1"/>
        <body name="link2" pos="0 0 0.3">
          <joint name="j2" axis="0 1 0" range="-1.6 2.3" damping="5"/>
          <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.06" rgba="0.95 0.95 0.95 1"/>
          <body name="link3" pos="0.4 0 0">
            <joint name="j3" axis="0 1 0" range="-2.2 2.8" damping="5"/>
            <geom type="capsule" fromto="0 0 0 0.35 0 0" size="0.05" rgba="0.95 0.95 0.95 1"/>
            <geom type="box" pos="0.38 0 0" size="0.03 0.05 0.03" rgba="0.2 0.2 0.2 1"/>
          </body>
        </body>
      </body>
    </body>
    <body name="hand" mocap="true" pos="0.9 0 0.85">
      <geom type="ellipsoid" size="0.09 0.05 0.03" rgba="0.95 0.75 0.6 1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <position joint="j1" kp="300"/> <position joint="j2" kp="300"/> <position joint="j3" kp="300"/>
  </actuator>
</mujoco>
"""


def load_model(xml: str | None) -> tuple[mujoco.MjModel, str]:
    if xml:
        return mujoco.MjModel.from_xml_path(xml), xml
    try:
        from jahir_sim.cell.builder import build_cell  # type: ignore[import-not-found,unused-ignore]
    except ImportError:
        return mujoco.MjModel.from_xml_string(FALLBACK), "built-in 3-joint arm"
    return build_cell().model, "JAHIR cell (build_cell)"


def synthetic_episode(n_steps: int = 30, seed: int = 1) -> dict[str, Any]:
    """A plausible episode JSON: durations ~ 4 s + 1.2 s/bolt, the paper's Kalman timer, the
    hand-over rule with a 1.5 s delivery and the light-barrier override."""
    from jahir_sim.timing.kalman import KalmanParams, run_filter

    rng = np.random.default_rng(seed)
    bolts = rng.integers(0, 5, n_steps).astype(np.float64)
    true = 4.0 + 1.2 * bolts + rng.normal(0.0, 0.5, n_steps)
    true[20] += 6.0  # a dropped bolt (the paper's Fig. 7)
    params = KalmanParams(x0=np.array([5.0, 1.0]), Q=np.diag([0.05, 0.01]), r=0.4, P0=np.diag([2.0, 0.5]))
    out = run_filter(params, bolts, true)
    deliver, fetch = 1.5, 2.0
    steps = []
    t_pick = 0.0
    for k in range(n_steps):
        t_finish = t_pick + true[k]
        scheduled = t_pick + out.predicted[k] - deliver
        start = max(min(scheduled, t_finish), t_pick + fetch)
        arrive = start + deliver
        steps.append({
            "step": k + 1, "trial": k // 6 + 1, "bolts": int(bolts[k]), "true_duration": float(true[k]),
            "measured_duration": float(true[k]), "predicted": float(out.predicted[k]),
            "sigma": float(out.sigma[k]), "sigma_total": float(out.sigma_total[k]),
            "t_pick": t_pick, "t_finish": t_finish, "t_robot_start": start, "t_robot_arrive": arrive,
            "barrier_triggered": bool(t_finish < scheduled), "human_wait": max(0.0, arrive - t_finish),
            "robot_hold": max(0.0, t_finish - arrive),
        })
        t_pick = max(arrive, t_finish)
    waits = [s["human_wait"] for s in steps]
    return {"scenario": "bench_rerun (synthetic)", "seed": seed, "mode": "physics", "steps": steps,
            "summary": {"human_wait_mean": float(np.mean(waits)), "makespan": steps[-1]["t_finish"]}}


class Motion:
    """The driven motion, precomputed per control tick so that applying it costs ~nothing: arm
    actuators on slow sinusoids about the home pose; the hand (a mocap body, if any) swinging
    between the hand-over site and a point 0.4 m beyond it, back at the hand-over site at each
    t_finish, where the light barrier is blocked for ±0.25 s."""

    def __init__(self, model: mujoco.MjModel, episode: dict[str, Any], n_ticks: int, control_dt: float) -> None:
        t = np.arange(n_ticks) * control_dt
        lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
        center = np.clip(model.key_ctrl[0] if model.nkey else np.zeros(model.nu), lo, hi)
        amp = np.minimum(0.35, 0.4 * (hi - lo))
        phase = np.arange(model.nu) * 0.9
        self.ctrl = center + amp * np.sin(2 * np.pi * t[:, None] / 6.0 + phase)
        finish = np.array([st["t_finish"] for st in episode["steps"]])
        k = np.searchsorted(finish, t)
        t0 = np.where(k > 0, finish[np.maximum(k - 1, 0)], 0.0)
        t1 = np.where(k < len(finish), finish[np.minimum(k, len(finish) - 1)], t0 + 5.0)
        swing = np.sin(np.pi * np.clip((t - t0) / np.maximum(t1 - t0, 1e-6), 0.0, 1.0))
        handover = model.site("handover").pos.copy() if _has_site(model, "handover") else np.zeros(3)
        self.mocap = int(model.body_mocapid[np.flatnonzero(model.body_mocapid >= 0)[0]]) if model.nmocap else -1
        self.hand = handover + swing[:, None] * np.array([0.0, 0.4, 0.0])
        self.blocked = (np.minimum(np.abs(t - t0), np.abs(t1 - t)) < 0.25).tolist()


def _has_site(model: mujoco.MjModel, name: str) -> bool:
    return any(model.site(i).name == name for i in range(model.nsite))


def rollout(model: mujoco.MjModel, motion: Motion, n_steps: int, control_every: int,
            recorder: FrameRecorder | None) -> tuple[float, float]:
    """Process CPU seconds of the loop, and of the record calls within it."""
    data = mujoco.MjData(model)
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    every = recorder.decimation(model.opt.timestep) if recorder is not None else 0
    clock = time.process_time
    in_record = 0.0
    ctrl, hand, blocked, mocap = motion.ctrl, motion.hand, motion.blocked, motion.mocap
    start = clock()
    for i in range(n_steps):
        if i % control_every == 0:
            k = i // control_every
            data.ctrl[:] = ctrl[k]
            if mocap >= 0:
                data.mocap_pos[mocap] = hand[k]
        mujoco.mj_step(model, data)
        if recorder is not None and i % every == 0:
            t0 = clock()
            recorder.record(data.time, data, barrier_blocked=blocked[i // control_every])
            in_record += clock() - t0
    return clock() - start, in_record


def episode_overhead(scenario_path: str, repeat: int, rrd: str | None) -> int:
    """Wall time of the physics episode without and with the Rerun observer; prints the ratio."""
    from jahir_sim.episode.physics import run_physics_episode
    from jahir_sim.scenario import load_scenario
    from jahir_sim.viz.observer import RerunObserver

    scenario = load_scenario(scenario_path)
    seed = scenario.seed
    run_physics_episode(scenario, seed)  # warm-up: imports, the motion plan (cached per process)
    import rerun  # noqa: F401  (imported once per process by --rerun; not part of the episode)

    bare, recorded, writing = np.inf, np.inf, np.inf
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(rrd) if rrd else Path(tmp) / "episode.rrd"
        for _ in range(repeat):
            t0 = time.perf_counter()
            result = run_physics_episode(scenario, seed)
            bare = min(bare, time.perf_counter() - t0)
            obs = RerunObserver(out, scenario)
            original = obs.on_end
            spent: list[float] = []

            def on_end(result: Any, original: Any = original, spent: list[float] = spent) -> None:
                t1 = time.perf_counter()
                original(result)
                spent.append(time.perf_counter() - t1)

            obs.on_end = on_end  # type: ignore[method-assign]
            t0 = time.perf_counter()
            run_physics_episode(scenario, seed, [obs])
            recorded = min(recorded, time.perf_counter() - t0)
            writing = min(writing, spent[0])
        size = out.stat().st_size
        n_frames = len(obs.recorder) if obs.recorder is not None else 0
    print(f"physics episode {scenario_path}: {len(result.steps)} steps, {result.summary['makespan']:.1f} s simulated; "
          f"wall time, best of {repeat} interleaved runs")
    print(f"  without --rerun     {bare:8.3f} s")
    print(f"  with --rerun        {recorded:8.3f} s   ({n_frames} frames at {scenario.physics.record_hz:g} Hz; "
          f"write_rrd {writing:.3f} s of it, {size / 1e6:.1f} MB)")
    print(f"ratio with / without = {recorded / bare:.3f}   (target ≤ 1.10)")
    if rrd:
        print(f"recording kept: {rrd}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="scenarios/nominal.toml", help="the physics episode to measure")
    ap.add_argument("--synthetic", action="store_true", help="the isolated measurement on a driven model instead")
    ap.add_argument("--xml", help="--synthetic: an MJCF file to step instead of the cell")
    ap.add_argument("--seconds", type=float, default=150.0, help="simulated seconds (an episode is ~150 s)")
    ap.add_argument("--rate", type=float, default=30.0, help="recording rate, frames per second of sim time")
    ap.add_argument("--control-dt", type=float, default=0.01, help="control tick of the driver, s")
    ap.add_argument("--rrd", help="keep the written recording here")
    ap.add_argument("--repeat", type=int, default=None,
                    help="interleaved repeats; the best time of each counts (default 2, --synthetic 3)")
    args = ap.parse_args(argv)
    if not args.synthetic:
        return episode_overhead(args.scenario, args.repeat or 2, args.rrd)
    args.repeat = args.repeat or 3

    model, label = load_model(args.xml)
    episode = synthetic_episode()
    n_steps = round(args.seconds / model.opt.timestep)
    control_every = max(1, round(args.control_dt / model.opt.timestep))
    motion = Motion(model, episode, n_steps // control_every + 1, control_every * model.opt.timestep)
    arm = [model.joint(i).name for i in range(model.njnt) if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE]
    arm = [n for n in arm if "finger" not in n][:6]
    # Interleaved repeats, best of each: the machine is shared, so single timings are noisy.
    bare, recorded, in_record = np.inf, np.inf, np.inf
    for _ in range(args.repeat):
        bare = min(bare, rollout(model, motion, n_steps, control_every, None)[0])
        recorder = FrameRecorder(model, joint_names=arm, rate=args.rate)
        loop, inside = rollout(model, motion, n_steps, control_every, recorder)
        recorded, in_record = min(recorded, loop), min(in_record, inside)
    for s in episode["steps"]:
        recorder.event(s["t_pick"], "pick", f"step {s['step']}: human takes cube")
        recorder.event(s["t_robot_start"], "delivery_start", f"step {s['step']}: delivery starts")
        recorder.event(s["t_robot_arrive"], "arrival", f"step {s['step']}: cube at the hand-over position")
        recorder.event(s["t_finish"], "barrier", f"step {s['step']}: light barrier")
    recorder.event(episode["steps"][20]["t_pick"] + 1.0, "disturbance", "step 21: a bolt drops")
    frames = recorder.frames()
    t0 = time.process_time()
    import rerun  # noqa: F401  (a one-off per process, reported apart)

    import_rerun = time.process_time() - t0
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.rrd) if args.rrd else Path(tmp) / "bench.rrd"
        write = np.inf
        for _ in range(args.repeat):
            t0 = time.process_time()
            write_rrd(out, model, frames, episode)
            write = min(write, time.process_time() - t0)
        size = out.stat().st_size
    ratio = (bare + in_record + write) / bare
    print(f"model: {label}: {model.nbody} bodies, {model.ngeom} geoms, timestep {model.opt.timestep} s")
    print(f"sim time {args.seconds:.0f} s = {n_steps} steps; {len(frames)} frames at {args.rate:g} Hz "
          f"of {len(frames.body_names)} bodies, {len(frames.joint_names)} joints")
    print("CPU seconds (process time), best of", args.repeat)
    per_frame = in_record / max(len(frames), 1) * 1e6
    print(f"  stepping (mj_step, controls)   {bare:8.3f} s   ({bare / n_steps * 1e6:.1f} µs/step)")
    print(f"  the same with recording        {recorded:8.3f} s   (A/B difference {recorded - bare:+.3f} s; noisy)")
    print(f"  inside record() calls          {in_record:8.3f} s   ({per_frame:.1f} µs/frame)")
    print(f"  write_rrd                      {write:8.3f} s   ({size / 1e6:.2f} MB; "
          f"import rerun once: {import_rerun:.2f} s)")
    print(f"ratio (stepping + record + write_rrd) / stepping = {ratio:.3f}   (target ≤ 1.10)")
    print(f"  A/B: (stepping with recording + write_rrd) / stepping = {(recorded + write) / bare:.3f}")
    print(f"  the same including the one-off rerun import = {(bare + in_record + write + import_rerun) / bare:.3f}")
    if args.rrd:
        print(f"recording kept: {args.rrd}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
