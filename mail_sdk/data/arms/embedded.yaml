# The four standard arms of the paper's ladder (Table 3) on the embedded suite:
#   mail run examples/arms/embedded.yaml            (store: runs/embedded-embedded.sqlite)
# Base and Missing-view FT run without routes (a lost role stays missing); the two
# prediction arms route the wrist (and each role under all-vision loss) through optical-flow
# extrapolation and the third-person views through the world model, each behind its gate
# (Table 5 defaults; override thresholds under the gate's `config:`).
# The world-model route uses the small CPU world model trained on the reference
# demonstrations (`tiny-world-model`, shipped); on a GPU with PersistWorld / Ctrl-World
# installed, name `persistworld` instead (see examples/arms/robocasa365.yaml).
arms:
  - name: Base
    description: reference policy trained on clean demonstrations only (base checkpoint)
    policy: {name: reference, config: {checkpoint: base}}
    query_interval: 8
    horizon: 16

  - name: Clean FT + prediction
    description: clean fine-tune, missing views predicted and gated
    policy: {name: reference, config: {checkpoint: clean-ft}}
    query_interval: 8
    horizon: 16
    routes:
      wrist:        {predictor: {name: flow}, gate: {name: flow}}
      third_person: {predictor: {name: tiny-world-model}, gate: {name: world-model}}
      all_vision:   {predictor: {name: flow}, gate: {name: flow}}

  - name: Missing-view FT
    description: missing-view fine-tune (availability curriculum), no prediction
    policy: {name: reference, config: {checkpoint: mvft}}
    query_interval: 8
    horizon: 16

  - name: MINT
    description: missing-view fine-tune + gated prediction routes
    policy: {name: reference, config: {checkpoint: mvft}}
    query_interval: 8
    horizon: 16
    routes:
      wrist:        {predictor: {name: flow}, gate: {name: flow}}
      third_person: {predictor: {name: tiny-world-model}, gate: {name: world-model}}
      all_vision:   {predictor: {name: flow}, gate: {name: flow}}
