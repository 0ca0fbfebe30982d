"""How every command-line entry point fails: one line naming the problem (and the file, when
there is one) on stderr and exit status 1; the traceback only with `--debug`.

    if __name__ == "__main__":
        sys.exit(cli.run(main, sys.argv[1:], "mavca.pipeline"))

argparse's own errors keep their usage line and exit status 2; Ctrl-C exits 130.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

DEBUG_FLAG = "--debug"


class CLIError(Exception):
    """An error whose message says it all (what went wrong, and where): printed as it is."""


def add_debug_flag(parser: argparse.ArgumentParser) -> None:
    """Document `--debug` in a parser's help (`run` acts on it before parsing)."""
    parser.add_argument(DEBUG_FLAG, action="store_true", help="show the traceback of an error")


def describe(err: BaseException) -> str:
    """One line for an exception: its message, with the file an OSError names."""
    if isinstance(err, OSError) and err.filename is not None:
        where = str(err.filename) + (f" -> {err.filename2}" if err.filename2 else "")
        text = f"{err.strerror or type(err).__name__}: {where}"
    elif isinstance(err, MemoryError):
        text = str(err) or "out of memory"
    else:
        message = str(err).strip()
        text = (
            message
            if isinstance(err, ValueError) and message
            else f"{type(err).__name__}: {message}"
        )
    return " ".join(text.split())


def run(main: Callable[[list[str]], object], argv: list[str], prog: str) -> int:
    """Call `main(argv)` and turn an exception into one line on stderr and exit status 1."""
    debug = DEBUG_FLAG in argv
    try:
        main(argv)
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as err:
        if debug:
            raise
        print(f"{prog}: error: {describe(err)} (--debug shows the traceback)", file=sys.stderr)
        return 1
    return 0
