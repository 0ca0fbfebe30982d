"""How every command-line entry point fails: one line naming the problem (and the file, when
there is one) on stderr and exit status 1; the traceback only with `--debug`.

    if __name__ == "__main__":
        sys.exit(cli.run(main, sys.argv[1:], "mavca.pipeline"))

argparse's own errors keep their usage line and exit status 2. Ctrl-C and SIGTERM stop the
run the same way (mavca.stopping): one line, "stopped; run it again to resume", exit status
130 (Ctrl-C) or 143 (SIGTERM).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from mavca import stopping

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
            if isinstance(err, ValueError | CLIError) and message
            else f"{type(err).__name__}: {message}"
        )
    return " ".join(text.split())


def run(main: Callable[[list[str]], object], argv: list[str], prog: str) -> int:
    """Call `main(argv)` and turn an exception into one line on stderr and exit status 1
    (a stop by Ctrl-C or SIGTERM: 130 or 143)."""
    debug = DEBUG_FLAG in argv
    try:
        with stopping.stop_on_sigterm():
            main(argv)
    except KeyboardInterrupt as err:
        if debug:
            raise
        print(f"{prog}: {stopping.STOP_MESSAGE}", file=sys.stderr)
        return 143 if isinstance(err, stopping.Stopped) else 130
    except Exception as err:
        if debug:
            raise
        print(f"{prog}: error: {describe(err)} (--debug shows the traceback)", file=sys.stderr)
        return 1
    return 0
