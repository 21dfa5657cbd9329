"""Scripted experts for the embedded suite: privileged state in, smooth OSC deltas out.

They exist to make demonstrations for imitation (and to give the proprio-only reference
number); they are never a policy under test. Each task's script is a short phase machine —
move above, descend, grasp, lift, move, release — with proportional control toward the
phase's target, clipped deltas and a gripper held per phase, so the motions are smooth and
the same from scene to scene.

* ``ScriptedExpert`` (registered ``"scripted-expert"``) reads the simulator ground truth
  (``env.privileged()``) at every control step.
* ``BlindExpert`` (``"blind-expert"``) runs the same script, but every object is where it would
  be at the centre of its placement range and the robot's own state comes from
  proprioception only: what a policy that cannot see achieves (DESIGN §"Embedded suite").

Both are ``Policy`` objects and ``mail_sdk.protocols.Privileged``: they need ``bind(env)`` before
``reset``. A chunk of ``h`` actions is planned closed-loop by running the script on the env
itself for ``h`` steps and restoring the exact snapshot afterwards (the env is left
byte-identical); at the next query the script continues from its state after the steps that
were actually executed, so a chunk cut short (interruption onset, query interval < h) is
handled exactly.
"""

from __future__ import annotations

import copy
from typing import Any, Callable

import numpy as np
from pydantic import Field

from mail_sdk.protocols import PolicySpec
from mail_sdk.types import ActionChunk, FrozenModel, Observation

from .geometry import quat_xyzw_to_mat, rot_z, rotvec, yaw

__all__ = ["ScriptedExpert", "BlindExpert", "SCRIPTS", "World"]

POS_SCALE = 0.05   # m of OSC goal offset per unit action (robosuite default_panda.json)
ROT_SCALE = 0.5    # rad per unit action
OPEN, CLOSE = -1.0, 1.0
# The grip site's x axis is the finger-closing axis; R_REF points the gripper straight down
# with the fingers closing along world y (finger angle π/2).
R_REF = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def _wrap(a: float, period: float) -> float:
    """a wrapped into [−period/2, period/2)."""
    return (a + period / 2.0) % period - period / 2.0


class World:
    """What a script reads: the gripper's pose and opening, and the task's objects."""

    def __init__(self, eef_pos, eef_mat, gripper_qpos, base_mat, objects: dict[str, Any]):
        self.eef_pos = np.asarray(eef_pos, dtype=np.float64)
        self.eef_mat = np.asarray(eef_mat, dtype=np.float64)
        self.gripper_qpos = np.asarray(gripper_qpos, dtype=np.float64)
        self.base_mat = np.asarray(base_mat, dtype=np.float64)
        self.objects = objects

    def __getitem__(self, key: str) -> Any:
        return self.objects[key]

    @property
    def finger_angle(self) -> float:
        """World yaw of the finger-closing axis."""
        x = self.eef_mat[:, 0]
        return float(np.arctan2(x[1], x[0]))

    def servo(self, target: np.ndarray, rot: np.ndarray, grip: float, speed: float = 1.0,
              k: float = 2.0) -> np.ndarray:
        """Proportional step toward position ``target`` and orientation ``rot`` (3×3).

        The position command is ``k`` × the error (k = 2: OSC alone leaves a ~1 cm
        steady-state offset), scaled as a whole (straight-line motion) to at most ``speed``;
        the orientation command is the axis-angle of rot·R^T; both are expressed in the
        robot base frame, as OSC_POSE expects.
        """
        dpos = k * (np.asarray(target) - self.eef_pos) / POS_SCALE
        n = float(np.max(np.abs(dpos)))
        if n > speed:
            dpos *= speed / n
        drot = np.clip(rotvec(rot @ self.eef_mat.T) / ROT_SCALE, -1.0, 1.0)
        bt = self.base_mat.T
        return np.concatenate([bt @ dpos, bt @ drot, [grip]])

    def near(self, target: np.ndarray, xy: float, z: float) -> bool:
        d = np.asarray(target) - self.eef_pos
        return bool(np.linalg.norm(d[:2]) < xy and abs(d[2]) < z)

    def aligned(self, rot: np.ndarray, tol: float = 0.08) -> bool:
        """Within ``tol`` rad of orientation ``rot`` (any axis)."""
        return float(np.linalg.norm(rotvec(rot @ self.eef_mat.T))) < tol


