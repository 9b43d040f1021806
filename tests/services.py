"""Throw-away servers the deployment tests start themselves: a PostgreSQL database server and
nginx, each on a temporary folder and a free port of 127.0.0.1, run as an unprivileged user when
the tests run as root (PostgreSQL refuses root), stopped after.

Debian's packages provide them (``apt-get install postgresql nginx``; ``.ci/run`` installs them).
Where a binary is missing the test is skipped with the reason, except under ``CI=true``, where it
fails: CI must run these tests.
"""

from __future__ import annotations

import contextlib
import glob
import os
import pwd
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

USERS = ("postgres", "www-data", "nobody")
"""Who runs the servers when the tests run as root: the first of these that exists."""


def missing(what: str) -> None:
    """Skip the test because ``what`` is missing, or fail it under CI=true."""
    reason = f"{what} is not installed (apt-get install postgresql nginx, as .ci/run does)"
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"CI must run this test: {reason}")
    pytest.skip(reason)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def postgres_bin() -> Path | None:
    """The folder of PostgreSQL's server binaries (initdb, pg_ctl), if installed."""
    found = shutil.which("pg_ctl")
    if found:
        return Path(os.path.realpath(found)).parent
    versions = sorted(glob.glob("/usr/lib/postgresql/*/bin/pg_ctl"),
                      key=lambda p: int(Path(p).parent.parent.name))
    return Path(versions[-1]).parent if versions else None


def runner() -> tuple[str | None, dict[str, str]]:
    """The user to run a server as (None: this one) and its environment."""
    if os.geteuid() != 0:
        return None, dict(os.environ)
    for name in USERS:
        with contextlib.suppress(KeyError):
            entry = pwd.getpwnam(name)
            return name, {**os.environ, "HOME": entry.pw_dir, "USER": name}
    raise RuntimeError(f"running as root and none of {USERS} exists to run the server as")


def own_folder(prefix: str) -> Path:
    """A new temporary folder the server's user owns."""
    folder = Path(tempfile.mkdtemp(prefix=prefix))
    user, _ = runner()
    if user is not None:
        entry = pwd.getpwnam(user)
        os.chown(folder, entry.pw_uid, entry.pw_gid)
    return folder


def run_as(args: list[str], **kwargs) -> subprocess.CompletedProcess[str]:
    user, env = runner()
    return subprocess.run(args, user=user, env=env, capture_output=True, text=True, check=True,
                          timeout=120, **kwargs)


class Postgres:
    """A PostgreSQL server of its own: ``initdb`` on a temporary folder (trust authentication,
    user ``somik``), ``pg_ctl start`` on a free port of 127.0.0.1, a database per :meth:`url`.
    """

    USER = "somik"

    def __init__(self, durable: bool = False) -> None:
        """``durable``: each commit waits for the disk (PostgreSQL's default); the tests'
        server does not (``fsync=off``: a throw-away database needs no crash safety)."""
        bin_dir = postgres_bin()
        if bin_dir is None:
            missing("PostgreSQL (initdb, pg_ctl)")
        self.bin = bin_dir
        self.folder = own_folder("somik-pg-")
        self.data = self.folder / "data"
        self.port = free_port()
        self.commands: list[list[str]] = [
            [str(self.bin / "initdb"), "-D", str(self.data), "-U", self.USER, "--auth=trust",
             "--no-sync", "-E", "UTF8"],
            [str(self.bin / "pg_ctl"), "-D", str(self.data), "-l", str(self.folder / "log"),
             "-w", "-o", f"-p {self.port} -k {self.folder} -c listen_addresses=127.0.0.1 "
             f"-c fsync={'on' if durable else 'off'} -c max_connections=100", "start"],
        ]
        """What starts it (docs/deploy.md shows the same)."""
        for command in self.commands:
            run_as(command)
        self.databases = 0

    def url(self, name: str | None = None) -> str:
        """The Optuna storage URL of a new database on this server (``name`` or a fresh one)."""
        self.databases += 1
        name = name or f"somik{self.databases}"
        run_as([str(self.bin / "createdb"), "-h", "127.0.0.1", "-p", str(self.port),
                "-U", self.USER, name])
        return f"postgresql+psycopg://{self.USER}@127.0.0.1:{self.port}/{name}"

    def stop(self) -> None:
        with contextlib.suppress(subprocess.SubprocessError):
            run_as([str(self.bin / "pg_ctl"), "-D", str(self.data), "-m", "immediate", "-w",
                    "stop"])
        shutil.rmtree(self.folder, ignore_errors=True)


@contextlib.contextmanager
def postgres(durable: bool = False) -> Iterator[Postgres]:
    server = Postgres(durable)
    try:
        yield server
    finally:
        server.stop()


