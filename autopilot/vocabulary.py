"""The paper's names: states, actions and time steps of its two systems, and named indices.

No dependencies: every layer (learning, control, the companion, logs, sim) speaks these names.

Quadrotor (the paper's 8 states, 2 actions), in the heading frame (x forward, y right):

    [roll_rad, pitch_rad, roll_rate_radps, pitch_rate_radps, vx_mps, vy_mps, x_m, y_m]
    [roll_target_rad, pitch_target_rad]

A quadrotor model's state is the 8 measured states, then the targets of the two periods before
(QUAD_TARGET_HISTORY), which the companion knows because it sent them.
"""

from __future__ import annotations

CARTPOLE_STATES = ("x_m", "xdot_mps", "theta_rad", "thetadot_radps")
CARTPOLE_ACTIONS = ("force_n",)
CARTPOLE_DT_S = 0.02  # the cart pole's step, s

QUAD_STATES = ("roll_rad", "pitch_rad", "roll_rate_radps", "pitch_rate_radps", "vx_mps", "vy_mps", "x_m", "y_m")
QUAD_ACTIONS = ("roll_target_rad", "pitch_target_rad")
# the attitude targets of the two control periods before, carried as states by the quadrotor models
# (the autopilot is still executing them: ArduCopter follows a target about 0.16 s late); they follow
# the 8 measured states, so QUAD_STATES' indices hold in a model's state too
QUAD_TARGET_HISTORY = (
    "roll_target_prev_rad",
    "pitch_target_prev_rad",
    "roll_target_prev2_rad",
    "pitch_target_prev2_rad",
)
QUAD_DT_S = 0.04  # the quadrotor's control period, s (25 Hz)
# the paper's quadrotor mission: the rectangle's corners (north, east from the start, m) and the fence
# around it (north min, max, east min, max, m) that README's example, the model check and the
# experiments fly
RECTANGLE_NE_M = ((2.0, 3.0), (-2.0, 3.0), (-2.0, -3.0), (2.0, -3.0))
RECTANGLE_FENCE_M = (-3.0, 3.0, -4.0, 4.0)

# indices into a quadrotor state vector (QUAD_STATES order)
ROLL, PITCH, ROLL_RATE, PITCH_RATE, VX, VY, X, Y = range(8)
TILT = slice(ROLL, PITCH + 1)  # [roll, pitch]
RATES = slice(ROLL_RATE, PITCH_RATE + 1)  # [roll rate, pitch rate]
VELOCITY = slice(VX, VY + 1)  # [vx, vy]
POSITION = slice(X, Y + 1)  # [x, y]
# indices into a quadrotor action vector (QUAD_ACTIONS order)
ROLL_TARGET, PITCH_TARGET = range(2)


class StateActionNames:
    """Sizes of anything with `state_names` and `action_names` (a dynamics layout, a planning problem)."""

    state_names: tuple[str, ...]
    action_names: tuple[str, ...]

    @property
    def p(self) -> int:
        """Number of states."""
        return len(self.state_names)

    @property
    def q(self) -> int:
        """Number of actions."""
        return len(self.action_names)
