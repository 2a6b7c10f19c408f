"""Regression frames kept by the fuzz campaign (benchmarks/bench_fuzz.py --save-corpus)."""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest

from oisac.link.receiver import Receiver

CORPUS = sorted((Path(__file__).parent / "corpus").glob("*.png"))


@pytest.mark.skipif(not CORPUS, reason="no corpus frames saved yet")
@pytest.mark.parametrize("path", CORPUS, ids=[p.name for p in CORPUS])
def test_corpus_frame_decodes_without_error(path):
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None
    r = Receiver().receive(img)
    assert r.status in ("ok", "no_markers", "bad_packet")
    # the campaign kept these for being slow or failing once: none may accept garbage now
    if r.packet is not None:
        assert -0.6 - 1e-9 <= r.packet.v <= 0.6 + 1e-9 and 0 <= (r.packet.seq or 0) < 4096
