"""What every generated table of docs/ shares: its error type and its command line.

A table script lists its tables as `Block`s (the text and the markers it lives between)
and hands them to `cli`: with no arguments it prints them, with `--write FILE` it puts
each between its markers in FILE (`benchmarks.sweep.write_marked`); a data file that is
not what a table reads ends the command with its message and status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

from benchmarks.sweep import write_marked


class TableError(ValueError):
    """A data file is not what a generated table reads."""


class Block(NamedTuple):
    text: str
    begin: str
    end: str


def cli(description: str, blocks: Callable[[], Sequence[Block]]) -> None:
    """The table script's `main`: print its blocks, or write them with `--write FILE`."""
    ap = argparse.ArgumentParser(description=description.split("\n\n")[0])
    ap.add_argument("--write", type=Path, default=None, metavar="FILE")
    args = ap.parse_args()
    try:
        built = blocks()
        for block in built:
            if args.write:
                write_marked(args.write, block.text, block.begin, block.end, TableError)
            else:
                print(block.text, end="" if block.text.endswith("\n") else "\n")
    except TableError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
