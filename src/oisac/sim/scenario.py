"""Scenarios as TOML files: the leader's velocity profile, formation set-points and settings.

A scenario file (see ``scenarios/`` in the repository, or :func:`builtin_scenarios`)::

    name = "circle"                 # a plain file name: letters, digits, . _ - (not starting with .)
    duration = 60.0                 # s
    s0 = [1.25, -0.3, 0.0]          # initial leader pose in F: x (m), y (m), gamma (rad)
    start = "rest"                  # optional: "rest", or "formation" (both robots already moving)
    plan_horizon = 1.0              # optional: s ahead the leader's screen shows its speed changes

    [[segment]]                     # leader commands, in order; the last one lasts to the end
    duration = 60.0                 # s
    v = 0.125                       # m/s
    omega = 0.1                     # rad/s
    s_bar = [0.75, 0.0, 0.5236]     # desired pose in F during the segment

    [display]                       # optional: f_pub (Hz), t_tx (s), queue_size
    [follower]                      # optional: smoother, hold_time (s), estimator, mode, brake_decel,
                                    # predict, crosscheck, safety, camera_yaw (rad),
                                    # camera_yaw_weight, learn_yaw, law
    [camera]                        # optional: fps, jpeg (bool), shake (rad per m/s^2)

Every value is checked; an error names the file, the field and the allowed range.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

from oisac.errors import ConfigError
from oisac.estimation.camera_yaw import YawCalibrationParams
from oisac.files import MAX_CONFIG_BYTES, one_line, read_bounded
from oisac.link.packet import RELAY_AGE_MAX as PLAN_HORIZON_MAX

__all__ = [
    "CameraSettings",
    "Fault",
    "FollowerSettings",
    "Scenario",
    "Segment",
    "builtin_scenarios",
    "load_scenario",
]

V_MAX, OMEGA_MAX = 0.6, 0.2  # SPEC limits the leader's profile must respect


@dataclass(frozen=True)
class Segment:
    """One piece of the leader's velocity profile.

    Attributes:
        duration: Seconds.
        v: Commanded linear velocity, m/s (|v| <= 0.6).
        omega: Commanded angular velocity, rad/s (|omega| <= 0.2).
        s_bar: Desired leader pose in F during the segment, ``(x, y, gamma)`` (m, m, rad).
    """

    duration: float
    v: float
    omega: float
    s_bar: tuple[float, float, float]


@dataclass(frozen=True)
class FollowerSettings:
    """Follower options.

    Attributes:
        smoother: Apply the paper's acceleration smoother to the commands.
        hold_time: Seconds to keep the last measurement when markers are lost before
            commanding a stop (the paper keeps it; its follower then stops).
        estimator: Pose estimator, ``"planar"`` (oisac) or ``"paper"``.
        mode: Link mode, ``"default"`` or ``"paper"``.
        brake_decel: The smoother's braking limit, m/s^2 (the paper's symmetric smoother: 0.5,
            the acceleration limit; oisac brakes at up to 1.0).
        predict: Extrapolate the received velocity over the link's delay with the leader's
            transmitted acceleration state (default mode only).
        crosscheck: Check sensing against communication (the leader's track, the motion
            test, sequence windows; see :mod:`oisac.control.sources`).
        safety: Cap the speed towards the leader by the measured gap
            (:mod:`oisac.control.safety`).
        camera_yaw: The camera's yaw as a calibration drive estimated it, rad
            (:mod:`oisac.estimation.camera_yaw`; the paper's follower takes none).
        camera_yaw_weight: How many samples that estimate was drawn from.
        learn_yaw: Keep estimating the camera's yaw while driving.
        law: ``"weighted"`` (ours: the heading row's weight falls near the set-point,
            :class:`oisac.control.law.HeadingWeight`) or ``"paper"`` (all rows alike).
    """

    smoother: bool = True
    hold_time: float = 0.5
    estimator: str = "planar"
    mode: str = "default"
    brake_decel: float = 1.0
    predict: bool = True
    crosscheck: bool = True
    safety: bool = True
    camera_yaw: float = 0.0
    camera_yaw_weight: int = 0
    learn_yaw: bool = True
    law: str = "weighted"


@dataclass(frozen=True)
class CameraSettings:
    """The follower's camera in the loop.

    Attributes:
        fps: Frame rate, Hz.
        jpeg: Compress frames (a raw ROS image stream is not compressed).
        shake: Body-shake amplitude of the camera, rad of yaw per m/s^2 of the follower's
            acceleration.
        exposure: Exposure time, seconds (motion blur from the camera's own rotation).
    """

    fps: float = 30.0
    jpeg: bool = False
    shake: float = 0.015
    exposure: float = 0.012


STARTS = ("rest", "formation")
#: The largest camera yaw a scenario may give its follower, rad (the estimator's own bound).
_MAX_YAW = YawCalibrationParams().max_bias
#: The follower's control laws (:attr:`FollowerSettings.law`).
LAWS = ("weighted", "paper")
#: Longest scenario name (it names the run's files: ``<name>_<follower>.csv``).
MAX_NAME_CHARS = 100
_NAME = re.compile(rf"[A-Za-z0-9_-][A-Za-z0-9._-]{{0,{MAX_NAME_CHARS - 1}}}")
FAULT_KINDS = ("dropout", "frame_drop", "occlusion", "glare", "leader_stop")


@dataclass(frozen=True)
class Fault:
    """Something that goes wrong during a run.

    Attributes:
        kind: ``dropout`` (the camera delivers no image), ``frame_drop`` (each frame lost
            with probability ``level``), ``occlusion`` (marker B covered), ``glare`` (a bright
            patch over part of the screen, ``level`` its size as a fraction of the screen
            width), or ``leader_stop`` (the leader stops dead, ignoring its deceleration limit,
            and stays stopped).
        start: Seconds into the run.
        duration: Seconds (``leader_stop`` lasts to the end).
        level: Kind-specific strength in [0, 1].
    """

    kind: str
    start: float
    duration: float = 1.0
    level: float = 0.5

    def active(self, t: float) -> bool:
        """Whether the fault is in force at time ``t``."""
        if self.kind == "leader_stop":
            return t >= self.start
        return self.start <= t < self.start + self.duration


@dataclass(frozen=True)
class Scenario:
    """A closed-loop scenario.

    Attributes:
        name: Short name.
        duration: Seconds simulated.
        s0: Initial leader pose in F, ``(x, y, gamma)``.
        segments: Leader profile; the last segment extends to ``duration``.
        f_pub: Leader velocity publication rate, Hz.
        t_tx: Screen render-and-show time, seconds.
        queue_size: Screen node's subscriber queue size.
        follower: Follower options.
        camera: Camera options.
        seed: Base seed of the run's random streams.
        description: Free text.
        faults: Faults injected during the run (``[[fault]]`` tables).
        start: ``"rest"`` (both robots start standing) or ``"formation"``: both start already
            driving, the leader at the first segment's velocity and the follower at the
            velocity that holds the relative pose ``s0`` (the paper's braking trials start
            "until the formation stabilizes"; put ``s0`` at the first set-point).
        plan_horizon: Seconds ahead the leader's screen shows the speed changes its profile
            has planned (:mod:`oisac.control.preview`; a planned stop, a new cruise speed),
            or 0: the leader shows none, and its every change comes unannounced.
    """

    name: str
    duration: float
    s0: tuple[float, float, float]
    segments: tuple[Segment, ...]
    f_pub: float = 20.0
    t_tx: float = 0.060
    queue_size: int = 1
    follower: FollowerSettings = field(default_factory=FollowerSettings)
    camera: CameraSettings = field(default_factory=CameraSettings)
    seed: int = 1
    description: str = ""
    faults: tuple[Fault, ...] = ()
    start: str = "rest"
    plan_horizon: float = 0.0

    def __post_init__(self) -> None:
        if self.start not in STARTS:
            raise ConfigError(
                f"scenario {self.name}: start must be one of {', '.join(STARTS)}, got {self.start!r}"
            )
        h = self.plan_horizon
        if not (isinstance(h, int | float) and math.isfinite(h) and 0 <= h <= PLAN_HORIZON_MAX):
            raise ConfigError(
                f"scenario {self.name}: plan_horizon must lie in [0, {PLAN_HORIZON_MAX:.2f}] s, got {h!r}"
            )

    def speed_changes(self) -> list[tuple[float, float]]:
        """The leader's planned speed changes ``(start time s, speed m/s)``: every segment's start."""
        out, start = [], 0.0
        for seg in self.segments:
            out.append((start, seg.v))
            start += seg.duration
        return out

    def segment_at(self, t: float) -> tuple[int, Segment]:
        """Index and segment in force at time ``t`` (seconds)."""
        end = 0.0
        for k, seg in enumerate(self.segments):
            end += seg.duration
            if t < end:
                return k, seg
        return len(self.segments) - 1, self.segments[-1]

    def with_(self, **changes: Any) -> Scenario:
        """A copy with some fields replaced (``follower`` / ``camera`` fields by dict)."""
        if isinstance(changes.get("follower"), dict):
            changes["follower"] = replace(self.follower, **changes["follower"])
        if isinstance(changes.get("camera"), dict):
            changes["camera"] = replace(self.camera, **changes["camera"])
        return replace(self, **changes)


class _Reader:
    """Typed access to a TOML table with errors that name the file and the field."""

    def __init__(self, source: str, table: dict[str, Any], prefix: str = "") -> None:
        self.source, self.table, self.prefix = source, table, prefix

    def _fail(self, key: str, why: str) -> ConfigError:
        return ConfigError(f"{self.source}: {self.prefix}{key} {why}")

    def number(
        self, key: str, default: float | None, lo: float, hi: float, *, positive: bool = False
    ) -> float:
        if key not in self.table:
            if default is None:
                raise self._fail(key, "is missing")
            return default
        value = self.table[key]
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self._fail(key, f"must be a number, got {value!r}")
        if not lo <= value <= hi or (positive and value <= 0):
            raise self._fail(key, f"= {value} is outside the allowed range [{lo}, {hi}]")
        return float(value)

    def integer(self, key: str, default: int, lo: int, hi: int) -> int:
        value = self.table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self._fail(key, f"must be an integer, got {value!r}")
        if not lo <= value <= hi:
            raise self._fail(key, f"= {value} is outside the allowed range [{lo}, {hi}]")
        return value

    def boolean(self, key: str, default: bool) -> bool:
        value = self.table.get(key, default)
        if not isinstance(value, bool):
            raise self._fail(key, f"must be true or false, got {value!r}")
        return value

    def choice(self, key: str, default: str, allowed: tuple[str, ...]) -> str:
        value = self.table.get(key, default)
        if value not in allowed:
            raise self._fail(key, f"must be one of {', '.join(allowed)}, got {value!r}")
        return str(value)

    def pose(self, key: str, default: tuple[float, float, float] | None) -> tuple[float, float, float]:
        if key not in self.table and default is not None:
            return default
        value = self.table.get(key)
        if (
            not isinstance(value, list)
            or len(value) != 3
            or not all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value
            )
        ):
            raise self._fail(key, f"must be [x, y, gamma] (m, m, rad), got {value!r}")
        x, y, g = (float(v) for v in value)
        if not 0.2 <= x <= 5.0 or abs(y) > 3.0 or abs(g) > math.pi / 2:
            raise self._fail(key, "= [x, y, gamma] must have x in [0.2, 5] m, |y| <= 3 m, |gamma| <= pi/2")
        return x, y, g

    def sub(self, key: str) -> _Reader:
        value = self.table.get(key, {})
        if not isinstance(value, dict):
            raise self._fail(key, "must be a table")
        return _Reader(self.source, value, f"{self.prefix}{key}.")

    def check_keys(self, allowed: set[str]) -> None:
        unknown = sorted(set(self.table) - allowed)
        if unknown:
            names = ", ".join(sorted(allowed))
            raise ConfigError(f"{self.source}: unknown field {self.prefix}{unknown[0]} (allowed: {names})")


def _tables(data: dict[str, Any], key: str, source: str) -> list[_Reader]:
    """Readers for an array of tables (``[[key]]``), each naming itself ``key[k].``."""
    raw = data.get(key, [])
    if not isinstance(raw, list):
        raise ConfigError(f"{source}: {key} must be an array of tables ([[{key}]])")
    out = []
    for k, table in enumerate(raw):
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: {key}[{k}] must be a table")
        out.append(_Reader(source, table, f"{key}[{k}]."))
    return out


def parse_scenario(data: dict[str, Any], source: str = "<scenario>") -> Scenario:
    """Build a :class:`Scenario` from a parsed TOML document.

    Raises:
        ConfigError: A field is missing, unknown, of the wrong type or out of range.
    """
    top = _Reader(source, data)
    top.check_keys(
        {
            *("name", "description", "duration", "s0", "seed", "segment", "display"),
            *("follower", "camera", "fault", "start", "plan_horizon"),
        }
    )
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{source}: name must be a non-empty string")
    if not _NAME.fullmatch(name):
        raise ConfigError(
            f"{source}: name {name[:80]!r} must be a plain file name: letters, digits, '.', '_' or '-', "
            f"not starting with '.', at most {MAX_NAME_CHARS} characters (it names the run's files)"
        )
    duration = top.number("duration", None, 0.0, 3600.0, positive=True)
    segment_tables = _tables(data, "segment", source)
    if not segment_tables:
        raise ConfigError(f"{source}: needs at least one [[segment]]")
    segments = []
    for r in segment_tables:
        r.check_keys({"duration", "v", "omega", "s_bar"})
        segments.append(
            Segment(
                duration=r.number("duration", None, 0.0, 3600.0, positive=True),
                v=r.number("v", None, -V_MAX, V_MAX),
                omega=r.number("omega", 0.0, -OMEGA_MAX, OMEGA_MAX),
                s_bar=r.pose("s_bar", None),
            )
        )
    faults = []
    for r in _tables(data, "fault", source):
        r.check_keys({"kind", "start", "duration", "level"})
        faults.append(
            Fault(
                kind=r.choice("kind", "", FAULT_KINDS),
                start=r.number("start", None, 0.0, 3600.0),
                duration=r.number("duration", 1.0, 0.0, 3600.0),
                level=r.number("level", 0.5, 0.0, 1.0),
            )
        )
    disp = top.sub("display")
    disp.check_keys({"f_pub", "t_tx", "queue_size"})
    fol = top.sub("follower")
    fol.check_keys(
        {"smoother", "hold_time", "estimator", "mode", "brake_decel", "predict", "crosscheck", "safety"}
        | {"camera_yaw", "camera_yaw_weight", "learn_yaw", "law"}
    )
    cam = top.sub("camera")
    cam.check_keys({"fps", "jpeg", "shake", "exposure"})
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{source}: description must be a string")
    return Scenario(
        name=name,
        description=description,
        duration=duration,
        s0=top.pose("s0", None),
        seed=top.integer("seed", 1, 0, 2**31 - 1),
        segments=tuple(segments),
        f_pub=disp.number("f_pub", 20.0, 0.0, 1000.0, positive=True),
        t_tx=disp.number("t_tx", 0.060, 0.0, 10.0, positive=True),
        queue_size=disp.integer("queue_size", 1, 1, 1000),
        follower=FollowerSettings(
            smoother=fol.boolean("smoother", True),
            hold_time=fol.number("hold_time", 0.5, 0.0, 60.0),
            estimator=fol.choice("estimator", "planar", ("planar", "paper")),
            mode=fol.choice("mode", "default", ("default", "paper")),
            brake_decel=fol.number("brake_decel", 1.0, 0.5, 5.0),
            predict=fol.boolean("predict", True),
            crosscheck=fol.boolean("crosscheck", True),
            safety=fol.boolean("safety", True),
            camera_yaw=fol.number("camera_yaw", 0.0, -_MAX_YAW, _MAX_YAW),
            camera_yaw_weight=fol.integer("camera_yaw_weight", 0, 0, 10**6),
            learn_yaw=fol.boolean("learn_yaw", True),
            law=fol.choice("law", "weighted", LAWS),
        ),
        camera=CameraSettings(
            fps=cam.number("fps", 30.0, 1.0, 240.0),
            jpeg=cam.boolean("jpeg", False),
            shake=cam.number("shake", 0.015, 0.0, 1.0),
            exposure=cam.number("exposure", 0.012, 0.0, 0.2),
        ),
        faults=tuple(faults),
        start=top.choice("start", "rest", STARTS),
        plan_horizon=top.number("plan_horizon", 0.0, 0.0, PLAN_HORIZON_MAX),
    )


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario TOML file.

    The file is read only if it is a regular file of at most 64 KiB
    (:data:`oisac.files.MAX_CONFIG_BYTES`).

    Raises:
        ConfigError: The file cannot be read, is not TOML, or a field is invalid.
    """
    p = Path(path)
    raw = read_bounded(p, MAX_CONFIG_BYTES, "scenario", ConfigError)
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as err:
        raise ConfigError(f"cannot read scenario {p}: not UTF-8 text ({err.reason})") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{p}: not valid TOML: {one_line(str(err))}") from None
    except RecursionError:
        raise ConfigError(f"{p}: not valid TOML: nested too deeply") from None
    return parse_scenario(data, str(p))


def builtin_scenarios() -> dict[str, Scenario]:
    """The scenarios shipped with oisac (the paper's experiments), by name."""
    out = {}
    for entry in sorted(resources.files("oisac.scenarios").iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".toml"):
            sc = parse_scenario(tomllib.loads(entry.read_text(encoding="utf-8")), entry.name)
            out[sc.name] = sc
    return out
