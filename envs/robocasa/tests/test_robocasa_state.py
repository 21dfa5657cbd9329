"""RoboCasa365's proprioception is the 16-D dataset state its checkpoints were trained on.

Checked without robocasa: the state function and the declared layout (test_robocasa_real.py
checks the env's state against robosuite's own observables in .venv-robocasa).
"""

import math

import numpy as np

from mail_robocasa.env import PROPRIO_LAYOUT_MOBILE, RoboCasaEnv, robocasa365_state


def test_end_effector_is_expressed_in_the_base_frame():
    yaw = math.pi / 2  # base turned 90°: its x axis points along world y
    base_mat = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    base_pos = np.array([1.0, 2.0, 0.0])
    base_quat = np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])  # xyzw
    s = robocasa365_state(base_pos, base_mat, np.array([1.0, 3.0, 0.5]), base_mat,
                          np.array([0.02, -0.02]))
    assert s.shape == (16,)
    np.testing.assert_allclose(s[0:3], base_pos)
    np.testing.assert_allclose(s[3:7], base_quat, atol=1e-12)
    np.testing.assert_allclose(s[7:10], [1.0, 0.0, 0.5], atol=1e-12)   # 1 m ahead of the base
    np.testing.assert_allclose(np.abs(s[10:14]), [0, 0, 0, 1], atol=1e-12)  # same orientation
    np.testing.assert_allclose(s[14:16], [0.02, -0.02])


def test_layout_matches_the_presets():
    from mail_groot.layout import ROBOCASA365 as GROOT
    from mail_openpi.keys import ROBOCASA365

    assert RoboCasaEnv.PROPRIO_DIM == ROBOCASA365["state_dim"] == 16
    assert sorted(ROBOCASA365["state_indices"]) == list(range(16))
    assert [(s.start, s.stop) for s in GROOT.state] == list(PROPRIO_LAYOUT_MOBILE.values())
    covered = sorted(i for lo, hi in PROPRIO_LAYOUT_MOBILE.values() for i in range(lo, hi))
    assert covered == list(range(16))
