"""Compose the JAHIR cell from the assets in `assets/` and a `CellConfig`, with `mujoco.MjSpec`.

Parts loaded from MJCF files and attached with name scoping (`MjSpec.attach`):
    assets/rv6sl/rv6sl.xml    the arm, prefix `robot/`, on a frame at `robot_base_xy` facing the human
    assets/gripper/gripper.xml  at the arm's flange site, prefix `gripper/`
    assets/hand/hand.xml      the human's mocap hand, prefix `hand/` (its body renamed to `hand`)
Parts generated here because their shape is a function of the config: table, slide (chute) with its
escapement and retractable end stop, bolt tray with bolts, tower base, cubes with their hole patterns,
light barrier, sites.

The contract names (see docs/cell-and-motion.md, "The cell") are bare where the issue names them: sites
`robot_base`, `flange`, `handover`, `barrier_emitter`, `barrier_receiver`, `slide_pick`,
`tower_base`, bodies `cube_<n>` and `hand`; joints keep their prefix (`robot/j1` … `robot/j6`).

Collision bits (contype / conaffinity), chosen so only pairs that can physically touch are checked:
    static cell parts (floor, table, chute, tray, tower base,
        the light barrier's posts and housings, the escapement)    1 / 0   (stop and pin: 0 / 0 while down)
    cubes                                                          2 / 3   (cube–static, cube–cube)
    gripper pads and palm                                          4 / 3   (cubes and the static parts)
    arm links, other gripper parts                                 0 / 3   (the static parts and the cubes;
                                                                            the robot's base is excluded
                                                                            from the table)
    hand, bolts, beam, decoration                                  0 / 0   (never)
Decoration on a part that collides sits on a massless child body of its own (a cube's bolt holes:
`cube_<n>_holes`; the tray's bolts: `bolt_tray_bolts`): MuJoCo's broad phase bounds every geom of a
body that collides, at every physics step, asleep or not (325 geoms for 86 that collide, before).
The robot's contacts with the static parts are reported at every physics step by contact sensors
(`sensors.SceneryContacts`); its planned motions keep ≥ 5 mm from them (tests/test_cell_collisions.py).
Every robot geom collides with every cube too, and with nothing else; a contact sensor sees all the
robot's contacts (`robot_any_contact`) and a few (`robot_cube_contact_<j>`) those with the cubes that
are the robot's to touch (the ones on the chute, in the gripper or in the hand it hands over to),
so the episode counts the robot's contacts with every other cube at every physics step as the
difference (`sensors.CubeContacts`; one sensor per cube, scanning MuJoCo's contact list each, cost
~10 % of a step of the six-tower cell).
The light barrier (`jahir_sim.cell.sensors.LightBarrier`) sees every geom but its own housings and posts;
the hand's visible geoms are in group 1 (`sensors.HAND_GROUP`), the only members of that group.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from jahir_sim.cell.config import CellConfig
from jahir_sim.cell.handles import GRIPPER_OPEN, CellHandles

__all__ = ["ASSETS", "Cell", "build_cell", "build_spec", "hole_layout", "load_part"]



def _assets_folder() -> Path:
    """The MJCF assets: the package `jahir_sim.assets` (the repository's assets/ folder, mapped in
    pyproject.toml; a wheel carries it), or assets/ beside the package in a checkout used without
    installing (PYTHONPATH only)."""
    try:
        return Path(str(resources.files("jahir_sim.assets")))
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[2] / "assets"


ASSETS = _assets_folder()

#: Half the height of the chute's guide rails: from the floor's underside (4 mm) to 8 mm above its top.
RAIL_HALF_HEIGHT = 0.006
#: The chute's escapement (`_escapement`): a pin behind the pick nest holds the queue this far (m) up the
#: chute from where it would rest against the front cube, so the cube the gripper lifts touches nothing
#: but the end stop; a side clamp holds the queue's second cube while the pin lets the first into the
#: nest. ESCAPEMENT_GAP = the pin's thickness plus its clearance to the front cube.
ESCAPEMENT_PIN = (0.004, 0.012, 0.025)  # thickness (along the chute), half width, height above the floor
ESCAPEMENT_CLEARANCE = 0.0035  # from the front cube resting on the stop to the pin
ESCAPEMENT_GAP = ESCAPEMENT_CLEARANCE + ESCAPEMENT_PIN[0]
#: How far the pin and the end stop drop (below the chute floor, through its slots) and the clamp's
#: jaws travel across.
ESCAPEMENT_PIN_DROP = 0.03
STOP_DROP = 0.05
ESCAPEMENT_CLAMP_TRAVEL = 0.0045

# Collision bits (the table in the module docstring). The gripper's pads and palm (contype 4) are
# set in assets/gripper/gripper.xml.
STATIC_BIT = 1  # the static cell parts; every arm and gripper geom has it in conaffinity
CUBE_BIT = 2
_STATIC = (STATIC_BIT, 0)  # (contype, conaffinity)
_CUBE = (CUBE_BIT, STATIC_BIT | CUBE_BIT)
_NONE = (0, 0)

# Geom and site groups (what a viewer shows or hides; the hand's geoms are `sensors.HAND_GROUP`, 1).
_SOLID_GROUP = 0  # geoms that collide
_DECOR_GROUP = 2  # geoms that never collide: bolts, beam, decoration
_SITE_GROUP = 4
#: The chute's end stop and the escapement's pin as they collide (switched off while they are down,
#: `_escapement`), hidden: their kinematic copies show where they are.
SWITCHED_GROUP = 3
#: The gripper pads' contact time constant (assets/gripper/gripper.xml: solref 4 ms, critically damped).
PAD_TIMECONST = 0.004
#: The largest damping rate times the timestep the pads' contacts get (`pad_solref`).
PAD_DAMPING_STEP = 1.25

_BOX = mujoco.mjtGeom.mjGEOM_BOX
_CYL = mujoco.mjtGeom.mjGEOM_CYLINDER
_CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE
_PLANE = mujoco.mjtGeom.mjGEOM_PLANE

FloatArray = NDArray[np.float64]


def load_part(relpath: str) -> mujoco.MjSpec:
    """Load an asset MJCF (path relative to `assets/`) as a spec to attach."""
    path = ASSETS / relpath
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: cell asset not found; jahir_sim reads its MJCF assets from the package jahir_sim.assets "
            "(the repository's assets/ folder): reinstall jahir-sim (`pip install .` from a checkout)"
        )
    return mujoco.MjSpec.from_file(str(path))


def _quat_axis(axis: tuple[float, float, float], angle: float) -> list[float]:
    s = math.sin(angle / 2)
    return [math.cos(angle / 2), axis[0] * s, axis[1] * s, axis[2] * s]


def _look_at(eye: list[float], target: list[float]) -> list[float]:
    """Camera `xyaxes` looking from eye to target with the image's up towards +z."""
    forward = np.asarray(target) - np.asarray(eye)
    forward /= np.linalg.norm(forward)
    x = np.cross(forward, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, forward)
    return [*x.tolist(), *y.tolist()]


