"""A run's log as an MCAP file (ROS 1 encoding), written as the run goes, for Foxglove.

Messages are serialised with rosbags' ROS 1 Noetic typestore (``ros1`` message encoding, schemas
registered as ``ros1msg`` with their full definitions), so Foxglove, ``mcap`` readers and
rosbags all read them without a ROS install. Every topic of :data:`oisac.logs.topics.TOPICS` is
registered when the file is opened; camera frames are written as they are decoded, and the rows
of the control steps before each frame with it (:meth:`McapLog.add_rows`), so the file grows in
time order and an interrupted run keeps everything up to its last chunk; :meth:`McapLog.close`
(also on leaving a ``with`` block) writes the rest and the index.
"""

from __future__ import annotations

import types
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any, Self

import numpy as np
from mcap.writer import CompressionType, Writer

from oisac.link.results import RxResult
from oisac.logs.draw import annotate, encode_jpeg
from oisac.logs.messages import Messages, to_ns
from oisac.logs.topics import TOPICS, frame_messages, row_messages

__all__ = ["McapLog", "ros1_schema_name"]


def ros1_schema_name(msgtype: str) -> str:
    """The ROS 1 name of a rosbags type name (``geometry_msgs/msg/Pose`` -> ``geometry_msgs/Pose``)."""
    return msgtype.replace("/msg/", "/")


class McapLog:
    """An MCAP file being written.

    Args:
        path: The file to write (replaced if it exists).
        metadata: Written as the file's ``oisac`` metadata record (scenario, follower, ...).
        jpeg_quality: Of the camera images.

    Raises:
        OSError: The file cannot be created.
    """

    def __init__(self, path: Path, metadata: Mapping[str, str] | None = None, jpeg_quality: int = 80) -> None:
        self.path = path
        self.messages = Messages()
        self.jpeg_quality = jpeg_quality
        self.counts: Counter[str] = Counter()
        self.rows_written = 0
        self._fh: IO[bytes] | None = path.open("wb")
        self._writer = Writer(self._fh, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros1", library="oisac")
        self._channels: dict[str, int] = {}
        schemas: dict[str, int] = {}
        for topic, msgtype in TOPICS.items():
            if msgtype not in schemas:
                text, _ = self.messages.typestore.generate_msgdef(msgtype, ros_version=1)
                schemas[msgtype] = self._writer.register_schema(
                    name=ros1_schema_name(msgtype), encoding="ros1msg", data=text.encode()
                )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="ros1", schema_id=schemas[msgtype]
            )
        if metadata:
            self._writer.add_metadata("oisac", dict(metadata))

    def write(self, topic: str, msg: Any, ns: int) -> None:
        """Write ``msg`` on ``topic`` (one of :data:`TOPICS`) with log and publish time ``ns``."""
        if self._fh is None:
            raise ValueError(f"{self.path} is closed")
        self._writer.add_message(
            self._channels[topic],
            log_time=ns,
            data=self.messages.serialize(msg),
            publish_time=ns,
            sequence=self.counts[topic],
        )
        self.counts[topic] += 1

    def add_row(self, row: Mapping[str, float]) -> None:
        """Write the messages of one control step (a row of the run's log)."""
        ns = to_ns(row["t"])
        for topic, msg in row_messages(self.messages, row):
            self.write(topic, msg, ns)
        self.rows_written += 1

    def add_rows(self, rows: Sequence[Mapping[str, float]]) -> None:
        """Write the rows of ``rows`` not written yet (``rows`` is the run's growing list)."""
        for row in rows[self.rows_written :]:
            self.add_row(row)

    def add_frame(
        self, t: float, image: np.ndarray, result: RxResult, stats: Mapping[str, float] | None = None
    ) -> None:
        """Write one decoded camera frame: the image with its detections drawn, and the packet.

        Args:
            t: Exposure time, seconds.
            image: The camera image (BGR or grey).
            result: What the receiver got from it.
            stats: The frame's entry in the run's ``frames`` (point error, blur, receiver time).
        """
        jpeg = encode_jpeg(annotate(t, image, result), self.jpeg_quality)
        ns = to_ns(t)
        for topic, msg in frame_messages(self.messages, t, jpeg, result, stats):
            self.write(topic, msg, ns)

    def close(self) -> None:
        """Finish the file (summary and index) and close it; closing twice does nothing."""
        if self._fh is None:
            return
        fh, self._fh = self._fh, None
        try:
            self._writer.finish()  # type: ignore[no-untyped-call]
        finally:
            fh.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: types.TracebackType | None,
    ) -> None:
        self.close()
