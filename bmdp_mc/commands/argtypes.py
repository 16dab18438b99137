"""Argument types shared by the sub-commands: numbers are range-checked where they are parsed, so a bad
value is a one-line usage error (exit 2) before any work starts."""

from __future__ import annotations

import argparse
import math
import re
from typing import Callable

__all__ = ["positive_int", "nonnegative_int", "positive_float", "nonnegative_float", "fraction", "interval",
           "point", "byte_size", "format_bytes", "scheduler_address"]


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """A count: an integer >= 1."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def nonnegative_int(text: str) -> int:
    """A seed: an integer >= 0."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 (a time step, a density, a time budget)."""
    value = _float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    value = _float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {text}")
    return value


def fraction(text: str) -> float:
    """A finite number in [0, 1]."""
    value = _float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must lie in [0, 1], got {text}")
    return value


def interval(low: float, high: float, *, open_low: bool = False, unit: str = "") -> Callable[[str], float]:
    """The type of a finite number in ``[low, high]`` (``(low, high]`` with ``open_low``); ``unit`` names
    the unit in the message, e.g. ``degrees``."""
    bracket = "(" if open_low else "["
    where = f"{bracket}{low:g}, {high:g}]" + (f" {unit}" if unit else "")

    def check(text: str) -> float:
        value = _float(text)
        if not (low < value if open_low else low <= value) or not value <= high:
            raise argparse.ArgumentTypeError(f"must lie in {where}, got {text}")
        return value

    return check


def point(text: str) -> tuple[float, float]:
    """A point ``X,Y`` (where it lies is checked by the command)."""
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y, got {text!r}") from None
    return (x, y)


_SIZE = re.compile(r"(\d+(?:\.\d*)?|\.\d+)\s*([kmgt]?)i?b?", re.IGNORECASE)
_UNITS = {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}


def byte_size(text: str) -> int:
    """A memory size in bytes: a number with an optional unit K, M, G or T (powers of 1024), e.g. ``8G``."""
    m = _SIZE.fullmatch(text.strip())
    if m is None:
        raise argparse.ArgumentTypeError(f"not a size: {text!r} (expected e.g. 512M or 8G)")
    value = int(float(m.group(1)) * _UNITS[m.group(2).lower()])
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return value


def format_bytes(n: float) -> str:
    """``n`` bytes for people, e.g. ``3.2 GiB``."""
    units = ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB")
    k = 0
    while abs(n) >= 1024 and k < len(units) - 1:
        n, k = n / 1024, k + 1
    return f"{n:.0f} B" if k == 0 else (f"{n:.1f} {units[k]}" if n < 1e6 else f"{n:.2g} {units[k]}")


_ADDRESS = re.compile(r"(?:(tcp|tls|ws|wss|ucx)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})")


def scheduler_address(text: str) -> str:
    """A Dask scheduler's address ``[tcp://]HOST:PORT`` (also ``tls://``, ``ws://``, ``wss://``,
    ``ucx://``; an IPv6 host in brackets), port 1..65535; returned with its scheme."""
    m = _ADDRESS.fullmatch(text.strip())
    if m is None or not 1 <= int(m.group(3)) <= 65535:
        raise argparse.ArgumentTypeError(f"not a Dask scheduler address: {text!r} (expected tcp://HOST:PORT)")
    return f"{m.group(1) or 'tcp'}://{m.group(2)}:{int(m.group(3))}"
