"""Worker processes: out of the terminal's process group, and ended with their parent."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc; process groups")


_PARENT = """
import multiprocessing as mp, signal, sys, time
from mj_transport.processes import shield, start_shielded

# As in a terminal's session: a SIGHUP ends the parent (under nohup, as a CI runner may start the
# suite, it would be inherited as ignored and the parent would outlive it).
signal.signal(signal.SIGHUP, signal.SIG_DFL)

def worker():
    shield()
    time.sleep(120)

if __name__ == "__main__":
    p = mp.get_context("spawn").Process(target=worker, daemon=True)
    start_shielded(p)
    time.sleep(3.0)  # the worker is past shield()
    print(p.pid, flush=True)
    time.sleep(120)
"""


@pytest.mark.parametrize("sig", ["SIGHUP", "SIGKILL"])
def test_a_shielded_worker_ends_with_its_parent(tmp_path: Path, sig: str) -> None:
    """Workers leave the terminal's process group (shield), so a closed terminal's SIGHUP reaches
    the parent alone, and a parent that died (SIGHUP, SIGKILL) left them running as orphans: now
    they end with it. A real parent process starts a shielded worker; the signal goes to the parent."""
    import signal as _signal

    script = tmp_path / "parent.py"
    script.write_text(_PARENT)
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, env=env, start_new_session=True)
    try:
        assert parent.stdout is not None
        worker = int(parent.stdout.readline())
        assert os.getpgid(worker) == worker  # out of the parent's group: a group SIGHUP misses it
        parent.send_signal(getattr(_signal, sig))
        parent.wait(timeout=10)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and _alive(worker):
            time.sleep(0.05)
        assert not _alive(worker), f"the worker outlived its parent's {sig}"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(parent.pid, _signal.SIGKILL)
        with contextlib.suppress(NameError, ProcessLookupError):
            os.kill(worker, _signal.SIGKILL)


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, ended but not yet reaped by init, counts as ended)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


class _Starting:
    """A process whose start() meets a SIGINT already caught (as Python runs its handler at the
    next bytecode), between spawning the child and registering it."""

    def __init__(self) -> None:
        self.spawned = self.registered = False

    def start(self) -> None:
        import signal as _signal

        self.spawned = True
        handler = _signal.getsignal(_signal.SIGINT)
        assert callable(handler)
        handler(_signal.SIGINT, None)  # what the interpreter does with a tripped SIGINT
        self.registered = True


def test_a_ctrl_c_caught_while_a_worker_starts_waits_until_it_is_known() -> None:
    """A Ctrl-C caught just before start_shielded blocked SIGINT raised its KeyboardInterrupt inside
    start(), after the spawn and before multiprocessing registered the child: nobody stopped that
    worker, which rendered on (ffmpeg's "Error opening output" on the terminal, a traceback when
    the parent's semaphores were gone). Now start() completes and the interrupt follows it."""
    import signal as _signal

    from mj_transport.processes import start_shielded

    p = _Starting()
    with pytest.raises(KeyboardInterrupt):
        start_shielded(p)
    assert p.spawned and p.registered
    assert _signal.getsignal(_signal.SIGINT) is _signal.default_int_handler  # restored
