"""A minimal autopilot on a real loopback socket, for tests of the facade's protocol handling: it
sends heartbeats and answers each COMMAND_LONG after `ack_delay_s` with what `answer(msg)` says.
And `sitl_vehicle`: the facade connected to our SITL run in the test's own event loop."""

from __future__ import annotations

import asyncio
import contextlib

from autopilot.link import mavlink, open_link
from autopilot.vehicle import Vehicle
from sim.sitl import SitlSettings, SitlVehicle


@contextlib.asynccontextmanager
async def sitl_vehicle(settings: SitlSettings):
    """(the SITL, the Vehicle connected to it) over loopback UDP (the settings' first link: udpin, the
    companion speaks first); both closed after."""
    sitl = SitlVehicle(settings)
    await sitl.start()
    runner = asyncio.create_task(sitl.run())
    try:
        vehicle = await Vehicle.connect(f"udpout:127.0.0.1:{sitl.links[0].link.local_address[1]}", timeout_s=5)
        try:
            yield sitl, vehicle
        finally:
            await vehicle.close()
    finally:
        sitl.stopped.set()
        await runner
        await sitl.close()


class Autopilot:
    def __init__(self, answer, ack_delay_s: float = 0.1) -> None:
        self.answer, self.ack_delay_s = answer, ack_delay_s
        self.commands: list = []  # every COMMAND_LONG heard, in order

    async def __aenter__(self) -> Autopilot:
        self.link = await open_link("udpin:127.0.0.1:0", source=(1, 1))
        self.port = self.link.local_address[1]
        self._tasks = [asyncio.create_task(self._serve()), asyncio.create_task(self._beat())]
        return self

    async def __aexit__(self, *exc) -> None:
        for t in self._tasks:
            t.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await t
        await self.link.close()

    async def vehicle(self) -> Vehicle:
        return await Vehicle.connect(f"udpout:127.0.0.1:{self.port}", timeout_s=5)

    async def _beat(self) -> None:
        mav = self.link.codec.mav
        while True:
            self.link.send(
                mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 4)
            )
            await asyncio.sleep(0.2)

    async def _serve(self) -> None:
        async for msg in self.link:
            if msg.get_type() == "COMMAND_LONG":
                self.commands.append(msg)
                asyncio.get_running_loop().call_later(self.ack_delay_s, self._ack, msg)

    def _ack(self, msg) -> None:
        mav = self.link.codec.mav
        self.link.send(mav.command_ack_encode(msg.command, self.answer(msg), 0, 0, msg.get_srcSystem(), 0))
