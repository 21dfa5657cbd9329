"""One control step of physics without robosuite's per-substep Python overhead.

robosuite runs its whole control stack at each of the ``n`` physics substeps of a control
step (25 at 20 Hz): ``RobotEnv._pre_action`` → ``Robot.control`` → the composite controller
→ every part controller. Most of that work gives the same result at every substep of one
control step: the action-dimension checks (the composite controller's ``action_limits``,
rebuilt three times per substep), the controller's base pose (fixed for a fixed-base robot,
read twice per substep), the goal in world coordinates, name → id lookups, the actuators'
ctrl ranges, and fresh Jacobian and mass-matrix buffers.

:class:`LeanSubsteps` keeps robosuite's own code at the first substep of every control step
(it sets the goal and pushes the robot's per-step buffers) and, at the others, runs the OSC
arm controller's update and control law with those invariants computed once — the same
float operations in the same order, through robosuite's own compiled helpers
(``opspace_matrices``, ``orientation_error``, ``nullspace_torques``), leaving the same
controller attributes (snapshots and digests include them) — and every other part
controller (the gripper) through its own ``run_controller``. States are bit-identical to
robosuite 1.5.2's ``env.step`` (``tests/test_physics.py`` compares whole episodes of every
embedded task). :func:`lean_substeps` builds it only for the configuration it reproduces and
says why not otherwise (a mobile base, another controller or robosuite version): the env
then runs robosuite's control at every substep. ``RobosuiteEnv.physics`` says which:
``"lean"`` or ``"stock (<why>)"``; ``MAIL_LEAN_PHYSICS=0`` makes it stock everywhere (to rule
the lean step out, or to time it: benchmarks/bench_demo.py).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

__all__ = ["LeanSubsteps", "lean_substeps"]

ROBOSUITE_VERSION = "1.5.2"  # the version whose OSC update and control law this reproduces


def lean_substeps(rs: Any) -> "LeanSubsteps | str":
    """A :class:`LeanSubsteps` for robosuite env ``rs``, or why its substeps cannot be lean."""
    import robosuite

    if os.environ.get("MAIL_LEAN_PHYSICS", "1") == "0":  # to rule it out, or time it
        return "MAIL_LEAN_PHYSICS=0"
    if robosuite.__version__ != ROBOSUITE_VERSION:  # before importing 1.5.2's module layout
        return f"robosuite {robosuite.__version__} (the lean substeps reproduce {ROBOSUITE_VERSION})"
    from robosuite.controllers.composite.composite_controller import CompositeController
    from robosuite.controllers.parts.arm.osc import OperationalSpaceController
    from robosuite.environments.robot_env import RobotEnv
    from robosuite.robots.fixed_base_robot import FixedBaseRobot

    if not rs.lite_physics:
        return "lite_physics is off"
    if type(rs)._pre_action is not RobotEnv._pre_action:
        return f"{type(rs).__name__} overrides _pre_action"
    if len(rs.robots) != 1:
        return f"{len(rs.robots)} robots"
    robot = rs.robots[0]
    if not isinstance(robot, FixedBaseRobot) or type(robot).control is not FixedBaseRobot.control:
        return f"robot {type(robot).__name__} is not a plain fixed-base robot"
    cc = robot.composite_controller
    for method in ("run_controller", "update_state"):
        if getattr(type(cc), method) is not getattr(CompositeController, method):
            return f"composite controller {type(cc).__name__} overrides {method}"
    if not all(robot._enabled_parts.get(p, False) for p in cc.part_controllers):
        return "not every part controller is enabled"
    arms = [p for p, c in cc.part_controllers.items() if p in cc.arms]
    for part in arms:
        c = cc.part_controllers[part]
        if type(c) is not OperationalSpaceController:
            return f"arm controller {type(c).__name__} is not OSC"
        if c.interpolator_pos is not None or c.interpolator_ori is not None:
            return "the OSC controller interpolates its goal"
        if c.input_ref_frame != "base" or not isinstance(c.ref_name, str) or not c.lite_physics:
            return "the OSC controller is not in the base frame with one reference site"
    return LeanSubsteps(rs, arms)


class LeanSubsteps:
    """Substeps 2…n of a control step for a fixed-base robot with OSC arms (module docstring).

    Call :meth:`begin` after robosuite's own control at the first substep, then
    :meth:`control` between ``mj_step1`` and ``mj_step2`` of every later substep.
    """

    def __init__(self, rs: Any, arms: list[str]):
        self._rs, self._arms = rs, arms
        self._setup()

    def _setup(self) -> None:
        """Handles into the current sim and controllers (robosuite rebuilds its controllers
        at every ``reset`` and its sim at a hard reset)."""
        import mujoco

        rs = self._rs
        robot = rs.robots[0]
        self._sim, self._cc = rs.sim, robot.composite_controller
        m, d = rs.sim.model._model, rs.sim.data._data
        self._m, self._d = m, d
        # Views into mjData stay valid for its lifetime: fetch them once, not per substep.
        self._qpos, self._qvel, self._qM, self._bias, self._ctrl = \
            d.qpos, d.qvel, d.qM, d.qfrc_bias, d.ctrl
        self._site_xpos, self._site_xmat = d.site_xpos, d.site_xmat
        self._mass = np.ndarray(shape=(m.nv, m.nv), dtype=np.float64, order="C")
        self._full_m, self._jac_site = mujoco.mj_fullM, mujoco.mj_jacSite
        idx = robot._ref_actuators_indexes_dict
        ctrlrange = rs.sim.model.actuator_ctrlrange
        from robosuite.controllers.parts.gripper.simple_grip import SimpleGripController

        self._parts = []  # (controller, its OSC constants or None, ctrl slot and range)
        self._held = set()  # grippers whose command is fixed for the whole control step
        for part, c in self._cc.part_controllers.items():
            if type(c) is SimpleGripController and c.interpolator is None:
                self._held.add(id(c))
            osc = None
            if part in self._arms:
                osc = (rs.sim.model.site_name2id(c.ref_name),
                       rs.sim.model.site_name2id(f"{c.naming_prefix}{c.part_name}_center"),
                       np.asarray(c.qpos_index), np.asarray(c.qvel_index),
                       np.zeros((3, m.nv)), np.zeros((3, m.nv)))
            self._parts.append((c, osc, idx[part], ctrlrange[idx[part], 0],
                                ctrlrange[idx[part], 1]))
        self._goals: dict[int, tuple] = {}

    def begin(self) -> None:
        """What stays fixed for the rest of the control step: the goal in world coordinates
        (the base does not move; the goal and gains change only at a policy step)."""
        if self._sim is not self._rs.sim or \
                self._cc is not self._rs.robots[0].composite_controller:
            self._setup()
        self._goals = {id(c): (c.origin_pos + np.dot(c.origin_ori, c.goal_pos),
                               np.dot(c.origin_ori, c.goal_ori),
                               c.kp[0:3], c.kp[3:6], c.kd[0:3], c.kd[3:6])
                       for c, osc, *_ in self._parts if osc is not None}

    def control(self, last: bool) -> None:
        """Set ``ctrl`` for this substep exactly as ``Robot.control(policy_step=False)``;
        ``last``: the control step's last substep."""
        ctrl = self._ctrl
        for c, osc, idx, low, high in self._parts:
            if osc is None:
                if not last and id(c) in self._held:
                    # A simple gripper's command is a function of its goal alone: ctrl holds
                    # it since the policy step; running it at the last substep leaves the
                    # controller's attributes (joint_pos, vels) as robosuite leaves them.
                    continue
                out = c.run_controller()
            else:
                out = c.torques = self._osc(c, *osc, *self._goals[id(c)])
            ctrl[idx] = np.clip(out, low, high)

    def _osc(self, c, ref, base, qpos_i, qvel_i, jacp, jacr, goal_pos, goal_ori, kp_pos,
             kp_ori, kd_pos, kd_ori) -> np.ndarray:
        """robosuite 1.5.2's ``OperationalSpaceController.update`` + ``run_controller``
        (base frame, no interpolator, lite physics), its invariants hoisted."""
        from robosuite.utils.control_utils import (nullspace_torques, opspace_matrices,
                                                   orientation_error)

        m, d, qvel = self._m, self._d, self._qvel
        if c.new_update:  # update(): kinematics and dynamics at this substep
            self._jac_site(m, d, jacp, jacr, ref)
            c.ref_pos[:] = self._site_xpos[ref]
            c.ref_ori_mat[:, :] = self._site_xmat[ref].reshape([3, 3])
            c.ref_pos_vel[:] = np.dot(jacp, qvel)
            c.ref_ori_vel[:] = np.dot(jacr, qvel)
            c.J_pos[:, :] = jacp[:, qvel_i]
            c.J_ori[:, :] = jacr[:, qvel_i]
            c.J_full[:3], c.J_full[3:] = c.J_pos, c.J_ori
            c.joint_pos = self._qpos[qpos_i]
            c.joint_vel = qvel[qvel_i]
            self._full_m(m, self._mass, self._qM)
            c.mass_matrix = self._mass[qvel_i, :][:, qvel_i]
            c.new_update = False
        ori_error = orientation_error(goal_ori, c.ref_ori_mat)
        position_error = goal_pos - c.ref_pos
        self._jac_site(m, d, jacp, jacr, base)  # the base's velocity (zero unless it moves)
        desired_force = np.multiply(position_error, kp_pos) + \
            np.multiply(-(c.ref_pos_vel - np.dot(jacp, qvel)), kd_pos)
        desired_torque = np.multiply(ori_error, kp_ori) + \
            np.multiply(-(c.ref_ori_vel - np.dot(jacr, qvel)), kd_ori)
        lambda_full, lambda_pos, lambda_ori, nullspace = opspace_matrices(
            c.mass_matrix, c.J_full, c.J_pos, c.J_ori)
        if c.uncoupling:
            wrench = np.concatenate([np.dot(lambda_pos, desired_force),
                                     np.dot(lambda_ori, desired_torque)])
        else:
            wrench = np.dot(lambda_full, np.concatenate([desired_force, desired_torque]))
        torques = np.dot(c.J_full.T, wrench) + self._bias[qvel_i]
        torques += nullspace_torques(c.mass_matrix, nullspace, c.initial_joint, c.joint_pos,
                                     c.joint_vel)
        c.new_update = True
        return torques