def down(finger_angle: float) -> np.ndarray:
    """Gripper pointing straight down, fingers closing along world yaw ``finger_angle``."""
    return rot_z(finger_angle - np.pi / 2.0) @ R_REF


def _grasp_angle(w: World, obj_yaw: float, period: float,
                 clearance: Callable[[float], float] | None = None) -> float:
    """The finger angle that closes across the object's faces, closest to the current one.

    With ``clearance(angle) -> m`` (free space along the finger axis), the candidate with
    the most clearance wins among those equivalent under the object's symmetry.
    """
    best = w.finger_angle + _wrap(obj_yaw - w.finger_angle, period)
    if clearance is None:
        return best
    # A round object (period π) may be grasped at any angle: try eight.
    step = period if period < np.pi else np.pi / 8
    candidates = [best + k * step for k in range(int(round(np.pi / step)))]
    scored = [(round(clearance(a), 3), -abs(_wrap(a - w.finger_angle, np.pi)), a)
              for a in candidates]
    a = max(scored)[2]
    return w.finger_angle + _wrap(a - w.finger_angle, np.pi)


HAND_HALF = 0.11  # m: half the Panda hand's length along the finger axis


def _clear_of(points: list[np.ndarray], centre: np.ndarray) -> Callable[[float], float]:
    """Clearance of the hand at ``centre`` from ``points`` (obstacle centres), by angle."""
    def clearance(angle: float) -> float:
        u = np.array([np.cos(angle), np.sin(angle)])
        free = 1.0
        for p in points:
            d = np.asarray(p[:2]) - centre[:2]
            along, across = abs(float(d @ u)), abs(float(d @ [-u[1], u[0]]))
            # an obstacle is in the way when it lies within the hand's sweep
            free = min(free, across if along < HAND_HALF + 0.03 else 1.0)
        return free
    return clearance


def _clear_of_box(lo: np.ndarray, hi: np.ndarray, centre: np.ndarray) -> Callable[[float], float]:
    """Clearance along the finger axis from the walls of an axis-aligned box (a bin)."""
    def clearance(angle: float) -> float:
        u = np.abs([np.cos(angle), np.sin(angle)])
        room = np.minimum(centre[:2] - lo, hi - centre[:2])  # distance to the walls, per axis
        with np.errstate(divide="ignore"):
            return float(np.min(np.where(u > 1e-6, room / u, np.inf)) - HAND_HALF)
    return clearance


# -- task scripts ------------------------------------------------------------------------------
# A script is ``f(world, memory) -> action``; ``memory`` is a dict it may update (phase,
# counters, latched targets). Scripts must be deterministic functions of their inputs.

Script = Callable[[World, dict], np.ndarray]

HOVER = 0.08         # m above a grasp point before descending
GRASP_STEPS = 10     # gripper closes at 0.2 per step: −1 → +1 in 10
RELEASE_STEPS = 8


def _pick(w: World, mem: dict, obj: str, period: float, grasp_dz: float = 0.0,
          clearance: Callable[[float], float] | None = None,
          across: float | None = None) -> bool:
    """Shared approach → descend → grasp phases; returns True once the object is held.

    The fingers close across the object's faces (its yaw, modulo ``period``), or along the
    world yaw ``across`` where given (a part without a body frame of its own: a handle).
    """
    phase = mem.setdefault("phase", "approach")
    pos = w[f"{obj}_pos"]
    if phase in ("approach", "descend"):
        if "angle" not in mem:
            face = yaw(w[f"{obj}_mat"]) if across is None else across
            mem["angle"] = _grasp_angle(w, face, period, clearance)
        angle = mem["angle"]
    if phase == "approach":
        target = pos + [0.0, 0.0, HOVER]
        mem["action"] = w.servo(target, down(angle), OPEN)
        if w.near(target, 0.012, 0.02) and w.aligned(down(angle)):
            mem["phase"] = "descend"
        return False
    if phase == "descend":
        target = pos + [0.0, 0.0, grasp_dz]
        mem["action"] = w.servo(target, down(angle), OPEN, speed=0.6)
        if w.near(target, 0.008, 0.008):
            mem["phase"], mem["t"] = "grasp", 0
            mem["hold"] = w.eef_pos.tolist()
        return False
    if phase == "grasp":
        mem["action"] = w.servo(np.array(mem["hold"]), down(mem["angle"]), CLOSE, speed=0.3)
        mem["t"] += 1
        if mem["t"] >= GRASP_STEPS:
            mem["phase"] = "held"
        return False
    return True


