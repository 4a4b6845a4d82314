"""Start ``pzdrig sim-rig`` as its own process and stop it again (benchmarks, system tests).

``SimRigProcess(seed=...)`` starts the standalone simulated rig (``rig.sim.standalone``) on free ports,
reads the JSON line of endpoints it prints (``.endpoints``: socketcand, amplifier pty, control channel)
within ``startup_timeout_s`` (a start that prints nothing raises ``TimeoutError`` instead of blocking
on the pipe), and ``stop()`` sends SIGTERM, waits up to 10 s (then kills) and returns the exit code.
The child's stderr goes to a temporary file, so a chatty child never blocks on a full pipe.
``rt_priority`` > 0 runs it (every thread) under SCHED_FIFO at that priority, for benchmarks on a
shared machine: it stands in for the rig controller, a computer of its own, whose watchdog a busy host
must not be able to trip by starving the simulator (needs CAP_SYS_NICE; refused: ``PermissionError``).
"""

from __future__ import annotations

import json
import os
import resource
import select
import signal
import subprocess
import sys
import tempfile


class SimRigProcess:
    """``pzdrig sim-rig --host 127.0.0.1 --port 0`` as a child process."""

    def __init__(self, seed: int | None = None, startup_timeout_s: float = 60.0, rt_priority: int = 0) -> None:
        command = [sys.executable, "-m", "pzdrig.cli", "sim-rig", "--host", "127.0.0.1", "--port", "0"]
        if seed is not None:
            command += ["--seed", str(seed)]
        if rt_priority > 0 and os.geteuid() != 0 and resource.getrlimit(resource.RLIMIT_RTPRIO)[0] < rt_priority:
            # checked here: a refusal inside preexec_fn would only say "Exception occurred in preexec_fn"
            raise PermissionError(f"sim-rig rt_priority {rt_priority}: needs root/CAP_SYS_NICE or ulimit -r >= "
                                  f"{rt_priority} (it is {resource.getrlimit(resource.RLIMIT_RTPRIO)[0]})")
        self.rt_priority = rt_priority
        self._stderr = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 (lives as long as the process object)
        self.process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=self._stderr, text=True,
                                        preexec_fn=self._realtime if rt_priority > 0 else None)
        ready, _, _ = select.select([self.process.stdout], [], [], startup_timeout_s)
        if not ready:
            self.stop()
            raise TimeoutError(f"sim-rig printed no startup line within {startup_timeout_s} s")
        line = self.process.stdout.readline()
        if not line:
            code = self.stop()
            raise RuntimeError(f"sim-rig exited at start-up (code {code}): {self.stderr_text}")
        self.endpoints: dict = json.loads(line)

    def _realtime(self) -> None:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))

    @property
    def stderr_text(self) -> str:
        """What the child wrote on stderr so far."""
        if self._stderr.closed:
            return ""
        self._stderr.seek(0)
        return self._stderr.read()

    def stop(self) -> int:
        """SIGTERM, wait up to 10 s, kill if still alive; returns the exit code."""
        return terminate(self.process, 10.0)


def terminate(process: subprocess.Popen, timeout_s: float) -> int:
    """Stop a child process: SIGTERM, wait up to ``timeout_s``, then SIGKILL; returns its exit code."""
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return process.returncode
