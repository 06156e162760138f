"""Materials the floor plan is built from: radio loss and magnetic moment, one table for both models.

Radio losses are one-pass attenuations at 2.4 GHz of the direct anchor-to-node path, of the order reported
by ITU-R P.2040 (building materials) and the usual indoor measurement campaigns (glass 2-4 dB, a concrete
pillar 10-20 dB, a steel cabinet 15-25 dB). Near the floor the path grazes most furniture rather than
passing through it, so furniture values sit at the low end.

Magnetic moments are per square metre of footprint, split into an induced part (along the Earth's field, as
soft steel magnetises in it) and a remanent part (random direction, fixed per object: welding, machining,
motors). The values are chosen so that a steel cabinet shifts |B| by a few uT at 20-30 cm, a robot cell or a
linear rail by tens of uT, matching the paper's statement that the room's field is weakly and the laboratory's
strongly disturbed (its Fig. 8). docs/simulator.md gives the reasoning.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Material:
    name: str
    loss_db: float  # one-pass attenuation of the direct path at 2.4 GHz
    induced_am2_per_m2: float  # induced moment per m^2 of footprint, along the Earth's field
    remanent_am2_per_m2: float  # remanent moment per m^2 of footprint, random direction
    dipole_height_m: float  # height of the magnetic centre of the object above the floor
    description: str


MATERIALS: dict[str, Material] = {
    m.name: m
    for m in (
        Material("glass", 3.0, 0.0, 0.0, 0.0, "glass wall or partition"),
        Material("drywall", 3.0, 0.0, 0.0, 0.0, "plasterboard partition"),
        Material("brick", 8.0, 0.0, 0.0, 0.0, "brick wall"),
        Material("concrete", 14.0, 1.5, 0.8, 0.5, "reinforced concrete column or wall (rebar)"),
        Material("wood", 2.0, 0.0, 0.0, 0.0, "wooden furniture"),
        Material(
            "table", 1.5, 0.5, 0.3, 0.35, "table on steel legs; the path near the floor grazes the legs"
        ),
        Material("metal_cabinet", 18.0, 12.0, 4.0, 0.5, "sheet-steel cabinet"),
        Material("robotic_cell", 12.0, 10.0, 6.0, 0.3, "robot cell: steel frame, robot base, mesh fence"),
        Material("linear_rail", 10.0, 20.0, 10.0, 0.15, "steel linear rail with a robot arm carriage"),
        Material("machine", 16.0, 12.0, 8.0, 0.4, "machine tool or steel bench"),
    )
}


def material_names() -> str:
    return ", ".join(sorted(MATERIALS))
