"""Private network namespaces for tests with real peers that bind all interfaces or need their real address.

A namespace lives as long as the sleeping process that holds it: programs run in it through ``nsenter``, and
Python code on a thread of its own that joined it with ``setns`` (the threads that thread starts are in it too).
Needs root (or user namespaces) and ``unshare``/``nsenter``/``ip``: :func:`namespace_or_skip` says why not.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import threading
from collections.abc import Callable, Sequence
from typing import Any

import pytest

CLONE_NEWNET = 0x40000000


class NetworkNamespace:
    """A network namespace with its loopback up; ``close()`` (or the holder's death) removes it."""

    def __init__(self) -> None:
        self._holder = subprocess.Popen(["unshare", "-n", "sh", "-c", "ip link set lo up && echo up && exec sleep 1d"],
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if self._holder.stdout.readline().strip() != "up":
            self._holder.wait(5)
            raise OSError(f"cannot make a network namespace: {self._holder.stderr.read().strip()}")
        self.pid = self._holder.pid

    def command(self, args: Sequence[str]) -> list[str]:
        """``args`` as a command that runs in this namespace."""
        return ["nsenter", "-t", str(self.pid), "-n", "--", *map(str, args)]

    def run(self, args: Sequence[str], **kwargs: Any) -> subprocess.CompletedProcess:
        return subprocess.run(self.command(args), capture_output=True, text=True, **kwargs)

    def popen(self, args: Sequence[str], **kwargs: Any) -> subprocess.Popen:
        return subprocess.Popen(self.command(args), **kwargs)

    def call(self, fn: Callable[..., Any], *args: Any, timeout: float = 300.0) -> Any:
        """``fn(*args)`` on a thread inside this namespace; its result, or its exception raised here."""
        outcome: dict[str, Any] = {}

        def inside() -> None:
            try:
                join(self.pid)
                outcome["value"] = fn(*args)
            except BaseException as exc:  # noqa: BLE001 (re-raised on the caller's thread)
                outcome["error"] = exc

        thread = threading.Thread(target=inside, name=f"netns-{self.pid}", daemon=True)
        thread.start()
        thread.join(timeout)
        if thread.is_alive():
            raise TimeoutError(f"{fn.__name__} ran more than {timeout:g} s in the network namespace")
        if "error" in outcome:
            raise outcome["error"]
        return outcome.get("value")

    def close(self) -> None:
        if self._holder.poll() is None:
            self._holder.kill()
        self._holder.wait()
        for stream in (self._holder.stdout, self._holder.stderr):
            stream.close()


def join(pid: int) -> None:
    """Move the calling thread into the network namespace of process ``pid``."""
    fd = os.open(f"/proc/{pid}/ns/net", os.O_RDONLY)
    try:
        if ctypes.CDLL(None, use_errno=True).setns(fd, CLONE_NEWNET) != 0:
            raise OSError(ctypes.get_errno(), f"setns into the network namespace of {pid}")
    finally:
        os.close(fd)


def namespace_or_skip() -> NetworkNamespace:
    """A new namespace, or the test skipped with the reason this machine cannot make one."""
    missing = [tool for tool in ("unshare", "nsenter", "ip") if shutil.which(tool) is None]
    if missing:
        pytest.skip(f"network namespaces need {', '.join(missing)}")
    try:
        return NetworkNamespace()
    except OSError as exc:
        pytest.skip(str(exc))


def link(a: NetworkNamespace, b: NetworkNamespace, address_a: str, address_b: str, prefix: int = 24) -> None:
    """A veth pair between two namespaces, ``address_a`` on ``a``'s end and ``address_b`` on ``b``'s (a Wi-Fi
    link between a laptop and a drone, say)."""
    for args in (["ip", "link", "add", "veth0", "type", "veth", "peer", "name", "veth1", "netns", str(b.pid)],
                 ["ip", "addr", "add", f"{address_a}/{prefix}", "dev", "veth0"], ["ip", "link", "set", "veth0", "up"]):
        a.run(args, check=True)
    for args in (["ip", "addr", "add", f"{address_b}/{prefix}", "dev", "veth1"], ["ip", "link", "set", "veth1", "up"]):
        b.run(args, check=True)
