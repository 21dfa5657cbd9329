# The embedded suite's long tasks: robosuite's own Panda tasks whose healthy completion leaves,
# after a 30 % onset, more than the flow route's 64-step minimum tenancy and more than the
# world model's 8-block generation cap (Table 5) to run — so every MINT mechanism acts.
#
# Same recipe as embedded.yaml (CPU rendering, no downloads, widened placements, frozen scenes
# shipped); the reference policy's shipped checkpoints and the tiny world model are trained on
# these tasks' demonstrations too (`mail record-demos --suite embedded-long`).
# Editing anything here changes the suite's hash: rebuild with `mail scenes build embedded-long`.
name: embedded-long
backend: robosuite
description: long robosuite Panda tasks (nut assembly), two third-person cameras and the wrist camera
robot: Panda
control_hz: 20
image_size: 128
n_bench: 25
n_train: 100
settle_steps: 10
construction_seed: 0
shipped: true
requires: {robosuite: "1.5.2", mujoco: "3.3.7"}
categories: [assembly]
tasks:
  - name: NutAssemblySquare
    env: NutAssemblySquare
    # Scripted expert on the 100 training scenes: 100/100; its 57 noise-free episodes of
    # `mail record-demos --suite embedded-long` complete in 122 / 138 / 156 steps (min /
    # median / max); T_max = 300 ≥ 1.5 × the longest.
    horizon: 300
    category: assembly
    instruction: put the square nut on the square peg
    cameras: {agentview: third_person, sideview: third_person, robot0_eye_in_hand: wrist}
    # robosuite's own range is 0.5 cm × 11.5 cm at any yaw; widened to 8 × 14 cm so the nut's
    # place needs vision, with the handle turned towards the robot ± 0.4 rad (yaw π: the
    # handle site is at +x in the nut's frame). At any yaw the reference policy never
    # learned the grasp (0/25 healthy for every arm): the expert's grasp and turn then jump
    # between symmetric choices, which one regression head cannot follow.
    placement:
      SquareNutSampler: {x_range: [-0.15, -0.07], y_range: [0.08, 0.22], rotation: [2.7416, 3.5416]}
    privileged:
      nut: {body: SquareNut_main}
      handle: {site: SquareNut_handle_site, placed: SquareNut_main}
      peg: {body: peg1}
    expert: nut_assembly
