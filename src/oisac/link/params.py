"""Every tuning value of the marker search and the receiver, in one place.

As OpenCV's ``aruco::DetectorParameters`` does for its detector: one frozen dataclass whose
defaults are what the receiver uses, each field documented. The work caps bound what one image
can cost, whatever it shows (tiled look-alikes, nests of squares, posters): they are what keep
a crafted frame within a small multiple of a normal frame's decode time.
"""

from __future__ import annotations

from dataclasses import dataclass

from oisac.errors import InputError
from oisac.link.images import MAX_IMAGE_PIXELS

__all__ = ["DEFAULT_PARAMS", "DetectorParams"]


@dataclass(frozen=True)
class DetectorParams:
    """Tuning values of the marker search, the screen assembly and the receiver's budgets."""

    # --- input ---
    max_image_pixels: int = MAX_IMAGE_PIXELS
    """Most pixels (width x height) of an image; larger ones are refused before conversion."""

    # --- binarisation ---
    threshold_offset: int = -8
    """A pixel is white if it is this much above the mean of its window, grey levels (negative)."""
    saturated: int = 250
    """Grey level at and above which a pixel counts as white whatever its surround."""
    block_fraction_near: int = 20
    """Cold search, first pass: the threshold window is the image width over this (near screens)."""
    block_fraction_far: int = 80
    """Cold search, second pass: the image width over this (far screens, one-module rings).

    In clutter (a pass over ``max_candidates``), one pass runs per image, in turn."""
    min_block_near: int = 15
    """Least threshold window of the first cold pass, pixels (odd)."""
    min_block_far: int = 7
    """Least threshold window of the second cold pass and of the tracking window, pixels (odd)."""
    track_block: float = 0.6
    """Threshold window in the tracking window, in last marker sizes."""
    low_contrast_floor: float = 1.0
    """Low-contrast passes: a pixel is white if it is this many grey levels above the mean of its
    window, or ``low_contrast_std`` of the window's standard deviations if that is more (a dim
    or backlit screen's rings are a few grey levels deep; the noise of a flat area is cleared
    as speckle)."""
    low_contrast_std: float = 0.3
    """Low-contrast passes: the margin above the window's mean, in its standard deviations."""
    low_contrast_fractions: tuple[int, ...] = (80, 20)
    """Cold search, when the passes above found no screen whose packet decodes: one
    low-contrast pass per entry, the threshold window the image width over it (at least
    ``min_block_far``), ``low_contrast_per_image`` of them per image, in turn. Not in clutter
    (a pass over ``max_candidates``): look-alikes do not hide in low contrast, and the work
    stays that of the two passes above. The tracking window has one too, at its own window.
    Default mode only: the paper mode's packet has no check (a majority vote of repeated
    bits), so every screen they add could give a wrong packet. The small window goes first: it
    finds dim screens from 0.8 m on, the large one near ones. A third, 40, found one more frame
    in 1,400 wild-camera frames (seed 2, 0.5 to 1.5 m, 0 to 50 degrees)."""
    low_contrast_per_image: int = 1
    """Low-contrast passes per image, at most: the entries of ``low_contrast_fractions`` take
    turns from image to image. A low-contrast pass traces the noise of flat areas too (2,000
    to 10,000 contours in a room's frame, against a few hundred in a normal pass) and costs
    3 to 18 ms: all three on every image in which no screen decoded made such an image cost
    5 to 12 times the median frame, a follower that lost sight of its leader a whole core at
    30 frames a second. A screen that needs one is found within as many images as there are
    entries and then tracked in its window, whose own low-contrast pass runs every image."""
    low_contrast_hold: int = 30
    """For this many images after a screen found in low contrast gave the packet (1 s at 30
    frames a second), every entry of ``low_contrast_fractions`` runs on each image: while the
    link is in low contrast (a dim room, a steep view), a screen lost from its window is found
    again on the next image."""
    low_contrast_majority: int = 3
    """Low-contrast passes: side of the majority (median) filter on the binary image, pixels
    (odd; 0 for none). At a margin of a grey level, the noise of flat areas leaves blobs of a
    pixel or two that speckle clearing misses where they are sparse: in the fuzz campaign's
    frames with no screen, a median of 4,400 contours a pass (1,600 with the filter). Rings a
    module wide stay; on 1,400 wild-camera frames (seed 2, 0.5 to 1.5 m and 0 to 50 degrees)
    the filter lost 3 frames and gained 3."""
    low_contrast_majority_near: int = 5
    """Low-contrast passes with a threshold window of at least ``low_contrast_near_block``
    pixels (the cold search's near pass, and the tracking window of a near screen): side of
    their majority filter instead. Their screens' modules are 5 pixels or more (0.8 m: 7), so
    a 5 x 5 majority keeps the rings and clears the noise blobs of 3 to 4 pixels that a 3 x 3
    one leaves: in the fuzz campaign's costliest frames, 250 to 900 contours where there were
    1,000 to 1,900. On 2,800 wild-camera frames (0.5 to 3 m, 0 to 60 degrees) it lost the same
    frames with seed 3 and 2 frames more with seed 2."""
    low_contrast_near_block: int = 25
    """Least threshold window (pixels) of the low-contrast passes that use
    ``low_contrast_majority_near``."""
    low_contrast_max_corners: int = 6000
    """Low-contrast passes: most corner pixels (where the binary image flips both ways) before
    the margin is raised; a third of them is about the number of contours to trace (1,600 a
    pass in the median fuzz frame, 5,600 at most). On 1,400 wild-camera frames (seed 2, 0.5
    to 1.5 m, 0 to 50 degrees) the raise lost 7 frames at 6,000 and 34 at 3,000."""
    low_contrast_floor_step: float = 1.0
    """Low-contrast passes: grey levels the margin is raised by when the corners are too many."""
    low_contrast_raises: int = 3
    """Low-contrast passes: most raises of the margin (each a binarisation more, ~1 ms)."""
    low_contrast_edge: float = 6.0
    """Low-contrast passes: least white-black spread of a short edge's template and of the
    stripe samples, grey levels (``template_contrast`` and ``stripe_contrast`` elsewhere)."""
    speckle_window: int = 9
    """Window of the speckle test, pixels."""
    speckle_density: float = 0.15
    """Fraction of corner pixels in the window above which the binary image is noise, blanked."""

    # --- marker candidates ---
    hole_ratio: tuple[float, float] = (0.12, 0.8)
    """Area of the hole over the outer contour (the layout's is (4/6)^2; blur moves it a lot)."""
    core_ratio: tuple[float, float] = (0.02, 0.45)
    """Area of the core over the outer contour (the layout's is (2/6)^2)."""
    hole_core_ratio: tuple[float, float] = (0.06, 0.6)
    """Low-contrast passes, markers found from their black ring: area of the core over the
    ring's outer border (the layout's is (2/4)^2)."""
    min_area_px: float = 20.0
    """Least area of a candidate's outer contour, pixels."""
    min_convexity: float = 0.8
    """Least area of the outer contour over its convex hull's."""
    quad_epsilon: float = 0.08
    """Polygon approximation tolerance of the outer corners, fraction of the hull's perimeter."""
    max_nests_examined: int = 512
    """Contours with the right nesting examined one by one per pass (largest first): a cost cap."""
    max_per_nest: int = 2
    """Candidates kept per nest of concentric contours (a marker gives up to two)."""
    nest_centre_tolerance: float = 0.25
    """Two candidates are one nest when their centres are closer than this many outer sizes."""
    max_candidates: int = 64
    """Candidates kept per pass: the largest half, the rest rotated across frames."""
    clutter_window: float = 0.65
    """Degraded mode (the last cold search had a pass over ``max_candidates``): the image is
    searched in a window of this fraction of its width and height (0.42 of its area) around
    the point the candidates over the cap gather at, which moves over the image from frame to
    frame, not in full (an audit still searches it all). Over the cap, a full pass keeps the
    candidates nearest that point anyway; the window only drops the largest quarter kept from
    elsewhere and the contours there, which a wall of look-alikes has by the thousand (2,100,
    3 ms of tracing, the largest cost of such an image). 1 searches the whole image."""

    # --- edges between candidates ---
    min_pair_gap: float = 1.0
    """Least centre distance of the two markers of an edge, in marker sizes."""
    max_pair_gap: float = 10.0
    """Largest centre distance of the two markers of an edge, in marker sizes."""
    pair_size_ratio: tuple[float, float] = (0.4, 2.5)
    """Range of the size ratio of the two markers of an edge."""
    short_edge_extent: tuple[float, float] = (1.0, 2.9)
    """Range of a short edge's length over its markers' mean extent along it (the layout's is
    1.7; normal frames up to 60 degrees measured 1.53 to 2.46), checked before its template."""
    run_contrast: float = 20.0
    """Least white-black spread of a centre-to-centre profile to count its runs, grey levels."""
    run_hysteresis: float = 0.12
    """Hysteresis band of the run count, fraction of the profile's spread."""
    template_misses: int = 1
    """Neighbouring samples of a short edge's template allowed out of order."""
    template_contrast: float = 15.0
    """Least white-black spread of the template's samples, grey levels."""
    max_short_edges: int = 64
    """Short edges (largest first) paired with each other into screens (no long-edge stripes)."""
    edge_ratio: float = 2.5
    """Largest length (and marker size) ratio of a screen's two sides."""
    edge_cos: float = 0.9
    """Least |cos| of the angle between a screen's two sides (about 25 degrees)."""
    edge_gap: tuple[float, float] = (0.6, 4.5)
    """Distance between the sides' middles over their length (the layout's L1/L2 is 2.3)."""

    # --- screens ---
    max_screen_pairs: int = 600
    """Matched edge pairs (candidate screens) kept per pass for ordering and duplicate removal."""
    duplicate_tolerance: float = 0.25
    """Two screens are one when no corner differs by more than this many marker sizes."""
    max_stripe_checks: int = 256
    """Distinct screens per pass whose stripes are checked (cheap, but look-alikes are many)."""
    max_data_checks: int = 48
    """Screens per pass whose data area is scored (of those that passed the stripe check, in
    the order above: untried first, the overflow rotating)."""
    max_data_checks_cluttered: int = 16
    """The same in clutter (a pass over ``max_candidates``), where the screens that share no
    marker with another go first: a wall of look-alikes sharing markers is not scored in full."""
    max_quads: int = 12
    """Screens per pass that passed the stripe check and are ranked by their data area."""
    min_stripe_score: float = 0.9
    """Least fraction of stripe and quiet-zone neighbours in the layout's brightness order."""
    stripe_contrast: float = 15.0
    """Least white-black spread of the stripe samples, grey levels."""
    max_completions: int = 2
    """When the whole image's passes found no screen of four markers: short edges an image
    (largest first, pass by pass) whose other edge's markers are looked for
    (:mod:`~oisac.link.completion`; a marker seen obliquely or under glare whose centre
    merged with its ring gives no nest). 0 turns it off. Default mode only."""
    completion_search: float = 3.0
    """Completion: modules either way around a predicted marker that its pattern is looked
    for in (the edge's own corners put the other edge a module or two off)."""
    completion_sampling: int = 4
    """Completion: samples a module of the panel grid the image is resampled onto."""
    completion_ratios: tuple[float, ...] = tuple(round(0.6 * 1.07**k, 3) for k in range(15))
    """Completion: sizes of the other edge's markers over the edge's that are tried, each a
    turn of the panel about the edge (0.82 is a 15.6-inch panel seen at 60 degrees from 1 m
    with the near edge found; above 1, the far edge was found)."""
    completion_match: float = 0.35
    """Completion: least normalised correlation of the image with a marker's pattern."""
    completion_fit: float = 1.0
    """Completion: how far, in modules (at the scale found), the other edge's two markers may
    be from where the edge's length at that scale puts them."""
    completion_stripe_score: float = 0.75
    """Completion: ``min_stripe_score`` of a completed screen (its pattern-found markers are
    good to a pixel or so, which puts a few stripe samples on an edge); the edge it grew from
    passed the template test, and its packet must still pass the check."""
    completion_reach: float = 0.5
    """Completion: a candidate this many marker sizes from a marker found is that marker."""
    min_copy_agreement: float = 0.75
    """Fraction of cells alike in the copies from which a screen ranks as consistent."""
    failed_memory: int = 8
    """Frames for which a screen that did not decode is tried after the untried ones."""
    retrack_after: int = 2
    """Without a key: after this many images in a row whose tracked screen did not decode, the
    whole image is searched on (up to ``max_screens``) until a screen decodes."""

    # --- data cells ---
    level_window: int = 5
    """When no plain read of the data cells decodes, they are read once more against each
    cell's own neighbourhood (:func:`~oisac.link.modulation.level`): a block of this many
    cells a side (odd), whose black and white levels follow a lamp's reflection on a glossy
    panel. Within the image's copy decodings (``max_decodes``, ``max_keyed_decodes``)."""
    level_floor: float = 0.25
    """Least white-black spread of a block, as a fraction of the whole matrix's."""
    blend_window: int = 5
    """A frame exposed across a screen change is re-read (:func:`~oisac.link.modulation.unmix`)
    with each cell placed between the darkest and brightest cells of a block of this many
    cells a side (odd; :func:`~oisac.link.modulation.span_level`): the light a room adds to the
    panel is nearly one value over a block, and a block of 25 cells (moved inwards at the
    matrix's edges) holds a cell black in both frames and one white in both with probability
    0.998 for random packets."""
    blend_second_read: bool = True
    """A decoded image whose cells lie off its packet's levels (over 1/8 of them) is read once
    more against that packet, for the other packet of a blend, and the newer is taken. It
    lowers the loss where every row blends (0.5 m on the wild model: 0.026 to 0.011) and costs
    up to 3 decodings and 1-2 ms an image that passes the test, as most images of a blurred
    screen do (``benchmarks/bench_completion.py --compare second-read``); off, a blend that
    decodes gives its dominant packet."""
    blend_max_age: int = 2
    """Images after the last decoded packet during which a frame that does not decode is
    re-read as a blend of that packet and the next (:func:`~oisac.link.modulation.unmix`).
    At 20 screen updates a second a packet shows for 1.5 frames of a 30 fps camera, so the
    blend of it and the next comes in the next image or the one after; later, the screen has
    moved on and the re-read would spend a decoding on a packet no longer shown."""

    # --- per-image budgets ---
    max_screens: int = 4
    """Screens per image whose packet is decoded (with a key: put to the MAC check)."""
    max_decodes_cluttered: int = 2
    """Copy decodings per image in clutter (a pass over ``max_candidates``), with a key or not:
    the look-alikes take their turns over frames instead."""
    max_keyed_decodes: int = 4
    """With a key: copy decodings per image (each a forgery chance: the per-image bound)."""
    max_decodes: int = 4
    """Without a key: copy decodings per image (a cost cap: each tries Reed-Solomon 3 times)."""
    audit_every: int = 15
    """With a key, while tracking: every this many frames the whole image is searched too."""

    # --- ring fits ---
    first_fit_range: tuple[float, float] = (-1.25, 0.5)
    """Profile extent of the first ring fit from a candidate's outer corners, modules."""
    follow_fit_range: tuple[float, float] = (-1.0, 1.0)
    """Profile extent of the re-fit of last frame's rings, modules either side."""

    # --- tracking ---
    follow_margin_modules: float = 2.5
    """Margin of the grey window around last frame's rings, modules (ring fits, quiet zone)."""
    follow_margin_px: int = 4
    """And pixels added to it."""
    window_sizes: float = 1.2
    """Margin of the tracking window around last frame's points, marker sizes..."""
    window_extent: float = 0.15
    """...plus this fraction of the screen's extent..."""
    window_px: int = 8
    """...plus these pixels."""
    min_window_px: int = 8
    """Least side of a tracking window worth searching, pixels."""
    follow_shape_change: float = 0.25
    """Largest relative change of a ring side between frames for the re-fit to be kept."""
    track_reach: float = 1.5
    """A tracked marker is looked for within this many marker sizes of its last position."""
    track_size_ratio: tuple[float, float] = (0.5, 2.0)
    """Range of a tracked marker's size over its last size."""

    def __post_init__(self) -> None:
        for name in (
            "max_image_pixels",
            "max_nests_examined",
            "max_per_nest",
            "max_candidates",
            "max_short_edges",
            "max_screen_pairs",
            "max_stripe_checks",
            "max_data_checks",
            "max_data_checks_cluttered",
            "max_quads",
            "retrack_after",
            "max_screens",
            "max_decodes_cluttered",
            "max_keyed_decodes",
            "max_decodes",
            "audit_every",
            "low_contrast_per_image",
            "low_contrast_hold",
            "low_contrast_max_corners",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"DetectorParams.{name} must be a positive integer, got {value!r}")
        if (
            isinstance(self.low_contrast_raises, bool)
            or not isinstance(self.low_contrast_raises, int)
            or (self.low_contrast_raises < 0)
        ):
            raise InputError(
                f"DetectorParams.low_contrast_raises must be >= 0, got {self.low_contrast_raises!r}"
            )
        if not self.low_contrast_floor_step > 0:
            raise InputError(
                f"DetectorParams.low_contrast_floor_step must be > 0, got {self.low_contrast_floor_step!r}"
            )
        nb = self.low_contrast_near_block
        if isinstance(nb, bool) or not (isinstance(nb, int) and nb >= 3):
            raise InputError(f"DetectorParams.low_contrast_near_block must be an integer >= 3, got {nb!r}")
        for name in ("low_contrast_majority", "low_contrast_majority_near"):
            m = getattr(self, name)
            if isinstance(m, bool) or not isinstance(m, int) or m < 0 or (m and (m < 3 or m % 2 == 0)):
                raise InputError(f"DetectorParams.{name} must be 0 or an odd integer >= 3, got {m!r}")
        for f in self.low_contrast_fractions:
            if isinstance(f, bool) or not isinstance(f, int) or f < 1:
                raise InputError(
                    f"DetectorParams.low_contrast_fractions must hold positive integers, got {f!r}"
                )
        if not 0.0 < self.clutter_window <= 1.0:
            raise InputError(f"DetectorParams.clutter_window must be in (0, 1], got {self.clutter_window!r}")
        if self.max_candidates < 4:
            raise InputError(f"DetectorParams.max_candidates must be at least 4, got {self.max_candidates}")
        if not isinstance(self.blend_second_read, bool):
            raise InputError(
                f"DetectorParams.blend_second_read must be True or False, got {self.blend_second_read!r}"
            )
        for name in ("level_window", "blend_window"):
            w = getattr(self, name)
            if isinstance(w, bool) or not isinstance(w, int) or w < 3 or w % 2 == 0:
                raise InputError(f"DetectorParams.{name} must be an odd integer >= 3, got {w!r}")
        if not 0.0 < self.level_floor <= 1.0:
            raise InputError(f"DetectorParams.level_floor must be in (0, 1], got {self.level_floor!r}")
        m = self.max_completions
        if isinstance(m, bool) or not isinstance(m, int) or m < 0:
            raise InputError(f"DetectorParams.max_completions must be a non-negative integer, got {m!r}")
        for name in ("completion_reach", "completion_search", "completion_fit"):
            if not getattr(self, name) > 0:
                raise InputError(f"DetectorParams.{name} must be > 0, got {getattr(self, name)!r}")
        if not self.completion_ratios or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0 for x in self.completion_ratios
        ):
            raise InputError(
                f"DetectorParams.completion_ratios must be positive numbers, got {self.completion_ratios!r}"
            )
        cs = self.completion_sampling
        if isinstance(cs, bool) or not isinstance(cs, int) or cs < 2:
            raise InputError(f"DetectorParams.completion_sampling must be an integer >= 2, got {cs!r}")
        score = self.completion_stripe_score
        if not 0.0 <= score <= 1.0:
            raise InputError(f"DetectorParams.completion_stripe_score must be in [0, 1], got {score!r}")
        if not -1.0 <= self.completion_match <= 1.0:
            raise InputError(
                f"DetectorParams.completion_match must be in [-1, 1], got {self.completion_match!r}"
            )
        age = self.blend_max_age
        if isinstance(age, bool) or not isinstance(age, int) or age < 0:
            raise InputError(f"DetectorParams.blend_max_age must be a non-negative integer, got {age!r}")


#: The receiver's defaults.
DEFAULT_PARAMS = DetectorParams()
