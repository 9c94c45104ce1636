"""Where a Rerun recording goes: the .rrd file, and live viewers (spawned, or at a gRPC address)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..errors import MjspaceError

__all__ = ["SPAWN_PORT", "grpc_url", "sinks_for"]

SPAWN_PORT = 9876  # Rerun's default gRPC port


def grpc_url(addr: str) -> str:
    """A Rerun gRPC URL from ``HOST:PORT`` or a full ``rerun+http(s)://...`` URL."""
    if "://" in addr:
        return addr
    if ":" not in addr:
        raise MjspaceError(f"--connect {addr!r}: give HOST:PORT (e.g. 127.0.0.1:9876) or a rerun+http:// URL")
    return f"rerun+http://{addr}/proxy"


def sinks_for(path: Path, spawn: bool, connect: str | None) -> list[Any]:
    """The sinks of a recording: the file always; a spawned viewer and/or a viewer at ``connect``."""
    import rerun as rr

    try:
        sinks: list[Any] = [rr.FileSink(str(path))]
    except Exception as exc:  # the bindings raise plain exceptions for I/O problems
        raise MjspaceError(f"cannot create {path}: {exc}") from exc
    if spawn:
        try:
            rr.spawn(connect=False, port=SPAWN_PORT, hide_welcome_screen=True)
        except Exception as exc:
            raise MjspaceError(f"cannot start the Rerun viewer: {exc}") from exc
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{SPAWN_PORT}/proxy"))
    if connect is not None:
        sinks.append(rr.GrpcSink(grpc_url(connect)))
    return sinks
