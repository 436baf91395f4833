"""MAVProxy shows and changes the SITL vehicle's parameters as on the patched ArduCopter
(issue 12, item 5): the real mavproxy.py fetches the list, `param set` and `param show`."""

from __future__ import annotations

import contextlib
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

from bimppi_link.processes import free_udp_port
from sitl.config import AutopilotConfig
from sitl.params import ParamStore

from .mavproxy_run import REPO, require_mavproxy


class Console:
    """MAVProxy driven through its console (stdin), as an operator types."""

    def __init__(self, master: str, cwd: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "MAVProxy.mavproxy", f"--master={master}", "--no-state",
             "--cmd", "set param_ftp False"],
            cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        self.out = ""
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line)

    def type(self, line: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def wait_for(self, text: str, deadline_s: float = 30.0) -> bool:
        end = time.monotonic() + deadline_s
        start = len(self.out)
        while time.monotonic() < end:
            with contextlib.suppress(queue.Empty):
                self.out += self.lines.get(timeout=0.2)
            if text in self.out[start:]:
                return True
        return False

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)


def test_param_show_and_set_in_real_mavproxy(tmp_path: Path) -> None:
    require_mavproxy()
    gcs, companion = free_udp_port(), free_udp_port()
    sitl = subprocess.Popen([sys.executable, "-m", "sitl", "--companion",
                             f"udpin:127.0.0.1:{companion}", "--gcs", f"udpin:127.0.0.1:{gcs}",
                             "--quiet"], cwd=REPO)
    console = Console(f"udpout:127.0.0.1:{gcs}", tmp_path)
    try:
        count = len(ParamStore.boot_with_frame_file(AutopilotConfig()))  # the vehicle's
        assert console.wait_for(f"Received {count} parameters"), console.out
        console.type("param show INSP_TMO_MS")
        assert console.wait_for("INSP_TMO_MS      100"), console.out
        console.type("param set INSP_TMO_MS 250")
        for _ in range(10):  # its cache changes when the vehicle's PARAM_VALUE is back
            console.type("param show INSP_TMO_MS")
            if console.wait_for("INSP_TMO_MS      250", 1.0):
                break
        else:
            raise AssertionError(console.out)
        console.type("param show MOT_BIDIR")
        assert console.wait_for("MOT_BIDIR        1"), console.out
    finally:
        console.close()
        sitl.terminate()
        sitl.wait(10)
