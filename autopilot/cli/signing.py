"""`autopilot signing`: MAVLink 2 signing between the companion and the vehicle.

    autopilot signing setup --connect URL --key-file companion.key    # a new key, given to the vehicle
    autopilot fly --signing-key companion.key ...                      # then every flight signs

`setup` writes a new random key to --key-file (never over an existing file: give it to `setup` again to
hand the same key to another vehicle), sends it with SETUP_SIGNING and checks that the vehicle then
signs. The key crosses the link in the clear: set it up only over a link you trust (USB, or a cable
to the companion), never over a radio. Keep the file: a vehicle with a key refuses unsigned frames on
its telemetry ports (ArduPilot accepts unsigned ones on its USB port, channel 0, where `remove`
can clear it). `remove` sends the all-zero key over a signed link.
"""

from __future__ import annotations

import argparse
import asyncio
import os
from pathlib import Path


def add_parser(sub) -> list[str]:
    p = sub.add_parser(
        "signing",
        help="set up or remove MAVLink 2 signing with the vehicle",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    s = p.add_subparsers(dest="signing_command", metavar="ACTION")
    for name, text in (("setup", "give the vehicle a key and check it signs"), ("remove", "remove the key")):
        a = s.add_parser(name, help=text)
        a.add_argument(
            "--connect", default="tcp:127.0.0.1:5760", metavar="URL", help="the vehicle (default tcp:127.0.0.1:5760)"
        )
        a.add_argument(
            "--key-file", type=Path, required=True, metavar="FILE", help="the key (setup: written if absent)"
        )
    return ["signing"]


def run(args) -> int:
    from autopilot.link.codec import read_signing_key
    from autopilot.vehicle import Vehicle

    if args.signing_command is None:
        raise ValueError("give an action: setup or remove (autopilot signing --help)")
    if args.signing_command == "setup" and not args.key_file.exists():
        key = os.urandom(32)
        fd = os.open(args.key_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)  # never over an existing key
        with os.fdopen(fd, "w") as f:
            f.write(key.hex() + "\n")
        print(f"a new signing key in {args.key_file} (keep it: the vehicle will want it)")
    key = read_signing_key(args.key_file)

    async def main() -> None:
        vehicle = await Vehicle.connect(args.connect, key=None if args.signing_command == "setup" else key)
        try:
            await vehicle.setup_signing(key if args.signing_command == "setup" else bytes(32))
        finally:
            await vehicle.close()

    asyncio.run(main())
    done = "signs with the key" if args.signing_command == "setup" else "no longer signs"
    print(f"the vehicle on {args.connect} {done}; fly with --signing-key {args.key_file}")
    return 0
