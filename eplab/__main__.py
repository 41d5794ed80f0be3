"""`eplab` and `python -m eplab`: the command line, with Ctrl-C and SIGTERM handled from its
first instant.

Until a command takes them over (`eplab run` and `eplab sweep` stop their work at the next chunk
and keep what it computed), either signal interrupts whatever runs, which cleans up as it
unwinds (no temporary file or folder left, worker processes ended); the command then ends with
one line and exit code 128 + the signal's number, never a traceback.
"""

import signal
import sys


def main() -> None:
    received: list[int] = []

    def interrupted(signum, frame):
        received.append(signum)
        raise KeyboardInterrupt

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, interrupted)
    try:
        from eplab import cli

        cli.main()
    except KeyboardInterrupt:
        pass
    except SystemExit:
        if not received:  # the command's own exit, an interrupted run's included
            raise
    # typer ends an interrupted command with exit code 130 whatever the signal was: say which it was
    signum = received[-1] if received else signal.SIGINT
    print(f"eplab: interrupted by {signal.Signals(signum).name}", file=sys.stderr)
    sys.exit(128 + signum)


if __name__ == "__main__":
    main()