def lift(w: World, mem: dict) -> np.ndarray:
    if _pick(w, mem, "cube", np.pi / 2):
        target = np.array(mem["hold"]) + [0.0, 0.0, 0.15]
        mem["action"] = w.servo(target, down(mem["angle"]), CLOSE, speed=0.6)
    return mem["action"]


def stack(w: World, mem: dict) -> np.ndarray:
    # Of cube A's two grasps, take the one whose hand does not reach over cube B.
    if not _pick(w, mem, "cube_a", np.pi / 2,
                 clearance=_clear_of([w["cube_b_pos"]], w["cube_a_pos"])):
        return mem["action"]
    phase = mem["phase"]
    b = w["cube_b_pos"]
    # cubeA (half 0.02) resting on cubeB (half 0.025): centres 0.045 apart.
    place = b + [0.0, 0.0, 0.045 + 0.008]
    if phase == "held":
        target = np.array([w.eef_pos[0], w.eef_pos[1], place[2] + 0.06])
        mem["action"] = w.servo(target, down(mem["angle"]), CLOSE, speed=0.6)
        if w.eef_pos[2] > place[2] + 0.04:
            mem["phase"] = "carry"
    elif phase == "carry":
        angle = _grasp_angle(w, yaw(w["cube_b_mat"]), np.pi / 2) if "angle_b" not in mem \
            else mem["angle_b"]
        mem["angle_b"] = angle
        target = place + [0.0, 0.0, 0.05]
        mem["action"] = w.servo(target, down(angle), CLOSE)
        if w.near(target, 0.01, 0.02) and w.aligned(down(angle), 0.1):
            mem["phase"] = "lower"
    elif phase == "lower":
        mem["action"] = w.servo(place, down(mem["angle_b"]), CLOSE, speed=0.4)
        if w.near(place, 0.008, 0.006):
            mem["phase"], mem["t"] = "release", 0
    elif phase == "release":
        mem["action"] = w.servo(place, down(mem["angle_b"]), OPEN, speed=0.3)
        mem["t"] += 1
        if mem["t"] >= RELEASE_STEPS:
            mem["phase"] = "retreat"
    else:
        mem["action"] = w.servo(place + [0.0, 0.0, 0.1], down(mem["angle_b"]), OPEN, speed=0.5)
    return mem["action"]


BIN_HALF = np.array([0.195, 0.245])  # robosuite PickPlace bins: table_full_size / 2


def pick_place(w: World, mem: dict) -> np.ndarray:
    # The can is round: any finger angle closes across it; take the one whose hand stays
    # clear of bin 1's walls.
    bin_xy = w["bin_pos"][:2]
    # Grasp 2 cm above the can's centre so the palm stays clear of its lid.
    if not _pick(w, mem, "can", np.pi, grasp_dz=0.02,
                 clearance=_clear_of_box(bin_xy - BIN_HALF, bin_xy + BIN_HALF, w["can_pos"])):
        return mem["action"]
    phase = mem["phase"]
    # The target quadrant's centre (0.86 m from the robot base) is at the edge of the Panda's
    # reach; place the can in the quadrant's near half instead (still ≥ 4 cm inside it).
    goal = w["target_pos"] + [-0.055, -0.07, 0.0]
    transit_z, release_z = 1.0, goal[2] + 0.09
    if phase == "held":
        target = np.array([w.eef_pos[0], w.eef_pos[1], transit_z])
        mem["action"] = w.servo(target, down(mem["angle"]), CLOSE, speed=0.8)
        if w.eef_pos[2] > transit_z - 0.04:
            mem["phase"] = "carry"
    elif phase == "carry":
        target = np.array([goal[0], goal[1], transit_z])
        mem["action"] = w.servo(target, down(mem["angle"]), CLOSE)
        if w.near(target, 0.02, 0.04):
            mem["phase"] = "lower"
    elif phase == "lower":
        target = np.array([goal[0], goal[1], release_z])
        mem["action"] = w.servo(target, down(mem["angle"]), CLOSE, speed=0.6)
        if w.near(target, 0.02, 0.015):
            mem["phase"], mem["t"] = "release", 0
    elif phase == "release":
        target = np.array([goal[0], goal[1], release_z])
        mem["action"] = w.servo(target, down(mem["angle"]), OPEN, speed=0.3)
        mem["t"] += 1
        if mem["t"] >= RELEASE_STEPS:
            mem["phase"] = "retreat"
    else:
        mem["action"] = w.servo(np.array([goal[0], goal[1], transit_z + 0.05]),
                                down(mem["angle"]), OPEN, speed=0.6)
    return mem["action"]


