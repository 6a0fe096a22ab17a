"""A real Redis for the tests: Debian's ``redis-server``, started by the test itself on a free
loopback port in a temporary directory (never a system service), and stopped after.

Where ``redis-server`` is not installed the tests that need it skip, saying so — unless
``VFRIEND_CI=1``, where they fail naming it (CI must run them). ``vfriend worker`` processes
are started the way :class:`service_helpers.Server` starts ``vfriend serve``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import redis
from needs import program
from service_helpers import REPO, Process, free_port, wait_until

REDIS_SERVER = "redis-server"


def redis_server_path() -> str:
    """The ``redis-server`` to run, or a skip (a failure under ``VFRIEND_CI=1``) saying it is missing."""
    return program(REDIS_SERVER, "Debian's package: apt-get install redis-server; the Redis tests start their own "
                                 "on a loopback port")


class RedisServer(Process):
    """``redis-server --port N --bind 127.0.0.1 --dir DIR --appendonly yes --save ""`` as a subprocess."""

    def __init__(self, directory: Path):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.executable = redis_server_path()
        self.port = free_port()
        self.process: subprocess.Popen | None = None
        self.log_path = self.directory / "redis.log"

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def client(self) -> redis.Redis:
        return redis.Redis(host="127.0.0.1", port=self.port, socket_timeout=5, socket_connect_timeout=2)

    def start(self) -> "RedisServer":
        """Start it (again, on the same port and directory: its append-only file is reloaded)."""
        log = open(self.log_path, "ab")
        self.process = subprocess.Popen(
            [self.executable, "--port", str(self.port), "--bind", "127.0.0.1", "--dir", str(self.directory),
             "--appendonly", "yes", "--save", "", "--protected-mode", "yes"],
            stdout=log, stderr=subprocess.STDOUT)
        log.close()

        def answers():
            if self.process.poll() is not None:
                raise AssertionError(f"redis-server exited with {self.process.returncode}: {self.log_path.read_text()[-2000:]}")
            try:
                return self.client().ping()
            except redis.RedisError:
                return False

        wait_until(answers, 30, interval=0.1, what="redis-server to answer PING")
        return self



class Worker(Process):
    """``python -m service.cli worker --redis URL --data-dir DIR --name NAME`` as a subprocess."""

    def __init__(self, redis_url: str, data_dir: Path, name: str, env: dict | None = None, concurrency: int = 1):
        self.redis_url, self.data_dir, self.name = redis_url, Path(data_dir), name
        self.env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self.concurrency = concurrency
        self.process: subprocess.Popen | None = None
        self.log_path = self.data_dir.parent / f"worker-{name}.log"

    def start(self) -> "Worker":
        log = open(self.log_path, "ab")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "worker", "--redis", self.redis_url, "--data-dir", str(self.data_dir),
             "--name", self.name, "--concurrency", str(self.concurrency)],
            cwd=REPO, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        log.close()
        wait_until(lambda: self.process.poll() is not None or "running up to" in self.log_tail(), 60, interval=0.2,
                   what=f"worker {self.name} to start")
        assert self.process.poll() is None, f"worker {self.name} exited:\n{self.log_tail()}"
        return self


@pytest.fixture()
def redis_server(tmp_path):
    """A fresh redis-server of the test's own, stopped after it."""
    server = RedisServer(tmp_path / "redis").start()
    try:
        yield server
    finally:
        server.kill()
