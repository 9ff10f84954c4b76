"""jou's files, one module each: their readers and writers (errors name the file, the row, the key;
outputs are written atomically).

============================  ======================================  ==============================
file                          module                                  functions
============================  ======================================  ==============================
``STATS.csv``                 :mod:`jou_lib.io.formats.stats`            ``read_stats``, ``write_stats``
``LEGS.csv``                  :mod:`jou_lib.io.formats.legs`             ``read_legs``, ``write_legs``
``MODEL.yaml``, physical      :mod:`jou_lib.io.formats.model`            ``read_model``, ``write_model``,
model YAML                                                            ``read_physical_model``,
                                                                      ``write_physical_model``,
                                                                      ``read_any_model``
TUM trajectories              :mod:`jou_lib.io.formats.tum`              ``read_tum``, ``write_tum``
ROS-parameter YAML            :mod:`jou_lib.io.formats.rosparam`         ``rosparam_dict``, ``write_rosparam``
NMEA GGA sentences (a table)  :mod:`jou_lib.io.formats.nmea`             ``gga_positions``, ``parse_gga``
NavSatFix fixes (a table)     :mod:`jou_lib.io.formats.navsat`           ``navsat_positions``
(shared)                      :mod:`jou_lib.io.common`           ``atomic_write``, ``read_yaml`` …
============================  ======================================  ==============================
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ...lazy import lazy_namespace

if TYPE_CHECKING:  # for type checkers and editors; at run time each name is imported when first used
    from .legs import LEG_COLUMNS, read_legs, write_legs
    from .navsat import navsat_positions
    from .nmea import gga_positions, parse_gga
    from .model import read_any_model, read_model, read_physical_model, write_model, write_physical_model
    from .rosparam import ROSPARAM_NAMESPACE, rosparam_dict, write_rosparam
    from .stats import STATS_COLUMNS, read_stats, write_stats
    from .tum import read_tum, write_tum

_EXPORTS = {
    "LEG_COLUMNS": ".legs",
    "read_legs": ".legs",
    "write_legs": ".legs",
    "read_any_model": ".model",
    "read_model": ".model",
    "read_physical_model": ".model",
    "write_model": ".model",
    "write_physical_model": ".model",
    "navsat_positions": ".navsat",
    "gga_positions": ".nmea",
    "parse_gga": ".nmea",
    "ROSPARAM_NAMESPACE": ".rosparam",
    "rosparam_dict": ".rosparam",
    "write_rosparam": ".rosparam",
    "STATS_COLUMNS": ".stats",
    "read_stats": ".stats",
    "write_stats": ".stats",
    "read_tum": ".tum",
    "write_tum": ".tum",
}
__getattr__, __dir__ = lazy_namespace(__name__, _EXPORTS)


__all__ = [
    "LEG_COLUMNS",
    "STATS_COLUMNS",
    "ROSPARAM_NAMESPACE",
    "read_legs",
    "write_legs",
    "read_stats",
    "write_stats",
    "read_model",
    "write_model",
    "read_physical_model",
    "write_physical_model",
    "read_any_model",
    "read_tum",
    "write_tum",
    "rosparam_dict",
    "write_rosparam",
    "gga_positions",
    "parse_gga",
    "navsat_positions",
]
