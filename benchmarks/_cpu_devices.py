"""``--cpu-devices N``: split this CPU into N XLA devices, read ahead of the other arguments because the flag must be
in ``XLA_FLAGS`` before JAX starts (so this module imports no JAX)."""

from __future__ import annotations

import argparse
import os


def requested(argv) -> int:
    """N from ``--cpu-devices N`` in ``argv`` (default: every core)."""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--cpu-devices", type=int, default=os.cpu_count() or 1)
    return parser.parse_known_args(argv)[0].cpu_devices


def split_cpu(argv) -> None:
    """Adds ``--xla_force_host_platform_device_count=N`` to ``XLA_FLAGS`` when N > 1."""
    n = requested(argv)
    if n > 1:
        flags = os.environ.get("XLA_FLAGS", "")
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}"
