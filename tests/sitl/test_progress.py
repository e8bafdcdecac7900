"""The demo's pipeline shows its progress on a terminal: the collection in vehicle time, the
training per restart (off a terminal the bars are quiet: tests/autopilot/cli/test_operator.py)."""

import logging
import sys

import pytest

from autopilot.experiments.pipeline import run_pipeline
from autopilot.experiments.progress import log_lines


@pytest.mark.sitl
def test_pipeline_progress_on_a_terminal(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    handler = log_lines(sys.stdout)  # the demo's step lines, as `autopilot demo` shows them
    try:
        run_pipeline(tmp_path, collect_s=30.0, restarts=1, seed=0, progress=True)
    finally:
        logging.getLogger("autopilot").removeHandler(handler)
    out, err = capsys.readouterr()
    assert "[1/3] collecting" in out and "[2/3] training" in out
    assert "collecting: " in err and "30/30" in err  # vehicle seconds flown of the total
    assert "restart 1/1" in err