def _rot_y(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def hole_layout(count: int, size: float) -> list[tuple[float, float]]:
    """Hole centres (x, y) on a cube face for `count` holes: dice patterns on a 3×3 grid."""
    g = 0.27 * size
    patterns: dict[int, list[tuple[int, int]]] = {
        0: [],
        1: [(0, 0)],
        2: [(-1, -1), (1, 1)],
        3: [(-1, -1), (0, 0), (1, 1)],
        4: [(-1, -1), (-1, 1), (1, -1), (1, 1)],
        5: [(-1, -1), (-1, 1), (0, 0), (1, -1), (1, 1)],
        6: [(-1, -1), (-1, 0), (-1, 1), (1, -1), (1, 0), (1, 1)],
    }
    if count not in patterns:
        raise ValueError(f"hole count must be 0..6 (got {count})")
    return [(i * g, j * g) for i, j in patterns[count]]


def _geom(
    body: mujoco.MjsBody,
    name: str,
    gtype: mujoco.mjtGeom,
    size: list[float],
    material: str,
    bits: tuple[int, int] = _NONE,
    *,
    pos: list[float] | FloatArray | None = None,
    quat: list[float] | None = None,
    fromto: list[float] | FloatArray | None = None,
    friction: float | None = None,
    group: int | None = None,
) -> mujoco.MjsGeom:
    g = body.add_geom(name=name, type=gtype, size=list(size) + [0.0] * (3 - len(size)), material=material)
    g.contype, g.conaffinity = bits
    g.group = group if group is not None else (_SOLID_GROUP if bits != _NONE else _DECOR_GROUP)
    if bits == _NONE:
        g.density = 0.0
    if pos is not None:
        g.pos = list(pos)
    if quat is not None:
        g.quat = quat
    if fromto is not None:
        g.fromto = list(fromto)
    if friction is not None:
        g.friction = [friction, 0.005, 0.0001]
    return g


def _materials(spec: mujoco.MjSpec) -> None:
    sky = spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX)
    sky.builtin = mujoco.mjtBuiltin.mjBUILTIN_GRADIENT
    sky.rgb1, sky.rgb2, sky.width, sky.height = [0.78, 0.84, 0.9], [0.35, 0.4, 0.48], 256, 1536
    floor = spec.add_texture(name="floor_tex", type=mujoco.mjtTexture.mjTEXTURE_2D)
    floor.builtin = mujoco.mjtBuiltin.mjBUILTIN_CHECKER
    floor.rgb1, floor.rgb2, floor.width, floor.height = [0.46, 0.47, 0.49], [0.44, 0.45, 0.47], 300, 300
    floor.mark = mujoco.mjtMark.mjMARK_EDGE
    floor.markrgb = [0.4, 0.41, 0.43]
    mat = spec.add_material(name="floor", texrepeat=[8, 8], reflectance=0.05)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_tex"
    palette = {
        "table_top": [0.80, 0.78, 0.74, 1], "table_frame": [0.25, 0.27, 0.3, 1],
        "mat_human": [0.36, 0.5, 0.62, 1], "plate_robot": [0.55, 0.57, 0.6, 1],
        "chute": [0.75, 0.77, 0.8, 1], "chute_rail": [0.95, 0.6, 0.1, 1],
        "tray": [0.2, 0.45, 0.3, 1], "bolt": [0.82, 0.82, 0.86, 1], "tower_base": [0.3, 0.3, 0.32, 1],
        "hole": [0.12, 0.08, 0.05, 1], "barrier_housing": [0.95, 0.8, 0.1, 1], "barrier_post": [0.2, 0.2, 0.22, 1],
        "beam": [1.0, 0.1, 0.1, 0.7], "human_shirt": [0.2, 0.3, 0.5, 1], "human_trousers": [0.15, 0.15, 0.18, 1],
        "human_skin": [0.87, 0.69, 0.56, 1],
    }
    for name, rgba in palette.items():
        spec.add_material(name=name, rgba=rgba, specular=0.3)
    woods = ([0.86, 0.68, 0.45, 1], [0.8, 0.6, 0.38, 1], [0.9, 0.74, 0.52, 1])
    for i, rgba in enumerate(woods):
        spec.add_material(name=f"wood_{i}", rgba=rgba, specular=0.15)


