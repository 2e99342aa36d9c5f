"""argparse types shared by the tools' command lines (mission.py, fleet, monitor)."""

from __future__ import annotations

import argparse
import math

from gcs_tools.link.forward import parse_udpout


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return value


def positive_float(text: str) -> float:
    value = _finite(text)
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def non_negative_float(text: str) -> float:
    value = _finite(text)
    if not value >= 0.0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def vehicle_address(text: str) -> tuple[int, str, int]:
    """J=HOST:PORT -> (J, HOST, PORT)."""
    j, sep, addr = text.partition("=")
    host, sep2, port = addr.rpartition(":")
    if not (sep and sep2 and j.isdigit() and host and port.isdigit() and 0 < int(port) < 65536):
        raise argparse.ArgumentTypeError(
            f"expected J=HOST:PORT, e.g. 2=127.0.0.1:14541, got {text!r}"
        )
    return int(j), host, int(port)


def udpout(text: str) -> tuple[str, int]:
    """udpout:HOST:PORT -> (HOST, PORT)."""
    try:
        return parse_udpout(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def port_number(text: str) -> int:
    """A TCP port 0..65535 (0: the system picks a free one)."""
    if not (text.isdigit() and 0 <= int(text) < 65536):
        raise argparse.ArgumentTypeError(f"expected a port 0..65535, got {text!r}")
    return int(text)
