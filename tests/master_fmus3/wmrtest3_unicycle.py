"""FMI 3.0 model exchange twin of ``WmrPlant`` in its ideal kinematic mode, for the master's
model exchange integrator.

States x_b, y_b, θ; inputs v_cmd, omega_cmd; outputs the states and the feature point
(x_p, y_p) = (x_b + d cos θ, y_b + d sin θ) (4). The derivatives are ``PlantModel.derivative``
of :mod:`wmr_fmu.model.robot` itself (kinematic mode, no lag, no limits: ẋ_b = v cos θ,
ẏ_b = v sin θ, θ̇ = ω (1)), so the master's RK4 over a communication step must give the
co-simulation plant's states bit for bit. (The FMU runs in the host's interpreter, which has
wmr_fmu installed.)
"""

from pythonfmu3 import (
    Float64,
    Fmi3Causality,
    Fmi3Initial,
    Fmi3SlaveBase,
    Fmi3Variability,
    ModelExchange,
)

from wmr_fmu.model.robot import PlantModel, RobotParameters, feature_point


class WmrTest3Unicycle(Fmi3SlaveBase, ModelExchange):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.x0 = 0.1
        self.y0 = 0.1
        self.theta0 = 0.0
        self.feature_offset = 0.3
        self.v_cmd = 0.0
        self.omega_cmd = 0.0
        self.x_b, self.y_b, self.theta = self.x0, self.y0, self.theta0
        self.der_x_b = self.der_y_b = self.der_theta = 0.0
        self.model = PlantModel(RobotParameters(), "kinematic")
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        for name in ("x_b", "y_b", "theta"):  # value references 1, 2, 3
            self.register_variable(Float64(name, causality=Fmi3Causality.output, start=0.0,
                                           variability=Fmi3Variability.continuous,
                                           initial=Fmi3Initial.exact))
        for k, name in enumerate(("der_x_b", "der_y_b", "der_theta")):
            self.register_variable(Float64(name, causality=Fmi3Causality.local,
                                           variability=Fmi3Variability.continuous,
                                           derivative=k + 1))
        for name, start in (("x0", 0.1), ("y0", 0.1), ("theta0", 0.0), ("feature_offset", 0.3)):
            self.register_variable(Float64(name, causality=Fmi3Causality.parameter,
                                           variability=Fmi3Variability.fixed, start=start))
        for name in ("v_cmd", "omega_cmd"):
            self.register_variable(Float64(name, causality=Fmi3Causality.input, start=0.0,
                                           variability=Fmi3Variability.continuous))
        self.register_variable(Float64("x_p", causality=Fmi3Causality.output,
                                       getter=lambda: self._feature()[0]))
        self.register_variable(Float64("y_p", causality=Fmi3Causality.output,
                                       getter=lambda: self._feature()[1]))

    def _feature(self):
        return feature_point(self.x_b, self.y_b, self.theta, self.feature_offset)

    def enter_initialization_mode(self):
        self.x_b, self.y_b, self.theta = self.x0, self.y0, self.theta0

    def exit_initialization_mode(self):
        self.x_b, self.y_b, self.theta = self.x0, self.y0, self.theta0

    def get_continuous_state_derivatives(self):
        d = self.model.derivative([self.x_b, self.y_b, self.theta, 0.0, 0.0], self.v_cmd,
                                  self.omega_cmd, 0.0, 0.0)
        self.der_x_b, self.der_y_b, self.der_theta = d[0], d[1], d[2]
        return [d[0], d[1], d[2]]
