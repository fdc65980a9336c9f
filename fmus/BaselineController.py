"""BaselineController FMU: the AVSKC law (24) with adaptation switched off (fixed model).

Estimates stay at ``phi_a_initial_*``/``phi_b_initial_*``: set them to a nominal calibration for a
classical calibrated image-based law, or to the AVSKC's initial estimates to show what adaptation
buys. Everything else as ``AvskcController`` (same ports, same timing:
:class:`wmr_fmu.fmu_contract.KinematicController`).
"""

from wmr_fmu.fmu_contract import KinematicController


class BaselineController(KinematicController):
    description = (
        "Baseline kinematic controller: the law (24) with the estimates frozen at "
        "phi_*_initial (no adaptation). With initial values from a nominal calibration it is a "
        "classical calibrated IBVS law; same ports as AvskcController."
    )
    adapt = False
