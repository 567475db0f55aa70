"""Connecting to an existing Ray cluster within a deadline.

``ray.init(address=...)`` on an address where no cluster answers retries for many minutes
(each of Ray's 20 attempts waits about 35 s for the GCS). :func:`connect` bounds the whole
connection by ``timeout_s``: first a TCP connection to the address is tried every
:data:`RETRY_S` until it is accepted (a cluster that is still starting gets the time), then
``ray.init`` runs on a helper thread that the caller waits for until the deadline. If the
deadline passes, :class:`~arm4dof.errors.CampaignError` says which address did not answer
and why; a ``ray.init`` still waiting then is left to Ray (a daemon thread, gone with the process).
"""

from __future__ import annotations

import socket
import threading
import time
from typing import Any

from arm4dof.errors import CampaignError

__all__ = ["RAY_TIMEOUT_S", "RETRY_S", "connect", "host_port"]

#: Default longest wait for an existing Ray cluster to answer [s] (``--ray-timeout``).
RAY_TIMEOUT_S = 20.0

#: Pause between two TCP connection attempts [s].
RETRY_S = 0.5


def host_port(address: str) -> tuple[str, int] | None:
    """``(host, port)`` of ``host:port``, ``[v6]:port`` or ``ray://host:port``; ``None`` for anything
    else (``auto``, ``local``, a name Ray resolves itself)."""
    text = address.strip()
    if "://" in text:
        text = text.split("://", 1)[1]
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        return None
    return host.strip("[]"), int(port)


def _wait_reachable(address: str, deadline: float, timeout_s: float) -> None:
    """Return once a TCP connection to ``address`` is accepted; raise at ``deadline``."""
    target = host_port(address)
    if target is None:
        return
    while True:
        left = deadline - time.monotonic()
        try:
            socket.create_connection(target, timeout=max(0.1, min(left, 5.0))).close()
            return
        except OSError as exc:
            error = exc.strerror or str(exc) or type(exc).__name__
        if deadline - time.monotonic() <= RETRY_S:
            raise CampaignError(f"cannot reach the Ray cluster at {address} within {timeout_s:g} s: {error}; "
                                "check --ray-address (or $RAY_ADDRESS), or wait longer with --ray-timeout")
        time.sleep(RETRY_S)


def connect(address: str, *, timeout_s: float = RAY_TIMEOUT_S, **init: Any) -> None:
    """``ray.init(address=address, **init)``, failing after ``timeout_s`` [s] instead of retrying for minutes.

    Raises:
        CampaignError: If ``timeout_s`` is not > 0, if the address refuses or drops TCP
            connections until the deadline, if ``ray.init`` has not returned by then, or if it failed.
    """
    if not timeout_s > 0:
        raise CampaignError(f"--ray-timeout must be > 0 s, got {timeout_s}")
    import ray

    deadline = time.monotonic() + timeout_s
    _wait_reachable(address, deadline, timeout_s)
    outcome: dict[str, BaseException] = {}

    def run() -> None:
        try:
            ray.init(address=address, **init)
        except BaseException as exc:  # noqa: BLE001 - handed to the waiting thread
            outcome["error"] = exc

    thread = threading.Thread(target=run, name="ray-connect", daemon=True)
    thread.start()
    thread.join(max(0.0, deadline - time.monotonic()))
    if thread.is_alive():
        raise CampaignError(f"the Ray cluster at {address} accepted a connection but did not answer within "
                            f"{timeout_s:g} s; is it the address of a Ray head? (--ray-timeout sets the wait)")
    if "error" in outcome:
        exc = outcome["error"]
        raise CampaignError(f"cannot connect to the Ray cluster at {address}: {type(exc).__name__}: {exc}") from exc
