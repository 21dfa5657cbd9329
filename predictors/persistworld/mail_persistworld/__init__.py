"""Action-conditioned world-model route of MINT (eq. 7 / eq:wm): PersistWorld adapter, tiny model.

Registered predictors:

- ``persistworld`` (:class:`mail_persistworld.predictor.PersistWorldPredictor`): the adapter.
  ``backend="ctrl-world"`` (default) drives the real PersistWorld / Ctrl-World pipeline where it
  is installed on a GPU; ``backend="stand-in"`` is a deterministic numpy stand-in with the same
  call, for running the route's logic anywhere; ``backend="tiny"`` the small CPU model.
- ``tiny-world-model``: the adapter on the small CPU world model of :mod:`mail_persistworld.tiny`
  with its shipped checkpoint.

Both are checked by the gate ``world-model`` of mail-gates. Heavy imports (torch, diffusers)
happen only inside the backends.
"""

__version__ = "0.1.0"
