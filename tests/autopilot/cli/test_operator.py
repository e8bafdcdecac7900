"""What an operator sees: clear errors naming the file and what was expected, no files left behind
by a failed connect, the live Rerun recording opt-in and never overwritten, progress lines on a
terminal only."""

import io
import socket

import numpy as np
import pytest

from autopilot.cli import main
from autopilot.companion.controllers import ExcitationPilot
from autopilot.companion.estimate import QuadState
from autopilot.experiments.progress import progress_bar
from autopilot.learning.dataset import save_table


def error_of(argv, capsys) -> str:
    assert main(argv) == 2
    return capsys.readouterr().err


def test_a_header_only_csv_says_it_has_no_rows(tmp_path, capsys):
    f = tmp_path / "empty.csv"
    f.write_text("x_m,xdot_mps,theta_rad,thetadot_radps,force_n\n")
    err = error_of(["train", str(f), "--preset", "cartpole", "--out", str(tmp_path / "m.npz")], capsys)
    assert "empty.csv" in err and "no data rows" in err and "zero-size" not in err


def test_wrong_columns_name_what_is_missing_and_what_the_file_has(tmp_path, capsys):
    f = save_table({"x_m": np.zeros(10), "speed": np.ones(10)}, tmp_path / "wrong.csv")
    err = error_of(["train", str(f), "--preset", "cartpole", "--out", str(tmp_path / "m.npz")], capsys)
    assert "xdot_mps" in err and "speed" in err and "episode" not in err


def test_a_file_that_is_not_a_model_is_refused_without_numpy_internals(tmp_path, capsys):
    bad = tmp_path / "objects.npz"
    np.savez(bad, header=np.array([{"a": 1}], dtype=object))  # a pickled object array
    err = error_of(["fly", "--model", str(bad), "--waypoint", "1,0"], capsys)
    assert "objects.npz" in err and "not a model file written by `autopilot train`" in err
    assert "allow_pickle" not in err


def test_few_rows_get_a_warning(tmp_path, capsys):
    rng = np.random.default_rng(0)
    cols = {n: rng.normal(size=300) for n in ("x_m", "xdot_mps", "theta_rad", "thetadot_radps", "force_n")}
    f = save_table(cols, tmp_path / "few.csv")
    main(["train", str(f), "--preset", "cartpole", "--out", str(tmp_path / "m.npz"), "--restarts", "1"])
    assert "collect longer" in capsys.readouterr().err


def refused_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed again: connecting is refused


def test_a_failed_connect_leaves_no_files(tmp_path, capsys):
    log = tmp_path / "fly.mcap"
    rc = main(["collect", "--connect", f"tcp:127.0.0.1:{refused_port()}", "--log", str(log), "--rerun", "file"])
    assert rc != 0
    assert list(tmp_path.iterdir()) == []  # neither the MCAP log nor the .rrd


def test_the_live_rerun_recording_never_overwrites(tmp_path, capsys):
    (tmp_path / "fly.rrd").write_bytes(b"an earlier recording")
    err = error_of(
        ["collect", "--connect", f"tcp:127.0.0.1:{refused_port()}", "--log", str(tmp_path / "fly.mcap"), "--rerun",
         "file"], capsys,
    )  # fmt: skip
    assert "fly.rrd exists" in err
    assert (tmp_path / "fly.rrd").read_bytes() == b"an earlier recording"


def test_progress_is_drawn_on_a_terminal_only():
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    quiet, tty = io.StringIO(), Terminal()
    for stream in (quiet, tty):
        with progress_bar(10, "collecting", unit="s", stream=stream) as bar:
            bar.update(4)
    assert quiet.getvalue() == ""
    assert "collecting" in tty.getvalue() and "4/10" in tty.getvalue()


def test_the_collection_reports_its_progress_in_vehicle_time():
    seen = []
    pilot = ExcitationPilot(1.0, 2.0, on_step=lambda flown_s, samples: seen.append((round(flown_s, 2), samples)))
    for k in range(30):
        pilot.step(QuadState(t_s=10.0 + 0.04 * k, values=np.zeros(8), altitude_m=2.0, climb_mps=0.0, yaw_rad=0.0), k)
    assert seen[0] == (0.0, 1) and seen[25] == (1.0, 26) and pilot.done


def all_options():
    import argparse

    from autopilot.cli import build_parser

    parser, _ = build_parser()
    todo = [("autopilot", parser)]
    while todo:
        name, p = todo.pop()
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                todo += [(f"{name} {k}", sub) for k, sub in a.choices.items()]
            elif a.option_strings and a.help is not argparse.SUPPRESS and a.dest != "help":
                yield name, a


def test_every_option_says_its_default():
    """An option with a value says in its help what it is when not given ("default ...")."""
    import argparse

    silent = [
        f"{cmd} {a.option_strings[-1]}"
        for cmd, a in all_options()
        if not isinstance(a, argparse._StoreTrueAction | argparse._AppendAction)
        and "default" not in (a.help or "")
        and not a.required
    ]
    assert silent == []


def test_help_texts_say_what_the_commands_need(capsys):
    texts = {}
    for command in ("fly", "logs", "train"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        texts[command] = " ".join(capsys.readouterr().out.split())
    assert "required, here or in --config" in texts["fly"]
    assert "Tools for the companion" in texts["logs"]
    assert "(default 0.2)" in texts["train"]


def test_logs_rerun_does_not_overwrite_without_being_asked(tmp_path, capsys):
    from logs.recorder import Recorder

    log = tmp_path / "fly.mcap"
    with Recorder(log) as rec:
        rec.record("/log", {"t_vehicle_s": 0.0, "level": "info", "text": "hello"})
    out = tmp_path / "fly.rrd"
    out.write_bytes(b"kept")
    err = error_of(["logs", "rerun", str(log), "-o", str(out)], capsys)
    assert "fly.rrd exists" in err and out.read_bytes() == b"kept"
    assert main(["logs", "rerun", str(log), "-o", str(out), "--overwrite"]) == 0
    assert out.read_bytes() != b"kept"


def test_train_shows_each_restart_with_its_likelihood_on_a_terminal(tmp_path, monkeypatch, capsys):
    import sys

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    rng = np.random.default_rng(0)
    cols = {n: rng.normal(size=400) for n in ("x_m", "xdot_mps", "theta_rad", "thetadot_radps", "force_n")}
    f = save_table(cols, tmp_path / "d.csv")
    assert main(["train", str(f), "--preset", "cartpole", "--out", str(tmp_path / "m.npz"), "--restarts", "2"]) == 0
    err = capsys.readouterr().err
    assert "restart 2/2" in err and "-log likelihood per point" in err and "4/4" in err  # 2 GPs x 2 restarts
