"""Dynamics layouts of the paper's two systems, so that models are configurations, not code."""

from __future__ import annotations

from autopilot.learning.dynamics import DynamicsLayout, LearnedRate
from autopilot.vocabulary import (
    CARTPOLE_ACTIONS,
    CARTPOLE_DT_S,
    CARTPOLE_STATES,
    QUAD_ACTIONS,
    QUAD_DT_S,
    QUAD_STATES,
    QUAD_TARGET_HISTORY,
)


def cartpole_layout(selection: str = "ard") -> DynamicsLayout:
    """Extended cart pole: GPs for the linear and angular accelerations, Euler kinematics.

    selection `ard`: every state and the action are inputs (ARD sorts them out);
    `manual`: only [force, theta], the paper's manual variable selection.
    """
    if selection == "ard":
        inputs = CARTPOLE_STATES + CARTPOLE_ACTIONS
    elif selection == "manual":
        inputs = ("force_n", "theta_rad")
    else:
        raise ValueError(f"unknown variable selection {selection!r}: use 'ard' or 'manual'")
    return DynamicsLayout(
        state_names=CARTPOLE_STATES,
        action_names=CARTPOLE_ACTIONS,
        dt_s=CARTPOLE_DT_S,
        learned=(LearnedRate("xdot_mps", inputs), LearnedRate("thetadot_radps", inputs)),
        kinematics=(("x_m", "xdot_mps"), ("theta_rad", "thetadot_radps")),
        effects=(("xdot_mps", "force_n", 1),),
    )


def quadrotor_layout(target_history: bool = True) -> DynamicsLayout:
    """Quadrotor lateral dynamics (the paper's 8 states, 2 actions), physics-informed inputs.

    Angular rates depend on their own axis' angle, rate and target, and (`target_history`) on the
    targets of the two periods before: ArduCopter follows a target about 0.16 s late, so on its data
    the rate responds mostly to the target one period old (a least-squares fit of the roll
    acceleration on the firmware over our physics: 54 % of its spread unexplained from the current
    target alone, 7 % with the two before; docs/quadrotor.md). Those targets are states with known
    shift dynamics (delays), after the 8. Lateral accelerations depend on the tilt and the own-axis
    velocity (drag). x, y and the angles are Euler kinematics.
    """
    history = QUAD_TARGET_HISTORY if target_history else ()
    roll_history = tuple(n for n in history if n.startswith("roll"))
    pitch_history = tuple(n for n in history if n.startswith("pitch"))
    return DynamicsLayout(
        state_names=QUAD_STATES + history,
        action_names=QUAD_ACTIONS,
        dt_s=QUAD_DT_S,
        learned=(
            LearnedRate("roll_rate_radps", ("roll_rad", "roll_rate_radps", "roll_target_rad") + roll_history),
            LearnedRate("pitch_rate_radps", ("pitch_rad", "pitch_rate_radps", "pitch_target_rad") + pitch_history),
            LearnedRate("vx_mps", ("roll_rad", "pitch_rad", "vx_mps")),
            LearnedRate("vy_mps", ("roll_rad", "pitch_rad", "vy_mps")),
        ),
        kinematics=(
            ("roll_rad", "roll_rate_radps"),
            ("pitch_rad", "pitch_rate_radps"),
            ("x_m", "vx_mps"),
            ("y_m", "vy_mps"),
        ),
        effects=(("roll_rate_radps", "roll_target_rad", 1), ("pitch_rate_radps", "pitch_target_rad", 1)),
        delays=(tuple(zip(history[:2], QUAD_ACTIONS)) + tuple(zip(history[2:], history[:2])) if history else ()),
    )


# how each preset is trained by default (FitcSettings fields). The cart pole keeps the paper's FITC
# with a zero prior mean. The quadrotor uses Titsias' VFE objective and a linear prior mean: on
# ArduCopter data FITC collapsed length-scales and the zero mean ran away off the data (the
# measurements are in docs/quadrotor.md)
TRAINING_DEFAULTS = {
    "cartpole": {"objective": "fitc", "prior_mean": "zero"},
    "cartpole-manual": {"objective": "fitc", "prior_mean": "zero"},
    "quadrotor": {"objective": "vfe", "prior_mean": "linear"},
    "quadrotor-no-history": {"objective": "vfe", "prior_mean": "linear"},
}

PRESETS = {
    "cartpole": lambda: cartpole_layout("ard"),
    "cartpole-manual": lambda: cartpole_layout("manual"),
    "quadrotor": quadrotor_layout,
    "quadrotor-no-history": lambda: quadrotor_layout(target_history=False),  # the paper's 8 states only
}
