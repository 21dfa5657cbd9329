"""Entry point of mail-flow: registers its factories lazily (nothing heavy imported here)."""

from mail_sdk.hookspecs import hookimpl


@hookimpl
def register_predictors(register):
    register("flow", "mail_flow.predictor:FlowPredictor",
             description="Farneback optical-flow extrapolation of the lost cameras (eq. 6); "
                         "wrist and all-vision loss")
