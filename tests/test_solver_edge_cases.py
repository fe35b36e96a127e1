"""Solver edge cases from the operator's side: a kinked path, a zero-length segment, a path
beyond the arm. Each is refused by ``onwing plan`` (no hardware, so no motion) with exit 2 and
a reason that names where the problem is."""

from __future__ import annotations

from pathlib import Path

import pytest

from executive.cli import main


def _plan(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    rc = main(["plan", str(path)])
    cap = capsys.readouterr()
    return rc, cap.out + cap.err


def test_a_kinked_path_is_refused_at_the_kink(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "kink.yaml"
    p.write_text("points_mm:\n  - [0, 0, 0]\n  - [40, 0, 0]\n  - [41, 30, 0]\n  - [42, 60, 0]\n")
    rc, text = _plan(p, capsys)
    assert rc == 2, text
    assert "cannot follow" in text and "insertion" in text and "bend the sections cannot take" in text


def test_a_zero_length_segment_is_a_located_file_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "zero.yaml"
    p.write_text("segments:\n  - line: {length_mm: 50}\n  - arc: {angle_deg: 10, length_mm: 0, toward: [0, 0, 1]}\n")
    rc, text = _plan(p, capsys)
    assert rc == 2, text
    assert "zero.yaml:3:" in text and "length_mm" in text


def test_a_path_beyond_the_arm_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "long.yaml"
    p.write_text("segments:\n  - line: {length_mm: 1400}\n")
    rc, text = _plan(p, capsys)
    assert rc == 2, text
    assert "1270" in text or "arm's length" in text or "beyond" in text
