"""The one table of closed-loop scenarios: `tools/demo --scenario NAME` and the daemon's lockstep
and real-time tests run the same ones. Each names the simulator's settings (the plant), the
daemon's settings (the controller) and how long it runs."""
from collections import namedtuple

Scenario = namedtuple("Scenario", "sim_sets ctl_sets duration what")

DURATION = 20.0

SCENARIOS = {
    "nominal": Scenario([], [], DURATION, "the paper's plant and controller"),
    "heavy-rod": Scenario(["plant.m1=0.432"], [], DURATION, "rod mass +20 %"),
    "friction": Scenario(["plant.fc=2", "plant.fc_vel=0.001"], [], DURATION,
                         "2 N Coulomb friction on the cart"),
    # What the model does not know (issue 22): stick-slip friction and a force bias the
    # controller is not told of; its estimator finds them (estimator.disturbance).
    "friction-case4": Scenario(["plant.fc=2"], ["mpc.case=4"], DURATION,
                               "2 N Coulomb friction, case 4"),
    "friction-3N": Scenario(["plant.fc=3"], [], DURATION, "3 N Coulomb friction on the cart"),
    "friction-3N-case4": Scenario(["plant.fc=3"], ["mpc.case=4"], DURATION,
                                  "3 N Coulomb friction, case 4"),
    "bias": Scenario(["plant.bias=2"], [], DURATION,
                     "a constant 2 N force on the cart (a cable, a slope, an amplifier offset)"),
    "bias-case4": Scenario(["plant.bias=2"], ["mpc.case=4"], DURATION, "2 N force bias, case 4"),
    "noise": Scenario(["noise.pend_std=0.003", "noise.cart_std=3e-5"], [], DURATION,
                      "encoder noise"),
    "case4": Scenario([], ["mpc.case=4"], DURATION, "case 4 (integrator)"),
    "T50ms": Scenario([], ["mpc.T=0.05"], DURATION, "prediction step 50 ms"),
    # 200 N on the cart for 50 ms at t = 8 s, while balancing: far more than the 40 N the
    # controller has, so the rod falls (and the cart may reach an end stop); the controller
    # catches a 120 N push now.
    "push": Scenario(["push.time=8", "push.force=200", "push.duration=0.05"], [], 25.0,
                     "a push that knocks it over at 8 s"),
}