def _table(spec: mujoco.MjSpec, cfg: CellConfig) -> None:
    h = cfg.table_height
    table = spec.worldbody.add_body(name="table")
    x0, x1, hy = -0.55, 0.78, 0.6
    cx, hx = (x0 + x1) / 2, (x1 - x0) / 2
    _geom(table, "table_top", _BOX, [hx, hy, 0.02], "table_top", _STATIC, pos=[cx, 0, h - 0.02], friction=0.5)
    for i, (lx, ly) in enumerate([(x0 + 0.05, -hy + 0.05), (x0 + 0.05, hy - 0.05), (x1 - 0.05, -hy + 0.05),
                                  (x1 - 0.05, hy - 0.05)]):
        _geom(table, f"table_leg_{i}", _BOX, [0.025, 0.025, (h - 0.04) / 2], "table_frame",
              pos=[lx, ly, (h - 0.04) / 2])
    _geom(table, "table_apron", _BOX, [hx - 0.03, hy - 0.03, 0.03], "table_frame", pos=[cx, 0, h - 0.07])
    # Human side: a blue work mat; robot side: a steel mounting plate under the arm.
    _geom(table, "human_mat", _BOX, [0.27, 0.45, 0.0006], "mat_human", pos=[-0.26, 0.05, h + 0.0006])
    # The human, sitting at the table's front edge (decoration only; the hand is its own mocap body).
    human = spec.worldbody.add_body(name="human", pos=[x0 - 0.32, -0.05, 0.0])
    seat = h - 0.29
    _geom(human, "chair_seat", _BOX, [0.2, 0.2, 0.02], "table_frame", pos=[0, 0, seat])
    _geom(human, "chair_post", _CYL, [0.025, seat / 2], "table_frame", pos=[0, 0, seat / 2])
    _geom(human, "chair_foot", _CYL, [0.25, 0.01], "table_frame", pos=[0, 0, 0.01])
    _geom(human, "torso", _CAPSULE, [0.14], "human_shirt", fromto=[-0.02, 0, seat + 0.2, 0.02, 0, seat + 0.52])
    _geom(human, "shoulders", _CAPSULE, [0.07], "human_shirt",
          fromto=[0.03, -0.19, seat + 0.58, 0.03, 0.19, seat + 0.58])
    _geom(human, "head", mujoco.mjtGeom.mjGEOM_SPHERE, [0.1], "human_skin", pos=[0.06, 0, seat + 0.79])
    # the left arm rests on the table beyond the bolt tray, out of the right hand's way
    _geom(human, "left_upper_arm", _CAPSULE, [0.045], "human_shirt",
          fromto=[0.04, 0.2, seat + 0.56, 0.07, 0.38, seat + 0.33])
    _geom(human, "left_forearm", _CAPSULE, [0.04], "human_shirt",
          fromto=[0.07, 0.38, seat + 0.33, 0.26, 0.64, h + 0.045])
    _geom(human, "thighs", _CAPSULE, [0.08], "human_trousers", fromto=[0, 0, seat + 0.1, 0.38, 0, seat + 0.12])
    _geom(human, "shins", _CAPSULE, [0.06], "human_trousers", fromto=[0.4, 0, seat + 0.1, 0.42, 0, 0.06])
    rx, ry = cfg.robot_base_xy
    _geom(table, "robot_plate", _BOX, [0.2, 0.2, 0.0015], "plate_robot", pos=[rx, ry, h + 0.0015])


