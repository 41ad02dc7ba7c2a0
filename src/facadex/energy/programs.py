"""Named building programs: loads, schedules and constructions from published prototypes.

A program names a DOE commercial prototype building type whose space mix, loads and
schedules ship with ``honeybee-energy-standards`` (ASHRAE 90.1-2019 vintage), the
construction type of that prototype (constructions are taken for the weather file's ASHRAE
climate zone), the prototype's window-to-wall ratio (the baseline of the before/after
study) and a published benchmark of heating and cooling energy to check results against.

======================  ===================  ============  ===========
name                    prototype            walls         WWR
======================  ===================  ============  ===========
``large-office``        LargeOffice          Mass          0.40
``midrise-apartment``   MidriseApartment     SteelFramed   0.20
======================  ===================  ============  ===========

The WWRs are those of the DOE prototype models (PNNL scorecards: large office 40 %,
mid-rise apartment 20 %). The benchmark band (:attr:`Program.plausible_kwh_m2`) is stated
on docs/energy.md with its source.
"""

from __future__ import annotations

from dataclasses import dataclass

from facadex.errors import InputError

__all__ = ["PROGRAMS", "Program", "get_program"]

_KBTU_FT2_TO_KWH_M2 = 3.15459  # 1 kBtu/ft² = 3.15459 kWh/m²


@dataclass(frozen=True)
class Program:
    """A building program.

    Attributes
    ----------
    name : str
        The name used on the command line.
    building_type : str
        A DOE prototype in ``honeybee_energy.lib.programtypes.BUILDING_TYPES``.
    construction_type : str
        ``"Mass"``, ``"SteelFramed"``, ``"WoodFramed"`` or ``"Metal Building"``.
    default_wwr : float
        The prototype's window-to-wall ratio (the baseline when none is given).
    plausible_kwh_m2 : (float, float)
        Range of annual ideal heating + cooling energy per floor area (kWh/m²) that a
        result of this program must fall in to be plausible (see docs/energy.md).
    description : str
    """

    name: str
    building_type: str
    construction_type: str
    default_wwr: float
    plausible_kwh_m2: tuple[float, float]
    description: str

    def honeybee_program(self):
        """The honeybee ProgramType of the prototype's space mix (loads and schedules).

        Service hot water is left out: it is no part of space heating or cooling, and
        without a plant EnergyPlus would only report it apart.
        """
        from honeybee_energy.lib.programtypes import building_program_type_by_identifier

        program = building_program_type_by_identifier(self.building_type).duplicate()
        program.service_hot_water = None
        return program

    def construction_set(self, climate_zone: str):
        """The ASHRAE 90.1-2019 construction set for a climate zone such as ``"5A"``."""
        from honeybee_energy.lib.constructionsets import construction_set_by_identifier

        digit = "".join(ch for ch in str(climate_zone) if ch.isdigit())[:1] or "5"
        return construction_set_by_identifier(f"2019::ClimateZone{digit}::{self.construction_type}")


# Benchmark: U.S. DOE Buildings Energy Data Book, table 3.6.9 (new large office, site energy
# for heating + cooling over 16 climate cities: 9.2 kBtu/ft² in San Francisco to 33.4 in
# Fairbanks). Ideal loads are thermal energy, which a real plant turns into less (cooling,
# COP > 1) or more (heating, efficiency < 1) site energy; the band is therefore widened by a
# factor 3 both ways. A result outside it signals a modelling error, not a poor building.
_OFFICE_BAND = (9.2 * _KBTU_FT2_TO_KWH_M2 / 3, 33.4 * _KBTU_FT2_TO_KWH_M2 * 3)

PROGRAMS: dict[str, Program] = {
    "large-office": Program(
        "large-office", "LargeOffice", "Mass", 0.40, _OFFICE_BAND,
        "DOE prototype large office (ASHRAE 90.1-2019 space mix, loads and schedules), as the paper"),
    "midrise-apartment": Program(
        # no published heating + cooling benchmark of this prototype was at hand: a sanity band
        # only (from a passive house's 15 kWh/m² heating down to a third, up to 300 kWh/m²)
        "midrise-apartment", "MidriseApartment", "SteelFramed", 0.20, (5.0, 300.0),
        "DOE prototype mid-rise apartment (ASHRAE 90.1-2019), a residential program"),
}


def get_program(name: str) -> Program:
    """The program of that name; :class:`InputError` naming the known ones otherwise.

    >>> get_program("large-office").default_wwr
    0.4
    """
    try:
        return PROGRAMS[name]
    except KeyError:
        raise InputError(f"unknown program {name!r}; known programs: {', '.join(sorted(PROGRAMS))}") from None
