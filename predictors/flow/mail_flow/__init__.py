"""Farneback optical-flow extrapolation of a lost camera (MINT flow route, eq. 6 / eq:flow).

Registered as predictor ``flow`` (``make_predictor("flow", **config)``); the class is
:class:`mail_flow.predictor.FlowPredictor`, checked by the gate ``flow`` of mail-gates. Used
for wrist loss and for all-vision loss. Cost: ``python benchmarks/flow_cost.py``.
"""

__version__ = "0.1.0"
