"""`eplab` and `python -m eplab`: the command line, with Ctrl-C and SIGTERM handled from its
first instant.

Until a command takes them over (`eplab run` and `eplab sweep` stop their work at the next chunk
and keep what it computed), either signal interrupts whatever runs, which cleans up as it
unwinds (no temporary file or folder left, worker processes ended); the command then ends with
one line and exit code 128 + the signal's number, never a traceback.
"""

import signal
import sys


class Interrupted(BaseException):
    """Ctrl-C or SIGTERM, unwinding the command. Not KeyboardInterrupt: CPython marks a
    KeyboardInterrupt that passes through exec() of a string (namedtuple and dataclass code do
    so on import) as unhandled, and then ends the process by SIGINT whatever exit code it chose."""


def main() -> None:
    received: list[int] = []

    def interrupted(signum, frame):
        received.append(signum)
        raise Interrupted

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, interrupted)
    try:
        from eplab import cli

        cli.main()
    except Interrupted:
        pass
    except SystemExit:
        if not received:  # the command's own exit, an interrupted run's included
            raise
    signum = received[-1] if received else signal.SIGINT
    print(f"eplab: interrupted by {signal.Signals(signum).name}", file=sys.stderr)
    sys.exit(128 + signum)


if __name__ == "__main__":
    main()
