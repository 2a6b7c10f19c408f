"""The follower's receiver: camera image in, marker points and packet out.

Stateful like a video decoder: after a screen is found, the next frame is searched first in a
window around the last position (cheaper, and a look-alike elsewhere cannot take over), and
the whole image only when that fails.

Every screen whose packet decodes (authenticates, with a key) is a :class:`Sighting`. With a
key, every screen of an image is verified against the verifier's state from before the image,
so a second authenticated screen in view (a relay re-showing the leader's frames) is reported,
not taken for a replay; a cold search decodes every screen of the stage (contour pass) in which
one authenticates, up to the per-image budget, and while tracking the whole image (every stage)
is audited every ``audit_every`` frames. The primary result
is the sighting with the newest counter. All tuning values and work caps are in
:class:`~oisac.link.params.DetectorParams`; ``RxResult.counters`` says how much work an image
took.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import replace

import numpy as np

from oisac.core.camera import CameraIntrinsics
from oisac.errors import InputError
from oisac.link.assembly import marker_ids, nearest_quad
from oisac.link.auth import FreshnessVerifier, LinkKey
from oisac.link.completion import complete_passes
from oisac.link.copies import CopyDecoder
from oisac.link.decoding import MatrixDecoder
from oisac.link.found import Found, ImageSearch, PassFinds
from oisac.link.images import GrayFrame
from oisac.link.layout import ScreenLayout
from oisac.link.low_turns import LowContrastTurns
from oisac.link.markers import (
    MarkerCandidate,
    find_candidates,
    focus_point,
    screen_edges,
    stripe_score,
)
from oisac.link.memory import FailedScreens
from oisac.link.packet import Mode, VelocityLimits
from oisac.link.params import DEFAULT_PARAMS, DetectorParams
from oisac.link.ranking import ScreenRanker
from oisac.link.refine import diagonal_centres, ring_sides
from oisac.link.results import RxResult, RxStatus, Sighting
from oisac.link.rings import settle_rings
from oisac.link.scratch import Scratch
from oisac.link.screen_maps import ScreenMaps
from oisac.link.windows import clutter_window, cold_passes, ring_window, search_window, window_passes

__all__ = ["MAX_KEYED_DECODES", "MAX_KEYED_SCREENS", "Receiver", "RxResult", "RxStatus", "Sighting"]

#: Screens per image whose packet is decoded (with a key: put to the MAC check).
MAX_KEYED_SCREENS = DEFAULT_PARAMS.max_screens
#: With a key, copy decodings (combined or single copies, each up to 3 Reed-Solomon tries and
#: 2 counters at the MAC check) per image: the per-image forgery bound is this many times one's.
MAX_KEYED_DECODES = DEFAULT_PARAMS.max_keyed_decodes
_RANK_SUBS = [0, 2, 4, 6, 8]  # of a cell's 3 x 3 sub-samples: the corners and the centre


class Receiver:
    """Decodes screen frames from camera images, one video stream per instance.

    Args:
        layout: Screen layout shared with the transmitter.
        mode: ``paper`` or ``default``.
        limits: Velocity range of the quantiser.
        intrinsics: Camera model; when given, images must match its size and lens distortion
            is undone. None accepts any image size and assumes no distortion.
        key: Shared key (default mode): then only authenticated packets whose counter is
            newer than the last accepted one (before the image) are accepted.
        clock: With a key, for a leader sending clock counters: this robot's clock, seconds
            (e.g. ``time.time``), synchronised with the leader's (see
            :class:`~oisac.link.auth.FreshnessVerifier`).
        max_lead: With ``clock``: how far the leader's clock may be ahead of this one, s.
        params: Tuning values, work caps and per-image budgets.
    """

    def __init__(
        self,
        layout: ScreenLayout | None = None,
        mode: Mode | str = Mode.DEFAULT,
        limits: VelocityLimits | None = None,
        intrinsics: CameraIntrinsics | None = None,
        key: LinkKey | None = None,
        clock: Callable[[], float] | None = None,
        max_lead: float = 0.5,
        params: DetectorParams | None = None,
    ) -> None:
        self.mode = Mode.parse(mode)
        if key is not None and self.mode is not Mode.DEFAULT:
            raise InputError("authenticated packets need the default mode")
        if params is not None and not isinstance(params, DetectorParams):
            raise InputError(f"params must be DetectorParams, got {type(params).__name__}")
        self.params = params or DEFAULT_PARAMS
        self.verifier = None if key is None else FreshnessVerifier(key, clock=clock, max_lead=max_lead)
        self.layout = layout or ScreenLayout.for_mode(self.mode)
        self.limits = limits or VelocityLimits()
        self.intrinsics = intrinsics
        _ = self.layout.stripe_samples, self.layout.marker_centres_px  # (kept: not in the first image)
        self._maps = ScreenMaps(self.layout, intrinsics)
        self._copies = CopyDecoder(self.layout, self.limits, self.verifier, self.params)
        self._matrix = MatrixDecoder(self.layout, self.mode, self._copies, self.limits, self._maps.warp)
        # for ranking screens, each cell's centre and four corners of its inner half
        rank_samples = self._matrix.sample_screen.reshape(-1, 9, 2)[:, _RANK_SUBS].reshape(-1, 2)
        score_data = self.mode is Mode.DEFAULT and not self.layout.stripes_long
        p = self.params
        # the low-contrast passes check the edges and stripes of their screens against their
        # own least contrast
        low = replace(p, template_contrast=p.low_contrast_edge, stripe_contrast=p.low_contrast_edge)
        # completed screens (:mod:`~oisac.link.completion`) are stripe-checked at their own score
        self._completing = {q: replace(q, min_stripe_score=q.completion_stripe_score) for q in (p, low)}
        self._rankers = {
            q: ScreenRanker(
                self.layout,
                q,
                rank_samples,
                len(_RANK_SUBS),
                self._maps.homographies,
                self._maps.warp,
                score_data,
            )
            for q in (p, low, *self._completing.values())
        }
        self._low_params = low
        # only the default mode's check is strong enough for the screens they add
        self._low_passes = self.mode is Mode.DEFAULT
        self._last: np.ndarray | None = None  # last marker centres, (4, 2)
        self._rings: np.ndarray | None = None  # last outer-ring centre lines, (4, 4, 2)
        self._last_size = 0.0
        self._frame = 0  # images received
        self._since_full = 0  # images since the whole image was last searched
        self._failed = FailedScreens(self.params.failed_memory)
        self._track_fails = 0  # images in a row whose tracked screen did not decode
        self._cluttered = False  # the last cold search had more candidates than the cap
        self._low_turns = LowContrastTurns(self.params)
        self._scratch = Scratch()  # the binarisations' work images, kept from image to image

    def reset(self) -> None:
        """Forget the tracked screen (next frame is searched in the whole image)."""
        self._last = self._rings = None
        self._track_fails = 0

    def receive(self, image: object) -> RxResult:
        """Find the screens in ``image`` and decode their packets.

        Args:
            image: (H, W) grey or (H, W, 3) BGR camera image (see :class:`~oisac.link.images.GrayFrame`).

        Returns:
            The result for the primary screen (``points`` are set whenever four markers were
            found), with every decoded screen in ``sightings``.

        Raises:
            InputError: The image is not a usable array, is over the pixel limit, or does not
                match the intrinsics.
        """
        t0 = time.perf_counter()
        frame = GrayFrame(image, self.params.max_image_pixels)
        if self.intrinsics is not None and frame.shape != (
            self.intrinsics.height,
            self.intrinsics.width,
        ):
            raise InputError(
                f"image is {frame.shape[1]}x{frame.shape[0]} px but the camera is "
                f"{self.intrinsics.width}x{self.intrinsics.height}"
            )
        timings = {"gray": time.perf_counter() - t0}
        keyed = self.verifier is not None
        budget = self.params.max_keyed_decodes if keyed else self.params.max_decodes
        tracking = self._rings is not None or self._last is not None
        state = ImageSearch(
            [budget], budget, {}, audit=keyed and tracking and self._since_full + 1 >= self.params.audit_every
        )
        self._frame += 1
        self._failed.forget(self._frame)
        self._copies.next_image()
        if self.verifier is not None:
            self.verifier.begin_image()
        try:
            self._search_image(frame, timings, state)
        finally:
            if self.verifier is not None:
                self.verifier.end_image()
        state.counters["audit"] = int(state.audit)
        state.counters["copy_decodes"] = state.budget_start - state.budget[0]
        self._since_full = 0 if state.full else self._since_full + 1
        result = self._conclude(state, timings)
        timings["total"] = time.perf_counter() - t0
        return result

    def _search_image(self, frame: GrayFrame, timings: dict[str, float], state: ImageSearch) -> None:
        """Decode the screens of the image, most likely first, until a stop rule holds."""
        p = self.params
        for found, gray in self._screens(frame, timings, state):
            state.tried.append(found.points)
            state.counters["decoded"] = state.counters.get("decoded", 0) + 1
            before = self._copies.last_cells
            result = self._decode(gray, found.points, found.homography, timings, found.tracked, state.budget)
            counter = None
            if result.packet is not None and self.verifier is not None:
                counter = self.verifier.pending[-1]
            state.found.append((found, result, counter))
            state.decoded |= result.packet is not None
            if result.packet is not None:
                state.cells[len(state.found) - 1] = self._copies.last_cells
            if result.packet is None:
                self._failed.add(found.points, found.size, self._frame)
                self._copies.last_cells = before
            elif self.verifier is None or (found.tracked and not state.audit):
                # without a key, the first decoded screen; with one, the tracked screen
                # unless this image is an audit
                break
            if len(state.tried) >= p.max_screens or state.budget[0] <= 0:
                break

    def _conclude(self, state: ImageSearch, timings: dict[str, float]) -> RxResult:
        """The primary result from the screens decoded, and the tracking state it leaves."""
        if not state.found:
            self._last = self._rings = None
            return RxResult("no_markers", None, None, "markers not found", timings, counters=state.counters)
        good = [(n, f) for n, f in enumerate(state.found) if f[1].packet is not None]
        if good:
            # the newest counter; ties: the tracked one, else the first found
            def rank(item: tuple[int, tuple[Found, RxResult, int | None]]) -> tuple[int, int, int]:
                n, (found, _, counter) = item
                return (-1 if counter is None else counter, int(found.tracked), -n)

            best = max(good, key=rank)
            primary = best[1]
            self._copies.last_cells = state.cells[best[0]]  # a blend is re-read against it
            others = [f for _, f in good if f is not primary]
            sightings = tuple(
                Sighting(f.points, r.packet, c, f.tracked)
                for f, r, c in (primary, *others)
                if r.packet is not None
            )
        else:
            firm = [f for f in state.found if not f[0].low]
            if not firm:
                self._last = self._rings = None
                reason = "no screen of the low-contrast passes decoded"
                return RxResult("no_markers", None, None, reason, timings, counters=state.counters)
            primary, sightings = firm[0], ()
        found, result, _ = primary
        if found.low and result.packet is not None:
            self._low_turns.decoded(self._frame)
        self._track_fails = 0 if result.packet is not None else self._track_fails + 1
        self._last, self._rings, self._last_size = found.points, found.rings, found.size
        cold_look_alike = self.verifier is not None and not found.tracked
        if not good and (cold_look_alike or self._track_fails >= self.params.retrack_after):
            # only a screen that decodes is worth following: a look-alike would spend the next
            # image's budget first (with a key, one found cold is not followed at all)
            self._last = self._rings = None
        return replace(result, timings=timings, sightings=sightings, counters=state.counters)

    def _screens(
        self, frame: GrayFrame, timings: dict[str, float], state: ImageSearch
    ) -> Iterator[tuple[Found, np.ndarray]]:
        """Screens in the image, most likely first: last frame's, then near it, then anywhere.

        Each comes with the grey image it was found in: while last frame's rings are re-fitted
        in place, only the window around them is turned grey. Without a key, no new stage
        (contour pass) starts once a screen was decoded, whether or not its packet was good:
        the other quadruples of the stage are still tried, at little cost. With a key, the
        stage in which a screen authenticated is searched to its end (the caller stops at a
        tracked authenticated screen unless auditing), and a new stage starts after that only
        in an audit, which searches every stage.
        """

        def more() -> bool:
            if self.verifier is not None:
                # with a key, a new stage once a screen authenticated only in an audit
                return not state.decoded or state.audit
            if not state.tried:
                return True
            # a tracked look-alike that keeps failing must not hold the search forever
            stuck = state.found[0][0].tracked and self._track_fails >= self.params.retrack_after
            return stuck and len(state.tried) < self.params.max_screens and not state.decoded

        if self._rings is not None:
            t = time.perf_counter()
            window = frame.window(*ring_window(self._rings, self.layout.marker_modules, self.params))
            timings["gray"] += time.perf_counter() - t
            followed = self._follow(window, timings)
            if followed is not None:
                yield followed, window
        if not more():
            return
        t = time.perf_counter()
        gray = frame.full()
        timings["gray"] += time.perf_counter() - t
        if self._last is not None and self._track_fails < self.params.retrack_after:
            # (a tracked screen that keeps failing would only be found there again)
            near = search_window(self._last, self._last_size, gray.shape, self.params)
            for found in self._search(gray, near, timings, state, more):
                yield found, gray
        state.full = True
        for found in self._search(gray, None, timings, state, more):
            yield found, gray
        for found in self._completed(gray, timings, state):
            yield found, gray

    def _search(
        self,
        gray: np.ndarray,
        window: tuple[int, int, int, int] | None,
        timings: dict[str, float],
        state: ImageSearch,
        more: Callable[[], bool],
    ) -> Iterator[Found]:
        """Screens in the tracking window, or in the whole image if None, while ``more()``."""
        p, modules = self.params, self.layout.marker_modules
        if window is None:
            x0, y0, roi = 0, 0, gray
            degraded, scratch = self._cluttered, self._scratch
            # (in degraded mode one pass in a window; else, if nothing decodes, low-contrast ones)
            due = self._low_turns.due(self._frame) if self._low_passes and not degraded else None
            passes = cold_passes(gray.shape[1], p, degraded, self._frame, due)
            self._cluttered = False
        else:  # (a tracking window changes size every image: its work images are not kept)
            degraded, scratch = False, None
            x0, y0, x1, y1 = window
            roi = gray[y0:y1, x0:x1]
            if min(roi.shape[:2]) < p.min_window_px:
                return
            passes = window_passes(self._last_size, p, self._low_passes)
        standard = sum(not low for _, low in passes)
        seen_clutter = False
        for n, (block, low) in enumerate(passes):
            if not more() or (low and (seen_clutter or state.decoded)):  # (not in an audit)
                return
            t = time.perf_counter()
            rotation = standard * self._frame + n  # each pass and frame gathers elsewhere
            focus = None
            if degraded and not state.audit and p.clutter_window < 1.0:
                # the candidates over the cap gather at the focus: search around it only
                focus = focus_point(gray.shape, (0, 0), rotation)
                x0, y0, x1, y1 = clutter_window(gray.shape, focus, p)
                roi = gray[y0:y1, x0:x1]
                state.counters["clutter_window"] = 1
            cands = find_candidates(
                roi, block, (x0, y0), p, rotation, state.counters, low, modules, focus, scratch
            )
            timings["search"] = timings.get("search", 0.0) + time.perf_counter() - t
            state.counters["low_passes"] = state.counters.get("low_passes", 0) + int(low)
            cluttered = window is None and len(cands) >= p.max_candidates
            seen_clutter |= len(cands) >= p.max_candidates
            if cluttered:
                self._cluttered = True
                state.counters["cluttered"] = 1
                used = state.budget_start - state.budget[0]
                left = max(0, min(state.budget[0], p.max_decodes_cluttered - used))
                state.budget_start -= state.budget[0] - left  # so that the count stays true
                state.budget[0] = left
            t = time.perf_counter()
            q = self._low_params if low else p
            for found in self._match(gray, cands, window is not None, state, rotation, cluttered, q, low):
                timings["match"] = timings.get("match", 0.0) + time.perf_counter() - t
                yield found
                t = time.perf_counter()
            timings["match"] = timings.get("match", 0.0) + time.perf_counter() - t
            if self._cluttered:
                return  # degraded mode from this pass on

    def _match(
        self,
        gray: np.ndarray,
        cands: list[MarkerCandidate],
        tracking: bool,
        state: ImageSearch,
        rotation: int,
        cluttered: bool,
        p: DetectorParams,
        low: bool,
    ) -> Iterator[Found]:
        """Candidate quadruples whose stripes all check out, refined to sub-pixel, best first.

        Screens at the points in ``state.tried`` (already decoded in this image) are skipped;
        the order is :class:`~oisac.link.ranking.ScreenRanker`'s, with the contrasts of ``p``
        (the receiver's parameters, or the low-contrast passes' version of them); ``low`` marks
        the screens of a low-contrast pass.
        """
        shorts = None
        if len(cands) < 4:
            quads = np.zeros((0, 4), dtype=np.intp)
        elif tracking and self._last is not None:
            near = nearest_quad(cands, self._last, self._last_size, p)
            index = {id(c): n for n, c in enumerate(cands)}
            quads = np.array([[index[id(c)] for c in near]] if near is not None else [], dtype=np.intp)
        else:
            quads, shorts = screen_edges(gray, cands, self.layout, self._last, p, state.counters, rotation)
        finds = PassFinds(cands, shorts, p, rotation, low)
        if not tracking and not cluttered and len(cands) >= 2:
            # (completed only after the whole image: a screen of four markers anywhere in
            # view goes first, and a screen completed in the tracking window would keep a
            # leader back in view from being searched for)
            state.passes.append(finds)
        yield from self._ordered(gray, finds, quads, tracking, state, cluttered)

    def _completed(self, gray: np.ndarray, timings: dict[str, float], state: ImageSearch) -> Iterator[Found]:
        """Screens of the whole image's passes completed from a short edge, once no other was found.

        Default mode only (its check rejects a wrong completion), not in clutter, while no
        screen decoded, within ``max_screens`` and the budget. Where a marker found by its
        pattern has rings too faint to fit, the points are the candidates' and the pattern's.
        """
        p = self.params
        if state.tried or not self._low_passes or self._cluttered or p.max_completions == 0:
            return
        passes = complete_passes(gray, state, self.layout, p, self._maps.unwarp, self._maps.warp)
        t = time.perf_counter()
        for finds, cands, quads in passes:
            timings["match"] = timings.get("match", 0.0) + time.perf_counter() - t
            completed = replace(finds, cands=cands, params=self._completing[finds.params])
            yield from self._ordered(gray, completed, quads, False, state, False)
            t = time.perf_counter()

    def _ordered(
        self,
        gray: np.ndarray,
        finds: PassFinds,
        quads: np.ndarray,
        tracking: bool,
        state: ImageSearch,
        cluttered: bool,
    ) -> Iterator[Found]:
        """The screens ``quads`` of a pass's candidates in :class:`~oisac.link.ranking.ScreenRanker`'s order.

        Each is refined to sub-pixel when all four of its candidates have corners and their
        rings settle. The pass's parameters give the contrasts and the ranker.
        """
        cands, p, rotation, low = finds.cands, finds.params, finds.rotation, finds.low
        if len(quads) == 0:
            return
        centres = np.array([c.centre for c in cands])
        cand_sizes = np.array([c.size for c in cands])
        coarse = centres[quads]  # (M, 4, 2)
        sizes = cand_sizes[quads].mean(axis=1)
        ids = marker_ids(centres, cand_sizes, p.duplicate_tolerance)[quads]
        failed = self._failed.failed_at(coarse.mean(axis=1), sizes)
        tried = np.array(state.tried).reshape(-1, 4, 2)
        work = state.counters
        order = self._rankers[p].order(gray, coarse, sizes, ids, failed, tried, rotation, cluttered, work)
        for n in order.tolist():
            quad = [cands[k] for k in quads[n].tolist()]
            points, rings = coarse[n], None
            if all(c.quad is not None for c in quad):
                outer = np.array([c.quad for c in quad])
                state.counters["refines"] = state.counters.get("refines", 0) + 1
                rings = settle_rings(gray, outer, self.layout.marker_modules, p.first_fit_range)
                if rings is not None:
                    points = diagonal_centres(rings)
            yield Found(points, self._maps.homography(points), rings, float(sizes[n]), tracking, low)

    def _follow(self, gray: np.ndarray, timings: dict[str, float]) -> Found | None:
        """Re-fit last frame's rings in place: no contours at all while the screen is steady."""
        if self._rings is None:
            return None
        t = time.perf_counter()
        try:
            rings = settle_rings(gray, self._rings, self.layout.marker_modules, self.params.follow_fit_range)
            if rings is None:
                return None
            # the markers must keep their shape; a jump or a collapse means we lost them
            if (
                np.abs(ring_sides(rings) / ring_sides(self._rings) - 1).max()
                > self.params.follow_shape_change
            ):
                return None
            points = diagonal_centres(rings)
            h = self._maps.homography(points)
            if (
                stripe_score(gray, h, self.layout, self._maps.warp, self.params)
                < self.params.min_stripe_score
            ):
                return None
            return Found(points, h, rings, self._last_size, tracked=True)
        finally:
            timings["follow"] = time.perf_counter() - t

    def _decode(
        self,
        gray: np.ndarray,
        points: np.ndarray,
        homography: np.ndarray,
        timings: dict[str, float],
        tracked: bool,
        budget: list[int],
    ) -> RxResult:
        """One screen's packet (see :meth:`~oisac.link.decoding.MatrixDecoder.decode`)."""
        return self._matrix.decode(gray, points, homography, timings, tracked, budget)
