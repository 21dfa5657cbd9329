# The embedded suite's long tasks: robosuite's own Panda tasks whose healthy completion leaves,
# after a 30 % onset, more than the flow route's 64-step minimum tenancy and more than the
# world model's 8-block generation cap (Table 5) to run — so every MINT mechanism acts.
#
# Same recipe as embedded.yaml (CPU rendering, no downloads, widened placements, frozen scenes
# shipped); the reference policy's shipped checkpoints are not trained on these tasks.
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
    # Scripted expert on the 100 training scenes: 94/100, completion 117 / 133 / 191 steps
    # (min / median / max); T_max = 300 ≥ 1.5 × the longest.
    horizon: 300
    category: assembly
    instruction: put the square nut on the square peg
    cameras: {agentview: third_person, sideview: third_person, robot0_eye_in_hand: wrist}
    # robosuite's own range is 0.5 cm × 11.5 cm; widened so the nut's place needs vision.
    placement:
      SquareNutSampler: {x_range: [-0.17, -0.05], y_range: [0.06, 0.24], rotation: any}
    privileged:
      nut: {body: SquareNut_main}
      handle: {site: SquareNut_handle_site, placed: SquareNut_main}
      peg: {body: peg1}
    expert: nut_assembly
