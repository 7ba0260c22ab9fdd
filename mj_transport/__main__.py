"""The ``mj-transport`` command (``python -m mj_transport`` too): :func:`mj_transport.cli.main`,
with a Ctrl-C while its modules are still loading (numpy, the scenario parser: about 0.3 s) given
as the command gives one later, ``mj-transport: interrupted`` and exit 130, not a traceback.
"""

from __future__ import annotations

import sys

EXIT_INTERRUPTED = 130  # 128 + SIGINT, as mj_transport.cli


def main() -> int:
    """Loads the command and runs it; the console script ``mj-transport`` calls this."""
    try:
        from mj_transport.cli import main as command
    except KeyboardInterrupt:
        print("mj-transport: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    return command()


if __name__ == "__main__":
    sys.exit(main())
