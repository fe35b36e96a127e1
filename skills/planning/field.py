"""Distance from centreline points to the engine's surfaces, fast enough for a sampling planner.

The world's own :class:`skills.world.clearance.Clearance` gives exact signed distances
(negative inside material or behind a wall) for batches of points at about a microsecond a
point, but a single point costs tens of microseconds of numpy overhead, and a sampling planner
asks one point at a time. :class:`LipschitzCache` answers "is this point at least ``r`` from
every surface?" from distances precomputed lazily in blocks on a grid: the distance changes
by at most the distance moved (it is 1-Lipschitz), so the value at the nearest grid node
decides the question unless the point lies within half a cell diagonal of the boundary; only
then is the exact distance computed. Answers are exact, never approximations.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from skills.models.arm import Arm
from skills.world.clearance import Clearance
from skills.world.model import World

__all__ = ["WorldDistance", "LipschitzCache"]

# node keys: one int per grid node (cheaper to hash than a tuple); indices within +-_OFF
_OFF = 1 << 20
_M = 1 << 21


class WorldDistance:
    """Signed distance to the world's surfaces, base frame, with surface names.

    Args:
        world: a :class:`skills.world.World`.
        arm: the robot (the clearance model needs its layout).
    """

    def __init__(self, world: World, arm: Arm) -> None:
        self.world = world
        self.clearance = Clearance(world, arm)

    def distance(self, points_mm: np.ndarray) -> np.ndarray:
        """Signed distance (N,) of base-frame points to the nearest surface, mm."""
        p = np.atleast_2d(np.asarray(points_mm, dtype=float))
        return np.asarray(self.clearance.distances(p)[0], dtype=float)

    def nearest(self, points_mm: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Signed distance (N,) and the nearest surface's name for each point."""
        p = np.atleast_2d(np.asarray(points_mm, dtype=float))
        d, code = self.clearance.distances(p)
        return np.asarray(d, dtype=float), [self.clearance.surface_name(int(c)) for c in code]


class LipschitzCache:
    """Exact "clear by at least r?" tests from a lazily filled grid of distances.

    Args:
        distance: batch signed distance function, (N, 3) -> (N,).
        cell_mm: grid spacing.
        block: cells per block edge computed at once.
    """

    def __init__(self, distance: Callable[[np.ndarray], np.ndarray], cell_mm: float = 3.0, block: int = 8) -> None:
        self._f = distance
        self.cell = float(cell_mm)
        self.block = int(block)
        self._half_diag = 0.5 * math.sqrt(3.0) * self.cell
        self._blocks: dict[tuple[int, int, int], np.ndarray] = {}
        self._nodes: dict[int, float] = {}  # node key (see _key) -> distance, plain floats: the planner's inner loop
        self.exact_calls = 0
        self.grid_points = 0

    def _node_value(self, i: int, j: int, k: int) -> float:
        v = self._nodes.get(((i + _OFF) * _M + j + _OFF) * _M + k + _OFF)
        if v is not None:
            return v
        b = self.block
        key = (i // b, j // b, k // b)
        arr = self._blocks.get(key)
        if arr is None:
            g = np.arange(b)
            gi, gj, gk = np.meshgrid(key[0] * b + g, key[1] * b + g, key[2] * b + g, indexing="ij")
            pts = np.stack([gi, gj, gk], axis=-1).reshape(-1, 3) * self.cell
            arr = np.asarray(self._f(pts), dtype=float).reshape(b, b, b)
            self._blocks[key] = arr
            self.grid_points += pts.shape[0]
            ijk = np.stack([gi, gj, gk], axis=-1).reshape(-1, 3).astype(np.int64) + _OFF
            keys = (ijk[:, 0] * _M + ijk[:, 1]) * _M + ijk[:, 2]
            self._nodes.update(zip(keys.tolist(), arr.reshape(-1).tolist(), strict=True))
        return float(arr[i - key[0] * b, j - key[1] * b, k - key[2] * b])

    def exact(self, x: float, y: float, z: float) -> float:
        """The exact signed distance of one point."""
        self.exact_calls += 1
        return float(self._f(np.array([[x, y, z]]))[0])

    def clear(self, x: float, y: float, z: float, r: float) -> bool:
        """True when the point is at least ``r`` mm from every surface (exactly)."""
        c = self.cell
        i, j, k = round(x / c), round(y / c), round(z / c)
        d0 = self._node_value(i, j, k)
        off = math.sqrt((x - i * c) ** 2 + (y - j * c) ** 2 + (z - k * c) ** 2)
        if d0 - off >= r:
            return True
        if d0 + off < r:
            return False
        return self.exact(x, y, z) >= r
