"""MAVLink link layer: bytes <-> typed messages over UDP, TCP and serial (the only pymavlink user).

link = await open_link("udpin:127.0.0.1:14550", source=(255, 190))
link.send(link.codec.mav.heartbeat_encode(...))
msg = await link.recv()
"""

from autopilot.link.address import LinkAddress, parse_link_url
from autopilot.link.codec import MavCodec, mavlink
from autopilot.link.transport import Link, open_link

__all__ = ["Link", "LinkAddress", "MavCodec", "mavlink", "open_link", "parse_link_url"]
