"""Units of the report: SI or US customary (``package.units``), as the agency tables.

The report draws every quantity that has a length unit in the unit system the run's
tables were written in (``run_metadata.table_units``, :mod:`hydrorisk_gis.ops.agency_tables`):
water film thickness in mm or in, rain intensity in mm/h or in/h, lengths and stations
in m or ft, areas in m² or ft², speeds in km/h or mph.  Probabilities (H_R, H_P, P(W|S))
and accelerations (g) are the same in both.  Map coordinates stay in the units of the
run's CRS (projected metres, DESIGN §3): they are positions a GIS must find, not lengths.

The factors are the exact ones of :mod:`hydrorisk_gis.kernels.units` (NIST SP 811).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hydrorisk_gis.kernels.units import KM_PER_MILE, M_PER_FT, MM_PER_IN
from hydrorisk_gis.ops.agency_tables import check_units


@dataclass(frozen=True)
class ReportUnits:
    """Conversions and labels of one unit system (``"si"`` or ``"us"``).

    Every ``*_value`` method takes the SI quantity (scalar or array) and returns it in
    this system; every ``*_unit`` attribute is the label to print beside it.
    """

    system: str

    def __post_init__(self):
        check_units(self.system)

    @property
    def us(self) -> bool:
        return self.system == "us"

    # labels
    @property
    def depth_unit(self) -> str:
        """Unit of a water film thickness: ``mm`` or ``in``."""
        return "in" if self.us else "mm"

    @property
    def intensity_unit(self) -> str:
        """Unit of a rain intensity: ``mm/h`` or ``in/h``."""
        return "in/h" if self.us else "mm/h"

    @property
    def length_unit(self) -> str:
        """Unit of a length or station: ``m`` or ``ft``."""
        return "ft" if self.us else "m"

    @property
    def area_unit(self) -> str:
        """Unit of an area: ``m²`` or ``ft²``."""
        return "ft²" if self.us else "m²"

    @property
    def speed_unit(self) -> str:
        """Unit of a speed: ``km/h`` or ``mph``."""
        return "mph" if self.us else "km/h"

    # values (from SI)
    def depth(self, mm):
        """Water film thickness (or any depth) given in mm, in :attr:`depth_unit`."""
        return np.asarray(mm, dtype=float) / MM_PER_IN if self.us else np.asarray(mm, dtype=float)

    def intensity(self, mm_h):
        """Rain intensity given in mm/h, in :attr:`intensity_unit`."""
        return self.depth(mm_h)

    def length(self, m):
        """Length given in m, in :attr:`length_unit`."""
        return np.asarray(m, dtype=float) / M_PER_FT if self.us else np.asarray(m, dtype=float)

    def area(self, m2):
        """Area given in m², in :attr:`area_unit`."""
        return np.asarray(m2, dtype=float) / M_PER_FT ** 2 if self.us else np.asarray(m2, dtype=float)

    def speed(self, kmh):
        """Speed given in km/h, in :attr:`speed_unit`."""
        return np.asarray(kmh, dtype=float) / KM_PER_MILE if self.us else np.asarray(kmh, dtype=float)

    def fmt_length(self, m: float) -> str:
        """``"50 m"`` / ``"164 ft"``: a length for a title (3 significant digits)."""
        return f"{float(self.length(m)):.3g} {self.length_unit}"
