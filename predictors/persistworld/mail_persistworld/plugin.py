"""Entry point of mail-persistworld: registers its factories lazily (nothing heavy imported here)."""

from mail_sdk.hookspecs import hookimpl


@hookimpl
def register_predictors(register):
    register("persistworld", "mail_persistworld.predictor:PersistWorldPredictor",
             description="action-conditioned world model (eq. 7): PersistWorld / Ctrl-World "
                         "on a GPU (backend='ctrl-world'), or backend='stand-in' | 'tiny'")
    register("tiny-world-model", "mail_persistworld.predictor:TinyWorldModelPredictor",
             description="the world-model route on the small CPU world model trained on the "
                         "reference demonstrations (shipped checkpoint, 64² per view)")


@hookimpl
def register_commands(register):
    register("world-model", "mail_persistworld.cli:add_parser",
             description="train / evaluate the tiny world model (checkpoint + manifest)")
