# Any vla-eval model server as an arm (Tutorial 1, "Your vla-eval model server"). Start the
# server in vla-eval's own environment, e.g. its pi0 server (chunk_size 10 by default):
#   python -m vla_eval.model_servers.pi0 --config <its yaml> --address 127.0.0.1:8001
#   mail run examples/arms/vla-eval.yaml --tasks Lift --scenes 1
# `cameras` are in the order the server reads obs["images"] (pi0: base, then wrist); a missing
# camera keeps its slot as a zero image. `server_chunk` is the server's chunk_size: each
# query collects that whole chunk, so every query (T_f's included) is a fresh model call.
arms:
  - name: vla-eval-server
    description: a vla-eval model server over its websocket protocol
    policy:
      name: vla-eval
      config:
        port: 8001
        cameras:
          - {name: agentview, role: third_person, height: 128, width: 128}
          - {name: robot0_eye_in_hand, role: wrist, height: 128, width: 128}
        action_dim: 7
        horizon: 8
        server_chunk: 10
    query_interval: 8
    horizon: 8
