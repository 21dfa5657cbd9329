"""The one root of the SDK's exceptions: ``except MailError`` catches every error the SDK and
its plugins raise on purpose (a bad config, a broken plugin, a corrupt store, a dead server).

Each subclass also derives from the builtin it refines (``ValueError`` for bad input,
``RuntimeError`` for a failure while running), so code that catches those keeps working.
"""

__all__ = ["MailError"]


class MailError(Exception):
    """An error of MAIL SDK or of one of its plugins; the message names the cause and place."""
