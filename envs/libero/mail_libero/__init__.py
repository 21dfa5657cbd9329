"""mail-libero: the LIBERO suites (robosuite 1.4, their own environment ``.venv-libero``).

Modules:
    suite: the suites as data (``data/<suite>.yaml``, generated from LIBERO's benchmark by
        ``envs/libero/scripts/make_suite_files.py``).
    env: ``LiberoEnv``, mail-robosuite's env on LIBERO's BDDL problems and robosuite 1.4.
    expert: a privileged scripted expert for LIBERO pick-and-place tasks.
    plugin: the entry point.
"""

import mail_robosuite  # noqa: F401 — sets MUJOCO_GL before anything imports MuJoCo
