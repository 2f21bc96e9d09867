"""Transports: which bus a node opens, and the loopback hub.

Choosing vcan0, the loopback hub or the in-process bus is configuration, never a code
path inside the plant or the TCU. Nodes get a python-can bus object; this module opens
it (through ``dbc.bus.open_bus`` where the codec package provides it) and starts or
checks the hub for the runner.
"""
from __future__ import annotations

import os
import socket
from dataclasses import dataclass
from pathlib import Path

import can

HUB_HOST = "127.0.0.1"
HUB_DEFAULT_PORT = 54701
HUB_START_TIMEOUT_S = 15.0
VCAN = "vcan0"


class TransportError(RuntimeError):
    """A bus that cannot be had: the message is one line, for a person."""


@dataclass(frozen=True)
class BusConfig:
    interface: str          # socketcan | remote | virtual
    channel: str            # vcan0 | ws://127.0.0.1:PORT/ | name

    @property
    def transport(self) -> str:
        return {"socketcan": "socketcan", "remote": "hub"}.get(self.interface, self.interface)

    def env(self) -> dict[str, str]:
        """Environment for a child process: python-can's own variables."""
        return {"CAN_INTERFACE": self.interface, "CAN_CHANNEL": self.channel}

    def argv(self) -> list[str]:
        return ["--interface", self.interface, "--channel", self.channel]


def hub_url(port: int, host: str = HUB_HOST) -> str:
    return f"ws://{host}:{port}/"


def open_bus(interface: str | None = None, channel: str | None = None, **kw) -> can.BusABC:
    """Open a bus by configuration (``dbc.bus.open_bus``: arguments, else CAN_INTERFACE /
    CAN_CHANNEL, else python-can's config files). Raises TransportError, one line."""
    from dbc import bus as dbc_bus
    try:
        return dbc_bus.open_bus(interface=interface, channel=channel, **kw)
    except dbc_bus.BusOpenError as e:
        raise TransportError(str(e)) from None
    except Exception as e:  # python-can raises many kinds; the person needs one line
        raise TransportError(describe_bus_error(interface, channel, e)) from None


def describe_bus_error(interface, channel, exc: BaseException) -> str:
    what = f"{interface or '(python-can default)'} {channel or ''}".strip()
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    if interface == "socketcan":
        if not socketcan_available():
            return f"cannot open {what}: this kernel has no SocketCAN (AF_CAN); use --transport hub"
        if channel and not Path(f"/sys/class/net/{channel}").exists():
            return (f"cannot open {what}: no such interface (create it: modprobe vcan; "
                    f"ip link add dev {channel} type vcan; ip link set up {channel})")
    if interface == "remote":
        return f"cannot reach the hub at {channel}: {text} (is `python -m hil hub` or the runner running?)"
    return f"cannot open {what}: {text}"


# ------------------------------------------------------------------ SocketCAN / vcan0
def socketcan_available() -> bool:
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError:
        return False
    s.close()
    return True


def vcan_exists(channel: str = VCAN) -> bool:
    return socketcan_available() and Path(f"/sys/class/net/{channel}").exists()


# ------------------------------------------------------------------------- the hub
class Hub:
    """The python-can-remote loopback hub (``dbc.hub.Hub``) bound to 127.0.0.1 only;
    ``port=0`` takes a free one. Errors are TransportError, one line."""

    def __init__(self, port: int = 0, log_path: Path | None = None):
        from dbc import hub as dbc_hub
        self._mod = dbc_hub
        self._hub = dbc_hub.Hub(port or None, log_path=log_path)

    @property
    def port(self) -> int:
        return self._hub.port

    @property
    def url(self) -> str:
        return self._hub.url

    @property
    def config(self) -> BusConfig:
        return BusConfig("remote", self.url)

    def start(self) -> "Hub":
        try:
            self._hub.start()
        except self._mod.HubError as e:
            raise TransportError(str(e)) from None
        return self

    def alive(self) -> bool:
        return self._hub.alive()

    def stop(self) -> None:
        self._hub.stop()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


def choose(transport: str = "auto", port: int = 0) -> tuple[str, BusConfig | None]:
    """Resolve --transport: ('socketcan', cfg), ('hub', None: start one) or ('virtual', None)."""
    if transport == "auto":
        transport = "socketcan" if vcan_exists() else "hub"
    if transport == "socketcan":
        if not socketcan_available():
            raise TransportError("no SocketCAN in this kernel (AF_CAN missing): use --transport hub")
        if not vcan_exists():
            raise TransportError(f"{VCAN} does not exist: sudo modprobe vcan; sudo ip link add dev "
                                 f"{VCAN} type vcan; sudo ip link set up {VCAN} (or --transport hub)")
        return "socketcan", BusConfig("socketcan", VCAN)
    if transport in ("hub", "virtual"):
        return transport, None
    raise TransportError(f"unknown transport {transport!r} (auto, socketcan, hub, virtual)")