def _slide(spec: mujoco.MjSpec, cfg: CellConfig) -> tuple[FloatArray, FloatArray]:
    """Chute rising from its lower end (end stop at `slide_pick_xy`) towards +x; returns frame (origin, R)."""
    h, s, length = cfg.table_height, cfg.cube_size, cfg.slide_length
    alpha = math.radians(cfg.slide_angle_deg)
    origin = np.array([cfg.slide_pick_xy[0], cfg.slide_pick_xy[1], h + cfg.slide_height + 0.02])
    rot = _rot_y(-alpha)
    slide = spec.worldbody.add_body(name="slide", pos=origin.tolist(), quat=_quat_axis((0, 1, 0), -alpha))
    w_in = s / 2 + 0.004
    fr = 0.2  # lacquered chute; the cube's 0.3 wins (MuJoCo uses the max), see config.SLIDE_FRICTION
    _geom(slide, "chute_floor", _BOX, [length / 2 + 0.004, w_in + 0.006, 0.004], "chute", _STATIC,
          pos=[length / 2 - 0.004, 0, -0.004], friction=fr)
    for side, name in ((1, "left"), (-1, "right")):
        # 8 mm high guide rails: the gripper's jaws close on the cube above them (episode.plan.GRIP_DEPTH)
        _geom(slide, f"chute_rail_{name}", _BOX, [length / 2, 0.003, RAIL_HALF_HEIGHT], "chute_rail", _STATIC,
              pos=[length / 2, side * (w_in + 0.003), RAIL_HALF_HEIGHT - 0.004], friction=fr)
    # Legs: vertical posts from the table to the chute's underside (decoration, no collision).
    for i, u in enumerate((0.03, length - 0.03)):
        top = origin + rot @ np.array([u, 0, -0.008])
        _geom(spec.worldbody, f"chute_leg_{i}", _BOX, [0.012, 0.02, (top[2] - h) / 2], "table_frame",
              pos=[top[0], top[1], (top[2] + h) / 2])
    return origin, rot


def _escapement(spec: mujoco.MjSpec, cfg: CellConfig, origin: FloatArray) -> None:
    """The chute's escapement, as a part feeder has one, which the episode drives
    (`cell.escapement.Escapement`). The pin `escapement_pin` rises through a slot in the chute floor
    behind the pick nest: the queue rests against it, ESCAPEMENT_GAP up the chute from the front cube,
    so the gripper lifts that cube without the queue pushing on it. `escapement_clamp_left|right`, two
    jaws above the rails, centre and hold the queue's second cube while the pin drops to let the first
    slide into the nest. The end stop `chute_stop` is retractable: it drops through the floor's end
    once the gripper holds the cube (the lift then drags nothing along it) and is back up before the
    next cube slides down. All collide with the cubes and the robot (static bits), not with the chute
    they pass through.

    The pin and the stop are static geoms of the chute whose collision the episode switches off while
    they are down (a body a cube rests against keeps that cube awake if it is a mocap body, and a resting
    queue that never sleeps doubled the episode's physics time); kinematic (mocap) bodies of the same
    names show where they are. The jaws, which touch a cube only while they clamp it, are mocap bodies."""
    s, alpha = cfg.cube_size, math.radians(cfg.slide_angle_deg)
    quat = _quat_axis((0, 1, 0), -alpha)
    rot = _rot_y(-alpha)
    w_in = s / 2 + 0.004
    slide = spec.body("slide")
    t, half_w, height = ESCAPEMENT_PIN
    x_pin = s + ESCAPEMENT_CLEARANCE + t / 2
    for name, x, size, z in (("chute_stop", -0.004, [0.004, w_in + 0.006, 0.022], 0.018),
                             ("escapement_pin", x_pin, [t / 2, half_w, (height + 0.004) / 2], (height - 0.004) / 2)):
        _geom(slide, name, _BOX, size, "chute_rail", _STATIC, pos=[x, 0, z], friction=0.2, group=SWITCHED_GROUP)
        shown = spec.worldbody.add_body(name=name, mocap=True, pos=(origin + rot @ np.array([x, 0.0, z])).tolist(),
                                        quat=quat)
        _geom(shown, f"{name}_shown", _BOX, size, "chute_rail")
    # the clamp's two jaws at the queue's second cube (resting against the pin), open: flush with the
    # rails' inner faces, above the rails; closing by ESCAPEMENT_CLAMP_TRAVEL each (the cube's 4 mm of
    # play on either side plus 0.5 mm of squeeze) they centre the cube on the chute and hold it
    x_clamp = s / 2 + 0.0005 + 2 * cfg.slide_pitch + ESCAPEMENT_GAP
    for side, name in ((1, "left"), (-1, "right")):
        clamp = spec.worldbody.add_body(name=f"escapement_clamp_{name}", mocap=True,
                                        pos=(origin + rot @ np.array([x_clamp, side * w_in, 0.0])).tolist(), quat=quat)
        pad = _geom(clamp, f"escapement_clamp_{name}_pad", _BOX, [0.015, 0.003, 0.01], "chute_rail", _STATIC,
                    pos=[0, side * 0.003, 2 * RAIL_HALF_HEIGHT + 0.012], friction=0.3)
        pad.solref = [max(0.004, 2 * cfg.timestep), 1.0]
        pad.solimp = [0.95, 0.99, 0.001, 0.5, 2.0]
        _geom(clamp, f"escapement_clamp_{name}_body", _BOX, [0.012, 0.012, 0.008], "table_frame",
              pos=[0, side * 0.018, 2 * RAIL_HALF_HEIGHT + 0.012])


