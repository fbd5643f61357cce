"""Grasp drift in a physics episode: the carried cube's pose in the TCP frame while the gripper holds it.

For every pick of a (one-tower by default) nominal episode: the physics steps at which both pads touch
the cube, nothing else does, and the hand's weld on it is off ("carried"); the drift is the largest
distance of the cube's centre, in the TCP frame, from where it was at the first carried step (and the
largest rotation, in degrees). Options change the pad contact or the solver at the first physics step
(the pads touch nothing before the first pick), to compare settings without editing the model.

    PYTHONPATH=. python scripts/grasp_drift.py --set physics.timestep=0.005 --set 'motion.type="minjerk"'
    PYTHONPATH=. python scripts/grasp_drift.py --pad-solimp 0.99 0.99 0.001 --noslip 2
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from jahir_sim.episode import physics as ph
from jahir_sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="nominal")
    ap.add_argument("--set", action="append", default=[], help="scenario override, e.g. physics.timestep=0.005")
    ap.add_argument("--towers", type=int, default=1)
    ap.add_argument("--pad-solimp", type=float, nargs="+", default=None, help="pad solimp (3 or 5 numbers)")
    ap.add_argument("--pad-solref", type=float, nargs=2, default=None, help="pad solref (positive or direct)")
    ap.add_argument("--pad-margin", type=float, nargs=2, default=None, help="pad margin and gap (m)")
    ap.add_argument("--pad-condim", type=int, default=None)
    ap.add_argument("--grip-kp", type=float, default=None, help="gripper servo kp (N/m)")
    ap.add_argument("--noslip", type=int, default=None, help="noslip_iterations")
    ap.add_argument("--primalnoslip", action="store_true", help="enable the primalnoslip flag")
    ap.add_argument("--impratio", type=float, default=None)
    ap.add_argument("--norefsafe", action="store_true", help="disable refsafe (solref[0] may go below 2 dt)")
    args = ap.parse_args()

    s = load_scenario(ROOT / "scenarios" / f"{args.scenario}.toml", [f"task.towers={args.towers}", *args.set])
    ids: dict[str, Any] = {}
    carried: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}  # (cube·100 + pick) -> poses in the TCP frame
    pick_no: dict[int, int] = {}
    state: dict[str, set[int]] = {"prev": set()}

    def setup(m: mujoco.MjModel) -> None:
        geom = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g): g for g in range(m.ngeom)}
        pads = [geom["gripper/finger_left_pad"], geom["gripper/finger_right_pad"]]
        ids["pads"] = set(pads)
        ids["cube_geoms"] = {g: int(n.split("_")[1]) for n, g in geom.items() if n and n.startswith("cube_")
                             and n.endswith("_box")}
        ids["tcp"] = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "gripper/tcp")
        ids["cube_body"] = {n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"cube_{n}")
                            for n in ids["cube_geoms"].values()}
        ids["weld"] = {n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"hand_grasp_{n}")
                       for n in ids["cube_geoms"].values()}
        for p in pads:
            if args.pad_solimp is not None:
                imp = list(args.pad_solimp) + [0.5, 2.0][len(args.pad_solimp) - 3:]
                m.geom_solimp[p] = imp
            if args.pad_solref is not None:
                m.geom_solref[p] = args.pad_solref
            if args.pad_margin is not None:
                m.geom_margin[p], m.geom_gap[p] = args.pad_margin
            if args.pad_condim is not None:
                m.geom_condim[p] = args.pad_condim
        if args.grip_kp is not None:
            a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "gripper/fingers")
            m.actuator_gainprm[a, 0] = args.grip_kp
            m.actuator_biasprm[a, 1] = -args.grip_kp
        if args.noslip is not None:
            m.opt.noslip_iterations = args.noslip
        if args.primalnoslip:
            m.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_PRIMALNOSLIP)
        if args.impratio is not None:
            m.opt.impratio = args.impratio
        if args.norefsafe:
            m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_REFSAFE)

    def step(m: mujoco.MjModel, d: mujoco.MjData, n: int) -> None:
        if not ids:
            setup(m)
        pads, cg = ids["pads"], ids["cube_geoms"]
        for _ in range(n):
            mujoco.mj_step(m, d)
            touching: dict[int, set[int]] = {}
            for c in d.contact[: d.ncon]:
                for a, b in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                    if a in cg:
                        touching.setdefault(cg[a], set()).add(int(b))
            now: set[int] = set()
            for cube, others in touching.items():
                if others == pads and not d.eq_active[ids["weld"][cube]]:
                    now.add(cube)
                    if cube not in state["prev"]:
                        pick_no[cube] = pick_no.get(cube, 0) + 1
                        carried[cube * 100 + pick_no[cube]] = []
                    t = ids["tcp"]
                    r = d.site_xmat[t].reshape(3, 3)
                    b = ids["cube_body"][cube]
                    p = r.T @ (d.xpos[b] - d.site_xpos[t])
                    q = r.T @ d.xmat[b].reshape(3, 3)
                    carried[cube * 100 + pick_no[cube]].append((p, q))
            state["prev"] = now

    ph._mj_step = step  # type: ignore[assignment]
    t0 = time.perf_counter()
    try:
        result = ph.run_physics_episode(s, s.seed)
    except RuntimeError as e:  # e.g. the cube dropped: the human never takes it
        result = None
        print(f"episode failed: {e}")
    wall = time.perf_counter() - t0
    drifts: list[float] = []
    rots: list[float] = []
    for seq in carried.values():
        if len(seq) < 50:  # a touch, not a carry
            continue
        p0, q0 = seq[0]
        drifts.append(max(float(np.linalg.norm(p - p0)) for p, _ in seq))
        rots.append(max(math.degrees(math.acos(min(1.0, (float(np.trace(q0.T @ q)) - 1) / 2))) for _, q in seq))
    print(f"timestep {s.physics.timestep} s, motion {s.motion.type}, {args.towers} tower(s), wall {wall:.1f} s")
    print(f"  carries: {len(drifts)}; drift (mm): " + " ".join(f"{1e3 * x:.3f}" for x in drifts)
          + f"; max {1e3 * max(drifts, default=math.nan):.3f}")
    print("  rotation (deg): " + " ".join(f"{x:.3f}" for x in rots) + f"; max {max(rots, default=math.nan):.3f}")
    if result is not None:
        keys = ("limit_ratio_velocity", "limit_ratio_acceleration", "limit_ratio_jerk", "tracking_error_max",
                "mujoco_warnings", "robot_hand_contacts")
        print("  " + ", ".join(f"{k} {result.summary.get(k)}" for k in keys))


if __name__ == "__main__":
    main()
