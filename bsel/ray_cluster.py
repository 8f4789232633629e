"""A real multi-node Ray cluster on this machine, started with Ray's own ``ray start`` (for tests and benchmarks).

``LocalCluster(nodes=2, cpus_per_node=1)`` runs ``ray start --head --block`` and ``ray start --address ...
--block`` once per further node, each in its own process group, so that one node can be killed alone (as a machine
that fails mid-sweep) and the whole cluster stopped without touching any other Ray session on the machine
(``ray stop`` would stop every one). ``address`` is what ``--ray-address`` / ``RAY_ADDRESS`` take.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["LocalCluster", "free_port"]


def free_port() -> int:
    """A TCP port that is free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ray_cli() -> str:
    here = Path(sys.executable).with_name("ray")
    return str(here) if here.exists() else (shutil.which("ray") or "ray")


@dataclass
class LocalCluster:
    """A head node and ``nodes - 1`` worker nodes of ``cpus_per_node`` CPUs each, on 127.0.0.1.

    Attributes
    ----------
    nodes : nodes in all, the head included.
    cpus_per_node : CPUs each node offers (one simulation each).
    start_timeout_s : seconds to wait for every node to join.
    """

    nodes: int = 2
    cpus_per_node: int = 1
    start_timeout_s: float = 120.0
    address: str = ""
    processes: list[subprocess.Popen] = field(default_factory=list)
    temp_dir: str = ""

    def __enter__(self) -> LocalCluster:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def _env(self) -> dict[str, str]:
        return {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_DEDUP_LOGS": "0"}

    def start(self) -> None:
        """Start the head, then the worker nodes, and wait until all have joined."""
        # a short folder: Ray's socket paths must stay under the 107 characters a Unix socket allows
        self.temp_dir = tempfile.mkdtemp(prefix="bsel-ray-", dir="/tmp")
        port = free_port()
        self.address = f"127.0.0.1:{port}"
        common = ["--num-cpus", str(self.cpus_per_node), "--num-gpus", "0", "--block", "--disable-usage-stats"]
        common += ["--node-ip-address", "127.0.0.1"]
        head = [_ray_cli(), "start", "--head", "--port", str(port), "--include-dashboard", "false"]
        head += ["--temp-dir", self.temp_dir, *common]
        self.processes.append(self._spawn(head))
        self._wait(1)
        for _ in range(self.nodes - 1):
            self.processes.append(self._spawn([_ray_cli(), "start", "--address", self.address, *common]))
        self._wait(self.nodes)

    def _spawn(self, cmd: list[str]) -> subprocess.Popen:
        log = open(Path(self.temp_dir) / f"node{len(self.processes)}.log", "w")  # noqa: SIM115 - lives with the node
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=self._env(), start_new_session=True)

    def alive_nodes(self) -> int:
        """Nodes the cluster reports alive (asked by a short-lived driver, so this process stays out of Ray)."""
        code = (
            f"import ray; ray.init(address={self.address!r}, log_to_driver=False, logging_level='ERROR'); "
            "print(sum(1 for n in ray.nodes() if n['Alive']))"
        )
        try:
            out = subprocess.run(
                [sys.executable, "-c", code], capture_output=True, text=True, env=self._env(), timeout=120
            )
        except subprocess.TimeoutExpired:
            return 0
        lines = out.stdout.strip().splitlines()
        return int(lines[-1]) if out.returncode == 0 and lines and lines[-1].isdigit() else 0

    def _wait(self, n: int) -> None:
        deadline = time.monotonic() + self.start_timeout_s
        while time.monotonic() < deadline:
            dead = [p for p in self.processes if p.poll() is not None]
            if dead:
                log = (Path(self.temp_dir) / f"node{self.processes.index(dead[0])}.log").read_text()[-2000:]
                self.stop()
                raise RuntimeError(f"a Ray node exited while starting (code {dead[0].returncode}):\n{log}")
            if self.alive_nodes() >= n:
                return
            time.sleep(1.0)
        self.stop()
        raise RuntimeError(f"the local Ray cluster did not reach {n} node(s) in {self.start_timeout_s:.0f} s")

    def _tree(self, proc: subprocess.Popen) -> list:
        """The node's ``ray start`` process and every process under it (its raylet, its workers: Ray starts
        workers in sessions of their own, so a process group would miss them)."""
        import psutil

        try:
            root = psutil.Process(proc.pid)
            return [root, *root.children(recursive=True)]
        except psutil.NoSuchProcess:
            return []

    def kill_node(self, index: int) -> None:
        """SIGKILL node ``index`` (1: the first worker node) and every process of it, as a machine that fails."""
        import psutil

        tree = self._tree(self.processes[index])
        for p in tree:
            with contextlib.suppress(psutil.NoSuchProcess):
                p.kill()
        psutil.wait_procs(tree, timeout=30)

    def stop(self) -> None:
        """Stop every node of this cluster (worker nodes first), and nothing else."""
        import psutil

        for proc in reversed(self.processes):
            tree = self._tree(proc)
            for p in tree:
                with contextlib.suppress(psutil.NoSuchProcess):
                    p.terminate()
            _, alive = psutil.wait_procs(tree, timeout=20)
            for p in alive:
                with contextlib.suppress(psutil.NoSuchProcess):
                    p.kill()
            psutil.wait_procs(alive, timeout=20)
        self.processes.clear()
        if self.temp_dir:
            shutil.rmtree(self.temp_dir, ignore_errors=True)
