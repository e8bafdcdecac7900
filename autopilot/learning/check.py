"""The learned model's self-consistency, judged on data (no planner): what `autopilot train` checks.

- control effectiveness: for every expected effect (state, action, sign) of the layout, the sign
  and size of d(rate of state)/d(action) of the trained GP at the training points (summed over the
  action's past values where the layout carries them as delays: the effect of a target held that
  long); the fraction with the physically expected sign must be at least `min_sign_fraction`;
- length-scales relative to the data spread (the GPs standardize their inputs, so a length-scale
  of 1 is one standard deviation of that input): none shorter than `min_lengthscale`, where FITC
  overfits by explaining the data with wiggles and no noise (the collapse seen on ArduCopter data).
  A GP whose signal std is below `min_signal_to_noise` of its noise std adds nothing above the
  noise (with a linear prior mean the GP often switches itself off); its length-scales are moot;
- held-out k-step error: the open-loop RMSE after the longest horizon, per state, reported for
  every state and judged for the `judged` ones (the constrained states: the quadrotor's velocities):
  at most `max_rmse_fraction` of that state's spread (standard deviation) in the held-out data, or
  `rmse_floor` when the held-out flight barely moved it (a hover has no spread to compare with).
  Fast states (rates) are not judged at 25 steps: open loop they are noise after a second.

Each check gives a dict of numbers and a list of failure reasons in the user's words.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.learning.dynamics import DynamicsModel, joint_inputs
from autopilot.learning.validation import multistep_rmse


@dataclass(frozen=True)
class CheckLimits:
    min_sign_fraction: float = 0.99  # of the training points with the expected effectiveness sign
    min_lengthscale: float = 0.25  # standardized units (data standard deviations)
    min_signal_to_noise: float = 0.25  # sigma_f / sigma_n below which a GP's length-scales are not judged
    max_rmse_fraction: float = 0.5  # k-step RMSE / held-out standard deviation, per judged state
    rmse_floor: float = 0.1  # a judged state's k-step RMSE this small always passes (its units)
    max_points: int = 4000  # effectiveness is evaluated on at most this many training points


def effectiveness(model: DynamicsModel, X: NDArray, A: NDArray, limits: CheckLimits = CheckLimits()):
    """({"state<-action": {sign_ok_fraction, median, p5, p95}}, reasons) over the points (X, A)."""
    Z = joint_inputs(model.layout, X, A)
    if len(Z) > limits.max_points:
        Z = Z[np.linspace(0, len(Z) - 1, limits.max_points).astype(int)]
    report, reasons = {}, []
    lay = model.layout
    for state, action, sign in lay.effects:
        k = [r.state for r in lay.learned].index(state)
        gp, cols = model.gps[k], model._cols[k]
        _, J = gp.mean_and_jacobian(Z[:, cols])
        inputs = list(lay.learned[k].inputs)  # the action and its past values (delays): a held target's effect
        d = J[:, [inputs.index(n) for n in lay.delayed_copies(action) if n in inputs]].sum(axis=1)
        ok = float(np.mean(np.sign(d) == sign))
        name = f"d({state})/dt <- {action}"
        report[name] = {
            "sign_ok_fraction": ok,
            "median": float(np.median(d)),
            "p5": float(np.percentile(d, 5)),
            "p95": float(np.percentile(d, 95)),
        }
        if ok < limits.min_sign_fraction:
            expected = "positive" if sign > 0 else "negative"
            reasons.append(
                f"{name}: the response has the expected ({expected}) sign at only {ok:.0%} of the training points"
            )
    return report, reasons


def lengthscales(model: DynamicsModel, limits: CheckLimits = CheckLimits()):
    """({state: {input: standardized length-scale, "signal_to_noise": sigma_f / sigma_n}}, reasons)."""
    report, reasons = {}, []
    for r, gp in zip(model.layout.learned, model.gps):
        ls = gp.kernel.lengthscales
        snr = float(np.sqrt(gp.kernel.sigma_f2) / np.exp(gp.theta[-1]))
        report[r.state] = {**{n: float(v) for n, v in zip(r.inputs, ls)}, "signal_to_noise": snr}
        if snr < limits.min_signal_to_noise:
            continue
        short = [f"{n} {v:.2f}" for n, v in zip(r.inputs, ls) if v < limits.min_lengthscale]
        if short:
            reasons.append(
                f"the GP of {r.state} has collapsed length-scales ({', '.join(short)} data standard deviations; "
                f"minimum {limits.min_lengthscale}): it fits wiggles, not the dynamics"
            )
    return report, reasons


def heldout_error(
    model: DynamicsModel, states: list[NDArray], actions: list[NDArray], limits=CheckLimits(), judged=None
):
    """({"steps": k, state: {rmse, std, fraction}}, reasons) at the longest held-out horizon;
    `judged`: the state names held to the limits (default all)."""
    rmse = multistep_rmse(model, states, actions)
    if not rmse:
        return {}, []
    k = max(rmse)
    S = np.concatenate(states)
    report: dict = {"steps": k}
    reasons = []
    for i, n in enumerate(model.layout.state_names):
        std = float(S[:, i].std())
        frac = rmse[k][n] / std if std > 0 else 0.0
        report[n] = {"rmse": rmse[k][n], "std": std, "fraction": frac}
        if judged is not None and n not in judged:
            continue
        if frac > limits.max_rmse_fraction and rmse[k][n] > limits.rmse_floor:
            reasons.append(
                f"{n}: the {k}-step prediction error on held-out data is {frac:.0%} of its spread "
                f"(at most {limits.max_rmse_fraction:.0%})"
            )
    return report, reasons
