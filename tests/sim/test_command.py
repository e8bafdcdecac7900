"""The SITL's command line (sim/command.py): options, settings, announcements, errors (no process)."""

import argparse
import json
import os

import pytest

from autopilot.argv import join_negative_values
from sim.command import COMMA_OPTIONS, add_arguments, announcement, main, settings_from_args
from sim.sitl import LinkFaults, SitlSettings


def parse(*argv):
    return add_arguments(argparse.ArgumentParser()).parse_args(join_negative_values(list(argv), COMMA_OPTIONS))


def test_no_options_make_the_default_settings():
    args = parse()
    assert args.announce == "text"
    s, default = settings_from_args(args), SitlSettings()
    assert s.links == default.links and s.link_faults == (LinkFaults(),)
    for name in ("speedup", "position_estimate_delay_s", "seed", "wind", "noise", "lockstep", "signing_key"):
        assert getattr(s, name) == getattr(default, name), name
    assert s.controller_rate_hz == default.controller_rate_hz


def test_options_with_negative_comma_values_and_several_links():
    args = parse("--wind", "-2,3", "--noise", "0.1,0.05,0.01", "--outage", "4,2", "--link", "udpin:127.0.0.1:0")
    args.link.append("tcpin:127.0.0.1:0")
    s = settings_from_args(args)
    assert (s.wind.north_mps, s.wind.east_mps) == (-2.0, 3.0) and s.noise.attitude_rad == 0.01
    assert len(s.link_faults) == 2 and s.link_faults[1].down(5.0) and not s.link_faults[1].down(6.0)


@pytest.mark.parametrize("option", ["--wind", "--noise", "--outage"])
def test_malformed_comma_values_are_refused_naming_the_option(option):
    with pytest.raises(ValueError, match=option):
        settings_from_args(parse(option, "1,x"))


def test_announcements():
    served = ["tcpin:127.0.0.1:5760", "udpout:127.0.0.1:14550"]
    assert announcement(served) == "SITL vehicle (sysid 1) serving tcpin:127.0.0.1:5760, udpout:127.0.0.1:14550"
    assert json.loads(announcement(served, "json")) == {"serving": served, "pid": os.getpid()}


def test_a_bad_link_is_an_error_with_exit_code_2(capsys):
    assert main(["--link", "ftp:1.2.3.4:5"]) == 2
    assert "sim: error: unknown link kind 'ftp'" in capsys.readouterr().err
