"""Helpers shared by the sub-commands."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import InputError


def output_dir(args, default: str) -> Path:
    """The output folder of a command (``-o``).

    It is not created here: the atomic writers create it with the first file, so a
    run that fails on bad input leaves nothing behind, not even an empty folder.
    """
    out = Path(args.output or default)
    if out.exists() and not out.is_dir():
        raise InputError(f"output '{out}' exists and is not a folder; pass another -o/--output DIR")
    return out


def say(args, *lines: str) -> None:
    """Print a summary line unless ``--quiet``."""
    if not getattr(args, "quiet", False):
        for line in lines:
            print(line, file=sys.stdout)


def smoothing_option(text):
    """``--smoothing``: 'paper', 'uniform' or a number >= 0 (argparse type of ``surface``, ``demo``, ``patches``)."""
    if text in ("paper", "uniform"):
        return text
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'paper', 'uniform' or a number >= 0, got {text!r}") from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"expected 'paper', 'uniform' or a number >= 0, got {text!r}")
    return v

