"""Any vla-eval model server as a MAIL SDK policy (registered policy ``vla-eval``).

``mail_vla_eval.client.VlaEvalPolicy`` speaks vla-eval's model-server protocol
(``vla_eval.model_servers.serve``, protocol version 1); ``mail_vla_eval.codec`` is its
msgpack message format. This module imports nothing.
"""

__version__ = "0.1.0"
