"""The companion computer's install: what flies a vehicle works without JSBSim (the [sim] extra).

Each check runs in a fresh interpreter where `import jsbsim` fails as it does where the package is
absent (a finder at the front of sys.meta_path), so nothing already imported in this process helps.
The install itself resolving to aarch64 wheels is `.ci/run`'s dry-run step.
"""

import subprocess
import sys

from tests.sitl.conftest import ROOT

WITHOUT_JSBSIM = """
import sys

class NoJsbsim:
    def find_spec(self, name, path=None, target=None):
        if name == "jsbsim" or name.startswith("jsbsim."):
            raise ModuleNotFoundError("No module named 'jsbsim'", name="jsbsim")
        return None

sys.meta_path.insert(0, NoJsbsim())
"""


def run_without_jsbsim(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", WITHOUT_JSBSIM + code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )


def test_fly_help_and_every_command_parse_without_jsbsim():
    out = run_without_jsbsim(
        "from autopilot.cli import main\n"
        "import contextlib, io\n"
        "for argv in (['--help'], ['fly', '--help'], ['collect', '--help'], ['train', '--help'], ['logs', '--help']):\n"
        "    buf = io.StringIO()\n"
        "    with contextlib.redirect_stdout(buf):\n"
        "        try:\n"
        "            main(argv)\n"
        "        except SystemExit as e:\n"
        "            assert e.code == 0, (argv, e.code)\n"
        "    assert 'usage:' in buf.getvalue(), argv\n"
        "assert 'jsbsim' not in sys.modules\n"
        "print('ok')\n"
    )
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]


def test_the_planner_plans_with_a_learned_model_without_jsbsim():
    """Train the quadrotor's GPs on a short excitation of the reference model, plan one cycle of the
    rectangle's first leg: a finite action inside its bounds, and JSBSim never imported."""
    out = run_without_jsbsim(
        "import numpy as np\n"
        "from autopilot.companion.training import settings_for\n"
        "from autopilot.control.presets import quadrotor_problem, waypoint_objective\n"
        "from autopilot.control.sqp import SqpPlanner\n"
        "from autopilot.learning.dynamics import train_dynamics\n"
        "from autopilot.learning.presets import quadrotor_layout\n"
        "from sim.reference_models import QuadLateralModel, WithTargetHistory\n"
        "truth, rng = WithTargetHistory(QuadLateralModel()), np.random.default_rng(0)\n"
        "p = len(truth.state_names)\n"
        "X = np.zeros((400, p)); A = np.zeros((400, 2)); Xn = np.zeros((400, p)); x = np.zeros(p)\n"
        "for k in range(400):\n"
        "    a = np.clip(-0.2 * x[[5, 4]] * [1, -1] + 0.1 * rng.normal(size=2), -0.3, 0.3)\n"
        "    X[k], A[k] = x, a\n"
        "    x = Xn[k] = truth.predict(x[None], a[None])[0]\n"
        "model = train_dynamics(quadrotor_layout(), X, A, Xn, settings_for('quadrotor', num_restarts=1))\n"
        "problem = quadrotor_problem(state_names=model.layout.state_names)\n"
        "objective = waypoint_objective(2.0, 3.0, num_states=p)\n"
        "plan = SqpPlanner(problem, model).plan(np.zeros(p), objective, deadline_s=1.0)\n"
        "assert np.all(np.isfinite(plan.action)), plan\n"
        "assert np.all(plan.action <= problem.action_upper) and np.all(plan.action >= problem.action_lower)\n"
        "assert 'jsbsim' not in sys.modules\n"
        "print('ok', plan.status)\n"
    )
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr[-2000:]


def test_autopilot_sim_without_jsbsim_says_how_to_install_it():
    out = run_without_jsbsim("from autopilot.cli import main\nsys.exit(main(['sim']))\n")
    assert out.returncode == 2, out.stdout + out.stderr
    assert "pip install 'rlrco-autopilot[sim]'" in out.stderr and "Traceback" not in out.stderr, out.stderr
