# MAIL-Bench's official suite (paper §3.1): the 18 RoboCasa365 Atomic-Seen tasks, 50 fixed
# scenes each (900 in all), horizons of Table 4 in control steps at 20 Hz (RoboCasa365
# 1.0.1's, 1.5× the original ones), categories of Appendix C. Runs where robocasa is
# installed; scenes are frozen from the benchmark ("target") split.
name: robocasa365-atomic-seen
backend: robocasa
description: RoboCasa365 Atomic-Seen, PandaOmron, target kitchens and object instances
robot: PandaOmron
control_hz: 20
image_size: 256
n_bench: 50
n_train: 0
settle_steps: 10
# arm (6), gripper (1, −1 open), base (4), control mode (1, −1 = arm)
hold_action: [0, 0, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1]
construction_seed: 0
shipped: false
per_scene_model: true
requires: {robocasa: "1.0.1"}
env_kwargs:
  obj_instance_split: target
  layout_and_style_ids: [[1, 1], [2, 2], [3, 3], [4, 4], [5, 5], [6, 6], [7, 7], [8, 8], [9, 9], [10, 10]]
  randomize_cameras: false
  translucent_robot: false
categories: [pick-and-place, small appliances, fixtures and navigation]
cameras: {robot0_agentview_left: third_person, robot0_agentview_right: third_person,
          robot0_eye_in_hand: wrist}
tasks:
  - {name: CloseBlenderLid, env: CloseBlenderLid, horizon: 900, category: small appliances,
     instruction: close the blender lid}
  - {name: CloseFridge, env: CloseFridge, horizon: 900, category: fixtures and navigation,
     instruction: close the fridge door}
  - {name: CloseToasterOvenDoor, env: CloseToasterOvenDoor, horizon: 450,
     category: fixtures and navigation, instruction: close the toaster oven door}
  - {name: CoffeeSetupMug, env: CoffeeSetupMug, horizon: 600, category: small appliances,
     instruction: put the mug under the coffee machine dispenser}
  - {name: NavigateKitchen, env: NavigateKitchen, horizon: 450, category: fixtures and navigation,
     instruction: navigate to the target fixture}
  - {name: OpenCabinet, env: OpenCabinet, horizon: 1050, category: fixtures and navigation,
     instruction: open the cabinet door}
  - {name: OpenDrawer, env: OpenDrawer, horizon: 750, category: fixtures and navigation,
     instruction: open the drawer}
  - {name: OpenStandMixerHead, env: OpenStandMixerHead, horizon: 450, category: small appliances,
     instruction: open the stand mixer head}
  - {name: PickPlaceCounterToCabinet, env: PickPlaceCounterToCabinet, horizon: 750,
     category: pick-and-place, instruction: pick the object from the counter and place it in the cabinet}
  - {name: PickPlaceCounterToStove, env: PickPlaceCounterToStove, horizon: 600,
     category: pick-and-place, instruction: pick the object from the counter and place it on the stove}
  - {name: PickPlaceDrawerToCounter, env: PickPlaceDrawerToCounter, horizon: 750,
     category: pick-and-place, instruction: pick the object from the drawer and place it on the counter}
  - {name: PickPlaceSinkToCounter, env: PickPlaceSinkToCounter, horizon: 900,
     category: pick-and-place, instruction: pick the object from the sink and place it on the counter}
  - {name: PickPlaceToasterToCounter, env: PickPlaceToasterToCounter, horizon: 600,
     category: pick-and-place, instruction: pick the object from the toaster and place it on the counter}
  - {name: SlideDishwasherRack, env: SlideDishwasherRack, horizon: 450, category: small appliances,
     instruction: slide the dishwasher rack}
  - {name: TurnOffStove, env: TurnOffStove, horizon: 750, category: fixtures and navigation,
     instruction: turn off the stove burner}
  - {name: TurnOnElectricKettle, env: TurnOnElectricKettle, horizon: 450, category: small appliances,
     instruction: turn on the electric kettle}
  - {name: TurnOnMicrowave, env: TurnOnMicrowave, horizon: 450, category: small appliances,
     instruction: turn on the microwave}
  - {name: TurnOnSinkFaucet, env: TurnOnSinkFaucet, horizon: 600, category: fixtures and navigation,
     instruction: turn on the sink faucet}
