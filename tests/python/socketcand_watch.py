"""python-can's socketcand interface watching a bench run's in-process robot bus: counts SYNCs
and the controller's drive commands for a second, and puts one frame on the bus. Prints one
JSON line.

usage: socketcand_watch.py HOST PORT CHANNEL
"""

import json
import sys
import time

import can

host, port, channel = sys.argv[1], int(sys.argv[2]), sys.argv[3]
bus = can.Bus(interface="socketcand", host=host, port=port, channel=channel)
try:
    seen = {"sync": 0, "rpdo": 0, "frames": 0}
    # A node id no one has (0x6E): its heartbeat is a frame the run must record as injected.
    bus.send(can.Message(arbitration_id=0x76E, data=[0x7F], is_extended_id=False))
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        message = bus.recv(timeout=0.1)
        if message is None:
            continue
        seen["frames"] += 1
        if message.arbitration_id == 0x80:
            seen["sync"] += 1
        elif 0x201 <= message.arbitration_id <= 0x204:
            seen["rpdo"] += 1
    print(json.dumps(seen), flush=True)
finally:
    bus.shutdown()
