"""A real multi-node Ray cluster on this machine for the tests and benchmarks: ``ray start
--head`` and ``ray start --address`` processes with their own temp dir, their own explicit ports
and their own authentication token, stopped by process id (never ``ray stop``, which stops every
Ray process of the user on the machine, other people's too)."""
from __future__ import annotations

import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RAY = str(Path(sys.executable).with_name("ray"))


def free_ports(n: int) -> list[int]:
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


class LocalCluster:
    """``with LocalCluster(head_cpus=1) as c: c.add_node(2); c.address; c.env``."""

    def __init__(self, head_cpus: int = 1, pythonpath: str | None = None):
        # short: Ray's Unix socket paths live under the temp dir (≤ 107 bytes)
        self.temp = Path(tempfile.mkdtemp(prefix="mray-", dir="/tmp"))
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
        self.env.update({"RAY_AUTH_TOKEN": secrets.token_hex(32), "RAY_USAGE_STATS_ENABLED": "0",
                         "PYTHONPATH": pythonpath if pythonpath is not None else str(ROOT)})
        self.head_cpus = head_cpus
        self.address = ""
        self.nodes: list[subprocess.CompletedProcess] = []

    def _ports(self, head: bool, taken: tuple[int, ...] = ()) -> list[str]:
        p = free_ports(9)
        # a block of 201 worker ports holding none of the components' own ports (Ray refuses
        # a block that overlaps one: "worker_ports is trying to use a port ... used by other
        # components"), the head's GCS port included
        used = {*p[:7], p[8], *taken}
        base = p[7] % 20000 + 30000
        while any(base <= q <= base + 200 for q in used):
            base = (base + 211 - 30000) % 20000 + 30000
        self._taken = (*getattr(self, "_taken", ()), *used, *range(base, base + 201))  # later nodes avoid them
        args = [f"--node-manager-port={p[0]}", f"--object-manager-port={p[1]}",
                f"--min-worker-port={base}", f"--max-worker-port={base + 200}",
                f"--dashboard-agent-listen-port={p[3]}", f"--dashboard-agent-grpc-port={p[4]}",
                f"--metrics-export-port={p[5]}", f"--runtime-env-agent-port={p[6]}"]
        if head:
            args += [f"--dashboard-port={p[8]}"]
        return args

    def _start(self, args: list[str]) -> None:
        cmd = [RAY, "start", *args, "--disable-usage-stats"]
        p = subprocess.run(cmd, env=self.env, capture_output=True, text=True, timeout=120)
        if p.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{p.stdout}\n{p.stderr}")
        self.nodes.append(p)

    def start(self) -> "LocalCluster":
        port = free_ports(1)[0]
        self._start(["--head", f"--port={port}", f"--temp-dir={self.temp}", f"--num-cpus={self.head_cpus}",
                     "--include-dashboard=false", *self._ports(True, (port,))])
        self.address = f"{_node_ip(self.nodes[-1].stdout + self.nodes[-1].stderr)}:{port}"
        return self

    def add_node(self, cpus: int) -> None:
        self._start([f"--address={self.address}", f"--num-cpus={cpus}", *self._ports(False, self._taken)])

    def stop(self) -> None:
        """Stop this cluster's processes (found by its temp dir, and their children) by pid."""
        import psutil

        me = {os.getpid(), os.getppid()}
        found = set()
        for p in psutil.process_iter(["cmdline"]):
            try:
                if p.pid not in me and any(str(self.temp) in a for a in (p.info["cmdline"] or [])):
                    found.add(p)
                    found.update(p.children(recursive=True))
            except psutil.Error:
                pass
        for p in found:
            try:
                p.terminate()
            except psutil.Error:
                pass
        _, alive = psutil.wait_procs(list(found), timeout=5)
        for p in alive:
            try:
                p.kill()
            except psutil.Error:
                pass
        shutil.rmtree(self.temp, ignore_errors=True)

    def __enter__(self) -> "LocalCluster":
        try:
            return self.start()
        except BaseException:
            self.stop()
            raise

    def __exit__(self, *exc) -> None:
        self.stop()


def _node_ip(text: str) -> str:
    for line in text.splitlines():
        if "Local node IP:" in line:
            return line.rsplit(":", 1)[1].strip()
    return socket.gethostbyname(socket.gethostname())


def wait_for(predicate, timeout: float, step: float = 0.2) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step)
    return False


def reset_ray_auth_cache() -> None:
    """Forget the authentication token this process's Ray client cached. Ray reads the token
    (``RAY_AUTH_TOKEN`` or ``~/.ray/auth_token``) once per process and keeps it: after a test
    joined a test cluster with its own token, a later ``ray.init()`` of a local instance in the
    same process would present the stale one ("InvalidAuthToken")."""
    from ray._raylet import AuthenticationTokenLoader

    AuthenticationTokenLoader.instance().reset_cache()
