"""Dynamics models side by side on flights none of them was trained on: for each model its check
(passed, the sign of the control effectiveness, the length-scales) and its open-loop RMSE after
1, 10 and 25 steps on each evaluation log (.mcap, .tlog, ArduPilot .BIN, or a table). Prints one
JSON object; the table in docs/learning_from_your_flights.md is made from it.

    python scripts/compare_models.py --model manual=runs/manual.npz --model sysid=runs/sysid.npz \\
        --data runs/rectangle.mcap --data runs/sticks_seed9.BIN
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from autopilot.companion.training import load_training_table  # noqa: E402
from autopilot.learning.model_file import load_model  # noqa: E402
from autopilot.learning.validation import multistep_rmse, split_episodes  # noqa: E402

SHOWN = ("roll_rad", "pitch_rad", "vx_mps", "vy_mps", "x_m", "y_m")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", action="append", required=True, metavar="NAME=FILE", help="a model file, named")
    ap.add_argument("--data", action="append", required=True, type=Path, help="an evaluation log or table")
    args = ap.parse_args()
    try:
        models = {name: load_model(path) for name, _, path in (m.partition("=") for m in args.model)}
        tables = {p.name: load_training_table(p) for p in args.data}
    except (ValueError, OSError) as e:
        print(f"compare_models: {e}", file=sys.stderr)
        return 2
    out = {}
    for name, model in models.items():
        layout, check = model.layout, model.check or {}
        entry = {
            "check_passed": check.get("passed"),
            "effectiveness_sign_ok": {k: v.get("sign_ok_fraction") for k, v in check.get("effectiveness", {}).items()},
            "lengthscales": {
                f"d({r.state})/dt": dict(
                    zip(r.inputs, (round(float(v), 3) for v in gp.kernel.lengthscales), strict=True)
                )
                for r, gp in zip(layout.learned, model.gps, strict=True)
            },
            "rmse": {},
        }
        for data_name, table in tables.items():
            states, actions = split_episodes(table, layout)
            rmse = multistep_rmse(model, states, actions)
            entry["rmse"][data_name] = {h: {s: round(v[s], 4) for s in SHOWN} for h, v in rmse.items()}
        out[name] = entry
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
