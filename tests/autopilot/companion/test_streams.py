"""StreamKeeper: a stream a router slowed down is asked for again, not more often than retry_s."""

import asyncio
from types import SimpleNamespace

from autopilot.companion.streams import StreamKeeper


class Vehicle:
    target_system = 1

    def __init__(self):
        self.asked = []

    async def set_message_interval(self, name, hz):
        self.asked.append((name, hz))


def message(kind, t_s, system=1):
    return SimpleNamespace(get_type=lambda: kind, get_srcSystem=lambda: system, time_boot_ms=int(round(t_s * 1000)))


def test_a_slowed_stream_is_asked_for_again_and_a_kept_one_is_not():
    async def scenario():
        vehicle, logged = Vehicle(), []
        keeper = StreamKeeper(vehicle, {"ATTITUDE": 25.0, "LOCAL_POSITION_NED": 25.0}, lambda m, lvl: logged.append(m))
        for k in range(100):  # 4 s: ATTITUDE at 25 Hz throughout, LOCAL_POSITION_NED slowed to 4 Hz after 2 s
            t = k * 0.04
            keeper.observe("in", message("ATTITUDE", t))
            if t < 2.0 or k % 6 == 0:
                keeper.observe("in", message("LOCAL_POSITION_NED", t))
            keeper.observe("in", message("ATTITUDE", t + 0.001, system=2))  # another system's: not counted
            if t >= keeper.window_s:  # once a window of data is in (the flight checks from takeoff on)
                keeper.check(t)
            await asyncio.sleep(0)
        await asyncio.sleep(0)
        return vehicle, logged, keeper

    vehicle, logged, keeper = asyncio.run(scenario())
    assert vehicle.asked and all(a == ("LOCAL_POSITION_NED", 25.0) for a in vehicle.asked)
    assert len(vehicle.asked) == keeper.rerequests == 1  # within 2 s of asking: not again
    assert "LOCAL_POSITION_NED arrives at" in logged[0] and "asking the vehicle again" in logged[0]
