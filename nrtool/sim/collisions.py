"""End-effector / obstacle overlap detection and counting (``simulation.md`` §3, flag A27).

The obstacles' collision *response* is disabled (filter group/mask 0), so the EE passes through
them. ``getClosestPoints(robot, obstacle, 0, linkIndexA=link)`` ignores that filter and still
reports penetrations (negative distances); a pair overlaps when the smallest reported distance
is below ``-tolerance`` (default 0: any penetration). The EE bodies of the Gen3 are the bracelet
and the camera box. :class:`OverlapCounter` counts rising edges (onsets, the default
``N_collisions``), overlapping samples and overlap duration at the rate it is called.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from nrtool.sim._pybullet import pb

__all__ = ["OverlapCounter", "pair_overlaps"]


def pair_overlaps(
    cid: int,
    robot: int,
    links: Sequence[tuple[int, str]],
    obstacles: Sequence[int],
    tolerance: float = 0.0,
) -> NDArray[np.bool_]:
    """Overlap flags for every (EE link, obstacle) pair, link-major order.

    Args:
        cid: pybullet client id.
        robot: robot body id.
        links: ``(link index, name)`` of the EE bodies.
        obstacles: obstacle body ids.
        tolerance: a pair overlaps when its distance is below ``-tolerance`` [m].

    Returns:
        bool (len(links) · len(obstacles),).
    """
    out = np.zeros(len(links) * len(obstacles), dtype=bool)
    k = 0
    for link, _ in links:
        for ob in obstacles:
            pts = pb.getClosestPoints(robot, ob, 0.0, linkIndexA=link, physicsClientId=cid)
            if pts:
                out[k] = min(p[8] for p in pts) < -tolerance
            k += 1
    return out


class OverlapCounter:
    """Rising-edge counter over per-sample overlap flags.

    Args:
        n_pairs: number of (EE body, obstacle) pairs.
    """

    def __init__(self, n_pairs: int) -> None:
        self.prev = np.zeros(n_pairs, dtype=bool)
        self.onsets = 0
        self.samples = 0
        self.duration_s = 0.0

    def update(self, flags: NDArray[np.bool_], dt: float) -> int:
        """Add one sample; returns the number of new onsets in it.

        Args:
            flags: bool (n_pairs,).
            dt: time until the next sample [s] (for the duration).
        """
        new = int(np.count_nonzero(flags & ~self.prev))
        self.onsets += new
        self.samples += int(np.count_nonzero(flags))
        if bool(flags.any()):
            self.duration_s += dt
        self.prev = flags.copy()
        return new
