# The embedded suite: robosuite's own Panda tasks, CPU rendering, no downloads (the default).
#
# Placement ranges are widened from robosuite's defaults so that the task needs vision: a
# policy that sees only proprioception (the blind expert: the scripted expert with every
# object at the centre of its placement range) fails most scenes. Ranges are relative to
# each sampler's reference position (the table centre, or bin 1 for PickPlaceCan).
# Editing anything here changes the suite's hash: rebuild with `mail scenes build embedded`.
name: embedded
backend: robosuite
description: robosuite Panda tasks with widened placements, two third-person cameras and the wrist camera
robot: Panda
control_hz: 20
image_size: 128
n_bench: 25
n_train: 100
settle_steps: 10
construction_seed: 0
shipped: true
requires: {robosuite: "1.5.2", mujoco: "3.3.7"}
categories: [pick, pick-and-place, articulated]
tasks:
  - name: Lift
    env: Lift
    horizon: 150
    category: pick
    instruction: lift the red cube
    cameras: {agentview: third_person, sideview: third_person, robot0_eye_in_hand: wrist}
    placement:
      ObjectSampler: {x_range: [-0.12, 0.12], y_range: [-0.12, 0.12], rotation: any}
    privileged:
      cube: {body: cube_main}
    expert: lift

  - name: Stack
    env: Stack
    horizon: 250
    category: pick-and-place
    instruction: stack the red cube on the green cube
    cameras: {agentview: third_person, sideview: third_person, robot0_eye_in_hand: wrist}
    placement:
      ObjectSampler: {x_range: [-0.14, 0.14], y_range: [-0.14, 0.14], rotation: any}
    privileged:
      cube_a: {body: cubeA_main}
      cube_b: {body: cubeB_main}
    expert: stack

  - name: PickPlaceCan
    env: PickPlaceCan
    horizon: 300
    category: pick-and-place
    instruction: put the can into its bin
    # PickPlaceCan has no sideview camera: frontview is its second third-person view.
    cameras: {agentview: third_person, frontview: third_person, robot0_eye_in_hand: wrist}
    # robosuite already samples the can anywhere in bin 1 (±0.145 m × ±0.195 m).
    privileged:
      can: {body: Can_main}
      target: {body: VisualCan_main}
      bin: {body: bin1}
    expert: pick_place

  - name: Door
    env: Door
    horizon: 250
    category: articulated
    instruction: open the door
    cameras: {agentview: third_person, sideview: third_person, robot0_eye_in_hand: wrist}
    kwargs: {use_latch: false}
    placement:
      ObjectSampler: {x_range: [0.0, 0.14], y_range: [-0.12, 0.12]}
    privileged:
      handle: {site: Door_handle, placed: Door_main}
      leaf: {body: Door_door, placed: Door_main}
      hinge: {joint: Door_hinge, placed: Door_main}
    expert: door
