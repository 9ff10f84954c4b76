"""What every part of the validation uses: the names of the mean-error columns and a side's
IMU-initialised groups.
"""

from __future__ import annotations

from collections.abc import Iterable

from ...models.quadratic import side_of
from ...core.statistics import GroupStats


_E = ("e_x", "e_y", "e_theta")


def _side_groups(groups: Iterable[GroupStats], side: str) -> list[GroupStats]:
    return [g for g in groups if g.imu_ok and side_of(g.vx) == side]
