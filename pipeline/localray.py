"""A Ray cluster on this machine, to try the fan-out (:mod:`pipeline.fanout`) and to measure it: a head and
``workers - 1`` more nodes, each started by ``ray start --block`` as on a real cluster, with one token for all of
them (Ray's token authentication) in a folder of its own.

Ray binds its servers to every interface of a node and maps 127.0.0.1 to the node's address, so ``isolated=True``
(root and iproute2) starts the nodes in a network namespace whose only interface is loopback: nothing listens
outside it, and commands that use the cluster run inside it (:attr:`LocalCluster.prefix`). Used by the tests
(``tests/team``) and the benchmarks (``bench/ray_decode.py``).
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

PORT = 6379  #: the head's port (inside the namespace nothing else can hold it)


class LocalCluster:
    """``with LocalCluster(folder, nodes=2) as c:`` a cluster of ``nodes`` nodes of ``cpus`` CPUs each; ``c.address``
    to connect to, ``c.env`` and ``c.prefix`` to run a command that uses it (``[*c.prefix, *cmd]``, ``env=c.env``)."""

    def __init__(self, folder: str | Path, nodes: int = 2, cpus: int = 1, isolated: bool = True,
                 object_store_bytes: int = 150_000_000) -> None:
        self.folder = Path(folder)
        self.nodes, self.cpus, self.object_store_bytes = nodes, cpus, object_store_bytes
        self.namespace = f"reinvbc-ray-{os.getpid()}" if isolated else None
        self.prefix = ["ip", "netns", "exec", self.namespace] if isolated else []
        self.address = f"127.0.0.1:{PORT}"
        self.env: dict[str, str] = {}
        self._procs: list[subprocess.Popen] = []

    def __enter__(self) -> LocalCluster:
        if self.namespace and (os.geteuid() != 0 or not shutil.which("ip")):
            raise RuntimeError("an isolated Ray cluster needs root and iproute2 (ip netns)")
        self.folder.mkdir(parents=True, exist_ok=True)
        token = self.folder / "token"
        token.write_text(secrets.token_hex(32))
        token.chmod(0o600)
        self.env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token), "RAY_USAGE_STATS_ENABLED": "0"}
        try:
            if self.namespace:
                _check(["ip", "netns", "add", self.namespace])
                _check([*self.prefix, "ip", "link", "set", "lo", "up"])
            ray = str(Path(sys.executable).with_name("ray"))
            common = [f"--num-cpus={self.cpus}", f"--object-store-memory={self.object_store_bytes}",
                      "--disable-usage-stats", "--block"]
            for i in range(self.nodes):
                role = ["--head", f"--port={PORT}", "--include-dashboard=false"] if i == 0 else \
                    [f"--address={self.address}"]
                with open(self.folder / f"node{i}.log", "wb") as log:
                    self._procs.append(subprocess.Popen([*self.prefix, ray, "start", *role, *common], env=self.env,
                                                        stdout=log, stderr=subprocess.STDOUT,
                                                        start_new_session=True))
                self.wait_for(i + 1)
        except BaseException:
            self.__exit__()
            raise
        return self

    def wait_for(self, n: int, timeout_s: float = 180) -> None:
        """Wait until the cluster has ``n`` live nodes; TimeoutError with the nodes' logs when it does not."""
        probe = (f"import ray; ray.init(address={self.address!r}, log_to_driver=False, logging_level='ERROR'); "
                 "print(sum(x['Alive'] for x in ray.nodes()))")
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            res = subprocess.run([*self.prefix, sys.executable, "-c", probe], env=self.env, capture_output=True,
                                 text=True, timeout=120)
            if res.returncode == 0 and res.stdout.strip().splitlines()[-1:] == [str(n)]:
                return
            time.sleep(2)
        logs = "\n".join(p.read_text(errors="replace")[-2000:] for p in sorted(self.folder.glob("node*.log")))
        raise TimeoutError(f"the Ray cluster did not reach {n} nodes in {timeout_s:.0f} s:\n{logs}")

    def __exit__(self, *exc: object) -> None:
        for proc in reversed(self._procs):
            _stop_group(proc)
        self._procs.clear()
        if self.namespace:
            subprocess.run(["ip", "netns", "del", self.namespace], capture_output=True, timeout=60)


def _check(cmd: list[str]) -> None:
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {(res.stderr or res.stdout).strip()}")


def _stop_group(proc: subprocess.Popen, grace_s: float = 30) -> None:
    """SIGTERM a ``ray start --block`` and what it started (it stops its node), SIGKILL what is left."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)