# Door leaf geometry (robosuite door_lock.xml, in the leaf body's frame): a lever along the
# leaf's x axis, 0.04 m tall, centred 0.10 m in front of the panel (leaf −y).
LEVER = np.array([-0.10, -0.10, -0.025])


def _facing(leaf_mat: np.ndarray) -> np.ndarray:
    """Gripper horizontal, pointing at the panel (leaf +y), fingers closing vertically."""
    z = leaf_mat[:, 1] * np.array([1.0, 1.0, 0.0])
    z /= np.linalg.norm(z)
    x = np.array([0.0, 0.0, -1.0])
    return np.stack([x, np.cross(z, x), z], axis=1)


def door(w: World, mem: dict) -> np.ndarray:
    """Grasp the lever from the front with the fingers above and below it, then pull the
    leaf open along its arc about the hinge."""
    phase = mem.setdefault("phase", "turn")
    leaf_pos, leaf_mat = w["leaf_pos"], w["leaf_mat"]
    anchor, axis = w["hinge_anchor"], w["hinge_axis"]
    rot = _facing(leaf_mat)
    grasp = leaf_pos + leaf_mat @ LEVER
    front = grasp - rot[:, 2] * 0.10  # 10 cm in front of the lever, on the robot's side
    if phase == "turn":
        # Turn the hand first, 20 cm in front of the lever: clear of the leaf, so the sweep
        # of the hand never pushes the door.
        back = grasp - rot[:, 2] * 0.20
        mem["action"] = w.servo(back, rot, OPEN, speed=0.6)
        if w.aligned(rot, 0.15) and w.near(back, 0.04, 0.04):
            mem["phase"] = "approach"
    elif phase == "approach":
        mem["action"] = w.servo(front, rot, OPEN)
        if w.near(front, 0.012, 0.015) and w.aligned(rot, 0.1):
            mem["phase"] = "reach"
    elif phase == "reach":
        mem["action"] = w.servo(grasp, rot, OPEN, speed=0.5)
        if w.near(grasp, 0.008, 0.008):
            mem["phase"], mem["t"] = "grasp", 0
            mem["hold"] = w.eef_pos.tolist()
    elif phase == "grasp":
        mem["action"] = w.servo(np.array(mem["hold"]), rot, CLOSE, speed=0.3)
        mem["t"] += 1
        if mem["t"] >= GRASP_STEPS:
            mem["phase"] = "pull"
    elif np.linalg.norm(w.eef_pos - grasp) > 0.04:
        # The lever slipped out of the fingers: open, back off and grasp it again.
        mem["phase"] = "approach"
        mem["action"] = w.servo(front, rot, OPEN, speed=0.5)
    else:
        # The next target is the gripper's position rotated a little further about the
        # hinge axis (opening is +q about the axis); the hand turns with the leaf.
        d_theta = 0.1
        r = w.eef_pos - anchor
        k = axis / np.linalg.norm(axis)
        c, s = np.cos(d_theta), np.sin(d_theta)
        target = anchor + r * c + np.cross(k, r) * s + k * np.dot(k, r) * (1 - c)
        mem["action"] = w.servo(target, rot_z(d_theta) @ rot, CLOSE, speed=0.5)
    return mem["action"]


NUT_Z = 0.02   # m: the nut's centre above the table when it rests around the peg's base


