"""The `host:` levers (link/host.py): CPUs, SCHED_FIFO, locked memory. The planning and
the refusals on a fake system; each lever once on the real kernel, in a child process."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from bimppi_link.link import host, settings
from bimppi_link.schema import ConfigError


class FakeSystem:
    def __init__(self, cpus: frozenset[int] = frozenset({0, 1}),
                 refuse: frozenset[str] = frozenset()) -> None:
        self.cpus, self.refuse = cpus, refuse
        self.calls: list[tuple[str, object]] = []

    def _call(self, name: str, arg: object) -> None:
        if name in self.refuse:
            raise PermissionError(1, "Operation not permitted")
        self.calls.append((name, arg))

    def available_cpus(self) -> frozenset[int]:
        return self.cpus

    def set_cpus(self, cpus: frozenset[int]) -> None:
        self._call("cpus", cpus)

    def set_fifo(self, priority: int) -> None:
        self._call("fifo", priority)

    def lock_memory(self) -> None:
        self._call("mlock", None)


def test_defaults_touch_nothing() -> None:
    h = settings.load().host
    system = FakeSystem()
    out = host.configure(h.cpus, h.realtime_priority, h.lock_memory, system)
    assert system.calls == [] and out.applied == () and out.refused == ()


def test_every_lever_in_order_cpus_first() -> None:
    system = FakeSystem()
    out = host.configure((1,), 30, True, system)
    assert system.calls == [("cpus", frozenset({1})), ("fifo", 30), ("mlock", None)]
    assert out.applied == ("runs on CPU 1", "SCHED_FIFO priority 30", "memory locked in RAM")
    assert out.refused == ()


def test_a_cpu_the_process_may_not_use_is_a_config_error_naming_the_key() -> None:
    system = FakeSystem(cpus=frozenset({0, 1}))
    with pytest.raises(ConfigError, match=r"host\.cpus.*CPU 7.*allowed: \[0, 1\]"):
        host.configure((1, 7), 0, False, system)
    assert system.calls == []  # nothing applied before the refusal


def test_a_refused_lever_is_a_warning_naming_what_grants_it_and_the_rest_applies() -> None:
    system = FakeSystem(refuse=frozenset({"fifo"}))
    out = host.configure((0,), 40, True, system)
    assert system.calls == [("cpus", frozenset({0})), ("mlock", None)]
    assert out.applied == ("runs on CPU 0", "memory locked in RAM")
    (warning,) = out.refused
    assert warning.startswith("host.realtime_priority: not permitted")
    assert "LimitRTPRIO" in warning and "running without it" in warning


@pytest.mark.parametrize(("yaml_text", "key"), [
    ("host: {realtime_priority: 100}\n", "host.realtime_priority"),
    ("host: {cpus: [-1]}\n", "host.cpus"),
    ("host: {cpus: 3}\n", "host.cpus"),
    ("host: {lock_memory: maybe}\n", "host.lock_memory"),
])
def test_bad_host_settings_name_the_key(tmp_path: Path, yaml_text: str, key: str) -> None:
    f = tmp_path / "companion.yaml"
    f.write_text(yaml_text, encoding="utf-8")
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        settings.load(f)


def _child(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)],
                          capture_output=True, text=True, timeout=30)


def test_the_cpu_lever_on_the_real_kernel() -> None:
    cpu = min(os.sched_getaffinity(0))
    r = _child(f"""
        import os
        from bimppi_link.link import host
        out = host.configure(({cpu},), 0, False)
        print(sorted(os.sched_getaffinity(0)), out.applied)
    """)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"[{cpu}] ('runs on CPU {cpu}',)"


def _permitted(lever: str) -> bool:
    """Whether this process may use the lever: root, or the limit that grants it."""
    import resource

    if os.geteuid() == 0:
        return True
    limit = resource.RLIMIT_RTPRIO if lever == "fifo" else resource.RLIMIT_MEMLOCK
    soft, _ = resource.getrlimit(limit)
    return soft == resource.RLIM_INFINITY or soft >= (1 if lever == "fifo" else 1 << 30)


@pytest.mark.skipif(not _permitted("fifo"), reason="neither root nor RLIMIT_RTPRIO: the "
                    "real SCHED_FIFO call would be refused (the refusal is tested above)")
def test_the_realtime_lever_on_the_real_kernel() -> None:
    r = _child("""
        import os
        from bimppi_link.link import host
        out = host.configure((), 1, False)
        print(os.sched_getscheduler(0) == os.SCHED_FIFO, os.sched_getparam(0).sched_priority,
              out.refused)
    """)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "True 1 ()"


@pytest.mark.skipif(not _permitted("mlock"), reason="neither root nor an RLIMIT_MEMLOCK "
                    "above 1 GiB: mlockall would be refused (the refusal is tested above)")
def test_the_memory_lever_on_the_real_kernel() -> None:
    r = _child("""
        from bimppi_link.link import host
        out = host.configure((), 0, True)
        locked = next(line for line in open("/proc/self/status") if line.startswith("VmLck"))
        print(int(locked.split()[1]) > 0, out.refused)
    """)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "True ()"


def test_the_daemon_refuses_a_cpu_it_may_not_use_with_exit_2(tmp_path: Path) -> None:
    f = tmp_path / "companion.yaml"
    f.write_text("host: {cpus: [1023]}\n", encoding="utf-8")
    r = subprocess.run([sys.executable, "-m", "bimppi_link", "link", "--config", str(f),
                        "--autopilot", "udpout:127.0.0.1:9", "--duration", "1"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "host.cpus" in r.stderr and "CPU 1023" in r.stderr


def test_the_daemon_logs_what_it_applied(tmp_path: Path) -> None:
    cpu = min(os.sched_getaffinity(0))
    f = tmp_path / "companion.yaml"
    f.write_text(f"host: {{cpus: [{cpu}]}}\n", encoding="utf-8")
    r = subprocess.run([sys.executable, "-m", "bimppi_link", "link", "--config", str(f),
                        "--autopilot", "udpout:127.0.0.1:9", "--duration", "0.5"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert f"host: runs on CPU {cpu}" in r.stderr
