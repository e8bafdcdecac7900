"""README's Python snippets run as written (in a folder holding the files they name)."""

import re
import runpy
from pathlib import Path

import pytest

from autopilot.companion.training import settings_for, train_and_check
from autopilot.learning.dataset import load_table
from autopilot.learning.model_file import save_model
from autopilot.learning.presets import quadrotor_layout

ROOT = Path(__file__).resolve().parent.parent
SNIPPETS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)


def test_readme_has_snippets():
    assert SNIPPETS


@pytest.mark.parametrize("code", SNIPPETS, ids=[f"snippet{i}" for i in range(len(SNIPPETS))])
def test_snippet_runs(code, tmp_path, monkeypatch, capsys):
    if "runs/quad.npz" in code:  # the model README's walk-through trains; here from the committed ArduCopter data
        model, _ = train_and_check(
            load_table(ROOT / "tests/data/arducopter_excitation.npz"),
            quadrotor_layout(),
            settings_for("quadrotor", num_restarts=1),
        )
        save_model(model, tmp_path / "runs" / "quad.npz")
    monkeypatch.chdir(tmp_path)
    script = tmp_path / "snippet.py"
    script.write_text(code)
    runpy.run_path(str(script), run_name="__main__")
    assert capsys.readouterr().out.strip()  # it shows something