def nut_assembly(w: World, mem: dict) -> np.ndarray:
    """Grasp the nut by its handle, carry it above the peg with its hole turned square to the
    peg, lower it over the peg, release and back off (robosuite's success needs the hand
    > 4 cm from the nut)."""
    handle, centre = w["handle_pos"], w["nut_pos"]
    # The handle is a bar sticking out of the ring: close the fingers across it.
    radial = handle[:2] - centre[:2]
    if not _pick(w, mem, "handle", np.pi,
                 across=float(np.arctan2(radial[1], radial[0])) + np.pi / 2.0):
        return mem["action"]
    phase = mem["phase"]
    peg = w["peg_pos"]
    transit_z = peg[2] + 0.20   # the peg stands 0.1 m above the table (its body at 0.85 m)
    square = _wrap(yaw(w["peg_mat"]) - yaw(w["nut_mat"]), np.pi / 2.0)  # nut's yaw error
    if "rot" not in mem:
        # Latched once: of the turns within the wrist's comfortable range (±0.55π) that square
        # the nut to the peg, the one that leaves the handle (the hand) most on the robot's
        # side of the peg — the far side is out of reach.
        reach = centre - w.eef_pos
        turns = [a for k in (-2, -1, 0, 1) if abs(a := square + k * np.pi / 2.0) <= 0.55 * np.pi]
        turn = max(turns, key=lambda a: (rot_z(a) @ reach)[0])
        mem["rot"] = (rot_z(turn) @ down(mem["angle"])).tolist()
    rot = np.array(mem["rot"])
    # Closed loop on the nut itself (it may slip in the fingers): move the hand by the nut's
    # offset from the peg's axis.
    over = w.eef_pos[:2] + (peg[:2] - centre[:2])
    place_z = w.eef_pos[2] + (peg[2] - 0.03 + NUT_Z - centre[2])   # nut centre at table + 2 cm
    if phase == "held":   # lift straight up, clear of the peg
        target = np.array([w.eef_pos[0], w.eef_pos[1], transit_z])
        mem["action"] = w.servo(target, down(mem["angle"]), CLOSE, speed=0.6)
        if w.eef_pos[2] > transit_z - 0.03:
            mem["phase"] = "carry"
    elif phase == "carry":
        mem["action"] = w.servo(np.array([*over, transit_z]), rot, CLOSE)
        if np.linalg.norm(peg[:2] - centre[:2]) < 0.004 and w.aligned(rot, 0.05):
            mem["phase"] = "lower"
    elif phase == "lower":
        # Square the nut itself to the peg (it may have turned in the fingers).
        rot = rot_z(square) @ w.eef_mat
        # Down in short steps, so the servo's scaling never starves the xy correction.
        z = max(place_z, w.eef_pos[2] - 0.01)
        mem["action"] = w.servo(np.array([*over, z]), rot, CLOSE, speed=0.5)
        if abs(w.eef_pos[2] - place_z) < 0.006:
            mem["phase"], mem["t"] = "release", 0
            mem["hold"], mem["rot"] = w.eef_pos.tolist(), w.eef_mat.tolist()
    elif phase == "release":   # open where the nut was set down, then straight up
        mem["action"] = w.servo(np.array(mem["hold"]), rot, OPEN, speed=0.2)
        mem["t"] += 1
        if mem["t"] >= RELEASE_STEPS:
            mem["phase"] = "retreat"
    else:
        mem["action"] = w.servo(np.array(mem["hold"]) + [0.0, 0.0, 0.1], rot, OPEN, speed=0.6)
    return mem["action"]


SCRIPTS: dict[str, Script] = {"lift": lift, "stack": stack, "pick_place": pick_place,
                              "door": door, "nut_assembly": nut_assembly}


# -- the Policy ------------------------------------------------------------------------------

