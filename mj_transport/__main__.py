"""``python -m mj_transport``: the ``mj-transport`` command (:func:`mj_transport.cli.main`)."""

from __future__ import annotations

import sys

from mj_transport.cli import main

if __name__ == "__main__":
    sys.exit(main())
