"""Which screen is the leader: every decoded screen checked against the track before it is used.

A camera image may show more than one screen whose packet decodes: the leader, and a relay
re-showing its keyed frames, or a poster with a data matrix pasted from it. Per frame the
:class:`SourceMonitor`

1. estimates the pose of every sighting (a screen whose packet decoded; without a key, also
   the receiver's screen without a packet);
2. keeps those where the track predicts them (:meth:`LeaderTrack.pose_residual`) and, for
   authenticated counters, no older than the track's counter allows (a relay lags by at least
   one capture and one display); with a key, a screen whose counter is *ahead* of the track's
   shows the track was on a relay, and the track restarts on it;
3. without a track, takes the one newest counter; two screens with the same newest counter (a
   pasted matrix) are ambiguous and neither is used;
4. adds the chosen pose and its packet's claimed velocity to the track and runs the motion test;
   after ``TrackParams.strikes`` failures in a row the source is distrusted: its claims are
   dropped, and until they have agreed with its motion for a whole window again the follower
   runs on sensing alone (the leader's velocity as the camera sees it).

Every decision is counted in :attr:`SourceMonitor.counts` (the follower's diagnostics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from oisac.estimation.track import LeaderTrack, OwnPath, TrackParams, compose
from oisac.link.layout import ScreenLayout
from oisac.link.packet import Packet
from oisac.link.receiver import RxResult
from oisac.sensing.camera import CameraIntrinsics
from oisac.sensing.geometry import Mount
from oisac.sensing.pose import estimate_pose

__all__ = ["Selected", "SourceMonitor"]

COUNTS = (
    *("accepted", "off_track", "contradicted", "stale_counter", "ambiguous", "relocated"),
    *("inconsistent", "no_pose"),
)


@dataclass(frozen=True)
class Selected:
    """The leader's measurement from one frame.

    Attributes:
        stamp: Exposure stamp, seconds.
        pose: Leader pose in F ``[x, y, gamma]`` (m, m, rad).
        packet: Its packet, if one decoded.
        counter: Its authenticated full counter (with a key), else None.
    """

    stamp: float
    pose: np.ndarray
    packet: Packet | None
    counter: int | None


@dataclass(frozen=True)
class _Candidate:
    pose: np.ndarray
    packet: Packet | None
    counter: int | None


@dataclass
class SourceMonitor:
    """Chooses the leader among a frame's screens and checks its motion against its packets.

    Attributes:
        intrinsics: The camera's intrinsics (points are raw pixels).
        layout: The screen layout.
        mount: Mounting geometry.
        estimator: Pose estimator name.
        authenticated: Only screens with an accepted packet are candidates.
        own: The follower's own path in its odometry frame.
        params: The track's error budget.
        link_latency: Seconds a packet's velocity is older than its frame (its claim starts then).
        distrust_hold: Seconds the follower ignores the packets after a source was distrusted.
    """

    intrinsics: CameraIntrinsics
    layout: ScreenLayout
    mount: Mount
    estimator: str
    authenticated: bool
    own: OwnPath
    params: TrackParams = field(default_factory=TrackParams)
    link_latency: float = 0.085
    distrust_hold: float = 1.0

    def __post_init__(self) -> None:
        self.track = LeaderTrack(self.params)
        self.counts = dict.fromkeys(COUNTS, 0)
        self.verdict: bool | None = None  # last motion test (None: not enough track yet)
        self._distrusted_at = -math.inf
        self._since_distrust: bool | None = None  # verdict of the track built after a distrust

    def trusted(self, t: float) -> bool:
        """Whether the follower may act on the source at time ``t`` (not within a distrust)."""
        if t - self._distrusted_at < self.distrust_hold:
            return False
        return self._since_distrust is not False

    def reset(self) -> None:
        """Forget the track (a clock jump)."""
        self.track.reset()
        self.verdict = None

    def _candidates(self, result: RxResult) -> list[_Candidate]:
        """Every sighting of a frame (without any, the receiver's screen) with its pose."""
        raw: list[tuple[np.ndarray, Packet | None, int | None]] = [
            (s.points, s.packet, s.counter) for s in result.sightings
        ]
        if not raw and result.points is not None:
            raw = [(result.points, result.packet, None)]
        return self._posed(raw)

    def _posed(self, raw: list[tuple[np.ndarray, Packet | None, int | None]]) -> list[_Candidate]:
        """The screens ``(points, packet, counter)`` whose pose can be estimated, with it."""
        out = []
        for points, packet, counter in raw:
            if packet is None and self.authenticated:
                continue
            if not np.isfinite(points).all():
                self.counts["no_pose"] += 1
                continue
            ideal = self.intrinsics.undistort_points(points)
            est = estimate_pose(ideal, self.intrinsics, self.layout, self.mount, method=self.estimator)
            if est is None or not np.isfinite(est.pose.as_array()).all():
                self.counts["no_pose"] += 1
                continue
            out.append(_Candidate(est.pose.as_array(), packet, counter))
        return out

    def plain(self, stamp: float, result: RxResult) -> Selected | None:
        """The receiver's own screen, unchecked (the paper's follower): no track, no tests."""
        if result.points is None:
            return None
        cands = self._posed([(result.points, result.packet, None)])
        if not cands:
            return None
        return Selected(stamp, cands[0].pose, cands[0].packet, None)

    def select(self, stamp: float, result: RxResult) -> Selected | None:
        """The leader's measurement in one frame (None: none, or none to be trusted)."""
        cands = self._candidates(result)
        if not cands:
            return None
        base = self.own.at(stamp)
        in_o = [compose(base, c.pose) for c in cands]
        chosen = self._choose(stamp, cands, in_o)
        if chosen is None:
            self._words_only(stamp, cands)
            return None
        cand, pose_o = cands[chosen], in_o[chosen]
        self.track.add(stamp, pose_o, cand.pose, cand.counter)
        packet = cand.packet
        if packet is not None:
            self._claim(stamp, packet)
        self._judge_motion(stamp)
        self.counts["accepted"] += 1
        return Selected(stamp, cand.pose, packet, cand.counter)

    def _choose(self, stamp: float, cands: list[_Candidate], in_o: list[np.ndarray]) -> int | None:
        track, prm = self.track, self.params
        if track.empty:
            counters = [c.counter for c in cands]
            if all(c is None for c in counters):
                return 0 if len(cands) == 1 else self._ambiguous()
            newest = max(c for c in counters if c is not None)
            best = [k for k, c in enumerate(counters) if c == newest]
            return best[0] if len(best) == 1 else self._ambiguous()
        scored = []
        relocate = None
        for k, (cand, pose_o) in enumerate(zip(cands, in_o, strict=True)):
            lag = 0.0 if cand.counter is None else track.counter_lag(stamp, cand.counter)
            nis = track.pose_residual(stamp, pose_o, cand.pose)
            if nis > prm.gate_nis:
                if track.pose_residual(stamp, pose_o, cand.pose, claimed=False) <= prm.gate_nis:
                    # where sensing expects the tracked screen, not where its packets say it
                    # went: the same screen, whose claims contradict its motion
                    self.counts["contradicted"] += 1
                    track.strikes += 1
                    nis = prm.gate_nis
                else:
                    self.counts["off_track"] += 1
                    if cand.counter is not None and lag < -prm.counter_tolerance:
                        relocate = k  # authenticated and ahead of the track: the track lagged
                    continue
            if lag > prm.counter_tolerance:
                self.counts["stale_counter"] += 1
                continue
            scored.append((nis, k))
        if scored:
            return min(scored)[1]
        if relocate is not None:
            self.counts["relocated"] += 1
            track.reset()
            self.verdict = None
            return relocate
        return None

    def _claim(self, stamp: float, packet: Packet) -> None:
        """The velocity a packet in a frame exposed at ``stamp`` claims, from when it takes effect.

        A relay packet (the column leader's speed, :mod:`oisac.control.column`) claims nothing
        of the screen's own motion.
        """
        if packet.relay is not None or not (math.isfinite(packet.v) and math.isfinite(packet.omega)):
            return
        valid_from = stamp - self.link_latency + self.params.base_lag
        self.track.claim(valid_from, np.array([packet.v, packet.omega]), any(packet.accel))

    def _words_only(self, stamp: float, cands: list[_Candidate]) -> None:
        """Keep the leader's words from a screen whose place was refused.

        An authenticated packet with a timely counter is what the leader said, wherever the
        screen showing it stands (a relay): its velocity keeps the track's prediction tight.
        """
        if self.track.empty:
            return
        for cand in cands:
            packet = cand.packet
            if cand.counter is None or packet is None:
                continue
            if abs(self.track.counter_lag(stamp, cand.counter)) <= self.params.counter_tolerance:
                self._claim(stamp, packet)
                return

    def _ambiguous(self) -> int | None:
        """Count an ambiguous frame; no screen is chosen (None)."""
        self.counts["ambiguous"] += 1
        return None

    def _judge_motion(self, stamp: float) -> None:
        """Run the motion test; distrust the source after ``strikes`` failures in a row.

        A distrusted source's claims are dropped (its poses are still the screen's); it is
        trusted again once its motion agreed with its new claims over a whole window.
        """
        track, prm = self.track, self.params
        nis = track.motion_nis()
        if nis is not None:
            self.verdict = nis <= prm.motion_nis
            if self.verdict:
                if self._since_distrust is False and track.claims_span() >= prm.window - 1e-9:
                    self._since_distrust = True
            else:
                track.strikes += 1
        if track.strikes >= prm.strikes:
            self.counts["inconsistent"] += 1
            self._distrusted_at = stamp
            self._since_distrust = False
            track.forget_claims()
            self.verdict = False
        elif self.verdict:
            track.strikes = 0
