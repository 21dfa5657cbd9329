"""Entry point of mail-vla-eval: registers its factory lazily (nothing heavy imported here)."""

from mail_sdk.hookspecs import hookimpl


@hookimpl
def register_policies(register):
    register("vla-eval", "mail_vla_eval.client:VlaEvalPolicy",
             description="any vla-eval model server (OpenVLA, pi0, GR00T, OFT, X-VLA, ...)")
