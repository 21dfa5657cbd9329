# A randomly initialised ACT (lerobot 0.4.4) for the embedded suite: no download, runs on CPU.
# Its three cameras and 9-D proprio are the embedded suite's; actions are the Panda's 7-D
# OSC deltas. Random weights: it fails the tasks; it exercises the whole path.
#   bash adapters/lerobot/setup.sh                       # once: .venv-lerobot
#   .venv-lerobot/bin/mail serve lerobot --protocol openpi --port 8931 \
#       --config examples/lerobot/act-tiny.yaml
policy_type: act
init_seed: 0
action_dim: 7
state_dim: 9
cameras:
  - {name: robot0_eye_in_hand, role: wrist, height: 128, width: 128}
  - {name: agentview, role: third_person, height: 128, width: 128}
  - {name: sideview, role: third_person, height: 128, width: 128}
image_keys: {robot0_eye_in_hand: wrist, agentview: front, sideview: side}
policy_config:
  pretrained_backbone_weights: null   # resnet18 from scratch: nothing downloaded
  dim_model: 64
  n_heads: 2
  dim_feedforward: 128
  n_encoder_layers: 1
  n_decoder_layers: 1
  n_vae_encoder_layers: 1
  chunk_size: 16
  n_action_steps: 16
