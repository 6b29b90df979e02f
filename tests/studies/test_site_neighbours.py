"""The site study's neighbour measurement (src/scorecard/studies/site_neighbours.py) on entries
whose places and sites are known."""

from __future__ import annotations

import numpy as np
import pytest

from scorecard.studies.site_neighbours import site_neighbours


def test_neighbours_of_the_three_retrievals():
    rng = np.random.default_rng(0)
    entries = []
    for site in ("a", "b"):
        for ep in range(4):
            for i in range(5):
                xy = [float(i * 3), 0.0]  # entries i of every episode share a place
                key = rng.normal(size=4).tolist()
                entries.append({"site": site, "episode": f"e{ep}", "key": key, "position": xy})
    n = site_neighbours(entries, k=3, radius=1.0)
    assert n["site_buffer_keys"]["same_site"] == 1.0
    assert n["site_buffer_near"]["same_site_within_radius"] == 1.0
    assert n["site_buffer_near"]["mean_found"] == 3.0  # 3 other episodes at each place
    assert n["pooled_keys"]["same_site"] < 1.0
    assert n["site_buffer_keys"]["same_site_within_radius"] < 1.0
    assert n["chance_within_radius"] == pytest.approx(3 / 15)  # 3 of the 15 same-site entries