def _cube(spec: mujoco.MjSpec, cfg: CellConfig, n: int, pos: FloatArray, quat: list[float]) -> None:
    s, c = cfg.cube_size, cfg.cubes[n]
    body = spec.worldbody.add_body(name=f"cube_{n}", pos=pos.tolist(), quat=quat)
    body.add_freejoint(name=f"cube_{n}_free")
    g = _geom(body, f"cube_{n}_box", _BOX, [s / 2] * 3, f"wood_{n % 3}", _CUBE, friction=0.3, group=_SOLID_GROUP)
    g.mass = cfg.cube_mass
    # stiff wood-on-wood contacts: a 6-cube tower compresses < 0.2 mm per layer (default solref sinks ~0.7 mm)
    g.solref = [max(0.004, 2 * cfg.timestep), 1.0]
    g.solimp = [0.95, 0.99, 0.001, 0.5, 2.0]
    # the holes are drawn by geoms of a massless child body: MuJoCo's broad phase bounds every geom of
    # a body that collides, at every physics step, so decoration on the cube's own body costs time
    holes = body.add_body(name=f"cube_{n}_holes")
    for face, count in ((1, c.top_holes), (-1, c.bottom_holes)):
        tag = "top" if face > 0 else "bottom"
        for k, (hx, hy) in enumerate(hole_layout(count, s)):
            _geom(holes, f"cube_{n}_{tag}_hole_{k}", _CYL, [0.0042, 0.0008], "hole",
                  pos=[hx, hy, face * (s / 2 - 0.0007)])
    body.add_site(name=f"cube_{n}_center", size=[0.004, 0, 0], group=_SITE_GROUP)


def _tray(spec: mujoco.MjSpec, cfg: CellConfig, bolts: int) -> None:
    h = cfg.table_height
    tx, ty = cfg.tray_xy
    tray = spec.worldbody.add_body(name="bolt_tray", pos=[tx, ty, h])
    hx, hy, wall = 0.075, 0.065, 0.004
    _geom(tray, "tray_floor", _BOX, [hx, hy, 0.003], "tray", _STATIC, pos=[0, 0, 0.003])
    for name, pos, size in (
        ("tray_wall_front", [-hx + wall, 0, 0.015], [wall, hy, 0.015]),
        ("tray_wall_back", [hx - wall, 0, 0.015], [wall, hy, 0.015]),
        ("tray_wall_left", [0, hy - wall, 0.015], [hx, wall, 0.015]),
        ("tray_wall_right", [0, -hy + wall, 0.015], [hx, wall, 0.015]),
    ):
        _geom(tray, name, _BOX, size, "tray", _STATIC, pos=pos)
    # Bolts lie in the tray in rows (decoration: 8 mm × 30 mm dowels, no collision), on a body of their
    # own: the broad phase bounds every geom of a body that collides (the tray's), at every physics step.
    cols, rows = 3, 9
    loose = tray.add_body(name="bolt_tray_bolts")
    for k in range(min(bolts, cols * rows)):
        i, j = divmod(k, rows)
        x = -0.04 + 0.04 * i
        y = -0.048 + 0.012 * j
        _geom(loose, f"bolt_{k}", _CYL, [0.004, 0.015], "bolt", pos=[x, y, 0.0105],
              quat=_quat_axis((0, 1, 0), math.pi / 2))


