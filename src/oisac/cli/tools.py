"""The ``oisac`` commands that deal with the system around the link: ROS and key files."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import TextIO

from oisac.errors import InputError, OisacError
from oisac.link.auth import LinkKey

__all__ = ["keygen", "ros_environment", "ros_sim"]


def ros_environment() -> dict[str, str]:
    """Environment for roslaunch: oisac's ROS package on ROS_PACKAGE_PATH, this Python first on PATH."""
    from importlib import resources

    pkg = str(resources.files("oisac.ros") / "package")
    env = dict(os.environ)
    env["ROS_PACKAGE_PATH"] = os.pathsep.join(p for p in (pkg, env.get("ROS_PACKAGE_PATH", "")) if p)
    env["PATH"] = os.pathsep.join((os.path.dirname(sys.executable), env.get("PATH", "")))
    return env


def ros_sim(
    scenario: str, follower: str, launch_file: str = "sim_loop.launch", speed: float | None = None
) -> int:
    """Start the simulated loop over ROS (master, simulated pair, leader screen, follower).

    Returns:
        roslaunch's exit code.
    """
    import shutil
    import subprocess

    from oisac.cli.run import resolve_scenario

    resolve_scenario(scenario)  # a bad scenario is reported here, before ROS starts
    if shutil.which("roslaunch") is None:
        raise OisacError(
            "roslaunch not found: install ROS 1 from Debian (apt install python3-roslaunch python3-rospy "
            "python3-geometry-msgs python3-sensor-msgs python3-nav-msgs python3-std-msgs)"
        )
    args = ["roslaunch", "oisac", launch_file, f"scenario:={scenario}", f"follower:={follower}"]
    if speed is not None:  # simulated time (/clock) at that many times real time
        if not (math.isfinite(speed) and 0.05 <= speed <= 50.0):
            raise InputError(f"--speed must be in [0.05, 50], got {speed!r}")
        args += ["sim_time:=true", f"speed:={speed:g}"]
    return subprocess.call(args, env=ros_environment())


def keygen(output: Path | None, passphrase: bool, salt: str, stdin: TextIO | None = None) -> int:
    """Write a new link key as hex: 256 random bits, or scrypt of a passphrase read from ``stdin``.

    The file is created with mode 0600 and is never overwritten.
    """
    if passphrase:
        source = stdin or sys.stdin
        if source.isatty():
            import getpass

            text = getpass.getpass("passphrase: ")
        else:
            text = source.readline(1024).rstrip("\n")
        key = LinkKey.from_passphrase(text, salt)
    else:
        key = LinkKey.generate()
    if output is None:
        print(key.hex())
        return 0
    try:
        fd = os.open(output, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as err:
        raise OisacError(f"cannot create key file {output}: {err.strerror}") from None
    with os.fdopen(fd, "w") as fh:
        fh.write(key.hex() + "\n")
    print(f"wrote a {len(key.secret) * 8}-bit key to {output}", file=sys.stderr)
    return 0
