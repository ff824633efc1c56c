"""SOEM (through pysoem) watching the working counter while the segment's cable breaks.

Run inside the network namespace, on the MainDevice's end of the veth pair:

    python3 soem_cable_break.py IFACE SECONDS

Brings the segment to OP and runs process-data cycles at 1 ms for SECONDS, recording the
working counter SOEM's receive_processdata returns on each (-1: no frame came back). The
emulator's configuration breaks the cable for a while; prints one JSON object: the expected
working counter and the runs of equal working counters in order, as [wkc, cycles] pairs.
"""

import json
import sys
import time

import pysoem

import soem_bring_up

iface = sys.argv[1]
seconds = float(sys.argv[2])
RECEIVE_TIMEOUT_US = 50_000

master = pysoem.Master()
master.open(iface)
try:
    found = master.config_init()
    master.config_map()
    state = soem_bring_up.to_op(master, RECEIVE_TIMEOUT_US)
    runs = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        master.send_processdata()
        wkc = master.receive_processdata(RECEIVE_TIMEOUT_US)
        if runs and runs[-1][0] == wkc:
            runs[-1][1] += 1
        else:
            runs.append([wkc, 1])
        time.sleep(0.001)
    print(json.dumps({"found": found, "op": state == pysoem.OP_STATE, "expected_wkc": master.expected_wkc, "runs": runs}))
finally:
    master.close()
