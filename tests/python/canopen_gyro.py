"""python-canopen as the CANopen master of the emulated yaw-rate gyro on a real SocketCAN bus.

What an integrator does with a new sensor node: reset it and wait for its boot-up, read every
object of its EDS by SDO, read its TPDO configuration from the node (not from the EDS), start
it, produce SYNC and decode its TPDO1 by that configuration. The robot stands still, so what
the gyro reads is its bias and noise: the mean of the rates and the slope of the integrated
angle must agree, and both be the emulator's default bias (3.5 mrad/s). Prints one JSON line of
what it saw; exits non-zero on the first check that fails.

usage: canopen_gyro.py BUS EDS NODE_ID
"""

import json
import sys
import time

import canopen

from canopen_checks import Checks, booted_after_reset, read_every_entry

bus, eds, node_id = sys.argv[1], sys.argv[2], int(sys.argv[3])
checks = Checks()
seen, check = checks.seen, checks.check

network = canopen.Network()
network.connect(interface="socketcan", channel=bus)
try:
    node = canopen.RemoteNode(node_id, eds)
    network.add_node(node)
    check(booted_after_reset(node), "a boot-up after reset communication")
    seen["entries_read"] = read_every_entry(node)
    seen["product_code"] = node.sdo[0x1018][2].raw
    check(seen["product_code"] == 2, "the gyro's product code")

    # The PDO configuration as the node has it, read by SDO.
    node.tpdo.read(from_od=False)
    tpdo = node.tpdo[1]
    seen["tpdo1"] = {"cob_id": hex(tpdo.cob_id), "trans_type": tpdo.trans_type, "map": [f"{v.index:04X}:{v.subindex}" for v in tpdo.map]}
    check(tpdo.cob_id == 0x180 + node_id and tpdo.trans_type == 1, "TPDO1 synchronous on its COB-ID")
    check(seen["tpdo1"]["map"] == ["2300:1", "2300:2"], "TPDO1 maps the yaw rate and angle")

    samples = []
    tpdo.add_callback(lambda message: samples.append((time.monotonic(), message[0].raw, message[1].raw)))
    node.nmt.state = "OPERATIONAL"
    network.sync.start(0.01)
    time.sleep(2.0)
    network.sync.stop()
    time.sleep(0.05)
    seen["samples"] = len(samples)
    check(len(samples) >= 100, "TPDO1 on every SYNC")
    (t0, _, angle0), (t1, _, angle1) = samples[0], samples[-1]
    turned = ((angle1 - angle0 + 2**31) % 2**32 - 2**31) * 1e-6
    mean_rate = sum(rate for _, rate, _ in samples[1:]) / (len(samples) - 1) * 1e-6
    seen["mean_rate_rad_s"] = mean_rate
    seen["angle_slope_rad_s"] = turned / (t1 - t0)
    check(abs(seen["angle_slope_rad_s"] - mean_rate) < 1e-3, "the rate is the angle's slope")
    check(abs(mean_rate - 3.5e-3) < 1e-3, "a robot at rest reads the gyro's bias")
finally:
    network.disconnect()

print(json.dumps(seen), flush=True)
