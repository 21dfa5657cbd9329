"""Entry point of mail-lerobot: registers its factory lazily (lerobot is imported in make)."""

from mail_sdk.hookspecs import hookimpl


@hookimpl
def register_policies(register):
    register("lerobot", "mail_lerobot.policy:LeRobotPolicy",
             description="any LeRobot PreTrainedPolicy (ACT, Diffusion, pi0, SmolVLA, ...)")