NGINX_MAIN = """\
daemon off;
worker_processes 1;
pid {folder}/nginx.pid;
error_log stderr warn;
events {{ worker_connections 1024; }}
http {{
    access_log off;
    client_body_temp_path {folder}/body;
    proxy_temp_path {folder}/proxy;
    fastcgi_temp_path {folder}/fastcgi;
    uwsgi_temp_path {folder}/uwsgi;
    scgi_temp_path {folder}/scgi;
{site}
}}
"""
"""nginx's main configuration around the site's block (the block docs/deploy.md shows)."""


class Nginx:
    """nginx in front of some servers: ``site`` (the ``upstream`` and ``server`` blocks of
    docs/deploy.md, its addresses already replaced) inside :data:`NGINX_MAIN`, run in the
    foreground on a temporary folder."""

    def __init__(self, site: str) -> None:
        binary = shutil.which("nginx") or ("/usr/sbin/nginx" if Path("/usr/sbin/nginx").exists()
                                           else None)
        if binary is None:
            missing("nginx")
        self.folder = own_folder("somik-nginx-")
        self.conf = self.folder / "nginx.conf"
        indented = "\n".join("    " + line if line else line for line in site.splitlines())
        self.conf.write_text(NGINX_MAIN.format(folder=self.folder, site=indented))
        self.conf.chmod(0o644)
        user, env = runner()
        self.command = [binary, "-p", str(self.folder), "-c", str(self.conf)]
        run_as([*self.command, "-t"])  # the configuration is valid
        self.proc = subprocess.Popen(self.command, user=user, env=env,
                                     stderr=subprocess.PIPE, text=True)

    def pids(self) -> list[int]:
        """nginx's master and its worker."""
        import psutil

        master = psutil.Process(self.proc.pid)
        return [master.pid, *(c.pid for c in master.children())]

    def stop(self) -> str:
        """Stop nginx; its log (warnings and errors)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGQUIT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        log = self.proc.stderr.read() if self.proc.stderr else ""
        shutil.rmtree(self.folder, ignore_errors=True)
        return log


def wait_for_port(port: int, timeout: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 1.0):
            return True
        time.sleep(0.1)
    return False


DEPLOY = Path(__file__).resolve().parents[1] / "docs" / "deploy.md"
"""The page whose nginx block the tests load."""

DOC_SERVERS = ("10.0.0.11:8080", "10.0.0.12:8080")
"""The servers the block names (replaced by the test's)."""


def nginx_block(page: Path = DEPLOY) -> str:
    """The first ``nginx`` block of ``page``, as the reader copies it."""
    text = page.read_text(encoding="utf-8")
    start = text.index("```nginx\n") + len("```nginx\n")
    return text[start:text.index("```", start)]


def site_for(block: str, servers: list[int], port: int) -> str:
    """``block`` with its servers replaced by 127.0.0.1:``servers`` and its ``listen 80`` by
    127.0.0.1:``port``; nothing else changed."""
    lines = block.splitlines()
    named = [k for k, line in enumerate(lines) if line.strip().startswith("server ")
             and any(s in line for s in DOC_SERVERS)]
    assert len(named) == len(DOC_SERVERS) == len(servers), block
    for k, server in zip(named, servers, strict=True):
        doc = next(s for s in DOC_SERVERS if s in lines[k])
        lines[k] = lines[k].replace(doc, f"127.0.0.1:{server}")
    listen = [k for k, line in enumerate(lines) if line.strip() == "listen 80;"]
    assert len(listen) == 1, block
    lines[listen[0]] = lines[listen[0]].replace("listen 80;", f"listen 127.0.0.1:{port};")
    return "\n".join(lines) + "\n"


class Somik:
    """``somik serve --host 127.0.0.1 --port PORT ARGS`` as its own process (as docs/deploy.md
    starts one per machine), once it serves."""

    def __init__(self, *args: str) -> None:
        import sys
        import threading

        self.port = free_port()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "somik", "serve", "--host", "127.0.0.1", "--port",
             str(self.port), *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        threading.Thread(target=lambda: self.lines.extend(iter(self.proc.stdout.readline, "")),
                         daemon=True).start()
        deadline = time.monotonic() + 180
        while "serving at" not in self.text and time.monotonic() < deadline:
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        assert "serving at" in self.text, self.text

    @property
    def text(self) -> str:
        return "".join(self.lines)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


class Classroom:
    """Two ``somik serve`` behind nginx configured with docs/deploy.md's block."""

    def __init__(self, *serve_args: str) -> None:
        self.servers: list[Somik] = []
        self.nginx: Nginx | None = None
        try:
            self.servers = [Somik(*serve_args) for _ in DOC_SERVERS]
            self.port = free_port()
            self.site = site_for(nginx_block(), [s.port for s in self.servers], self.port)
            self.nginx = Nginx(self.site)
            assert wait_for_port(self.port), self.nginx.stop()
        except BaseException:
            self.stop()
            raise
        self.url = f"ws://127.0.0.1:{self.port}"

    def stop(self) -> str:
        log = self.nginx.stop() if self.nginx is not None else ""
        for server in self.servers:
            server.stop()
        return log
