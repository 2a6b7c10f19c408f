"""Run logs for tools: MCAP files for Foxglove, ROS message conversion, the Foxglove layout."""

from oisac.logs.mcap_log import McapLog
from oisac.logs.topics import FRAME_TOPICS, ROW_TOPICS, TOPICS

__all__ = ["FRAME_TOPICS", "ROW_TOPICS", "TOPICS", "McapLog"]