class ScriptedExpert:
    """The scripted expert of each embedded task, as a privileged ``Policy``.

    Needs ``bind(env)`` (a ``RobosuiteEnv``) before ``reset``. It reads no camera
    (``spec.cameras`` is empty), so a harness renders nothing for it.
    """

    blind = False

    class Config(FrozenModel):
        chunk: int = Field(16, ge=1, description="actions per chunk (spec.horizon), planned "
                           "closed-loop on the env and restored")

    def __init__(self, config: "ScriptedExpert.Config | None" = None, **kwargs: Any):
        self.config = config or self.Config(**kwargs)
        self.spec = PolicySpec(cameras=(), action_dim=7, horizon=self.config.chunk,
                               proprio_dim=9)
        self.env = None
        self._script: Script | None = None
        self._mem: dict = {}
        self._plan_step: int | None = None
        self._plan_mems: list[dict] = []
        self._objects: dict | None = None

    def bind(self, env) -> None:
        """Attach the env whose ground truth the script reads."""
        task = getattr(env, "task", None)
        name = getattr(task, "expert", None)
        if not hasattr(env, "privileged") or name is None:
            raise TypeError(f"{type(self).__name__} needs an env with privileged() and a task "
                            f"that names its expert script (got {type(env).__name__})")
        if name not in SCRIPTS:
            raise KeyError(f"task {task.name!r} names expert {name!r}; scripts: "
                           f"{', '.join(SCRIPTS)}")
        self.env, self._script = env, SCRIPTS[name]

    def reset(self, seed: int, instruction: str) -> None:
        if self.env is None:
            raise RuntimeError(f"{type(self).__name__}.reset: call bind(env) first (a "
                               "privileged policy reads the simulator)")
        self._mem, self._plan_step, self._plan_mems, self._objects = {}, None, [], None

    # World construction: the blind expert overrides the objects.
    def _world(self) -> World:
        p = self.env.privileged()
        return World(p["eef_pos"], p["eef_mat"], p["gripper_qpos"], p["base_mat"], p)

    def _control(self) -> np.ndarray:
        a = self._script(self._world(), self._mem)
        return np.clip(np.asarray(a, dtype=np.float64), -1.0, 1.0)

    def act(self, observation: Observation) -> ActionChunk:
        env = self.env
        if env is None:
            raise RuntimeError(f"{type(self).__name__}.act: call bind(env) first")
        step = env.steps
        if self._plan_step is not None and self._plan_mems:
            k = step - self._plan_step
            if not 0 <= k < len(self._plan_mems):
                raise RuntimeError(f"{type(self).__name__}: the env moved {k} steps since the "
                                   f"last query; a chunk covers {len(self._plan_mems) - 1}")
            self._mem = copy.deepcopy(self._plan_mems[k])
        h = self.spec.horizon
        actions, mems = [], [copy.deepcopy(self._mem)]
        start = env.snapshot() if h > 1 else None
        for j in range(h):
            a = self._control()
            actions.append(a)
            if j < h - 1:
                env.step(a)
            mems.append(copy.deepcopy(self._mem))
        if start is not None:
            env.restore(start)
        # mems[k] is the script state after executing k actions of this chunk.
        self._plan_step, self._plan_mems = step, mems
        return ActionChunk(actions=np.stack(actions),
                           metadata={"phase": mems[0].get("phase", "approach")})


class BlindExpert(ScriptedExpert):
    """The same scripts with no object knowledge: every object sits at the centre of its
    placement range (its true height kept), the gripper state comes from proprioception."""

    blind = True

    def _nominal_objects(self) -> dict:
        p = self.env.privileged()
        task = self.env.task
        out = dict(p)
        for key, item in task.privileged.items():
            placed = item.placed or item.body
            pl = p["placements"].get(placed)
            if pl is None:
                continue  # not randomised (e.g. a fixed target): known without vision
            # Rigid map taking the placed body's true pose to its nominal pose.
            rot = pl["nominal_mat"] @ pl["mat"].T

            def move(x):
                return rot @ (np.asarray(x) - pl["pos"]) + pl["nominal_pos"]

            if item.kind == "body":
                out[f"{key}_pos"] = move(p[f"{key}_pos"])
                out[f"{key}_mat"] = rot @ p[f"{key}_mat"]
            elif item.kind == "site":
                out[f"{key}_pos"] = move(p[f"{key}_pos"])
            else:
                out[f"{key}_anchor"] = move(p[f"{key}_anchor"])
                out[f"{key}_axis"] = rot @ p[f"{key}_axis"]
        return out

    def _world(self) -> World:
        if self._objects is None:
            # Fixed for the episode, computed from the scene's initial (settled) state.
            self._objects = self._nominal_objects()
        prop = self.env.proprio()
        lay = self.env.spec.proprio_layout
        eef_pos = prop[slice(*lay["eef_pos"])]
        eef_mat = quat_xyzw_to_mat(prop[slice(*lay["eef_quat"])])
        return World(eef_pos, eef_mat, prop[slice(*lay["gripper_qpos"])],
                     self._objects["base_mat"], self._objects)
