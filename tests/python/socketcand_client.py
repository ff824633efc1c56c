"""python-can's socketcand interface as a client of can-hub: joins the bus over TCP, sends one
frame onto it, and waits for a frame from it. Prints one JSON line of what it received.

usage: socketcand_client.py HOST PORT CHANNEL
"""

import json
import sys
import time

import can

host, port, channel = sys.argv[1], int(sys.argv[2]), sys.argv[3]
bus = can.Bus(interface="socketcand", host=host, port=port, channel=channel)
try:
    # Announce ourselves on the bus until the bench answers with 0x321.
    deadline = time.monotonic() + 10
    answer = None
    while answer is None and time.monotonic() < deadline:
        bus.send(can.Message(arbitration_id=0x123, data=[1, 2, 3], is_extended_id=False))
        message = bus.recv(timeout=0.2)
        if message is not None and message.arbitration_id == 0x321:
            answer = message
    print(json.dumps({"id": None if answer is None else answer.arbitration_id,
                      "data": None if answer is None else list(answer.data),
                      "extended": None if answer is None else answer.is_extended_id}), flush=True)
finally:
    bus.shutdown()
