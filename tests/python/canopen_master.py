"""python-canopen as the CANopen master of one emulated drive on a real SocketCAN bus.

What an integrator does with a new drive, with a third-party master: scan the bus, read every
object of the drive's EDS by SDO, select cyclic synchronous velocity through 0x6502/0x6061,
move long values by segmented and block transfer (0x1008 read, 0x2010 written), remap its
PDOs with tpdo/rpdo.save(), walk BaseNode402 to OPERATION ENABLED, command a
velocity by RPDO and read it back by TPDO, then stop the master's heartbeat and wait for the
drive's EMCY 0x8130. Prints one JSON line of what it saw; exits non-zero on the first check
that fails.

usage: canopen_master.py BUS EDS NODE_ID DEVICE_NAME VELOCITY_COUNTS
"""

import json
import sys
import time

import canopen

from canopen_checks import Checks, booted_after_reset, read_every_entry

bus, eds, node_id, device_name, velocity_counts = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4], int(sys.argv[5])
MASTER = 0x7F
checks = Checks()
seen, check = checks.seen, checks.check

network = canopen.Network()
network.connect(interface="socketcan", channel=bus)
try:
    # Every node answers the scanner's SDO uploads of 0x1000.
    network.scanner.search()
    time.sleep(0.5)
    seen["scanned"] = sorted(network.scanner.nodes)
    check(node_id in network.scanner.nodes, "the drive answers the scan")

    node = canopen.BaseNode402(node_id, eds)
    network.add_node(node)
    check(booted_after_reset(node), "a boot-up after reset communication")
    node.nmt.state = "PRE-OPERATIONAL"
    seen["entries_read"] = read_every_entry(node)
    seen["device_name"] = node.sdo[0x1008].raw
    check(seen["device_name"] == device_name, "0x1008 by segmented upload")

    # Long values by python-canopen's block client (CRC on): the name read, the axis label
    # (0x2010) written by block download and by segmented download, each read back.
    with node.sdo.open(0x1008, 0, "rb", block_transfer=True) as stream:
        seen["device_name_by_block"] = stream.read().decode()
    check(seen["device_name_by_block"] == device_name, "0x1008 by block upload")
    label = b"front-left wheel of the CMo-R, block"
    with node.sdo.open(0x2010, 0, "wb", size=len(label), block_transfer=True) as stream:
        stream.write(label)
    seen["label_by_block"] = node.sdo.upload(0x2010, 0).decode()
    check(seen["label_by_block"] == label.decode(), "0x2010 by block download, read back")
    node.sdo.download(0x2010, 0, b"front-left wheel, segmented")
    with node.sdo.open(0x2010, 0, "rb", block_transfer=True) as stream:
        seen["label_by_segments"] = stream.read().decode()
    check(seen["label_by_segments"] == "front-left wheel, segmented", "0x2010 by segmented download")
    try:
        node.sdo.download(0x1008, 0, b"a name of my own")
        check(False, "0x1008 (const) refuses a segmented download")
    except canopen.SdoAbortedError as error:
        seen["name_write_abort"] = hex(error.code)

    # Refused writes are aborts, not silence.
    try:
        node.sdo[0x6060].raw = 3
        check(False, "0x6060 = 3 (profile velocity) is refused")
    except canopen.SdoAbortedError as error:
        seen["mode_3_abort"] = hex(error.code)

    # Remap: what the drive starts with is read, replaced and saved (CiA 301 sequence).
    node.tpdo.read()
    node.rpdo.read()
    seen["tpdo1_before"] = [hex(v.index) for v in node.tpdo[1].map]
    node.tpdo[1].clear()
    node.tpdo[1].add_variable(0x6041)
    node.tpdo[1].add_variable(0x606C)
    node.tpdo[1].trans_type = 1
    node.tpdo[1].enabled = True
    node.tpdo[2].clear()
    node.tpdo[2].add_variable(0x6064)
    node.tpdo[2].trans_type = 1
    node.tpdo[2].enabled = True
    node.rpdo[1].clear()
    node.rpdo[1].add_variable(0x6040)
    node.rpdo[1].add_variable(0x60FF)
    node.rpdo[1].trans_type = 255
    node.rpdo[1].enabled = True
    node.tpdo.save()
    node.rpdo.save()
    node.tpdo.read()
    seen["tpdo1_after"] = [hex(v.index) for v in node.tpdo[1].map]
    check(seen["tpdo1_after"] == ["0x6041", "0x606c"], "the new TPDO1 mapping reads back")

    # Heartbeats both ways; a lost master quick-stops the drive.
    node.sdo[0x1017].raw = 50
    node.sdo[0x1016][1].raw = (MASTER << 16) | 200
    node.sdo[0x6007].raw = 3
    # Ramp down and hold (quick-stop option 6, or 5 on the profile ramp without 0x6085).
    node.sdo[0x605A].raw = 6 if 0x6085 in node.object_dictionary else 5
    master_heartbeat = network.send_periodic(0x700 + MASTER, [0x05], 0.05)

    node.setup_402_state_machine(read_pdos=False)
    if 0x6502 in node.object_dictionary:
        seen["csv_supported"] = node.is_op_mode_supported("CYCLIC SYNCHRONOUS VELOCITY")
        check(seen["csv_supported"], "0x6502 offers CSV")
    node.sdo[0x6060].raw = 9
    seen["op_mode"] = canopen.profiles.p402.OperationMode.CODE2NAME[node.sdo[0x6061].raw]
    check(seen["op_mode"] == "CYCLIC SYNCHRONOUS VELOCITY", "0x6061 shows CSV")

    node.nmt.state = "OPERATIONAL"
    network.sync.start(0.01)
    time.sleep(0.1)
    frame_lengths = []
    node.tpdo[1].add_callback(lambda pdo: frame_lengths.append(len(pdo.data)))
    node.state = "OPERATION ENABLED"
    seen["state"] = node.state
    check(seen["state"] == "OPERATION ENABLED", "BaseNode402 reaches OPERATION ENABLED")

    node.rpdo[1]["Target velocity"].raw = velocity_counts
    node.rpdo[1]["Controlword"].raw = 0x000F
    node.rpdo[1].transmit()
    time.sleep(0.5)
    seen["velocity_actual"] = node.tpdo[1]["Velocity actual value"].raw
    seen["tpdo1_lengths"] = sorted(set(frame_lengths))
    check(seen["tpdo1_lengths"] == [6], "TPDO1 carries statusword and velocity (6 bytes)")
    check(abs(seen["velocity_actual"] - velocity_counts) <= max(2, abs(velocity_counts) // 50), "velocity follows the RPDO")

    # The master goes silent: the drive reports the lost heartbeat and quick-stops.
    master_heartbeat.stop()
    # `wait` sees only EMCYs after it is called; the log has any that came before.
    emcy = node.emcy.wait(0x8130, timeout=2) or next((e for e in node.emcy.log if e.code == 0x8130), None)
    check(emcy is not None, "EMCY 0x8130 on the lost master heartbeat")
    seen["emcy"] = hex(emcy.code)
    time.sleep(0.3)
    seen["state_after"] = node.state
    check(seen["state_after"] == "QUICK STOP ACTIVE", "quick stop after the lost heartbeat")
    network.sync.stop()
    print(json.dumps(seen), flush=True)
finally:
    network.disconnect()
