"""The state's age (TIMESYNC): measured on the SITL over loopback UDP, and answers taken as data."""

import asyncio

import pytest
from pymavlink.dialects.v20 import ardupilotmega

from autopilot.link import open_link
from autopilot.vehicle import Vehicle
from sim.faults import LinkFaults
from sim.sitl import SitlSettings
from tests.autopilot.vehicle.peer import sitl_vehicle


@pytest.mark.parametrize("latency_s", [0.0, 0.1])
def test_the_state_age_is_the_links_latency_on_the_sitl(latency_s):
    """The SITL answers TIMESYNC with its own time (as ArduPilot does); its outgoing messages are
    `latency_s` late, so a probe for the newest ATTITUDE heard measures that latency, plus at most
    the 25 Hz stream's period (the newest message heard is up to one period old)."""

    async def main():
        faults = (LinkFaults(latency_s=latency_s),)
        async with sitl_vehicle(SitlSettings(links=("udpin:127.0.0.1:0",), speedup=3.0, link_faults=faults)) as (
            _,
            vehicle,
        ):
            await vehicle.set_message_interval("ATTITUDE", 25)
            await vehicle.telemetry.next("ATTITUDE")
            while vehicle.state_age.answers < 9:
                await vehicle.telemetry.next("ATTITUDE")
                vehicle.state_age.probe(vehicle.time_s)
            age = vehicle.state_age.age_s
            assert age is not None and latency_s - 0.001 <= age <= latency_s + 0.04 + 0.015  # (whole ms)
            assert vehicle.state_age.refused == 0

    asyncio.run(asyncio.wait_for(main(), 30))


def test_timesync_answers_are_data_an_odd_or_hostile_one_never_sets_the_age():
    async def main():
        link = await open_link("udpin:127.0.0.1:0")
        try:
            vehicle = Vehicle(link, 1)
            mav = ardupilotmega.MAVLink(None, srcSystem=1, srcComponent=1)

            def heard(msg):
                msg.pack(mav)
                vehicle._dispatch(msg)

            heard(mav.attitude_encode(10_000, 0, 0, 0, 0, 0, 0))
            age = vehicle.state_age
            first = age._next_id  # our ids start at random: another client's must not match them

            def answer(tc1_s, k):
                heard(mav.timesync_encode(int(tc1_s * 1e9), first + k))

            for k in range(4):
                age.probe(10.0)
                answer(10.03, k)  # answers to our first 4 requests: 30 ms
            assert age.answers == 4 and age.age_s is None  # fewer than 5 answers set nothing
            heard(mav.timesync_encode(int(10.03e9), 1))  # to no request of ours (another client's id)
            age.probe(10.0)
            heard(mav.timesync_encode(2**62, first + 4))  # ours, but the vehicle's clock a century on
            age.probe(10.0)
            answer(9.5, 5)  # ours, from before the state was measured
            heard(mav.timesync_encode(0, first + 6))  # the autopilot's own request: not an answer
            assert age.refused == 3 and age.age_s is None
            age.probe(10.0)
            answer(10.5, 6)  # a late one among good ones: the median holds
            age.probe(10.0)
            answer(10.03, 7)
            assert age.answers == 6 and age.age_s == pytest.approx(0.03)
            for t_ms in range(10_200, 12_200, 200):  # 2 s on without an answer: unknown
                heard(mav.attitude_encode(t_ms, 0, 0, 0, 0, 0, 0))
            assert age.age_s is not None
            heard(mav.attitude_encode(12_200, 0, 0, 0, 0, 0, 0))
            assert age.age_s is None
            age.probe(12.2)
            age.reset()  # a new phase: the answer on its way is ours: neither refused nor this phase's age
            answer(12.23, 8)
            assert age.refused == 3 and age.answers == 6
        finally:
            await link.close()

    asyncio.run(main())