def _barrier(spec: mujoco.MjSpec, cfg: CellConfig, handover: FloatArray) -> None:
    h = cfg.table_height
    yaw = math.radians(cfg.barrier_yaw_deg)
    u = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    centre = handover + np.array([cfg.barrier_shift_xy[0], cfg.barrier_shift_xy[1], cfg.barrier_height_offset])
    ends = {"barrier_emitter": centre - u * cfg.barrier_span / 2, "barrier_receiver": centre + u * cfg.barrier_span / 2}
    body = spec.worldbody.add_body(name="light_barrier")
    for name, p in ends.items():
        # the site's z axis points along the beam, towards the other end (the rangefinders look along it)
        z = u if name == "barrier_emitter" else -u
        quat = np.empty(4)
        mujoco.mju_quatZ2Vec(quat, z)
        body.add_site(name=name, pos=p.tolist(), quat=quat.tolist(), size=[0.006, 0, 0], group=_SITE_GROUP)
        _geom(body, f"{name}_post", _CYL, [0.008, (p[2] - h) / 2], "barrier_post", pos=[p[0], p[1], (p[2] + h) / 2])
        _geom(body, f"{name}_foot", _CYL, [0.03, 0.004], "barrier_post", pos=[p[0], p[1], h + 0.004])
        back = p - u * 0.012 * (1 if name == "barrier_emitter" else -1)
        _geom(body, f"{name}_housing", _BOX, [0.014, 0.014, 0.03], "barrier_housing", pos=back.tolist(),
              quat=_quat_axis((0, 0, 1), yaw))
    _geom(body, "barrier_beam", _CAPSULE, [0.0018], "beam",
          fromto=np.concatenate([ends["barrier_emitter"], ends["barrier_receiver"]]))
    # the beam as MuJoCo sees it at every physics step, from both ends, with a control tick's physics
    # steps of history (jahir_sim.cell.sensors.LightBarrier); the barrier's own body is invisible to them
    for sensor, site in (("barrier_beam", "barrier_emitter"), ("barrier_beam_back", "barrier_receiver")):
        spec.add_sensor(name=sensor, type=mujoco.mjtSensor.mjSENS_RANGEFINDER, objtype=mujoco.mjtObj.mjOBJ_SITE,
                        objname=site, nsample=cfg.sensor_history, intprm=[1, 0, 0])  # data: the distance only


def pad_solref(timestep: float) -> list[float]:
    """The gripper pads' contact solref at a physics timestep: gripper.xml's 4 ms critically damped
    contact (stiffness 1/tc², damping 2/tc) while tc ≥ 2·timestep. Beyond, MuJoCo's refsafe would make
    it a 2·timestep contact with 2.5× less damping at 5 ms, and the damping is what holds the carried
    cube (`scripts/grasp_drift.py`), so past the clamp the contact is given in MuJoCo's direct form
    (−stiffness, −damping), which refsafe leaves alone: the stiffness refsafe would give, 1/(2·timestep)²,
    and the damping 2/tc capped at PAD_DAMPING_STEP/timestep (it acts explicitly: b·timestep < 2; more
    than 1.25 raised the simulated jerk or dropped cubes at 5 ms). The measurements:
    docs/benchmarks.md, "The grasp at 5 ms"."""
    if PAD_TIMECONST >= 2 * timestep:
        return [PAD_TIMECONST, 1.0]
    return [-1.0 / (2 * timestep) ** 2, -min(2.0 / PAD_TIMECONST, PAD_DAMPING_STEP / timestep)]


def build_spec(config: CellConfig | None = None) -> mujoco.MjSpec:
    """The cell as an (uncompiled) spec, with keyframe `home`. See `build_cell` for the compiled form."""
    cfg = config or CellConfig()
    spec = _cell_spec(cfg)
    model = spec.compile()  # the home pose is solved on the compiled cell
    spec.add_key(name="home", **_home_key(model, cfg))
    return spec


