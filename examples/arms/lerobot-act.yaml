# A LeRobot policy (a randomly initialised ACT, runs on CPU) in its own environment, reached
# through `mail serve` over openpi's protocol (Tutorial 1, "Your LeRobot policy"):
#   bash adapters/lerobot/setup.sh                                  # once: .venv-lerobot
#   .venv-lerobot/bin/mail serve lerobot --protocol openpi --port 8931 \
#       --config examples/lerobot/act-tiny.yaml &
#   mail run examples/arms/lerobot-act.yaml --tasks Lift --scenes 1
# The client takes cameras, action horizon and weights from the server (preset auto).
arms:
  - name: lerobot-act
    description: random-init LeRobot ACT behind mail serve (its own venv)
    policy:
      name: openpi
      config: {port: 8931, preset: auto}
    query_interval: 8
    horizon: 16
