"""Transports: which bus a node opens, and the loopback hub.

Choosing vcan0, the loopback hub or the in-process bus is configuration, never a code
path inside the plant or the TCU. Nodes get a python-can bus object; this module opens
it (through ``dbc.bus.open_bus`` where the codec package provides it) and starts or
checks the hub for the runner.
"""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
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
    """Open a bus by configuration: arguments, else CAN_INTERFACE / CAN_CHANNEL, else
    python-can's config files. Raises TransportError with a one-line reason."""
    try:
        from dbc import bus as dbc_bus  # the codec engineer's helper, where it exists
        opener = getattr(dbc_bus, "open_bus", None)
    except ImportError:
        opener = None
    interface = interface or os.environ.get("CAN_INTERFACE") or None
    channel = channel or os.environ.get("CAN_CHANNEL") or None
    try:
        if opener is not None:
            return opener(interface=interface, channel=channel, **kw)
        args = {}
        if interface:
            args["interface"] = interface
        if channel:
            args["channel"] = channel
        return can.Bus(**args, **kw)
    except TransportError:
        raise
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
def port_free(port: int, host: str = HUB_HOST) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def free_port(host: str = HUB_HOST) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def port_accepts(port: int, host: str = HUB_HOST, timeout: float = 0.2) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


class Hub:
    """The python-can-remote loopback hub as a child process, bound to 127.0.0.1 only.

    Uses ``dbc.hub`` where the codec package provides a starter, else runs
    ``python -m can_remote -i virtual -c 0 -H 127.0.0.1 -p PORT`` itself.
    """

    def __init__(self, port: int = 0, log_path: Path | None = None):
        self.port = port or free_port()
        self.log_path = log_path
        self.proc: subprocess.Popen | None = None
        self._impl = None

    @property
    def url(self) -> str:
        return hub_url(self.port)

    @property
    def config(self) -> BusConfig:
        return BusConfig("remote", self.url)

    def start(self) -> "Hub":
        if not port_free(self.port):
            raise TransportError(f"port {self.port} on {HUB_HOST} is in use (another hub or "
                                 f"program?): choose another with --port, or 0 for a free one")
        impl = _dbc_hub_starter()
        if impl is not None:
            try:
                self._impl = impl(self.port)
                return self
            except Exception as e:
                raise TransportError(f"cannot start the hub on {HUB_HOST}:{self.port}: {e}") from None
        out = open(self.log_path, "wb") if self.log_path else subprocess.DEVNULL
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "can_remote", "-i", "virtual", "-c", "0",
             "-H", HUB_HOST, "-p", str(self.port), "-v", "0"],
            stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        if out is not subprocess.DEVNULL:
            out.close()
        deadline = time.monotonic() + HUB_START_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise TransportError(f"the hub exited at start (code {self.proc.returncode}); "
                                     f"port {self.port} in use?")
            if port_accepts(self.port):
                return self
            time.sleep(0.05)
        self.stop()
        raise TransportError(f"the hub did not listen on {HUB_HOST}:{self.port} within "
                             f"{HUB_START_TIMEOUT_S:.0f} s")

    def alive(self) -> bool:
        if self.proc is not None:
            return self.proc.poll() is None
        return port_accepts(self.port)

    def stop(self) -> None:
        if self._impl is not None:
            for name in ("stop", "close", "terminate", "shutdown"):
                fn = getattr(self._impl, name, None)
                if callable(fn):
                    try:
                        fn()
                    except Exception:
                        pass
                    break
            self._impl = None
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(3)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


def _dbc_hub_starter():
    """``dbc.hub.start_hub(port)``-like callable if the codec package has one."""
    try:
        from dbc import hub as dbc_hub
    except ImportError:
        return None
    for name in ("start_hub", "start"):
        fn = getattr(dbc_hub, name, None)
        if callable(fn):
            return lambda port, fn=fn: fn(host=HUB_HOST, port=port)
    return None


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
