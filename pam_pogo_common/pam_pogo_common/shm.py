"""Fast DDS shared-memory segments left behind by processes that died.

Each DDS participant on this host maps a data segment ``/dev/shm/fastrtps_<16 hex>`` (about
0.5 MB) and holds an exclusive ``flock`` on its companion ``..._el`` file for as long as it lives.
A clean stop unlinks both (every node of the workcell ends that way,
:func:`pam_pogo_common.node_main.run_node`); a process killed with SIGKILL, or one that crashed,
leaves them behind, and nothing else removes them: they are RAM in the tmpfs until reboot.
(The ``fastrtps_port<N>`` segments are the listening ports: reused by the next participant on
that port, bounded by the ports in use, and left alone here.)

:func:`clean_dead_segments` removes the data segments whose lock is free, i.e. whose owner is
gone. The launcher calls it after a stop in which it had to kill a node; the test suite at its
end (the fault tests kill nodes on purpose).
"""
from __future__ import annotations

import fcntl
import os
import re
import time
from pathlib import Path

SHM_DIR = Path('/dev/shm')
_SEGMENT = re.compile(r'^fastrtps_[0-9a-f]{16}$')


def clean_dead_segments(directory: Path | str = SHM_DIR, *, min_age_s: float = 10.0) -> list[str]:
    """Unlink the Fast DDS data segments whose owner process is gone; returns their names.

    Segments younger than ``min_age_s`` are left alone: a participant starting up creates its
    files a moment before it locks them.
    """
    directory = Path(directory)
    now = time.time()
    removed = []
    try:
        names = os.listdir(directory)
    except FileNotFoundError:
        return removed
    for name in names:
        if not _SEGMENT.match(name):
            continue
        lock = directory / f'{name}_el'
        try:
            if now - lock.stat().st_mtime < min_age_s:
                continue
            fd = os.open(lock, os.O_RDONLY)
        except FileNotFoundError:
            continue                   # being created or removed by its owner right now
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                continue               # its owner holds the lock: alive
            for path in (directory / name, lock):
                try:
                    path.unlink()
                except FileNotFoundError:
                    pass
            removed.append(name)
        finally:
            os.close(fd)
    return removed
