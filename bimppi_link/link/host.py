"""The companion's place on its host: the CPUs it runs on, a real-time priority, and its
memory locked in RAM (`host:` in companion.yaml; docs/install.md, "Real time on the Pi").

On a Raspberry Pi beside ArduPilot a 400 Hz loop meets the kernel's scheduler, other
processes and page faults. These are the three levers Linux gives for that, all off by
default:

- `host.cpus`: the CPUs the process may run on (sched_setaffinity), e.g. a core that
  ArduPilot does not use;
- `host.realtime_priority`: SCHED_FIFO at this priority (1..99), so nothing of normal
  priority preempts a sample being answered; keep it below ArduPilot's own threads on a
  shared core. 0 leaves the process as it was started: the systemd unit already starts
  it at FIFO 20 (deploy/bimppi-link.service), this is for the other ways to run it;
- `host.lock_memory`: mlockall(MCL_CURRENT | MCL_FUTURE), so no sample waits on a page
  brought back from swap or a file.

`plan` is pure (what to do, from the settings and the machine's CPUs); `apply` runs it
through a `System` (the real one calls the kernel). A CPU the machine does not have is a
configuration error naming the key; a lever the process is not permitted to use is a
warning saying what grants it, and the daemon runs on without it (a companion that will
not start is worse than one without real-time scheduling).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from ..schema import ConfigError

MCL_CURRENT, MCL_FUTURE = 1, 2  # <sys/mman.h> on Linux

# What grants each lever to an unprivileged service (the systemd unit sets the limits).
NEEDS = {
    "host.cpus": "a CPU in the process's allowed set (cgroup cpuset)",
    "host.realtime_priority": "CAP_SYS_NICE or LimitRTPRIO= at least the priority in the "
                              "systemd unit (deploy/bimppi-link.service)",
    "host.lock_memory": "CAP_IPC_LOCK or LimitMEMLOCK=infinity in the systemd unit",
}


class System(Protocol):
    def available_cpus(self) -> frozenset[int]: ...
    def set_cpus(self, cpus: frozenset[int]) -> None: ...
    def set_fifo(self, priority: int) -> None: ...
    def lock_memory(self) -> None: ...


@dataclass(frozen=True)
class Step:
    key: str  # the setting's dotted key
    what: str  # in words, for the log
    run: Callable[[System], None]


def plan(cpus: tuple[int, ...], realtime_priority: int, lock_memory: bool,
         available: frozenset[int]) -> list[Step]:
    """The steps the settings ask for, in the order they are applied (the CPUs first: a
    real-time thread should not start on a core it is about to leave)."""
    steps: list[Step] = []
    if cpus:
        missing = sorted(set(cpus) - available)
        if missing:
            raise ConfigError("host.cpus", f"CPU {missing[0]} is not one this process may "
                                           f"run on (allowed: {sorted(available)})")
        chosen = frozenset(cpus)
        steps.append(Step("host.cpus", f"runs on CPU {', '.join(map(str, sorted(chosen)))}",
                          lambda s: s.set_cpus(chosen)))
    if realtime_priority:
        steps.append(Step("host.realtime_priority", f"SCHED_FIFO priority {realtime_priority}",
                          lambda s: s.set_fifo(realtime_priority)))
    if lock_memory:
        steps.append(Step("host.lock_memory", "memory locked in RAM",
                          lambda s: s.lock_memory()))
    return steps


@dataclass(frozen=True)
class Outcome:
    applied: tuple[str, ...]  # what now holds, in words
    refused: tuple[str, ...]  # warnings: the key, the kernel's reason, what grants it


def apply(steps: list[Step], system: System) -> Outcome:
    applied: list[str] = []
    refused: list[str] = []
    for step in steps:
        try:
            step.run(system)
        except PermissionError as exc:
            refused.append(f"{step.key}: not permitted ({exc.strerror or exc}); needs "
                           f"{NEEDS[step.key]}: running without it")
        else:
            applied.append(step.what)
    return Outcome(tuple(applied), tuple(refused))


class LinuxSystem:
    """The kernel's calls, for this process."""

    def available_cpus(self) -> frozenset[int]:
        return frozenset(os.sched_getaffinity(0))

    def set_cpus(self, cpus: frozenset[int]) -> None:
        os.sched_setaffinity(0, cpus)

    def set_fifo(self, priority: int) -> None:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))

    def lock_memory(self) -> None:
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            code = ctypes.get_errno()
            # ENOMEM: more than RLIMIT_MEMLOCK allows, which the same limit grants
            error = PermissionError if code in (errno.EPERM, errno.ENOMEM) else OSError
            raise error(code, os.strerror(code))


def configure(cpus: tuple[int, ...], realtime_priority: int, lock_memory: bool,
              system: System | None = None) -> Outcome:
    """Plan and apply the `host:` settings on this process (ConfigError: a CPU it may not
    run on)."""
    system = system or LinuxSystem()
    available = system.available_cpus() if cpus else frozenset()  # only host.cpus needs it
    return apply(plan(cpus, realtime_priority, lock_memory, available), system)
