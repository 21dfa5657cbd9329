# A test suite that exercises per-scene models on the robosuite backend (RoboCasa's case):
# Lift is rebuilt for every scene, so each scene draws its own cube size and has its own XML.
name: lift-per-scene
backend: robosuite
robot: Panda
n_bench: 2
n_train: 0
settle_steps: 5
per_scene_model: true
requires: {robosuite: "1.5.2", mujoco: "3.3.7"}
tasks:
  - name: Lift
    env: Lift
    horizon: 100
    category: pick
    instruction: lift the red cube
    cameras: {agentview: third_person, robot0_eye_in_hand: wrist}
    placement:
      ObjectSampler: {x_range: [-0.12, 0.12], y_range: [-0.12, 0.12]}