def _cell_spec(cfg: CellConfig) -> mujoco.MjSpec:
    """The cell's spec without keyframes."""
    h, s = cfg.table_height, cfg.cube_size
    spec = mujoco.MjSpec()
    spec.modelname = "jahir_cell"
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    spec.option.timestep = cfg.timestep
    # implicitfast: the servos' large kv (damping) is integrated implicitly, so 2 ms steps stay stable
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # elliptic cones with impratio 10: stiffer, more accurate friction for the gripper's friction grasp
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    if cfg.sleep:
        spec.option.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    spec.visual.global_.offwidth = 1600
    spec.visual.global_.offheight = 1200
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    spec.visual.quality.shadowsize = 4096
    spec.stat.center = [0.0, 0.0, h]
    spec.stat.extent = 1.2
    _materials(spec)

    world = spec.worldbody
    _geom(world, "floor", _PLANE, [0, 0, 0.05], "floor", _STATIC, friction=0.8)
    world.add_light(name="key_light", pos=[-0.6, -1.0, 2.6], dir=[0.3, 0.45, -1.0], castshadow=True,
                    diffuse=[0.55, 0.55, 0.55])
    world.add_light(name="fill_light", pos=[1.2, 1.0, 2.4], dir=[-0.5, -0.4, -1.0], castshadow=False,
                    diffuse=[0.3, 0.3, 0.3])
    eye = [-0.55, -1.55, h + 0.95]
    world.add_camera(name="overview", pos=eye, xyaxes=_look_at(eye, [-0.05, 0.0, h + 0.18]))
    world.add_camera(name="human_view", pos=[-0.95, 0.0, h + 0.6], xyaxes=_look_at([-0.95, 0.0, h + 0.6],
                                                                                [0.1, 0.0, h + 0.05]))

    _table(spec, cfg)

    # Arm, facing the human (its base x axis along world -x), and the gripper on its flange.
    arm = load_part("rv6sl/rv6sl.xml")
    for key in list(arm.keys):
        arm.delete(key)
    rx, ry = cfg.robot_base_xy
    mount = world.add_frame(name="robot_mount", pos=[rx, ry, h], quat=[0.0, 0.0, 0.0, 1.0])
    spec.attach(arm, prefix="robot/", frame=mount)
    gripper = load_part("gripper/gripper.xml")
    spec.attach(gripper, prefix="gripper/", site=spec.site("robot/flange"))
    for side in ("left", "right"):
        spec.geom(f"gripper/finger_{side}_pad").solref = pad_solref(cfg.timestep)
    spec.site("robot/flange").name = "flange"
    spec.site("robot/robot_base").name = "robot_base"

    origin, rot = _slide(spec, cfg)
    _escapement(spec, cfg, origin)
    slide_quat = _quat_axis((0, 1, 0), -math.radians(cfg.slide_angle_deg))
    pick = origin + rot @ np.array([s / 2 + 0.0005, 0, s / 2])
    world.add_site(name="slide_pick", pos=pick.tolist(), quat=slide_quat, size=[0.006, 0, 0], group=_SITE_GROUP)

    tx, ty = cfg.tower_xy
    tower = world.add_body(name="tower_stand", pos=[tx, ty, h])
    _geom(tower, "tower_plate", _BOX, [0.04, 0.04, 0.004], "tower_base", _STATIC, pos=[0, 0, 0.004], friction=0.6)
    world.add_site(name="tower_base", pos=[tx, ty, h + 0.008], size=[0.006, 0, 0], group=_SITE_GROUP)

    handover = np.array([cfg.handover[0], cfg.handover[1], h + cfg.handover[2]])
    world.add_site(name="handover", pos=handover.tolist(), size=[0.01, 0, 0], group=_SITE_GROUP)
    _barrier(spec, cfg, handover)
    _tray(spec, cfg, sum(c.top_holes for c in cfg.cubes))

    for n in range(len(cfg.cubes)):
        if n < cfg.tower_cubes:
            p = np.array([tx, ty, h + 0.008 + s / 2 + n * (s + 0.0002) + 0.0001])
            _cube(spec, cfg, n, p, [1, 0, 0, 0])
        else:
            k = n - cfg.tower_cubes
            p = origin + rot @ np.array([s / 2 + 0.0005 + k * cfg.slide_pitch + (k > 0) * ESCAPEMENT_GAP, 0,
                                         s / 2 + 0.0003])
            _cube(spec, cfg, n, p, slide_quat)

    hand = load_part("hand/hand.xml")
    hx, hy, hz = cfg.hand_rest
    hand_frame = world.add_frame(name="hand_rest", pos=[hx, hy, h + hz])
    spec.attach(hand, prefix="hand/", frame=hand_frame)
    spec.body("hand/hand").name = "hand"

    for n in range(len(cfg.cubes)):
        # relpose is rewritten from the live poses when the grasp is switched on (CellHandles.hand_grasp).
        spec.add_equality(name=f"hand_grasp_{n}", type=mujoco.mjtEq.mjEQ_WELD, name1="hand", name2=f"cube_{n}",
                          objtype=mujoco.mjtObj.mjOBJ_BODY, active=0, solref=[0.01, 1.0],
                          data=[0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0])
    _robot_collides_with_scenery(spec, cfg.sensor_history)
    return spec


#: The static bodies the robot could reach (the table with its plate, the chute, the tower's stand,
#: the light barrier's posts and housings, the bolt tray, the floor): the robot collides with them,
#: and one contact sensor per body reports its contacts with the robot at every physics step.
SCENERY_BODIES = ("world", "table", "slide", "tower_stand", "light_barrier", "bolt_tray", "escapement_clamp_left",
                  "escapement_clamp_right")
#: Contacts each of the robot's contact sensors keeps per physics step (its deepest, by distance).
CONTACT_SLOTS = 16
#: Contact sensors that follow the cubes that are the robot's to touch at a time (the chute's queue,
#: the cube in the gripper, the one the hand takes from it): `sensors.CubeContacts` points them.
ROBOT_CUBE_SENSORS = 8


