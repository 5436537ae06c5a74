"""Where long commands' report lines go: the INFO lines of `fusionnav.train` and `fusionnav.reproduce`
(stages, grid-search rates, skipped runs) are printed plain on stdout by the CLI, as the commands
always printed them; library callers get them through `logging` like any other log line.
`fusionnav.parallel` hands the setting on to the processes it spawns."""

from __future__ import annotations

import logging
import sys

REPORTING_LOGGERS = ("fusionnav.train", "fusionnav.reproduce")


class _StdoutHandler(logging.StreamHandler):
    """Writes to whatever sys.stdout is at the time (test harnesses swap it)."""

    @property
    def stream(self):
        return sys.stdout

    @stream.setter
    def stream(self, _value):
        pass


def report_on_stdout() -> None:
    """Print the report loggers' INFO lines on stdout, once per process."""
    for name in REPORTING_LOGGERS:
        logger = logging.getLogger(name)
        if not any(isinstance(h, _StdoutHandler) for h in logger.handlers):
            handler = _StdoutHandler()
            handler.setFormatter(logging.Formatter("%(message)s"))
            logger.addHandler(handler)
        logger.setLevel(logging.INFO)


def reporting_on_stdout() -> bool:
    """Whether this process prints the report lines (`report_on_stdout` was called)."""
    return any(isinstance(h, _StdoutHandler) for h in logging.getLogger(REPORTING_LOGGERS[0]).handlers)
