"""Path files: segment geometry, smooth point paths, and clear errors for bad files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from skills.models.paths import load_path, parse_path_text, path_from_points, path_from_segments
from skills.yamlio import FileError

TRENT = Path(__file__).resolve().parents[1] / "missions" / "paths" / "trent_xwb_ipc_stage1.yaml"


def test_trent_path_geometry() -> None:
    p = load_path(TRENT)
    assert p.length_mm == pytest.approx(1161.0, abs=1e-3)
    np.testing.assert_allclose(p.at(0.0), 0.0)
    # after the first arc the heading is 19 deg up in XOZ
    h = p.heading_at(132.0 + 1.0)
    assert math.degrees(math.asin(h[2])) == pytest.approx(19.0, abs=0.05)
    assert abs(h[1]) < 1e-9
    # the end of the first arc: r = 132 / (19 deg)
    r = 132.0 / math.radians(19)
    np.testing.assert_allclose(p.at(132.0), [r * math.sin(math.radians(19)), 0.0, r * (1 - math.cos(math.radians(19)))], atol=1e-3)
    # the second arc turns toward -y and keeps the 19 deg tilt
    h2 = p.heading_at(132 + 280 + 349 + 1.0)
    assert h2[1] < 0
    assert math.degrees(math.asin(h2[2])) == pytest.approx(19.0 * math.cos(math.radians(25)), abs=2.0)
    pts = p.points_mm(2.0)
    assert pts.shape == (582, 3)
    d = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    np.testing.assert_allclose(d[:-1], 2.0, atol=1e-3)


def test_points_path_is_smooth_and_reproduces_a_sampled_arc() -> None:
    seg = path_from_segments([{"arc": {"angle_deg": 40, "length_mm": 300, "toward": [0, 1, 0]}}])
    pts = seg.points_mm(25.0)
    sm = path_from_points(pts)
    s = np.linspace(0, 290, 60)
    assert np.abs(sm.at(s) - seg.at(s)).max() < 0.05
    np.testing.assert_allclose(sm.heading_at(0.0), [1, 0, 0], atol=1e-3)


def _err(text: str) -> FileError:
    with pytest.raises(FileError) as ei:
        parse_path_text(text, "bad.yaml")
    return ei.value


def test_unknown_segment_type() -> None:
    e = _err("segments:\n  - line: {length_mm: 10}\n  - spiral: {length_mm: 5}\n")
    assert e.line == 3 and "unknown segment type 'spiral'" in str(e) and "arc" in e.hint


def test_zero_and_negative_lengths() -> None:
    assert _err("segments:\n  - line: {length_mm: 0}\n").line == 2
    e = _err("segments:\n  - arc: {angle_deg: 10, length_mm: -5, toward: [0, 0, 1]}\n")
    assert "out of range" in str(e) and "length_mm" in e.field


def test_toward_parallel_to_heading() -> None:
    e = _err("segments:\n  - line: {length_mm: 10}\n  - arc: {angle_deg: 10, length_mm: 50, toward: [2, 0, 0]}\n")
    assert e.line == 3 and "parallel to the heading" in str(e)


def test_nan_and_too_few_points() -> None:
    e = _err("points_mm:\n  - [0, 0, 0]\n  - [10, .nan, 0]\n")
    assert e.line == 3 and "finite" in str(e)
    e = _err("points_mm:\n  - [0, 0, 0]\n")
    assert "too few points" in str(e)


def test_other_bad_files() -> None:
    assert "exactly one" in str(_err("name: x\n"))
    assert "unknown key" in str(_err("segments:\n  - line: {lenght_mm: 3}\n"))
    assert "start at the guide exit" in str(_err("points_mm: [[1, 0, 0], [5, 0, 0]]\n"))
    assert "repeats point" in str(_err("points_mm: [[0, 0, 0], [5, 0, 0], [5, 0, 0]]\n"))
    assert "heading +x" in str(_err("points_mm: [[0, 0, 0], [-5, 0, 0]]\n"))
    with pytest.raises(FileError, match="file not found"):
        load_path("/nonexistent/path.yaml")
