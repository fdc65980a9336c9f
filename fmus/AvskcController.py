"""AvskcController FMU: the adaptive visual servoing kinematic controller (24), (32)-(37).

The sampled kinematic controller of :class:`wmr_fmu.fmu_contract.KinematicController` with
adaptation: estimates φ̂_a, φ̂_b start at ``phi_*_initial_*`` and are adapted within their
projection boxes. Ports follow the published kinematic controller contract
(``wmr_fmu.fmu_contract``).
"""

from wmr_fmu.fmu_contract import KinematicController


class AvskcController(KinematicController):
    description = (
        "Adaptive visual servoing kinematic controller (AVSKC, eq. 24 with adaptation 32-37): "
        "image point and desired trajectory in, velocity command out; uncalibrated camera."
    )
    adapt = True