def _robot_collides_with_scenery(spec: mujoco.MjSpec, samples: int) -> None:
    """Every arm and gripper geom collides with the static scenery (contype 1) and the cubes (contype 2),
    except the robot's base with the table it stands on. Contact sensors (found, distances of the
    CONTACT_SLOTS deepest contacts, with `sensor_history` physics steps of history) see every such
    contact: `robot_contact_<body>` the robot's with each scenery body (`sensors.SceneryContacts`),
    `robot_any_contact` the robot's with anything, `robot_cube_contact_<j>` the robot's with one cube
    each, pointed at run time at the cubes that are the robot's to touch; the robot's contacts with
    the other cubes are the difference (`sensors.CubeContacts`)."""
    for g in spec.geoms:
        if g.name.startswith(("robot/", "gripper/")):
            g.conaffinity |= STATIC_BIT | CUBE_BIT  # the pads and palm (contype 4) had the cubes already
        elif g.name.startswith(("barrier_emitter", "barrier_receiver")):  # posts, feet, housings: solid
            g.contype, g.conaffinity = _STATIC
    spec.add_exclude(bodyname1="robot/base", bodyname2="table")
    spec.add_exclude(bodyname1="robot/base", bodyname2="world")
    found_dist = [9, 1, CONTACT_SLOTS]  # found + dist, the deepest first
    for body in SCENERY_BODIES:
        spec.add_sensor(name=f"robot_contact_{body}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                        objtype=mujoco.mjtObj.mjOBJ_XBODY, objname="robot/base", reftype=mujoco.mjtObj.mjOBJ_BODY,
                        refname=body, intprm=found_dist, nsample=samples)
    spec.add_sensor(name="robot_any_contact", type=mujoco.mjtSensor.mjSENS_CONTACT,
                    objtype=mujoco.mjtObj.mjOBJ_XBODY, objname="robot/base", intprm=found_dist, nsample=samples)
    cubes = [g.name.removesuffix("_box") for g in spec.geoms if g.name.startswith("cube_") and g.name.endswith("_box")]
    for j, cube in enumerate(cubes[:ROBOT_CUBE_SENSORS]):  # the cube each looks at is set at run time
        spec.add_sensor(name=f"robot_cube_contact_{j}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                        objtype=mujoco.mjtObj.mjOBJ_XBODY, objname="robot/base",
                        reftype=mujoco.mjtObj.mjOBJ_BODY, refname=cube, intprm=found_dist, nsample=samples)


def _home_key(model: mujoco.MjModel, cfg: CellConfig) -> dict[str, list[float]]:
    """Keyframe `home` of the compiled cell: arm in a ready pose above the table (gripper down, open),
    hand at rest; the fields of `MjSpec.add_key`."""
    handles = CellHandles.from_model(model)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    q = _home_joint_angles(model, data, handles, cfg)
    qpos = model.qpos0.copy()
    qpos[handles.arm_qpos_adr] = q
    qpos[handles.finger_qpos_adr] = GRIPPER_OPEN
    ctrl = np.zeros(model.nu)
    ctrl[handles.gripper_actuator_id] = GRIPPER_OPEN
    act = np.zeros(model.na)
    act[handles.arm_act_adr] = q  # the arm's servo set-points (their rates, ctrl, are 0)
    return {"qpos": qpos.tolist(), "ctrl": ctrl.tolist(), "act": act.tolist(),
            "mpos": data.mocap_pos.ravel().tolist(), "mquat": data.mocap_quat.ravel().tolist()}


def _home_joint_angles(model: mujoco.MjModel, data: mujoco.MjData, handles: CellHandles, cfg: CellConfig) -> FloatArray:
    """Ready pose: TCP 25 cm above the table, between the slide's pick end and the hand-over point."""
    target = np.eye(4)
    target[:3, :3] = np.diag([1.0, -1.0, -1.0])  # tool pointing down, fingers closing along world y
    target[:3, 3] = [0.02, -0.12, cfg.table_height + 0.25]
    return handles.ik_tcp(model, data, target, q0=np.array([0.0, 0.5, 1.0, 0.0, 1.5, 0.0]))


@dataclass(frozen=True)
class Cell:
    """A built cell: the config it came from, the spec (for `to_xml`), the compiled model, its handles."""

    config: CellConfig
    spec: mujoco.MjSpec
    model: mujoco.MjModel
    handles: CellHandles

    def to_xml(self) -> str:
        """Self-contained MJCF of the compiled cell (no external files; opens in any MuJoCo viewer)."""
        return self.spec.to_xml()

    def make_data(self, key: str = "home") -> mujoco.MjData:
        """Fresh MjData reset to keyframe `key`, with kinematics computed."""
        data = mujoco.MjData(self.model)
        key_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, key)
        if key_id < 0:
            raise KeyError(f"keyframe {key!r} not in the cell; available: home")
        mujoco.mj_resetDataKeyframe(self.model, data, key_id)
        mujoco.mj_forward(self.model, data)
        return data


def build_cell(config: CellConfig | None = None) -> Cell:
    """Build and compile the cell for `config` (default: `CellConfig()`)."""
    cfg = config or CellConfig()
    spec = _cell_spec(cfg)
    # compiled once: keyframe `home` is a placeholder (qpos0) in the compile, then gets the pose solved
    # on the compiled model, in the model and in the spec (the same values `build_spec` compiles in)
    key = spec.add_key(name="home")
    model = spec.compile()
    for name, values in _home_key(model, cfg).items():
        getattr(model, f"key_{name}")[0] = values
        setattr(key, name, values)
    return Cell(config=cfg, spec=spec, model=model, handles=CellHandles.from_model(model))

