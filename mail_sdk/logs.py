"""Library chatter out of the terminal: what simulators print at import goes to a log file.

robosuite greets every process that imports it with warnings about a private macro file,
robosuite_models and the mink IK — a screen of text over ``mail run``'s progress bar, in every
worker. ``with route_library_logs(path):`` diverts those loggers' records to ``path`` (``mail run``
uses ``runs/NAME.log`` beside the store) and exports ``MAIL_SDK_LOG`` so that every process the
run starts does the same when it imports ``mail_sdk``. Nothing is dropped: the log keeps each
record, with its time and process.
"""

from __future__ import annotations

import contextlib
import logging
import os
from pathlib import Path
from typing import Iterator

__all__ = ["ENV", "LOGGERS", "route_library_logs", "install"]

ENV = "MAIL_SDK_LOG"
"""Environment variable naming the log file of library messages (inherited by workers)."""
LOGGERS = ("robosuite_logs",)
"""Loggers whose records go to the log instead of the terminal (robosuite's DefaultLogger)."""

_FORMAT = "%(asctime)s pid %(process)d [%(name)s %(levelname)s] %(message)s"


class _Divert(logging.Filter):
    """A logger filter: hand the record to the log file and stop it reaching any handler the
    library attaches (filters on the logger run before every handler, whenever added).
    Errors are logged and still shown: only the chatter leaves the terminal."""

    def __init__(self, handler: logging.Handler):
        super().__init__()
        self.handler = handler

    def filter(self, record: logging.LogRecord) -> bool:
        self.handler.handle(record)
        return record.levelno >= logging.ERROR


def _divert(path: str) -> list[tuple[logging.Logger, _Divert]]:
    added = []
    for name in LOGGERS:
        logger = logging.getLogger(name)
        if any(isinstance(f, _Divert) for f in logger.filters):
            continue
        handler = logging.FileHandler(path, delay=True, encoding="utf-8")
        handler.setFormatter(logging.Formatter(_FORMAT))
        f = _Divert(handler)
        logger.addFilter(f)
        added.append((logger, f))
    return added


def install() -> Path | None:
    """Divert ``LOGGERS`` to the file named by ``MAIL_SDK_LOG``, if set (at ``mail_sdk``'s
    import: how the processes of a run inherit it); returns the file."""
    path = os.environ.get(ENV)
    if not path:
        return None
    _divert(path)
    return Path(path)


@contextlib.contextmanager
def route_library_logs(path: str | Path) -> Iterator[Path]:
    """Within the block, library messages of this process and of every process it starts go
    to ``path``; afterwards the process is as it was (the variable and the filters removed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    before = os.environ.get(ENV)
    os.environ[ENV] = str(path)
    added = _divert(str(path))
    try:
        yield path
    finally:
        for logger, f in added:
            logger.removeFilter(f)
            f.handler.close()
        if before is None:
            os.environ.pop(ENV, None)
        else:
            os.environ[ENV] = before
