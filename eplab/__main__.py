"""`eplab` and `python -m eplab`: the command line, with Ctrl-C and SIGTERM handled from its
first instant.

Until a command takes them over (`eplab run` and `eplab sweep` stop their work at the next chunk
and keep what it computed), either signal interrupts whatever runs, which cleans up as it
unwinds (no temporary file or folder left, worker processes ended); the command then ends with
one line and exit code 128 + the signal's number, never a traceback.
"""

import os
import signal
import sys
import threading


class Interrupted(BaseException):
    """Ctrl-C or SIGTERM, unwinding the command. Not KeyboardInterrupt: CPython marks a
    KeyboardInterrupt that passes through exec() of a string (namedtuple and dataclass code do
    so on import) as unhandled, and then ends the process by SIGINT whatever exit code it chose."""


def handle_signals(received: list[int]) -> None:
    """Ctrl-C and SIGTERM raise Interrupted, each noted in `received`. Where one lands inside a
    callback that swallows exceptions (importlib's module-lock weakref callback, a destructor:
    CPython prints those as "Exception ignored" and goes on), the signal is sent again a
    millisecond later, to unwind at the next point that can."""

    def interrupted(signum, frame):
        received.append(signum)
        raise Interrupted

    def swallowed(unraisable) -> None:
        if isinstance(unraisable.exc_value, Interrupted):  # again, from a thread: after the callback
            try:
                threading.Timer(0.001, os.kill, (os.getpid(), received[-1])).start()
            except Interrupted:  # a signal while start() waits for the timer's thread, which runs all the same
                pass
            return
        previous(unraisable)

    previous = sys.unraisablehook
    sys.unraisablehook = swallowed
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, interrupted)


def main() -> None:
    received: list[int] = []
    handle_signals(received)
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
