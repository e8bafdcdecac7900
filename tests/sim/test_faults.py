"""The fault model: a faulty link (loss, latency, outage) and sensor noise, seeded (no sockets)."""

import numpy as np
import pytest

from sim.faults import FaultyLink, LinkFaults, SensorNoise
from sim.quadrotor_fdm import VehicleTruth
from tests.sim.conftest import FakeLink


class Clock:
    now_s = 0.0

    def __call__(self):
        return self.now_s


def faulty(faults, seed=0):
    clock = Clock()
    return FaultyLink(FakeLink("udpin:127.0.0.1:0"), faults, np.random.default_rng(seed), clock), clock


def heartbeat(mav):
    return mav.heartbeat_encode(6, 8, 0, 0, 4)


def test_an_outage_loses_both_ways_then_the_link_is_back():
    link, clock = faulty(LinkFaults(outage_start_s=1.0, outage_s=2.0))
    clock.now_s = 1.5
    link.link.deliver(heartbeat)
    assert list(link.receive()) == []
    link.send(heartbeat(link.link.codec.mav))
    assert link.link.sent == [] and link.lost == 2
    clock.now_s = 3.0
    link.link.deliver(heartbeat)
    assert len(list(link.receive())) == 1
    link.send(heartbeat(link.link.codec.mav))
    assert len(link.link.sent) == 1 and link.lost == 2


def test_latency_holds_outgoing_frames_until_due():
    link, clock = faulty(LinkFaults(latency_s=0.2))
    link.send(heartbeat(link.link.codec.mav))
    clock.now_s = 0.19
    link.flush()
    assert link.link.sent == []
    clock.now_s = 0.2
    link.flush()
    assert len(link.link.sent) == 1 and not link.delayed


def test_loss_is_seeded_and_near_its_probability():
    def lost(seed):
        link, _ = faulty(LinkFaults(loss=0.3), seed)
        for _ in range(1000):
            link.send(heartbeat(link.link.codec.mav))
        return link.lost

    assert lost(1) == lost(1) and 250 < lost(1) < 350


def test_no_noise_is_the_truth_and_draws_nothing():
    truth = VehicleTruth(0.0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), 0.0, True)
    rng = np.random.default_rng(0)
    assert SensorNoise().measure(truth, rng) is truth
    assert rng.random() == np.random.default_rng(0).random()
    noisy = SensorNoise(position_m=1.0).measure(truth, rng)
    assert noisy.position_ned_m.std() > 0 and not noisy.euler_rad.any()


def test_faults_refuse_impossible_values():
    for bad in ({"loss": 1.5}, {"latency_s": -0.1}, {"outage_s": -1.0}):
        with pytest.raises(ValueError):
            LinkFaults(**bad)
