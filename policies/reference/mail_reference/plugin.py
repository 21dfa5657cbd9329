"""Registers the reference policy and its commands (``mail record-demos``, ``mail train``)."""

from mail_sdk.hookspecs import hookimpl


@hookimpl
def register_policies(register):
    register("reference", "mail_reference.policy:ReferencePolicy",
             description="reference VLA (torch, in-process, CPU): masked visual tokens "
                         "(appendix eq.), h = 16; shipped checkpoints base / clean-ft / mvft")


@hookimpl
def register_commands(register):
    register("record-demos", "mail_reference.cli_record:add_parser",
             description="record scripted-expert demonstrations (all cameras, HDF5)")
    register("train", "mail_reference.cli_train:add_parser",
             description="train the reference policy (base, clean-ft, mvft)")
