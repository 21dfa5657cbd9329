# pi0.5 LIBERO under camera loss (docs/libero.md): openpi's pi05_libero checkpoint behind its own
# websocket server on a GPU machine, read through the openpi adapter's `libero` preset exactly
# as openpi's examples/libero/main.py sends it: agentview → observation/image and
# robot0_eye_in_hand → observation/wrist_image (rendered at 256², resize-with-pad to 224),
# observation/state = the env's first 8 proprio entries (eef pos, axis-angle, gripper qpos),
# prompt = the task's instruction, the first 5 actions of each chunk (replan_steps 5).
# Start the server (openpi checkout, GPU machine):
#   uv run scripts/serve_policy.py --env LIBERO      # pi05_libero on port 8000
# then, here (an SSH tunnel to port 8000, or host: the GPU machine):
#   mail run examples/arms/libero.yaml --suite libero --workers 8
arms:
  - name: pi0.5
    description: openpi pi05_libero, upstream server (no availability masks)
    policy:
      name: openpi
      config: {host: 127.0.0.1, port: 8000, preset: libero,
               state_indices: [0, 1, 2, 3, 4, 5, 6, 7]}
    query_interval: 5
    horizon: 5

  - name: pi0.5 + flow
    description: the same server; lost wrist / all-vision frames predicted by optical flow, gated
    policy:
      name: openpi
      config: {host: 127.0.0.1, port: 8000, preset: libero,
               state_indices: [0, 1, 2, 3, 4, 5, 6, 7]}
    query_interval: 5
    horizon: 5
    routes:
      wrist:      {predictor: {name: flow}, gate: {name: flow}}
      all_vision: {predictor: {name: flow}, gate: {name: flow}}
