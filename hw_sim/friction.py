"""Cable friction against the disks: the capstan law along a cable's route, and hysteresis when a spool reverses.

A cable sliding through the holes of the disks it passes loses tension at each turn by the
capstan law: over a wrap angle ``theta`` (rad) with friction coefficient ``mu``, the tension on
the far side is ``T_near exp(-mu theta)``, the near side being the one that pulls. Which side
pulls depends on where the cable slides: pulled in by its spool it slides toward the spool and
the tension falls toward its far end; paid out, the arm pulls it and the tension rises toward
the far end. Between the two, the cable sticks while its spool's motion takes up the friction
band, so a spool that reverses moves the arm only after it has gone through the band: the
hysteresis of a tendon drive.

:class:`CableSlip` keeps that state per cable as ``slip`` in [-1, 1]: +1 sliding toward the
spool, -1 sliding away, in between sticking. The tension at a point of the cable is
``T_spool exp(-mu slip theta_before)``, ``theta_before`` the wrap from the spool to that point.
Pure numpy, no I/O.
"""

from __future__ import annotations

import numpy as np

__all__ = ["capstan_ratio", "tension_along", "CableSlip"]


def capstan_ratio(mu: float | np.ndarray, wrap_rad: float | np.ndarray) -> np.ndarray:
    """T_far / T_near of a cable sliding over a wrap of ``wrap_rad`` with friction ``mu``: exp(-mu wrap)."""
    return np.exp(-np.asarray(mu, dtype=float) * np.abs(np.asarray(wrap_rad, dtype=float)))


def tension_along(t_spool_n: np.ndarray, mu: np.ndarray, slip: np.ndarray, wrap_before_rad: np.ndarray) -> np.ndarray:
    """Tension at points along cables, N.

    Args:
        t_spool_n: (C,) tension at each cable's spool.
        mu: (C,) friction coefficients.
        slip: (C,) slip state in [-1, 1] (:class:`CableSlip`).
        wrap_before_rad: (C, P) wrap from the spool to each point.

    Returns:
        (C, P) tensions: ``T_spool exp(-mu slip wrap_before)``.
    """
    f = np.exp(-(np.asarray(mu) * np.asarray(slip))[:, None] * np.asarray(wrap_before_rad))
    return np.asarray(t_spool_n)[:, None] * f


class CableSlip:
    """The slip state of every cable: where friction points, with the band it takes to turn it round.

    Args:
        n_cables: number of cables.
        slip0: initial state (+1: as if the cables had last been pulled in).
    """

    def __init__(self, n_cables: int, slip0: float = 1.0) -> None:
        self.slip = np.full(int(n_cables), float(slip0))

    def update(self, pulled_in_mm: np.ndarray, band_mm: np.ndarray) -> np.ndarray:
        """Move each cable's state by what its spool took in since the last update.

        Args:
            pulled_in_mm: (C,) cable taken in by the spool (negative: paid out), mm.
            band_mm: (C,) spool travel that turns friction from one direction to the other
                (the stretch the friction force makes over the cable: 2 (1 - e^-mu theta) T L / EA).

        Returns:
            the new state (C,), clipped to [-1, 1].
        """
        band = np.maximum(np.asarray(band_mm, dtype=float), 1e-9)
        self.slip = np.clip(self.slip + 2.0 * np.asarray(pulled_in_mm, dtype=float) / band, -1.0, 1.0)
        return self.slip
