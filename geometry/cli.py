"""The command-line parser every ``python -m`` entry point of this project shares.

A bad flag gives one clear line, ``<argparse's message> (see --help)``, raised as an
exception the entry point prints as ``error: ...`` (exit 2), instead of argparse's usage
block and ``sys.exit``.
"""
from __future__ import annotations

import argparse
import sys


class CliError(Exception):
    """Bad command-line input; the message is the one line the user sees."""


class OneLineParser(argparse.ArgumentParser):
    """An ``argparse.ArgumentParser`` whose errors raise ``error_class`` (default
    :class:`CliError`; a subclass or the ``error_class=`` argument picks another, e.g. an
    entry point's own one-line error) with the message and a pointer to ``--help``."""

    error_class: type[Exception] = CliError

    def __init__(self, *args, error_class: type[Exception] | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        if error_class is not None:
            self.error_class = error_class

    def error(self, message):  # one clear line instead of usage + error
        raise self.error_class(f"{message} (see --help)")


def run_reporting(action, success, errors: tuple = (OSError, ValueError)) -> int:
    """A command's last step: run ``action()``; print ``success(result)`` and return exit
    status 0, or, when it raises one of ``errors``, print ``error: <message>`` (one line)
    to stderr and return 2."""
    try:
        result = action()
    except errors as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(success(result))
    return 0
