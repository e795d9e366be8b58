"""A private ROS domain per run: the first free id, held by a file lock for the run's life."""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path
from typing import IO

from quad_msgs_py.errors import QuadError

#: Fast DDS derives UDP ports from the domain id; 0..101 are valid with default settings.
#: Leave 0 (the default a user's own graph is on) and the ids tests pick (1..100 random) alone
#: by searching from the top down.
DOMAIN_RANGE = range(101, 0, -1)


class DomainLock:
    """Holds ``ROS_DOMAIN_ID`` = :attr:`domain_id` exclusively until :meth:`release`."""

    def __init__(self, domain_id: int, handle: IO[str]) -> None:
        self.domain_id = domain_id
        self._handle = handle

    def release(self) -> None:
        fcntl.flock(self._handle, fcntl.LOCK_UN)
        self._handle.close()


def acquire_domain(preferred: int | None = None) -> DomainLock:
    """Lock a domain id no other quad run on this machine holds."""
    lock_dir = Path(tempfile.gettempdir()) / "quad-domains"
    lock_dir.mkdir(exist_ok=True)
    candidates = [preferred] if preferred is not None else list(DOMAIN_RANGE)
    for domain_id in candidates:
        handle = (lock_dir / f"{domain_id}.lock").open("w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        handle.write(str(os.getpid()))
        handle.flush()
        return DomainLock(domain_id, handle)
    raise QuadError(f"no free ROS domain id among {candidates}")


def graph_env(domain_id: int) -> dict[str, str]:
    """Environment for every process of a run: its domain, discovery on localhost only."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    return env
