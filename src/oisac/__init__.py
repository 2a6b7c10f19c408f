"""oisac: optical integrated sensing and communication for cooperative mobile robots.

The leader's screen (:class:`FrameRenderer`) shows its velocity between four feature markers;
the follower's :class:`Receiver` finds the markers and decodes the packet from camera images.
:class:`CameraModel` renders what a camera sees of the screen, for testing without hardware.
"""

from typing import TYPE_CHECKING, Any

from oisac.errors import ConfigError, InputError, OisacError
from oisac.link.layout import ScreenLayout
from oisac.link.packet import Mode, Packet, VelocityLimits
from oisac.link.receiver import Receiver, RxResult
from oisac.link.transmitter import FrameRenderer
from oisac.sensing.camera import CameraIntrinsics, load_camera_info
from oisac.sensing.geometry import Mount, RelativePose

if TYPE_CHECKING:
    from oisac.sim.camera_model import CameraEffects, CameraFrame, CameraModel

_SIMULATOR = ("CameraEffects", "CameraFrame", "CameraModel")


def __getattr__(name: str) -> Any:
    """The simulator's camera model, imported on first use (a robot never loads the simulator)."""
    if name in _SIMULATOR:
        from oisac.sim import camera_model

        return getattr(camera_model, name)
    raise AttributeError(f"module 'oisac' has no attribute {name!r}")


__all__ = [
    "CameraEffects",
    "CameraFrame",
    "CameraIntrinsics",
    "CameraModel",
    "ConfigError",
    "FrameRenderer",
    "InputError",
    "Mode",
    "Mount",
    "OisacError",
    "Packet",
    "Receiver",
    "RelativePose",
    "RxResult",
    "ScreenLayout",
    "VelocityLimits",
    "load_camera_info",
]

__version__ = "0.1.0"
